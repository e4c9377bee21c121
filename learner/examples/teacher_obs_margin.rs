//! How precise a state estimate the teacher needs: it flies with the env's training-time
//! observation error (`sim::ObsNoise`: correlated position, attitude and velocity errors, τ 0.1 s)
//! on its privileged input, as a student's implicit state estimate would give it, and we count
//! the episodes that ended (crashes) and gates per ended episode. Where the teacher crashes under
//! an error of a given size, a student whose estimate is that imprecise cannot fly its labels.
//!
//! ```text
//! cargo run --release -p learner --example teacher_obs_margin -- policy.bin [track] [steps_per_env]
//! ```

use sim::{EnvConfig, EpisodeStats, ObsNoise, VecEnv};

mod teacher_probe;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let teacher_probe::ProbeArgs { teacher, track_name: name, track, steps } = teacher_probe::parse()?;
    let n = 32;
    let err = |position: f64, attitude_deg: f64, velocity: f64| ObsNoise {
        position,
        attitude_deg,
        velocity,
        ..ObsNoise::default()
    };
    let cases = [
        ("clean", err(0.0, 0.0, 0.0)),
        ("position 0.1 m", err(0.1, 0.0, 0.0)),
        ("position 0.2 m", err(0.2, 0.0, 0.0)),
        ("attitude 2°", err(0.0, 2.0, 0.0)),
        ("attitude 4°", err(0.0, 4.0, 0.0)),
        ("velocity 0.2 m/s", err(0.0, 0.0, 0.2)),
        ("velocity 0.5 m/s", err(0.0, 0.0, 0.5)),
        ("0.1 m, 2°, 0.2 m/s", err(0.1, 2.0, 0.2)),
        ("0.2 m, 4°, 0.5 m/s", err(0.2, 4.0, 0.5)),
    ];
    for (label, obs_noise) in cases {
        let env = EnvConfig { track: name.clone(), obs_noise, ..EnvConfig::default() };
        let mut venv = VecEnv::with_track(&env, track.clone(), n, 1)?;
        let mut act = vec![0.0f32; n * 4];
        let mut eps: Vec<EpisodeStats> = Vec::new();
        for _ in 0..steps {
            teacher.mean_actions(venv.teacher_obs(), n, &mut act)?;
            venv.step(&act);
            venv.drain_episodes_into(&mut eps);
        }
        let crashed = eps.iter().filter(|e| matches!(e.outcome, sim::Outcome::Crashed(_))).count();
        let gates: f64 = eps.iter().map(|e| e.gates_passed as f64).sum::<f64>() / eps.len().max(1) as f64;
        println!(
            "{label:22} ended {:4} of which crashed {:5.1}% | gates per ended episode {gates:5.1}",
            eps.len(),
            100.0 * crashed as f64 / eps.len().max(1) as f64
        );
    }
    Ok(())
}
