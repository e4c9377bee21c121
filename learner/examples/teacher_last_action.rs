//! How much the teacher's action depends on its own last action, an input the corner student
//! cannot see: the teacher flies 32 envs, and at every step its action is also computed with the
//! last-action slice of its observation replaced (by zeros, or by the action of `k` steps ago).
//! Prints, per action dimension, the RMS of that difference next to the RMS of the step-to-step
//! change of the labels; then flies the teacher *on* the replaced input and counts crashes.
//! A large share of label variance explained by the last action bounds what a student without it
//! can imitate (and a student given it learns to copy it).
//!
//! ```text
//! cargo run --release -p learner --example teacher_last_action -- policy.bin [track] [steps_per_env]
//! ```

use std::collections::VecDeque;

use sim::observation::teacher_layout::LAST_ACTION;
use sim::{EnvConfig, EpisodeStats, TEACHER_OBS_DIM, VecEnv};

mod teacher_probe;

/// What replaces the last action in the teacher's observation.
#[derive(Clone, Copy, Debug)]
enum Replace {
    Zeros,
    Delayed(usize),
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let teacher_probe::ProbeArgs { teacher, track_name: name, track, steps } = teacher_probe::parse()?;
    let n = 32;
    for replace in [Replace::Zeros, Replace::Delayed(1), Replace::Delayed(3), Replace::Delayed(6)] {
        for fly_replaced in [false, true] {
            let env = EnvConfig { track: name.clone(), ..EnvConfig::default() };
            let mut venv = VecEnv::with_track(&env, track.clone(), n, 1)?;
            let mut act = vec![0.0f32; n * 4];
            let mut alt = vec![0.0f32; n * 4];
            let mut prev = vec![0.0f32; n * 4];
            let mut obs = vec![0.0f32; n * TEACHER_OBS_DIM];
            let mut history: VecDeque<Vec<f32>> = VecDeque::new();
            let (mut diff2, mut change2, mut count) = ([0.0f64; 4], [0.0f64; 4], 0usize);
            let mut eps: Vec<EpisodeStats> = Vec::new();
            for _ in 0..steps {
                obs.copy_from_slice(venv.teacher_obs());
                teacher.mean_actions(&obs, n, &mut act)?;
                for e in 0..n {
                    let row = &mut obs[e * TEACHER_OBS_DIM..(e + 1) * TEACHER_OBS_DIM];
                    match replace {
                        Replace::Zeros => row[LAST_ACTION].fill(0.0),
                        // Before k steps have passed, the oldest action the history holds.
                        Replace::Delayed(k) => {
                            if let Some(old) = history.get(history.len().saturating_sub(k)) {
                                row[LAST_ACTION].copy_from_slice(&old[e * 4..(e + 1) * 4]);
                            }
                        }
                    }
                }
                teacher.mean_actions(&obs, n, &mut alt)?;
                for i in 0..n * 4 {
                    diff2[i % 4] += f64::from(act[i] - alt[i]).powi(2);
                    change2[i % 4] += f64::from(act[i] - prev[i]).powi(2);
                }
                count += n;
                let flown = if fly_replaced { &alt } else { &act };
                // What the teacher's next observation will carry as its last action.
                history.push_back(flown.clone());
                if history.len() > 8 {
                    history.pop_front();
                }
                prev.copy_from_slice(flown);
                venv.step(flown);
                venv.drain_episodes_into(&mut eps);
            }
            let rms = |s: &[f64; 4]| s.map(|x| (x / count as f64).sqrt());
            let crashed = eps.iter().filter(|e| matches!(e.outcome, sim::Outcome::Crashed(_))).count();
            let gates: f64 = eps.iter().map(|e| e.gates_passed as f64).sum::<f64>() / eps.len().max(1) as f64;
            println!(
                "{replace:?} flying {}: RMS(a − a_replaced) {:.3?} | RMS step change {:.3?} | crashed {crashed} ({gates:.1} gates each)",
                if fly_replaced { "replaced" } else { "true" },
                rms(&diff2),
                rms(&change2),
            );
        }
    }
    Ok(())
}
