//! The run config: one TOML file read by the coordinator, the learner and `bootfly train`.

use std::path::PathBuf;

use learner::TeacherConfig;
use learner::finetune::{FinetuneConfig, RlMethod};
use learner::imitation::{IlMethod, ImitationConfig};
use learner::service::{LearnerServiceConfig, ServicePlan};
use policy::ActorConfig;
use serde::{Deserialize, Serialize};

use crate::error::CoordinatorError;

/// The plan: which phases run, and the evaluation schedule. Without `il` and `rl` a run is
/// Phase I only (the teacher).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanConfig {
    pub name: String,
    /// Evaluate the current policy every this many accepted samples of a phase (0: only at
    /// phase ends).
    pub eval_every_samples: u64,
    /// Phase I loads this trained teacher (`policy.bin`) instead of training one.
    pub teacher_path: Option<PathBuf>,
    /// Phase II: `bc` or `dagger` (settings in `[il]`, the pipeline's imitation config).
    pub il: Option<IlMethod>,
    /// Phase III: `ours`, `vanilla`, `pirlnav` or `scratch` (settings in `[rl]`, the pipeline's
    /// fine-tuning config).
    pub rl: Option<RlMethod>,
    /// H, the student's history length (`[student]` must take H corner frames).
    pub history: usize,
    /// Trials of every evaluation whose flights go into the run log (Foxglove scene and
    /// transforms; 0: none).
    pub eval_flights: usize,
    /// Log what the camera saw on those flights every this many control steps (PNG images with
    /// the projected gate corners, `/eval/camera`; 0: no images — they cost ≈ 10 kB each).
    pub eval_camera_every: usize,
    /// A pixel student: the frozen encoder artifact (`bootfly pretrain-encoder`) whose embeddings
    /// the student's TCN reads (`[student]` streams = `[embed]`). Unset: corner frames.
    pub encoder: Option<PathBuf>,
}

impl Default for PlanConfig {
    fn default() -> Self {
        Self {
            name: "run".into(),
            eval_every_samples: 0,
            teacher_path: None,
            il: None,
            rl: None,
            history: 32,
            eval_flights: 2,
            eval_camera_every: 0,
            encoder: None,
        }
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
    /// T of the actors' imitation batches (a DAgger round's last batch is cut to its budget).
    pub il_rollout_steps: usize,
}

impl Default for ServiceSection {
    fn default() -> Self {
        Self { actor_envs: 0, heartbeat_interval_ms: 500, lease_ms: 3000, poll_ms: 200, il_rollout_steps: 64 }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    pub plan: PlanConfig,
    pub service: ServiceSection,
    pub learner: LearnerServiceConfig,
    /// Phase I, and the env (`teacher.env`) and seed of every phase.
    pub teacher: TeacherConfig,
    /// The student's architecture (phases II and III).
    pub student: ActorConfig,
    /// Phase II settings (used when `plan.il` is set; its `method` follows `plan.il`).
    pub il: ImitationConfig,
    /// Phase III settings (used when `plan.rl` is set).
    pub rl: FinetuneConfig,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            plan: PlanConfig::default(),
            service: ServiceSection::default(),
            learner: LearnerServiceConfig::default(),
            teacher: TeacherConfig::default(),
            student: ActorConfig::student_corners(PlanConfig::default().history),
            il: ImitationConfig::default(),
            rl: FinetuneConfig::default(),
        }
    }
}

