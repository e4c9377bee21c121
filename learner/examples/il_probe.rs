//! Probe how well the corner student can regress an expert: collect β = 1 data from the scripted
//! pilot, train with a constant learning rate and report train / held-out MSE per action
//! dimension against the label variance, then the closed-loop evaluation.
//!
//! ```text
//! cargo run --release -p learner --example il_probe -- [steps_per_env] [grad_steps] [lr] [history] [track] [noise_px] [dropout] [scripted|policy.bin]
//! ```

use learner::imitation::{CollectSpec, Expert, StudentTrainer, collect};
use learner::{ActorInput, StudentObs, evaluate_policy};
use policy::burn::tensor::Device;
use policy::{ActorConfig, Policy};
use sim::{EnvConfig, EvalConfig, Rng, ScriptedPilot, Track};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, d: f64| args.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    let (steps, grad_steps, lr, h) =
        (arg(0, 1000.0) as usize, arg(1, 3000.0) as usize, arg(2, 1e-3), arg(3, 32.0) as usize);
    let name = args.get(4).cloned().unwrap_or_else(|| "splits".into());
    let mut env = EnvConfig { student_obs: true, history: h, track: name, ..EnvConfig::default() };
    env.camera.noise_px = arg(5, env.camera.noise_px);
    env.camera.dropout = arg(6, env.camera.dropout);
    println!("camera noise {} px, dropout {}", env.camera.noise_px, env.camera.dropout);
    let track = Track::builtin(args.get(4).map(String::as_str).unwrap_or("splits"))?;
    let expert = match args.get(7).map(String::as_str) {
        None | Some("scripted") => Expert::Scripted(ScriptedPilot::default()),
        Some(path) => Expert::Learned(Box::new(Policy::from_bytes(&std::fs::read(path)?, &Device::flex())?)),
    };
    let spec = CollectSpec {
        env: &env,
        obs: &StudentObs::corners(),
        track: &track,
        num_envs: 32,
        steps_per_env: steps,
        env_seed: 1,
        beta: 1.0,
        rollin: learner::imitation::RollIn::default(),
        record_executed: false,
        aux_labels: false,
    };
    let data = collect(&spec, &expert, None, &mut Rng::new(1))?.data;
    let held = collect(
        &CollectSpec { env_seed: 2, steps_per_env: steps / 4, ..spec },
        &expert,
        None,
        &mut Rng::new(2),
    )?
    .data;
    let n = data.len();
    let mut mean = [0.0f64; 4];
    let mut var = [0.0f64; 4];
    for i in 0..n {
        for (m, y) in mean.iter_mut().zip(data.label(i)) {
            *m += *y as f64 / n as f64;
        }
    }
    for i in 0..n {
        for ((v, m), y) in var.iter_mut().zip(&mean).zip(data.label(i)) {
            *v += (*y as f64 - m).powi(2) / n as f64;
        }
    }
    println!("{n} samples; label mean {mean:.3?} var {var:.4?}");
    let saturated = (0..n).filter(|&i| data.label(i)[0] > 0.99).count();
    println!("collective label > 0.99 in {:.1}% of samples", 100.0 * saturated as f64 / n as f64);
    let cfg = ActorConfig::student_corners(h);
    let mut t = StudentTrainer::new(&cfg, 1, &Device::flex(), 2, 10.0, 0.0)?;
    let sample: Vec<usize> = (0..n).step_by((n / 20_000).max(1)).collect();
    t.fit_normalizer(&data, &sample, h)?;
    let mut rng = Rng::new(7);
    let (mut w, mut l) = (Vec::new(), Vec::new());
    let per_dim = |t: &StudentTrainer,
                   d: &learner::imitation::FrameDataset|
     -> Result<[f64; 4], Box<dyn std::error::Error>> {
        let idx: Vec<usize> = (0..d.len()).step_by((d.len() / 4096).max(1)).collect();
        let (mut w, mut l) = (Vec::new(), Vec::new());
        d.gather_windows(&idx, h, &mut w);
        d.gather_labels(&idx, &mut l);
        let mut out = vec![0.0; l.len()];
        t.policy()?.mean_actions(&w, idx.len(), &mut out)?;
        let (mut e, mut bias) = ([0.0f64; 4], [0.0f64; 4]);
        for (i, (o, y)) in out.iter().zip(&l).enumerate() {
            e[i % 4] += ((o - y) as f64).powi(2) / idx.len() as f64;
            bias[i % 4] += (o - y) as f64 / idx.len() as f64;
        }
        println!("    bias (prediction − label) {bias:.4?}");
        Ok(e)
    };
    for g in 0..=grad_steps {
        if g % 500 == 0 {
            let (tr, he) = (per_dim(&t, &data)?, per_dim(&t, &held)?);
            let ev = evaluate_policy(
                &t.policy()?,
                ActorInput::corners(),
                &env,
                track.clone(),
                &EvalConfig { trials: 16, max_steps: 1500, ..EvalConfig::default() },
            )?;
            println!(
                "step {g:5} train mse {tr:.4?} held-out {he:.4?} | eval SR {:.0} gates {:.2} return {:.1}",
                ev.success_rate, ev.mean_gates_passed, ev.mean_return
            );
            let lens: Vec<(u32, u32)> = ev.episodes.iter().map(|e| (e.length, e.gates_passed)).collect();
            println!("    {} | (length, gates) {lens:?}", ev.summary());
        }
        let idx: Vec<usize> = (0..512).map(|_| rng.below(n as u64) as usize).collect();
        data.gather_windows(&idx, h, &mut w);
        data.gather_labels(&idx, &mut l);
        t.step(&w, &l, 512, lr)?;
    }
    Ok(())
}
