//! The evaluation protocol of the paper (§4.1, DESIGN.md §7): N trials from starts uniform in the
//! start cube, each until it completes `max_laps` laps or `max_steps` steps; success rate, mean gate
//! error, lap times, returns and crash causes.

use std::collections::BTreeMap;
use std::ops::Range;

use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::env::{CrashCause, Disturbances, EnvConfig, EpisodeStats, Outcome};
use crate::track::Track;
use crate::vec_env::VecEnv;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    pub trials: usize,
    pub max_laps: u32,
    pub max_steps: u32,
    pub seed: u64,
    pub disturbances: Disturbances,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            trials: 100,
            max_laps: 10,
            max_steps: 3000,
            seed: 1_000_003,
            disturbances: Disturbances::default(),
        }
    }
}

/// Metrics over all trials. `None` where nothing was measured (e.g. no gate ever passed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub trials: usize,
    /// % of trials that ended by the lap count or the time limit without a crash or missed gate
    pub success_rate: f64,
    /// mean distance to the gate centre over all gate passings, m
    pub mean_gate_error: Option<f64>,
    /// mean lap time over completed laps after the first, s
    pub lap_time: Option<f64>,
    /// mean time of the first lap (includes the start), s
    pub first_lap_time: Option<f64>,
    pub mean_return: f64,
    pub mean_laps: f64,
    /// % of trials that completed at least one lap. Not SR: the paper's §4.1 calls SR "the ratio
    /// of completed laps to total trials", which a one-lap reading turns into this number, so it
    /// is reported beside SR (docs/results.md, "What a lap-based reading of SR gives").
    #[serde(default)]
    pub lap_rate: f64,
    pub mean_gates_passed: f64,
    /// trials that ended in each crash cause
    pub crash_causes: BTreeMap<String, usize>,
    pub episodes: Vec<EpisodeStats>,
}

impl EvalReport {
    pub fn from_episodes(episodes: Vec<EpisodeStats>) -> Self {
        let n = episodes.len().max(1) as f64;
        let mut crash_causes = BTreeMap::new();
        let (mut ok, mut ge_sum, mut ge_n, mut lt_sum, mut lt_n, mut fl_sum, mut fl_n) =
            (0, 0.0, 0, 0.0, 0, 0.0, 0);
        for e in &episodes {
            match e.outcome {
                Outcome::Crashed(c) => *crash_causes.entry(c.name().to_string()).or_insert(0) += 1,
                Outcome::TimeLimit | Outcome::LapsCompleted => ok += 1,
            }
            ge_sum += e.gate_error_sum;
            ge_n += e.gate_errors;
            lt_sum += e.later_lap_time_sum;
            lt_n += e.later_laps;
            if let Some(t) = e.first_lap_time {
                fl_sum += t;
                fl_n += 1;
            }
        }
        let mean = |s: f64, c: u32| (c > 0).then(|| s / c as f64);
        Self {
            trials: episodes.len(),
            success_rate: 100.0 * ok as f64 / n,
            mean_gate_error: mean(ge_sum, ge_n),
            lap_time: mean(lt_sum, lt_n),
            first_lap_time: mean(fl_sum, fl_n),
            mean_return: episodes.iter().map(|e| e.episode_return).sum::<f64>() / n,
            mean_laps: episodes.iter().map(|e| e.laps as f64).sum::<f64>() / n,
            lap_rate: 100.0 * episodes.iter().filter(|e| e.laps >= 1).count() as f64 / n,
            mean_gates_passed: episodes.iter().map(|e| e.gates_passed as f64).sum::<f64>() / n,
            crash_causes,
            episodes,
        }
    }

    /// A one-line summary: `SR 97.0% | MGE 0.31 m | LT 7.85 s (first 8.90 s) | laps … | return …`.
    pub fn summary(&self) -> String {
        let opt =
            |v: Option<f64>, unit: &str| v.map(|x| format!("{x:.2} {unit}")).unwrap_or_else(|| "-".into());
        let crashes: Vec<String> = self.crash_causes.iter().map(|(k, v)| format!("{k}={v}")).collect();
        format!(
            "SR {:.1}% | MGE {} | LT {} (first {}) | laps {:.2} (≥ 1 in {:.1}%) | return {:.1} | crashes [{}]",
            self.success_rate,
            opt(self.mean_gate_error, "m"),
            opt(self.lap_time, "s"),
            opt(self.first_lap_time, "s"),
            self.mean_laps,
            self.lap_rate,
            self.mean_return,
            crashes.join(" ")
        )
    }
}