/// The first phase that runs: the teacher, unless it is loaded.
pub fn first_phase(cfg: &RunConfig) -> proto::v1::Phase {
    cfg.phases().first().map_or(proto::v1::Phase::Teacher, |p| p.phase())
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

    /// What the learner runs, in order.
    pub fn service_plan(&self) -> ServicePlan {
        ServicePlan {
            teacher: self.teacher.clone(),
            teacher_path: self.plan.teacher_path.clone(),
            history: self.plan.history,
            student: self.student.clone(),
            il: self.plan.il.map(|m| ImitationConfig { method: m, ..self.il.clone() }),
            il_rollout_steps: self.service.il_rollout_steps,
            rl: self.plan.rl.map(|m| (m, self.rl.clone())),
            encoder: self.plan.encoder.clone(),
        }
    }

    /// The phases that run, in order, with their budgets (nothing accepted yet).
    pub fn phases(&self) -> Vec<proto::v1::PhaseProgress> {
        if self.is_multi_phase() {
            self.service_plan().phases()
        } else {
            let p = proto::v1::PhaseProgress {
                phase: proto::v1::Phase::Teacher.into(),
                algorithm: "ppo".into(),
                accepted_samples: 0,
                budget_samples: self.teacher.total_steps,
            };
            vec![p]
        }
    }

    /// Whether the run has phases after the teacher (served by `learner::service::run_plan`).
    pub fn is_multi_phase(&self) -> bool {
        self.plan.il.is_some() || self.plan.rl.is_some()
    }

    pub fn validate(&self) -> Result<(), CoordinatorError> {
        // Keys of the learner crate's errors are relative to their section (`il.rounds`,
        // `rl.adaptive`, `student`, `teacher.total_steps` or a bare teacher key).
        let keyed = |e: learner::LearnerError, section: &str| match e {
            learner::LearnerError::Config { key, reason } => {
                let known = ["teacher", "il.", "rl.", "student", "plan.", "service."];
                let key = if known.iter().any(|k| key.starts_with(k)) {
                    key.to_string()
                } else {
                    format!("{section}.{key}")
                };
                bad(&key, reason)
            }
            // the env's own keys (`env.reward.…`) sit under the teacher's table, whose env every phase runs
            learner::LearnerError::Sim(e) if e.key().is_some_and(|k| k.starts_with("env.")) => {
                bad(&format!("teacher.{}", e.key().unwrap_or_default()), e.to_string())
            }
            other => bad(section, other.to_string()),
        };
        if self.plan.teacher_path.is_none() {
            learner::service::validate_for_service(&self.teacher).map_err(|e| keyed(e, "teacher"))?;
        }
        if self.is_multi_phase() {
            self.service_plan().validate().map_err(|e| keyed(e, "rl"))?;
        } else if self.plan.teacher_path.is_some() {
            return Err(bad("plan.teacher_path", "a loaded teacher needs a later phase (plan.il)"));
        }
        let e = self.actor_envs();
        let mut widths = vec![("teacher.num_envs", self.teacher.num_envs)];
        if self.plan.il.is_some() {
            widths.push(("il.num_envs", self.il.num_envs));
        }
        if self.plan.rl.is_some() {
            widths.push(("rl.num_envs", self.rl.num_envs));
        }
        for (key, n) in widths {
            if e == 0 || e > n {
                return Err(bad("service.actor_envs", format!("must be in 1..={n} ({key})")));
            }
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
        let e = RunConfig::from_toml("[teacher.env.reward]\ngate_offset = -1.0\n").unwrap_err();
        assert!(e.to_string().contains("`teacher.env.reward.gate_offset`"), "{e}");
    }

    /// A pixel plan's student is checked against the encoder's embedding width, which the check
    /// reads from the artifact's header.
    #[test]
    fn a_pixel_plan_checks_its_student_against_the_encoder() {
        let dir = std::env::temp_dir().join(format!("bootfly-pixel-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let enc_cfg = policy::EncoderConfig { embed: 24, ..policy::EncoderConfig::compact(24, 16) };
        let device = policy::burn::tensor::Device::flex();
        let enc = policy::FrozenEncoder::random(&enc_cfg, 1, &device).unwrap();
        let path = dir.join("encoder.bin");
        std::fs::write(&path, enc.to_bytes().unwrap()).unwrap();

        let mut cfg = RunConfig::from_toml(include_str!("../../configs/quick-3phase.toml")).unwrap();
        cfg.plan.encoder = Some(path.clone());
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("student") && e.contains("frame is 768"), "corner student, 32 × 24 frames: {e}");
        let mut student = policy::ActorConfig::student_corners(32);
        if let policy::NetConfig::Tcn { tcn, .. } = &mut student.net {
            tcn.streams = vec![24];
        }
        cfg.student = student;
        cfg.validate().unwrap();

        cfg.plan.encoder = Some(dir.join("missing.bin"));
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("plan.encoder") && e.contains("missing.bin"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
