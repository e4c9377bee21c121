//! The run config: one TOML file read by the coordinator, the learner and `bootfly train`.

use learner::TeacherConfig;
use learner::service::LearnerServiceConfig;
use serde::{Deserialize, Serialize};

use crate::error::CoordinatorError;

/// Evaluation schedule of the plan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanConfig {
    pub name: String,
    /// Evaluate the current policy every this many accepted samples (0: only at phase ends).
    pub eval_every_samples: u64,
}

impl Default for PlanConfig {
    fn default() -> Self {
        Self { name: "run".into(), eval_every_samples: 0 }
    }
}

/// How actors are sized and watched.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceSection {
    /// E per actor (0: `teacher.num_envs / 2`).
    pub actor_envs: usize,
    pub heartbeat_interval_ms: u32,
    /// An actor without a heartbeat for this long is dead.
    pub lease_ms: u32,
    /// How often the coordinator polls the learner and snapshots the status.
    pub poll_ms: u64,
}

impl Default for ServiceSection {
    fn default() -> Self {
        Self { actor_envs: 0, heartbeat_interval_ms: 500, lease_ms: 3000, poll_ms: 200 }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    pub plan: PlanConfig,
    pub service: ServiceSection,
    pub learner: LearnerServiceConfig,
    /// Phase I. (Phases II/III will add `[imitation]` and `[finetune]` sections.)
    pub teacher: TeacherConfig,
}

fn bad(key: &str, reason: impl Into<String>) -> CoordinatorError {
    CoordinatorError::Config { key: key.into(), reason: reason.into() }
}

impl RunConfig {
    /// Parses and validates; TOML errors name the key serde stopped at.
    pub fn from_toml(text: &str) -> Result<Self, CoordinatorError> {
        let cfg: RunConfig = toml::from_str(text).map_err(|e| {
            let key = toml_error_key(&e, text);
            bad(&key, e.message().to_string())
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn validate(&self) -> Result<(), CoordinatorError> {
        learner::service::validate_for_service(&self.teacher).map_err(|e| match e {
            learner::LearnerError::Config { key, reason } => {
                let key =
                    if key.starts_with("teacher.") { key.to_string() } else { format!("teacher.{key}") };
                bad(&key, reason)
            }
            other => bad("teacher", other.to_string()),
        })?;
        let e = self.actor_envs();
        if e == 0 || e > self.teacher.num_envs {
            return Err(bad("service.actor_envs", format!("must be in 1..={}", self.teacher.num_envs)));
        }
        if self.service.lease_ms <= self.service.heartbeat_interval_ms {
            return Err(bad("service.lease_ms", "must exceed service.heartbeat_interval_ms"));
        }
        Ok(())
    }

    pub fn actor_envs(&self) -> usize {
        if self.service.actor_envs == 0 {
            (self.teacher.num_envs / 2).max(1)
        } else {
            self.service.actor_envs
        }
    }
}

/// The dotted key of a TOML error: toml reports a byte span; the key is the table header above
/// it plus the key on that line.
fn toml_error_key(e: &toml::de::Error, text: &str) -> String {
    let Some(span) = e.span() else { return "config".into() };
    let before = &text[..span.start.min(text.len())];
    let table = before
        .lines()
        .rev()
        .find_map(|l| l.trim().strip_prefix('[').and_then(|l| l.strip_suffix(']')))
        .map(|t| t.trim().to_string());
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line = &text[line_start..];
    let key = line.split('=').next().map(str::trim).filter(|k| !k.is_empty() && !k.starts_with('['));
    match (table, key) {
        (Some(t), Some(k)) => format!("{t}.{k}"),
        (Some(t), None) => t,
        (None, Some(k)) => k.to_string(),
        (None, None) => "config".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_value_names_its_key() {
        let e = RunConfig::from_toml("[teacher]\nnum_envs = \"many\"\n").unwrap_err();
        assert!(e.to_string().contains("teacher.num_envs"), "{e}");
        let e = RunConfig::from_toml("[teacher]\nnum_envs = 8\nrollout_steps = 8\ntotal_steps = 100\n")
            .unwrap_err();
        assert!(e.to_string().contains("teacher.total_steps"), "{e}");
    }
}
