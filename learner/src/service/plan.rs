//! A run of several phases served from one learner process and one port: teacher (trained with
//! the Phase I loop, or loaded from a file) → imitation (BC / DAgger) → RL fine-tuning. After
//! each phase's budget the learner publishes the phase's final policy, reports `phase_done` and
//! waits until the coordinator (which evaluates it) says `Control { start_phase }`; after the
//! last phase it serves until `Control { stop }`.
//!
//! Under `run_dir`: the teacher phase as in [`run_teacher`](super::run_teacher) (`checkpoint/`,
//! `policy.bin`), `il/` (the imitation driver's data, checkpoint, metrics and `student.bin`) and
//! `rl/` (checkpoint, `policy.bin`). A restarted learner skips finished phases and resumes the
//! current one from its checkpoint.

use std::fs;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use policy::burn::tensor::Device;
use policy::{ActorConfig, Policy};
use proto::v1::{LearnerProgress, PhaseProgress};
use proto::{ObsMode, Phase, v1};
use sim::{EnvConfig, TEACHER_OBS_DIM};
use tokio::net::TcpListener;
use tokio::sync::{Notify, mpsc};
use transport::AuthToken;
use transport::ingest::{IngestService, VersionCell};

use crate::error::LearnerError;
use crate::finetune::{FinetuneConfig, RlMethod};
use crate::imitation::{Expert, IlSetup, ImitationConfig, RollIn, rewind_metrics, run_imitation_with};
use crate::metrics::{MetricsLine, MetricsSink};
use crate::observe::{StudentObs, scene_at};
use crate::service::hub::PolicyHub;
use crate::service::il::{GrpcRounds, il_snapshot, round_version, to_record};
use crate::service::ledger::Ledger;
use crate::service::progress::{LearnerControl, Progress};
use crate::service::rl::{RlPhase, RlWires, algorithm, run_rl};
use crate::service::run::{
    LearnerServiceConfig, ServiceOutcome, Serving, Trainer, io_err, load_or_new, teacher_wire,
};
use crate::service::sink::{Admission, LearnerSink, pacing};
use crate::service::source::GrpcSource;
use crate::teacher::TeacherConfig;

/// What the learner runs, in order. Built from the run config's `[plan]`, `[teacher]`, `[il]`,
/// `[rl]` and `[student]` sections (the coordinator crate parses and validates the file).
#[derive(Clone, Debug, PartialEq)]
pub struct ServicePlan {
    /// Phase I, and the env and seed of every phase.
    pub teacher: TeacherConfig,
    /// A trained teacher to load instead of running Phase I.
    pub teacher_path: Option<PathBuf>,
    /// H of the student.
    pub history: usize,
    pub student: ActorConfig,
    /// Phase II (its `method` is BC or DAgger).
    pub il: Option<ImitationConfig>,
    /// T of the actors' imitation batches.
    pub il_rollout_steps: usize,
    pub rl: Option<(RlMethod, FinetuneConfig)>,
    /// A pixel student's frozen encoder artifact (`plan.encoder`); `None`: corner frames. Actors
    /// are handed its bytes with their assignment and render the default scene at its resolution.
    pub encoder: Option<PathBuf>,
}

/// A `plan.encoder` that cannot be read or used.
fn encoder_error(p: &Path, e: impl std::fmt::Display) -> LearnerError {
    LearnerError::Config { key: "plan.encoder", reason: format!("{}: {e}", p.display()) }
}

impl ServicePlan {
    /// Whether Phase I trains here (a plan without IL or RL is a teacher-only run).
    pub fn trains_teacher(&self) -> bool {
        let scratch_only = self.il.is_none() && matches!(self.rl, Some((RlMethod::Scratch, _)));
        self.teacher_path.is_none() && !scratch_only
    }

    /// The student's environment (corner frames, H).
    pub fn student_env(&self) -> EnvConfig {
        EnvConfig { student_obs: true, history: self.history, ..self.teacher.env.clone() }
    }

