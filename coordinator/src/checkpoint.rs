//! What a restarted coordinator needs that the learner does not hold: the run id, the phases it
//! has already evaluated and released, the evaluation history, and how many times it has started
//! (each start writes its own MCAP segment: a finished MCAP file cannot be appended to, and a
//! killed one lacks its footer). Budgets and counts are never here: they come from the learner.
//!
//! Written to `<run dir>/coordinator.json` at every start and after every evaluation and phase
//! switch, by a write to a temporary file and a rename, so a kill leaves the previous state or the
//! new one.

use std::path::{Path, PathBuf};

use proto::v1::Evaluation;
use serde::{Deserialize, Serialize};

use crate::error::CoordinatorError;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CoordinatorState {
    pub run_id: String,
    /// Starts of the coordinator for this run before this one.
    pub restarts: u32,
    /// Finished phases (enum value) and the samples the learner accepted in them.
    pub done: Vec<(i32, u64)>,
    pub evals: Vec<SavedEval>,
}

/// An [`Evaluation`] in JSON (NaN, "not measured", as null).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedEval {
    pub phase: i32,
    pub policy_version: u64,
    pub at_samples: u64,
    pub episodes: u32,
    pub success_rate: f64,
    pub mean_gate_error: Option<f64>,
    pub mean_lap_time: Option<f64>,
    pub mean_return: f64,
    /// absent in states saved before it was measured
    #[serde(default)]
    pub lap_rate: f64,
    pub unix_time_ms: u64,
}

impl From<&Evaluation> for SavedEval {
    fn from(e: &Evaluation) -> Self {
        let finite = |x: f64| x.is_finite().then_some(x);
        Self {
            phase: e.phase,
            policy_version: e.policy_version,
            at_samples: e.at_samples,
            episodes: e.episodes,
            success_rate: e.success_rate,
            mean_gate_error: finite(e.mean_gate_error),
            mean_lap_time: finite(e.mean_lap_time),
            mean_return: e.mean_return,
            lap_rate: e.lap_rate,
            unix_time_ms: e.unix_time_ms,
        }
    }
}

impl From<&SavedEval> for Evaluation {
    fn from(e: &SavedEval) -> Self {
        Self {
            phase: e.phase,
            policy_version: e.policy_version,
            at_samples: e.at_samples,
            episodes: e.episodes,
            success_rate: e.success_rate,
            mean_gate_error: e.mean_gate_error.unwrap_or(f64::NAN),
            mean_lap_time: e.mean_lap_time.unwrap_or(f64::NAN),
            mean_return: e.mean_return,
            lap_rate: e.lap_rate,
            unix_time_ms: e.unix_time_ms,
        }
    }
}

pub fn state_path(run_dir: &Path) -> PathBuf {
    run_dir.join("coordinator.json")
}

/// The MCAP file of the `restarts`-th start: `run.mcap`, then `run.1.mcap`, `run.2.mcap`, …
pub fn mcap_path(run_dir: &Path, restarts: u32) -> PathBuf {
    if restarts == 0 { run_dir.join("run.mcap") } else { run_dir.join(format!("run.{restarts}.mcap")) }
}

fn io(path: &Path, source: std::io::Error) -> CoordinatorError {
    CoordinatorError::Io { path: path.display().to_string(), source }
}

impl CoordinatorState {
    /// The saved state of a run directory, if the coordinator ran there before.
    pub fn load(run_dir: &Path) -> Result<Option<Self>, CoordinatorError> {
        let path = state_path(run_dir);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io(&path, e)),
        };
        serde_json::from_str(&text).map(Some).map_err(|e| CoordinatorError::Config {
            key: "coordinator.json".into(),
            reason: format!("{}: {e} (delete it to start the run's bookkeeping afresh)", path.display()),
        })
    }

    pub fn save(&self, run_dir: &Path) -> Result<(), CoordinatorError> {
        let path = state_path(run_dir);
        let tmp = path.with_extension("json.tmp");
        let bytes = serde_json::to_vec_pretty(self).expect("plain data serialises");
        std::fs::write(&tmp, bytes).map_err(|e| io(&tmp, e))?;
        std::fs::rename(&tmp, &path).map_err(|e| io(&path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_round_trips_with_unmeasured_metrics() {
        let dir = std::env::temp_dir().join(format!("bootfly-coord-state-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(CoordinatorState::load(&dir).unwrap(), None);
        let e = Evaluation {
            phase: 2,
            policy_version: 7,
            mean_gate_error: f64::NAN,
            mean_lap_time: 7.5,
            lap_rate: 42.5,
            ..Default::default()
        };
        let s = CoordinatorState {
            run_id: "r-1".into(),
            restarts: 1,
            done: vec![(1, 4096)],
            evals: vec![SavedEval::from(&e)],
        };
        s.save(&dir).unwrap();
        let back = CoordinatorState::load(&dir).unwrap().unwrap();
        assert_eq!(back, s);
        let e2 = Evaluation::from(&back.evals[0]);
        assert!(e2.mean_gate_error.is_nan());
        assert_eq!((e2.policy_version, e2.mean_lap_time, e2.lap_rate), (7, 7.5, 42.5));
        // a state saved before the lap rate was measured still loads
        let mut old = serde_json::to_value(&back.evals[0]).unwrap();
        old.as_object_mut().unwrap().remove("lap_rate");
        assert_eq!(serde_json::from_value::<SavedEval>(old).unwrap().lap_rate, 0.0);
        assert_eq!(mcap_path(&dir, 0).file_name().unwrap(), "run.mcap");
        assert_eq!(mcap_path(&dir, 2).file_name().unwrap(), "run.2.mcap");
        std::fs::write(state_path(&dir), "{not json").unwrap();
        assert!(CoordinatorState::load(&dir).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
