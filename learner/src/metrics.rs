//! Training metrics as JSON lines with CleanRL's names (`charts/episodic_return`,
//! `losses/value_loss`, `charts/alpha`, `perf/SPS`, …), shared by the phases of a pipeline run.
//!
//! Every line carries its `phase`, a phase-local `iteration` and the phase's `global_step` (env
//! steps). Timing values live under `perf/`, so everything else is a deterministic function of the
//! seed (what the resume and determinism tests compare). A resumed phase first drops the lines it
//! wrote after its checkpoint, so the file reads as one uninterrupted run.

use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::checkpoint::write_file_atomic;
use crate::error::LearnerError;

/// One metrics record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricsLine {
    pub phase: String,
    pub iteration: u64,
    pub global_step: u64,
    #[serde(flatten)]
    pub values: BTreeMap<String, f64>,
}

impl MetricsLine {
    pub fn new(phase: &str, iteration: u64, global_step: u64) -> Self {
        Self { phase: phase.to_string(), iteration, global_step, values: BTreeMap::new() }
    }

    /// Records `value` under `name`; non-finite values are left out (JSON has no NaN).
    pub fn set(&mut self, name: &str, value: f64) -> &mut Self {
        if value.is_finite() {
            self.values.insert(name.to_string(), value);
        }
        self
    }

    pub fn get(&self, name: &str) -> Option<f64> {
        self.values.get(name).copied()
    }

    /// The line without its `perf/` (timing) values.
    pub fn deterministic(&self) -> Self {
        let values = self
            .values
            .iter()
            .filter(|(k, _)| !k.starts_with("perf/"))
            .map(|(k, v)| (k.clone(), *v))
            .collect();
        Self { values, ..self.clone() }
    }
}

/// Appends metrics lines to a file (or nowhere) and forwards them to an optional callback.
pub struct MetricsSink<'a> {
    file: Option<(fs::File, PathBuf)>,
    callback: Option<&'a mut dyn FnMut(&MetricsLine)>,
}

impl<'a> MetricsSink<'a> {
    /// `path = None` writes nothing.
    pub fn new(
        path: Option<&Path>,
        callback: Option<&'a mut dyn FnMut(&MetricsLine)>,
    ) -> Result<Self, LearnerError> {
        let file = match path {
            Some(p) => {
                if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                    fs::create_dir_all(dir).map_err(|e| LearnerError::io(dir, e))?;
                }
                let f = fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(p)
                    .map_err(|e| LearnerError::io(p, e))?;
                Some((f, p.to_path_buf()))
            }
            None => None,
        };
        Ok(Self { file, callback })
    }

    pub fn write(&mut self, line: &MetricsLine) -> Result<(), LearnerError> {
        if let Some((f, p)) = &mut self.file {
            let mut bytes = serde_json::to_vec(line).map_err(|e| LearnerError::Checkpoint {
                path: p.display().to_string(),
                reason: e.to_string(),
            })?;
            bytes.push(b'\n');
            f.write_all(&bytes).map_err(|e| LearnerError::io(p, e))?;
        }
        if let Some(cb) = self.callback.as_mut() {
            cb(line);
        }
        Ok(())
    }
}

/// All lines of a metrics file (a missing file has none).
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsLine>, LearnerError> {
    let text = match fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(LearnerError::io(path, e)),
    };
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            serde_json::from_str(l).map_err(|e| LearnerError::Checkpoint {
                path: path.display().to_string(),
                reason: e.to_string(),
            })
        })
        .collect()
}

/// Rewrites `path` without the lines of `phase` past iteration `upto` (what a phase resumed from
/// the checkpoint of iteration `upto` will write again).
pub fn truncate_phase(path: &Path, phase: &str, upto: u64) -> Result<(), LearnerError> {
    retain(path, |l| l.phase != phase || l.iteration <= upto)
}

/// Rewrites `path` without any line of `phase` (a phase that restarts from scratch).
pub fn remove_phase(path: &Path, phase: &str) -> Result<(), LearnerError> {
    retain(path, |l| l.phase != phase)
}

fn retain(path: &Path, keep: impl Fn(&MetricsLine) -> bool) -> Result<(), LearnerError> {
    if !path.exists() {
        return Ok(());
    }
    let keep: Vec<MetricsLine> = read_metrics(path)?.into_iter().filter(|l| keep(l)).collect();
    let mut out = Vec::new();
    for l in &keep {
        out.extend(serde_json::to_vec(l).map_err(|e| LearnerError::Checkpoint {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?);
        out.push(b'\n');
    }
    write_file_atomic(path, &out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_round_trip_flat_and_truncate_per_phase() {
        let dir = std::env::temp_dir().join(format!("bootfly-metrics-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let path = dir.join("metrics.jsonl");
        {
            let mut sink = MetricsSink::new(Some(&path), None).unwrap();
            for (phase, it) in [("il", 1), ("il", 2), ("rl", 1), ("rl", 2), ("rl", 3)] {
                let mut l = MetricsLine::new(phase, it, it * 10);
                l.set("losses/value_loss", 0.5).set("perf/SPS", 1e3).set("charts/alpha", f64::NAN);
                sink.write(&l).unwrap();
            }
        }
        let text = fs::read_to_string(&path).unwrap();
        assert!(text.lines().next().unwrap().contains("\"losses/value_loss\":0.5"), "{text}");
        let lines = read_metrics(&path).unwrap();
        assert_eq!(lines.len(), 5);
        assert_eq!(lines[0].get("charts/alpha"), None);
        assert_eq!(lines[0].deterministic().get("perf/SPS"), None);
        truncate_phase(&path, "rl", 1).unwrap();
        let kept: Vec<(String, u64)> =
            read_metrics(&path).unwrap().into_iter().map(|l| (l.phase, l.iteration)).collect();
        assert_eq!(kept, [("il".into(), 1), ("il".into(), 2), ("rl".into(), 1)]);
        let _ = fs::remove_dir_all(&dir);
    }
}