    /// What the student sees: corner frames, or embeddings of the frozen encoder `encoder` (run
    /// on `device`).
    pub fn student_obs(&self, device: &Device) -> Result<StudentObs, LearnerError> {
        let Some(p) = &self.encoder else { return Ok(StudentObs::corners()) };
        StudentObs::pixels_from_artifact(&self.encoder_bytes(p)?, device).map_err(|e| encoder_error(p, e))
    }

    /// Floats in one student frame: a corner frame, or the encoder's embedding. A config check
    /// decodes no weights: the encoder's config comes from its artifact's framing
    /// (`FrozenEncoder::read_config`), and its resolution must be one the renderer makes.
    fn frame_dim(&self, env: &EnvConfig) -> Result<usize, LearnerError> {
        let Some(p) = &self.encoder else { return Ok(StudentObs::corners().frame_dim(env)) };
        let cfg =
            policy::FrozenEncoder::read_config(&self.encoder_bytes(p)?).map_err(|e| encoder_error(p, e))?;
        let render = scene_at((cfg.width, cfg.height));
        render.validate().map_err(|e| encoder_error(p, e))?;
        Ok(cfg.embed)
    }

    fn encoder_bytes(&self, p: &Path) -> Result<Vec<u8>, LearnerError> {
        fs::read(p).map_err(|e| encoder_error(p, format!("cannot read it: {e}")))
    }

    /// The student frames' mode on the wire.
    pub fn frame_mode(&self) -> ObsMode {
        if self.encoder.is_some() { ObsMode::EmbeddingFrames } else { ObsMode::CornerFrames }
    }

    /// The IL budget in samples: every round collects `num_envs × steps` (rounded up as the
    /// in-process driver does).
    pub fn il_budget(il: &ImitationConfig) -> u64 {
        il.steps_per_env_total() * il.num_envs as u64
    }

    /// The phases and their budgets, in order.
    pub fn phases(&self) -> Vec<PhaseProgress> {
        let mut out = Vec::new();
        let p = |phase: v1::Phase, algorithm: &str, budget: u64| PhaseProgress {
            phase: phase.into(),
            algorithm: algorithm.into(),
            accepted_samples: 0,
            budget_samples: budget,
        };
        if self.trains_teacher() {
            out.push(p(v1::Phase::Teacher, "ppo", self.teacher.total_steps));
        }
        if let Some(il) = &self.il {
            let name = match il.method {
                crate::imitation::IlMethod::Bc => "bc",
                crate::imitation::IlMethod::Dagger => "dagger",
            };
            out.push(p(v1::Phase::Il, name, Self::il_budget(il)));
        }
        if let Some((m, rl)) = &self.rl {
            out.push(p(v1::Phase::Rl, algorithm(*m), rl.total_steps));
        }
        out
    }

    /// The checks the service adds to each phase's own validation; keys name the TOML path.
    pub fn validate(&self) -> Result<(), LearnerError> {
        let bad = |key, reason: String| Err(LearnerError::Config { key, reason });
        if self.trains_teacher() {
            super::validate_for_service(&self.teacher)?;
        }
        let env = self.student_env();
        if self.il.is_some() || self.rl.is_some() {
            if env.obs_noise.is_on() {
                // Teacher labels and the asymmetric critic need the true privileged state.
                return bad(
                    "teacher.env.obs_noise",
                    "student phases need the true state: use teacher.obs_noise".into(),
                );
            }
            if env.imu_noise.is_on() {
                return bad(
                    "teacher.env.imu_noise",
                    "remote actors send corner or embedding frames, which carry no IMU readings".into(),
                );
            }
            let want = env.history * self.frame_dim(&env)?;
            if self.student.obs_dim() != want {
                return bad(
                    "student",
                    format!(
                        "the student takes {} inputs; plan.history × {:?} frame is {want}",
                        self.student.obs_dim(),
                        self.frame_mode()
                    ),
                );
            }
        }
        if let Some(il) = &self.il {
            il.validate()?;
            if self.il_rollout_steps == 0 {
                return bad("service.il_rollout_steps", "must be ≥ 1".into());
            }
            if il.aux_weight > 0.0 {
                // Imitation batches carry student frames and labels, not the privileged state.
                return bad(
                    "il.aux_weight",
                    "the auxiliary odometry loss runs in-process only (`bootfly pipeline`): set 0".into(),
                );
            }
        }
        if let Some((m, rl)) = &self.rl {
            rl.validate()?;
            if *m != RlMethod::Scratch && self.il.is_none() {
                return bad(
                    "plan.rl",
                    format!("`{}` fine-tunes an imitation student: set plan.il", algorithm(*m)),
                );
            }
            if *m == RlMethod::Scratch && self.il.is_some() {
                return bad("plan.il", "`scratch` trains a fresh student: drop plan.il".into());
            }
            if !rl.total_steps.is_multiple_of(rl.num_envs as u64) || rl.total_steps == 0 {
                return bad(
                    "rl.total_steps",
                    format!(
                        "must be a positive multiple of rl.num_envs = {} (budgets are met exactly)",
                        rl.num_envs
                    ),
                );
            }
            if *m == RlMethod::Ours && rl.adaptive.alpha_source != crate::finetune::AlphaSource::Eval {
                return bad(
                    "rl.adaptive.alpha_source",
                    "the distributed coordinator computes α from its evaluations: use `eval`".into(),
                );
            }
        }
        Ok(())
    }
}