/// A policy over a whole batch of environments: reads what it needs from the vec-env (privileged
/// observations, student observations, or — for scripted pilots — the environments themselves) and
/// writes E × 4 actions.
pub trait BatchPolicy {
    fn act(&mut self, env: &VecEnv, actions: &mut [f32]);
}

impl<F: FnMut(&VecEnv, &mut [f32])> BatchPolicy for F {
    fn act(&mut self, env: &VecEnv, actions: &mut [f32]) {
        self(env, actions)
    }
}

/// The environment config evaluation runs under: the training config with the protocol's episode
/// limits and disturbances.
pub fn eval_env_config(cfg: &EnvConfig, eval: &EvalConfig) -> EnvConfig {
    EnvConfig {
        max_laps: eval.max_laps,
        max_steps: eval.max_steps,
        disturbances: eval.disturbances,
        // Training-time actuation and observation noise are never part of the protocol.
        action_noise: Default::default(),
        obs_noise: Default::default(),
        ..cfg.clone()
    }
}

/// Runs `eval.trials` single-episode trials in parallel and reports the metrics.
pub fn evaluate(
    cfg: &EnvConfig,
    track: Track,
    eval: &EvalConfig,
    policy: &mut impl BatchPolicy,
) -> Result<EvalReport, SimError> {
    evaluate_recorded(cfg, track, eval, policy, 0).map(|(report, _)| report)
}

/// One trial's flown path: the drone's pose at the start and after every control step until its
/// episode ended (for run logs and 3D viewers).
#[derive(Clone, Debug, PartialEq)]
pub struct Flight {
    pub env_index: usize,
    /// s between poses (the control period)
    pub dt: f64,
    /// world-frame position (m) and attitude quaternion q_WB as (w, x, y, z)
    pub poses: Vec<([f64; 3], [f64; 4])>,
}

/// [`evaluate`], also recording the flights of the first `record` trials (fewer if there are
/// fewer trials). Recording does not change what is flown.
pub fn evaluate_recorded(
    cfg: &EnvConfig,
    track: Track,
    eval: &EvalConfig,
    policy: &mut impl BatchPolicy,
    record: usize,
) -> Result<(EvalReport, Vec<Flight>), SimError> {
    if eval.trials == 0 {
        return Err(SimError::Invalid { key: "eval.trials".into(), reason: "must be >= 1".into() });
    }
    let env_cfg = eval_env_config(cfg, eval);
    let mut venv = VecEnv::with_track(&env_cfg, track, eval.trials, eval.seed)?.single_episode();
    let record = record.min(eval.trials);
    let pose = |venv: &VecEnv, i: usize| {
        let s = venv.envs()[i].state();
        let q = s.attitude;
        ([s.position.x, s.position.y, s.position.z], [q.w, q.i, q.j, q.k])
    };
    let mut flights: Vec<Flight> =
        (0..record).map(|i| Flight { env_index: i, dt: env_cfg.dt(), poses: vec![pose(&venv, i)] }).collect();
    let mut actions = vec![0.0f32; eval.trials * 4];
    let mut episodes = Vec::with_capacity(eval.trials);
    let mut was_done = vec![false; record];
    while !venv.all_done() {
        policy.act(&venv, &mut actions);
        venv.step(&actions);
        for (f, done) in flights.iter_mut().zip(&mut was_done) {
            if !*done {
                f.poses.push(pose(&venv, f.env_index));
                *done = venv.done()[f.env_index];
            }
        }
        venv.drain_episodes_into(&mut episodes);
    }
    episodes.sort_by_key(|e| e.env_index);
    Ok((EvalReport::from_episodes(episodes), flights))
}

/// Counts of every crash cause, zeros included (for tables with fixed columns).
pub fn crash_cause_columns(report: &EvalReport) -> Vec<(&'static str, usize)> {
    CrashCause::ALL
        .iter()
        .map(|c| (c.name(), report.crash_causes.get(c.name()).copied().unwrap_or(0)))
        .collect()
}

