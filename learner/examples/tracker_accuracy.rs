//! How often the u-sorted corner tracker (`learner::corner_tracker`, behind `--obs corners-delta`
//! in the paper's u order) follows the wrong corner along the teacher's own flight. The teacher
//! flies three copies of each env at once: one camera in gate order without noise (whose slots
//! are the corners' identities), and the tracker on u-sorted corners without noise and with the
//! camera's configured noise and dropout. A tracked corner is compared with the noise-free corner
//! nearest to it (within the noise's reach) that was also seen the step before; its motion is
//! counted wrong when it is further from that corner's true motion than the noise can explain.
//!
//! ```text
//! cargo run --release -p learner --example tracker_accuracy -- policy.bin [track] [steps]
//! ```

use learner::corner_tracker::CornerTracker;
use sim::{CornerOrder, EnvConfig, VecEnv};

mod teacher_probe;

/// Corners moving at most this much per step (normalised image units) count as slow: what the
/// prediction can follow within `MATCH_RADIUS`.
const SLOW: f32 = 0.05;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let teacher_probe::ProbeArgs { teacher, track_name: name, track, steps } = teacher_probe::parse()?;
    let noisy = EnvConfig { track: name, student_obs: true, history: 1, ..EnvConfig::default() };
    let mut clean = noisy.clone();
    (clean.camera.noise_px, clean.camera.dropout) = (0.0, 0.0);
    let mut truth = clean.clone();
    truth.camera.order = CornerOrder::Gate;
    let (n, c) = (16, noisy.corner_dim());
    // the noise moves a coordinate by at most this much (u, v normalised) per frame
    let reach = [
        (noisy.camera.noise_px / noisy.camera.width as f64) as f32,
        (noisy.camera.noise_px / noisy.camera.height as f64) as f32,
    ];
    for (label, cfg, tol) in [("no noise", &clean, [1e-6, 1e-6]), ("paper noise", &noisy, reach)] {
        let mut seen = VecEnv::with_track(cfg, track.clone(), n, 1)?;
        let mut ids = VecEnv::with_track(&truth, track.clone(), n, 1)?;
        let mut trackers: Vec<_> = (0..n).map(|_| CornerTracker::new(c / 2)).collect();
        let (mut shown, mut motion) = (vec![0.0f32; c], vec![0.0f32; c]);
        let mut before = ids.corner_frames().to_vec();
        let mut act = vec![0.0f32; n * 4];
        // (true motion per step, whether the tracker's was wrong) of every compared corner
        let mut compared: Vec<(f32, bool)> = Vec::new();
        for (i, t) in trackers.iter_mut().enumerate() {
            t.update(&seen.corner_frames()[i * c..(i + 1) * c], &mut shown, &mut motion);
        }
        for _ in 0..steps {
            teacher.mean_actions(ids.teacher_obs(), n, &mut act)?;
            seen.step(&act);
            ids.step(&act);
            if seen.teacher_obs() != ids.teacher_obs() {
                return Err("the two cameras' flights diverged".into());
            }
            let now_ids = ids.corner_frames();
            for (i, t) in trackers.iter_mut().enumerate() {
                if seen.terminated()[i] || seen.truncated()[i] {
                    t.reset();
                }
                t.update(&seen.corner_frames()[i * c..(i + 1) * c], &mut shown, &mut motion);
                if seen.terminated()[i] || seen.truncated()[i] {
                    continue;
                }
                let (now, prev) = (&now_ids[i * c..(i + 1) * c], &before[i * c..(i + 1) * c]);
                for k in 0..c / 2 {
                    let (p, m) = (&shown[2 * k..2 * k + 2], &motion[2 * k..2 * k + 2]);
                    if p[0] < 0.0 || m == [0.0, 0.0] {
                        continue; // an empty slot, or a corner without two detections yet
                    }
                    let near = |j: &usize| {
                        let q = &now[2 * j..2 * j + 2];
                        q[0] >= 0.0 && (q[0] - p[0]).abs() <= tol[0] && (q[1] - p[1]).abs() <= tol[1]
                    };
                    let Some(j) = (0..c / 2).find(near) else { continue };
                    if prev[2 * j] < 0.0 {
                        continue;
                    }
                    let want = [now[2 * j] - prev[2 * j], now[2 * j + 1] - prev[2 * j + 1]];
                    // differencing two noisy detections errs by at most twice the reach
                    let wrong = (0..2).any(|a| (m[a] - want[a]).abs() > 2.0 * tol[a] + 1e-6);
                    compared.push(((want[0].powi(2) + want[1].powi(2)).sqrt(), wrong));
                }
            }
            before.copy_from_slice(now_ids);
        }
        compared.sort_by(|a, b| a.0.total_cmp(&b.0));
        let n_all = compared.len().max(1);
        let q = |f: f64| compared.get((f * (n_all - 1) as f64) as usize).map_or(0.0, |c| c.0);
        let wrong_share =
            |c: &[(f32, bool)]| 100.0 * c.iter().filter(|c| c.1).count() as f64 / c.len().max(1) as f64;
        let slow = compared.partition_point(|c| c.0 <= SLOW);
        println!(
            "{label:12}: {} tracked corners compared, {:.2}% with a wrong motion ({:.2}% of those moving \
             ≤ {SLOW} per step, {:.2}% of the faster {:.1}%) | true motion per step median {:.4}, 90% {:.4}, 99% {:.4}",
            compared.len(),
            wrong_share(&compared),
            wrong_share(&compared[..slow]),
            wrong_share(&compared[slow..]),
            100.0 * (compared.len() - slow) as f64 / n_all as f64,
            q(0.5),
            q(0.9),
            q(0.99)
        );
    }
    Ok(())
}