fn read_teacher(p: &Path, device: &Device) -> Result<Policy, LearnerError> {
    let bytes = fs::read(p).map_err(|e| LearnerError::io(p, e))?;
    let policy = Policy::from_bytes(&bytes, device)?;
    if policy.obs_dim() != TEACHER_OBS_DIM {
        return Err(LearnerError::Config {
            key: "plan.teacher_path",
            reason: format!("{} takes {} inputs, not the privileged state", p.display(), policy.obs_dim()),
        });
    }
    Ok(policy)
}

struct Wires {
    sink: LearnerSink,
    hub: PolicyHub,
    version: VersionCell,
    progress: Progress,
}

/// Marks `phase` current in the progress, with its budget and what it already accepted.
fn enter(w: &Wires, plan: &ServicePlan, phase: v1::Phase, accepted: u64) {
    let phases = plan.phases();
    let cur = phases.iter().find(|p| p.phase == i32::from(phase)).cloned().unwrap_or_default();
    w.progress.update(|p| {
        p.phase = phase.into();
        p.algorithm = cur.algorithm.clone();
        p.budget_samples = cur.budget_samples;
        p.accepted_samples = accepted;
        p.phase_done = false;
        p.iterations = 0;
        p.alpha_request_version = None;
        if p.phases.is_empty() {
            p.phases = phases;
        }
    });
}

/// Records the finished phase in the progress's phase list and says the phase is done.
fn finish(w: &Wires, phase: v1::Phase, accepted: u64, version: u64) {
    w.progress.update(|p| {
        p.accepted_samples = accepted;
        p.policy_version = version;
        p.phase_done = true;
        for q in p.phases.iter_mut().filter(|q| q.phase == i32::from(phase)) {
            q.accepted_samples = accepted;
        }
    });
}

/// Phase I with the same `Trainer` as [`run_teacher`](super::run_teacher).
fn teacher_phase(
    plan: &ServicePlan,
    svc: &LearnerServiceConfig,
    dir: &Path,
    device: &Device,
    w: &Wires,
) -> Result<(Policy, u64), LearnerError> {
    let cfg = &plan.teacher;
    let (learner, state) = load_or_new(cfg, dir, device)?;
    let (shape, spec) = teacher_wire(cfg);
    let (tx, rx) = mpsc::channel(svc.queue_batches.max(1));
    // The ledger starts from the checkpoint's count, as the trainer does.
    let accepted = read_teacher_accepted(dir);
    let ledger = Ledger::new(cfg.total_steps, accepted, cfg.num_envs, cfg.rollout_steps);
    let (pacing, position) = pacing(svc.max_policy_lag);
    w.sink.switch(shape, ledger, tx, Admission::Paced(pacing));
    let meta = (Phase::Teacher, ObsMode::State, 0);
    let source = GrpcSource::new(spec, meta, (rx, position), (w.version.clone(), accepted), w.hub.clone());
    let trainer = Trainer {
        cfg: cfg.clone(),
        svc: svc.clone(),
        dir: dir.to_path_buf(),
        learner,
        state,
        source,
        progress: w.progress.clone(),
    };
    let out = trainer.run()?;
    w.sink.close();
    let policy = read_teacher(&dir.join("policy.bin"), device)?;
    Ok((policy, out.policy_version))
}