/// One gate's record over an evaluation: how often it was the target and how many trials crashed
/// (or missed it) while it was. Every episode starts targeting gate 0, so the gate an episode ended
/// on is `gates_passed mod n_gates`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GateRecord {
    pub attempts: u32,
    pub crashes: u32,
}

/// Where on the track the trials ended in a crash: one [`GateRecord`] per gate of a track with
/// `n_gates` gates (a gate is attempted by every trial that passed it, and by a trial that crashed
/// while it was next; a trial still flying at the time limit is not counted as attempting its
/// next gate).
pub fn gate_records(report: &EvalReport, n_gates: usize) -> Vec<GateRecord> {
    gate_records_of_laps(report, n_gates, 0..usize::MAX)
}

/// [`gate_records`] counting only the attempts made on the laps in `laps` (0 is the first lap).
/// The first lap enters gate 0 from the start cube, at rest; every later one from the last gate,
/// at racing speed — a student that cannot sense its own motion can fly one and not the other.
pub fn gate_records_of_laps(report: &EvalReport, n_gates: usize, laps: Range<usize>) -> Vec<GateRecord> {
    let mut records = vec![GateRecord::default(); n_gates];
    if n_gates == 0 {
        return records;
    }
    for e in &report.episodes {
        let crashed = matches!(e.outcome, Outcome::Crashed(_));
        let attempts = e.gates_passed as usize + usize::from(crashed);
        for k in (0..attempts).filter(|k| laps.contains(&(k / n_gates))) {
            records[k % n_gates].attempts += 1;
        }
        let g = e.gates_passed as usize;
        if crashed && laps.contains(&(g / n_gates)) {
            records[g % n_gates].crashes += 1;
        }
    }
    records
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(gates_passed: u32, outcome: Outcome) -> EpisodeStats {
        EpisodeStats { gates_passed, outcome, ..crate::env::empty_stats(0) }
    }

    #[test]
    fn gate_records_put_each_crash_on_the_gate_it_was_flying_to() {
        let report = EvalReport::from_episodes(vec![
            // crashed before the first gate
            episode(0, Outcome::Crashed(CrashCause::Ground)),
            // passed 0, 1, 2, then crashed on its way to gate 0 of the second lap
            episode(3, Outcome::Crashed(CrashCause::GateRim)),
            // passed 0 and 1, then ran out of time: gate 2 was not attempted
            episode(2, Outcome::TimeLimit),
        ]);
        let r = gate_records(&report, 3);
        assert_eq!(r[0], GateRecord { attempts: 4, crashes: 2 });
        assert_eq!(r[1], GateRecord { attempts: 2, crashes: 0 });
        assert_eq!(r[2], GateRecord { attempts: 1, crashes: 0 });
        assert!(gate_records(&report, 0).is_empty());
        // Split by lap: the crash on the way to gate 0 after gate 2 is the second lap's.
        let first = gate_records_of_laps(&report, 3, 0..1);
        let later = gate_records_of_laps(&report, 3, 1..usize::MAX);
        assert_eq!(first[0], GateRecord { attempts: 3, crashes: 1 });
        assert_eq!(later[0], GateRecord { attempts: 1, crashes: 1 });
        assert_eq!((later[1], later[2]), (GateRecord::default(), GateRecord::default()));
        for g in 0..3 {
            assert_eq!(first[g].attempts + later[g].attempts, r[g].attempts);
            assert_eq!(first[g].crashes + later[g].crashes, r[g].crashes);
        }
    }

    #[test]
    fn lap_rate_counts_trials_with_a_lap_whether_or_not_they_crashed() {
        let lapped = |laps, outcome| EpisodeStats { laps, ..episode(3 * laps, outcome) };
        let report = EvalReport::from_episodes(vec![
            lapped(1, Outcome::Crashed(CrashCause::GateRim)),
            lapped(2, Outcome::Crashed(CrashCause::Ground)),
            lapped(0, Outcome::TimeLimit),
            lapped(0, Outcome::Crashed(CrashCause::GateRim)),
        ]);
        assert_eq!(report.lap_rate, 50.0);
        assert_eq!(report.success_rate, 25.0);
        assert_eq!(report.mean_laps, 0.75);
    }
}
