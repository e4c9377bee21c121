//! How precise the on-board filter behind `--obs corners-ekf` is (`sim::Estimator`: gyro and
//! commanded thrust fused with the noisy u-sorted corner detections against the gate map), and
//! whether that is precise enough to fly on. Two flights per gyro model, 32 envs each:
//!
//! - *open loop*: the teacher flies the true state; the filter runs beside it and its attitude
//!   (angle of R̂ᵀR, and the tilt alone: the angle between the estimated and true body z axes),
//!   velocity and position errors are collected;
//! - *closed loop*: the teacher flies the filter's estimate in place of the true position,
//!   attitude, velocity and body rates, and the episodes that ended (crashes) are counted with
//!   the gates they passed, as `teacher_obs_margin` does for synthetic errors.
//!
//! ```text
//! cargo run --release -p learner --example estimator_accuracy -- policy.bin [track] [steps_per_env]
//! ```

use sim::observation::teacher_layout as at;
use sim::{ActionNoise, AeroCoeffs, AeroModel, RandomizationConfig};
use sim::{
    Disturbances, EnvConfig, EpisodeStats, Estimator, FilterTuning, ImuNoise, RateSource, TEACHER_OBS_DIM,
    VecEnv, teacher_observation,
};

mod teacher_probe;

/// A position error beyond this counts the filter as lost, m.
const LOST: f64 = 1.0;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let teacher_probe::ProbeArgs { teacher, track_name: name, track, steps } = teacher_probe::parse()?;
    let n = 32;
    let (tuning, clean, mismatch, disturbances) = tuning_args()?;
    let gyros = [
        ("exact gyro", ImuNoise::default()),
        (
            "gyro bias 0.02 + white 0.05 rad/s",
            ImuNoise { gyro_bias: 0.02, gyro: 0.05, ..ImuNoise::default() },
        ),
    ];
    for (label, imu_noise) in gyros {
        for closed in [false, true] {
            let mut env = EnvConfig {
                track: name.clone(),
                imu_noise,
                student_obs: true,
                history: 1,
                disturbances,
                ..EnvConfig::default()
            };
            if clean {
                (env.camera.noise_px, env.camera.dropout) = (0.0, 0.0);
            }
            if mismatch.realistic {
                env.aero = AeroModel::Realistic(AeroCoeffs::default());
            }
            if mismatch.randomized {
                env.randomization =
                    RandomizationConfig { enabled: true, gate_scale: 0.0, ..Default::default() };
            }
            env.action_noise = ActionNoise { std: mismatch.action_noise, tau: 0.1 };
            let mut venv = VecEnv::with_track(&env, track.clone(), n, 1)?;
            let mut filters: Vec<_> = (0..n).map(|_| Estimator::new(venv.shared(), tuning)).collect();
            let mut act = vec![0.0f32; n * 4];
            let mut obs = vec![0.0f32; n * TEACHER_OBS_DIM];
            let mut eps: Vec<EpisodeStats> = Vec::new();
            let (mut att, mut tilt, mut vel, mut pos) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            let (mut lost, mut matched, mut frames) = (0usize, 0usize, 0usize);
            let c = env.corner_dim();
            for step in 0..=steps {
                let shared = venv.shared();
                for (i, filter) in filters.iter_mut().enumerate() {
                    let mut sensed = [0.0f32; TEACHER_OBS_DIM];
                    sensed
                        .copy_from_slice(&venv.teacher_obs()[i * TEACHER_OBS_DIM..(i + 1) * TEACHER_OBS_DIM]);
                    venv.envs()[i].sense_imu(&mut sensed);
                    let fresh = step == 0 || venv.terminated()[i] || venv.truncated()[i];
                    matched +=
                        filter.advance(shared, fresh, &sensed, &venv.corner_frames()[i * c..(i + 1) * c]);
                    frames += 1;
                    let e = &venv.envs()[i];
                    let s = e.state();
                    let r = s.rotation();
                    let (dp, dv) =
                        ((filter.position() - s.position).norm(), (filter.velocity() - s.velocity).norm());
                    if e.step_count() >= 30 {
                        let rel = filter.rotation().tr_mul(&r);
                        let angle = ((rel.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
                        att.push(angle);
                        tilt.push(
                            filter
                                .rotation()
                                .column(2)
                                .dot(&r.column(2))
                                .clamp(-1.0, 1.0)
                                .acos()
                                .to_degrees(),
                        );
                        vel.push(dv);
                        pos.push(dp);
                        lost += (dp > LOST) as usize;
                    }
                    let row = &mut obs[i * TEACHER_OBS_DIM..(i + 1) * TEACHER_OBS_DIM];
                    row.copy_from_slice(&venv.teacher_obs()[i * TEACHER_OBS_DIM..(i + 1) * TEACHER_OBS_DIM]);
                    if closed {
                        let mut last = [0.0f32; 4];
                        last.copy_from_slice(&row[at::LAST_ACTION]);
                        let omega = filter.rates();
                        let gate = &shared.track.gates[e.next_gate()];
                        teacher_observation(
                            filter.position(),
                            filter.rotation(),
                            filter.velocity(),
                            &omega,
                            gate,
                            &last,
                            row,
                        );
                    }
                }
                if step == steps {
                    break;
                }
                teacher.mean_actions(&obs, n, &mut act)?;
                venv.step(&act);
                venv.drain_episodes_into(&mut eps);
            }
            let q = |v: &mut Vec<f64>, f: f64| {
                v.sort_by(f64::total_cmp);
                v.get(((v.len().max(1) - 1) as f64 * f) as usize).copied().unwrap_or(f64::NAN)
            };
            let crashed = eps.iter().filter(|e| matches!(e.outcome, sim::Outcome::Crashed(_))).count();
            let gates = eps.iter().map(|e| e.gates_passed as f64).sum::<f64>() / eps.len().max(1) as f64;
            println!(
                "{label} {}: attitude ° median {:.2} p90 {:.2} p99 {:.2} | tilt ° median {:.2} p90 {:.2} | \
                 velocity m/s median {:.3} p90 {:.3} p99 {:.3} | position m median {:.3} p90 {:.3} | lost (> {LOST} m) {:.2}% | \
                 corners used per frame {:.1} | episodes ended {} crashed {:.1}% gates per ended {:.1}",
                if closed { "closed loop" } else { "open loop" },
                q(&mut att, 0.5),
                q(&mut att, 0.9),
                q(&mut att, 0.99),
                q(&mut tilt, 0.5),
                q(&mut tilt, 0.9),
                q(&mut vel, 0.5),
                q(&mut vel, 0.9),
                q(&mut vel, 0.99),
                q(&mut pos, 0.5),
                q(&mut pos, 0.9),
                100.0 * lost as f64 / pos.len().max(1) as f64,
                matched as f64 / frames.max(1) as f64,
                eps.len(),
                100.0 * crashed as f64 / eps.len().max(1) as f64,
                gates,
            );
        }
    }
    Ok(())
}

/// What the flown vehicle has that the filter's nominal model lacks.
#[derive(Default)]
struct Mismatch {
    realistic: bool,
    randomized: bool,
    action_noise: f64,
}

/// `key=value` arguments after the probe's three set [`FilterTuning`] fields or, for
/// `blackout_prob`, `jump_prob` and `jump_size`, the env's evaluation disturbances (paper
/// Table 3); `clean` switches the camera's noise and dropout off, `no_gyro` predicts the rates
/// with the vehicle model instead of reading the gyro ([`RateSource::Model`]); `realistic`,
/// `randomized` (mass, thrust map and drag) and `action_noise=STD` fly a vehicle the filter's
/// nominal model does not know, and `filter_realistic` gives that model the realistic
/// aerodynamics ([`FilterTuning::aero`]).
fn tuning_args() -> Result<(FilterTuning, bool, Mismatch, Disturbances), Box<dyn std::error::Error>> {
    let mut t = FilterTuning::default();
    let mut d = Disturbances::default();
    let mut clean = false;
    let mut m = Mismatch::default();
    for arg in std::env::args().skip(4) {
        match arg.as_str() {
            "clean" => clean = true,
            "no_gyro" => t.rates = RateSource::Model,
            "realistic" => m.realistic = true,
            "filter_realistic" => t.aero = AeroModel::Realistic(AeroCoeffs::default()),
            "randomized" => m.randomized = true,
            pair => {
                let (key, value) = pair.split_once('=').ok_or(format!("{pair}: want key=value or a flag"))?;
                let value: f64 = value.parse()?;
                match key {
                    "start_attitude" => t.start_attitude = value,
                    "start_bias" => t.start_bias = value,
                    "accel" => t.accel = value,
                    "position" => t.position = value,
                    "gyro" => t.gyro = value,
                    "bias_walk" => t.bias_walk = value,
                    "rate_noise" => t.rate_noise = value,
                    "gate_chi2" => t.gate_chi2 = value,
                    "ambiguity" => t.ambiguity = value,
                    "blackout_prob" => d.blackout_prob = value,
                    "jump_prob" => d.jump_prob = value,
                    "jump_size" => d.jump_size = value,
                    "action_noise" => m.action_noise = value,
                    _ => {
                        return Err(
                            format!("{key}: not a FilterTuning, Disturbances or mismatch field").into()
                        );
                    }
                }
            }
        }
    }
    Ok((t, clean, m, d))
}