fn il_phase(
    plan: &ServicePlan,
    svc: &LearnerServiceConfig,
    teacher: &Policy,
    base_version: u64,
    dir: &Path,
    device: &Device,
    w: &Wires,
) -> Result<(Policy, u64), LearnerError> {
    let il = plan.il.as_ref().expect("the imitation phase runs only when the plan has one");
    let dir = dir.join("il");
    let env = plan.student_env();
    let obs = plan.student_obs(device)?;
    let (mode, frame) = (plan.frame_mode(), obs.frame_dim(&env));
    let final_version = round_version(base_version, il.rounds);
    let teacher_bytes = teacher.to_bytes()?;
    let done = dir.join("student.bin");
    let (policy, steps) = if done.is_file() {
        let p = Policy::from_bytes(&fs::read(&done).map_err(|e| LearnerError::io(&done, e))?, device)?;
        (p, ServicePlan::il_budget(il))
    } else {
        fs::create_dir_all(&dir).map_err(|e| io_err(&dir, e))?;
        let metrics_path = dir.join("metrics.jsonl");
        rewind_metrics(&dir, &metrics_path)?;
        let progress = w.progress.clone();
        let mut forward = |line: &MetricsLine| progress.push_metrics(to_record(line, v1::Phase::Il));
        let mut metrics = MetricsSink::new(Some(&metrics_path), Some(&mut forward))?;
        let track = env.resolve_track()?;
        let expert = Expert::Learned(Box::new(teacher.clone()));
        let mut rounds = GrpcRounds {
            sink: w.sink.clone(),
            hub: w.hub.clone(),
            version: w.version.clone(),
            progress: w.progress.clone(),
            cfg: il.clone(),
            base_version,
            rollout_steps: plan.il_rollout_steps,
            history: plan.history,
            obs_mode: mode,
            frame_dim: frame,
            teacher_bytes: teacher_bytes.clone(),
            queue: svc.queue_batches,
        };
        let setup = IlSetup {
            cfg: il,
            student: &plan.student,
            env: &env,
            obs: &obs,
            track: &track,
            teacher: &expert,
            seed: plan.teacher.seed,
            device: device.clone(),
            dir: Some(&dir),
            resume: true,
            stop_after_rounds: None,
        };
        let out = run_imitation_with(&setup, &mut rounds, &mut metrics)?;
        (out.policy, out.env_steps)
    };
    // The final student, for the coordinator's phase-end evaluation (and r_init).
    w.version.set(final_version);
    w.hub.publish(il_snapshot(
        (final_version, steps),
        (mode, frame, plan.history),
        policy.to_bytes()?,
        teacher_bytes,
        (1.0, RollIn::default()),
    ));
    finish(w, v1::Phase::Il, steps, final_version);
    Ok((policy, final_version))
}

