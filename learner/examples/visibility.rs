//! How often the student is blind: fly the expert (β = 1) and report, over its corner frames, the
//! fraction with no visible corner, with fewer than four, and the longest blind stretch.
//! A student without an IMU can only hold attitude from what it sees, so long blind stretches
//! bound what imitation can reach whatever the algorithm.
//!
//! ```text
//! cargo run --release -p learner --example visibility -- [scripted|path/to/policy.bin] [track] [steps_per_env]
//! ```

use learner::StudentObs;
use learner::imitation::{CollectSpec, Expert, collect};
use policy::Policy;
use policy::burn::tensor::Device;
use sim::{EnvConfig, Rng, ScriptedPilot, Track};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let who = args.first().cloned().unwrap_or_else(|| "scripted".into());
    let name = args.get(1).cloned().unwrap_or_else(|| "splits".into());
    let steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let expert = if who == "scripted" {
        Expert::Scripted(ScriptedPilot::default())
    } else {
        Expert::Learned(Box::new(Policy::from_bytes(&std::fs::read(&who)?, &Device::flex())?))
    };
    let env = EnvConfig { student_obs: true, history: 1, track: name.clone(), ..EnvConfig::default() };
    let track = Track::builtin(&name)?;
    let spec = CollectSpec {
        env: &env,
        obs: &StudentObs::corners(),
        track: &track,
        num_envs: 16,
        steps_per_env: steps,
        env_seed: 1,
        beta: 1.0,
        rollin: learner::imitation::RollIn::default(),
        record_executed: false,
        aux_labels: false,
    };
    let out = collect(&spec, &expert, None, &mut Rng::new(1))?;
    let d = &out.data;
    let n = d.len();
    let mut run = vec![0u32; n];
    let (mut blind, mut few, mut longest) = (0usize, 0usize, 0u32);
    let mut hist = [0usize; 17];
    for i in 0..n {
        let visible = d.frame(i).chunks_exact(2).filter(|c| c[0] >= 0.0).count();
        hist[visible.min(16)] += 1;
        if visible == 0 {
            blind += 1;
            run[i] = 1 + d.prev(i).map_or(0, |p| run[p]);
            longest = longest.max(run[i]);
        }
        if visible < 4 {
            few += 1;
        }
    }
    println!("{who} on {name}: {n} frames, {} episodes finished", out.episodes.len());
    println!(
        "blind {:.1}% | < 4 corners {:.1}% | longest blind stretch {longest} steps ({:.2} s)",
        100.0 * blind as f64 / n as f64,
        100.0 * few as f64 / n as f64,
        longest as f64 / env.control_hz
    );
    println!("visible-corner histogram (0..=16): {hist:?}");
    Ok(())
}
