//! How much perturbation the teacher recovers from: it flies with (a) white Gaussian noise of σ
//! added to every action, (b) the env's correlated actuation noise (`sim::ActionNoise`, what
//! robust teachers train under), or (c) its action replaced by the hover command with
//! probability p per env and step; we report the episodes that ended within the flight, the
//! share of them that crashed, and gates per ended episode. DAgger's labels are only useful where the
//! teacher can still recover, so a teacher that crashes under mild perturbation caps imitation.
//!
//! ```text
//! cargo run --release -p learner --example teacher_margin -- policy.bin [track] [steps_per_env]
//! ```

use sim::vehicle::GRAVITY;
use sim::{ActionNoise, EnvConfig, EpisodeStats, Rng, VecEnv};

mod teacher_probe;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let teacher_probe::ProbeArgs { teacher, track_name: name, track, steps } = teacher_probe::parse()?;
    let std: Vec<f32> = teacher.log_std().iter().map(|l| l.exp()).collect();
    println!("action std {std:.3?}");
    let clean = EnvConfig { track: name.clone(), ..EnvConfig::default() };
    let ou = |std: f64, tau: f64| EnvConfig { action_noise: ActionNoise { std, tau }, ..clean.clone() };
    let n = 32;
    for (label, env, p, sigma) in [
        ("clean", clean.clone(), 0.0, 0.0),
        ("white σ 0.1", clean.clone(), 1.0, 0.1),
        ("white σ 0.3", clean.clone(), 1.0, 0.3),
        ("correlated σ 0.1 τ 0.05 s", ou(0.1, 0.05), 0.0, 0.0),
        ("correlated σ 0.2 τ 0.1 s", ou(0.2, 0.1), 0.0, 0.0),
        ("hover 10% of steps", clean.clone(), 0.1, -1.0),
        ("hover 20% of steps", clean.clone(), 0.2, -1.0),
    ] {
        let mut venv = VecEnv::with_track(&env, track.clone(), n, 1)?;
        // Hover: collective = g, zero rates (`sim::Command::to_action`'s collective map).
        let hover = [(2.0 * GRAVITY / venv.envs()[0].vehicle().collective_max - 1.0) as f32, 0.0, 0.0, 0.0];
        let mut rng = Rng::new(3);
        let mut act = vec![0.0f32; n * 4];
        let mut eps: Vec<EpisodeStats> = Vec::new();
        for _ in 0..steps {
            teacher.mean_actions(venv.teacher_obs(), n, &mut act)?;
            for a in act.chunks_exact_mut(4) {
                if sigma >= 0.0 {
                    for x in a.iter_mut() {
                        *x = (*x + (sigma * rng.normal()) as f32).clamp(-1.0, 1.0);
                    }
                } else if rng.bernoulli(p) {
                    a.copy_from_slice(&hover);
                }
            }
            venv.step(&act);
            venv.drain_episodes_into(&mut eps);
        }
        let crashed = eps.iter().filter(|e| matches!(e.outcome, sim::Outcome::Crashed(_))).count();
        let gates: f64 = eps.iter().map(|e| e.gates_passed as f64).sum::<f64>() / eps.len().max(1) as f64;
        println!(
            "{label:28} ended {:4} of which crashed {:5.1}% | gates per ended episode {gates:6.1}",
            eps.len(),
            100.0 * crashed as f64 / eps.len().max(1) as f64
        );
    }
    Ok(())
}