/// Runs the plan's phases in order (blocking; run it off the async runtime).
fn drive(
    plan: &ServicePlan,
    svc: &LearnerServiceConfig,
    dir: &Path,
    device: &Device,
    w: &Wires,
) -> Result<Option<ServiceOutcome>, LearnerError> {
    let mut version = 0;
    let mut teacher = None;
    let mut first = true;
    // Between phases: wait for the coordinator's go (it evaluates the finished phase first).
    let go = |phase: v1::Phase, first: &mut bool| -> bool {
        let ok = std::mem::replace(first, false) || w.progress.wait_for_start(phase);
        if !ok {
            tracing::info!(?phase, "stopped before the phase started");
        }
        ok
    };
    if plan.trains_teacher() {
        let accepted = read_teacher_accepted(dir);
        enter(w, plan, v1::Phase::Teacher, accepted);
        go(v1::Phase::Teacher, &mut first);
        let (p, v) = teacher_phase(plan, svc, dir, device, w)?;
        finish(w, v1::Phase::Teacher, plan.teacher.total_steps, v);
        teacher = Some(p);
        version = v;
    } else if let Some(p) = &plan.teacher_path {
        teacher = Some(read_teacher(p, device)?);
    }
    let mut student = None;
    if let Some(il) = &plan.il {
        if !go(v1::Phase::Il, &mut first) {
            return Ok(None);
        }
        // A finished phase (a restarted learner) reports its whole budget from the start, so the
        // coordinator sees a replay and keeps the actors where they are.
        let finished = dir.join("il/student.bin").is_file();
        enter(w, plan, v1::Phase::Il, if finished { ServicePlan::il_budget(il) } else { 0 });
        let t = teacher.as_ref().expect("validated: imitation has a teacher");
        let (p, v) = il_phase(plan, svc, t, version, dir, device, w)?;
        student = Some(p);
        version = v;
    }
    if let Some((method, rl)) = &plan.rl {
        if !go(v1::Phase::Rl, &mut first) {
            return Ok(None);
        }
        enter(w, plan, v1::Phase::Rl, 0);
        let env = plan.student_env();
        let obs = plan.student_obs(device)?;
        let ph = RlPhase {
            method: *method,
            cfg: rl,
            env: &env,
            obs: &obs,
            student: &plan.student,
            init: student.as_ref(),
            seed: plan.teacher.seed,
            base_version: version + 1,
            dir: dir.join("rl"),
            device: device.clone(),
            checkpoint_every: svc.checkpoint_every,
            queue: svc.queue_batches,
            max_policy_lag: svc.max_policy_lag,
        };
        let wires = RlWires {
            sink: w.sink.clone(),
            hub: w.hub.clone(),
            version: w.version.clone(),
            progress: w.progress.clone(),
        };
        let Some((_, v)) = run_rl(&ph, &wires)? else { return Ok(None) };
        let accepted = rl.total_steps;
        finish(w, v1::Phase::Rl, accepted, v);
        version = v;
    }
    let p = w.progress.snapshot(&Default::default());
    Ok(Some(ServiceOutcome {
        accepted_samples: p.accepted_samples,
        iterations: p.iterations,
        policy_version: version,
        restarts: p.restarts,
    }))
}

fn read_teacher_accepted(dir: &Path) -> u64 {
    let s = fs::read_to_string(dir.join("checkpoint/service.json")).unwrap_or_default();
    let v: serde_json::Value = serde_json::from_str(&s).unwrap_or_default();
    v["accepted"].as_u64().unwrap_or(0)
}

/// Serves `plan` on `listener` until its last phase is done and then until the coordinator's
/// `Control { stop }` or `shutdown`.
pub async fn run_plan(
    plan: &ServicePlan,
    svc: &LearnerServiceConfig,
    listener: TcpListener,
    token: Option<AuthToken>,
    run_dir: &Path,
    device: Device,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<ServiceOutcome, LearnerError> {
    plan.validate()?;
    fs::create_dir_all(run_dir).map_err(|e| io_err(run_dir, e))?;
    crate::checkpoint::recover_interrupted(run_dir)?;
    let version = VersionCell::default();
    let hub = PolicyHub::empty();
    let sink = LearnerSink::idle(version.clone());
    let ingest = IngestService::new(sink.clone(), svc.ingest_config());
    let sink_handle = sink.clone();
    let progress = Progress::new(
        LearnerProgress { phases: plan.phases(), ..LearnerProgress::default() },
        svc.keep_metrics,
    );
    let control = LearnerControl { progress: progress.clone(), stop: Arc::new(Notify::new()) };

    let wires = Wires { sink, hub: hub.clone(), version, progress };
    let (plan2, svc2, dir, dev) = (plan.clone(), svc.clone(), run_dir.to_path_buf(), device);
    let interrupted = "stopped before the plan was done (the checkpoints are kept: restart to resume)";
    let serve = Serving { svc, token, listener, ingest, sink: sink_handle, hub, control, shutdown };
    let outcome = serve.while_training(interrupted, move || drive(&plan2, &svc2, &dir, &dev, &wires)).await?;
    outcome.ok_or_else(|| LearnerError::Source("stopped between phases".into()))
}
