//! Phase I (teacher PPO) served over gRPC: the generic on-policy loop — publish the policy, pull a
//! rollout from the source, update — with [`GrpcSource`] in place of the in-process source, so
//! `PpoLearner` is the same code either way. Writes into `run_dir`: `config.toml` (resolved),
//! `checkpoint/` (the learner's checkpoint plus `service.json`, replaced every
//! `checkpoint_every` iterations and at the end) and `policy.bin` (the final teacher). A learner
//! started on a `run_dir` with a checkpoint resumes from it: same version, same accepted count.

use std::fs;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use policy::burn::tensor::Device;
use proto::v1::{IterationMetrics, LearnerProgress};
use proto::{CriticInput, ObsMode, Phase, v1};
use serde::{Deserialize, Serialize};
use tokio::net::TcpListener;
use tokio::sync::{Notify, mpsc};
use transport::ingest::{IngestConfig, IngestService, VersionCell};
use transport::{AuthToken, GrpcServer, ServerConfig};

use crate::checkpoint::write_dir_atomic;
use crate::error::LearnerError;
use crate::ppo::PpoLearner;
use crate::rollout::{RolloutBatch, RolloutSource, SourceSpec};
use crate::service::hub::PolicyHub;
use crate::service::ledger::Ledger;
use crate::service::progress::{LearnerControl, Progress};
use crate::service::sink::{BatchShape, LearnerSink, pacing};
use crate::service::source::GrpcSource;
use crate::teacher::{EpisodeSummary, TeacherConfig};

/// How the learner serves (not part of the experiment's definition).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnerServiceConfig {
    /// Batches more than this many versions behind are dropped (and counted).
    pub max_policy_lag: u64,
    /// Iterations between checkpoints (a restarted learner loses at most this many updates).
    pub checkpoint_every: u64,
    /// Actor batches queued for the trainer before ingest back-pressures the actors.
    pub queue_batches: usize,
    /// A transition stream idle this long is closed.
    pub idle_timeout_s: f64,
    /// HTTP/2 PING period on every connection to the learner, and how long an unanswered PING
    /// may wait before the connection is closed: a frozen or half-open actor releases its streams
    /// within their sum (the idle timeout cannot see a peer whose stream is between batches).
    #[serde(deserialize_with = "positive_seconds")]
    pub keepalive_interval_s: f64,
    #[serde(deserialize_with = "positive_seconds")]
    pub keepalive_timeout_s: f64,
    /// Iterations of metrics kept for `GetProgress`.
    pub keep_metrics: usize,
    /// Serve TLS with this identity. Not part of the run config file: the binary sets it from
    /// the environment (certificates are deployment secrets, not experiment settings).
    #[serde(skip)]
    pub tls: Option<transport::ServerTls>,
}

impl Default for LearnerServiceConfig {
    fn default() -> Self {
        Self {
            max_policy_lag: 1,
            checkpoint_every: 1,
            queue_batches: 8,
            idle_timeout_s: 60.0,
            keepalive_interval_s: 10.0,
            keepalive_timeout_s: 10.0,
            keep_metrics: 4096,
            tls: None,
        }
    }
}

impl LearnerServiceConfig {
    /// The ingest settings: policy lag and stream idle timeout from this config.
    pub fn ingest_config(&self) -> IngestConfig {
        IngestConfig {
            max_policy_lag: self.max_policy_lag,
            idle_timeout: Duration::from_secs_f64(self.idle_timeout_s.max(0.1)),
            ..IngestConfig::default()
        }
    }

    /// The transport settings: the defaults with this config's keepalive.
    pub fn server_config(&self) -> ServerConfig {
        ServerConfig {
            keepalive_interval: Duration::from_secs_f64(self.keepalive_interval_s),
            keepalive_timeout: Duration::from_secs_f64(self.keepalive_timeout_s),
            tls: self.tls.clone(),
            ..ServerConfig::default()
        }
    }
}

/// A finite number of seconds in (0, 1 day]: refused while parsing, so the TOML error names the
/// key (exit 64) instead of `Duration::from_secs_f64` panicking on it later.
fn positive_seconds<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    let v = f64::deserialize(d)?;
    if v.is_finite() && v > 0.0 && v <= 86_400.0 {
        Ok(v)
    } else {
        Err(serde::de::Error::custom(format!("{v} is not a number of seconds in (0, 86400]")))
    }
}

/// What a finished phase hands back.
#[derive(Clone, Debug, PartialEq)]
pub struct ServiceOutcome {
    pub accepted_samples: u64,
    pub iterations: u64,
    pub policy_version: u64,
    pub restarts: u32,
}

/// Counters a restarted learner continues from (`checkpoint/service.json`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub(super) struct ServiceState {
    accepted: u64,
    iterations: u64,
    /// The first rollout only warmed the normalisers (as `teacher::train` does).
    warmed: bool,
    restarts: u32,
}

impl ServiceState {
    /// Published versions: 0 at the start, +1 after the warm-up, +1 per update.
    pub(super) fn published(&self, learner: &PpoLearner) -> u64 {
        learner.version() + u64::from(self.warmed)
    }
}

/// The checks that need the service's view of the config (budget rule of the module docs).
pub fn validate_for_service(cfg: &TeacherConfig) -> Result<(), LearnerError> {
    cfg.validate()?;
    if !cfg.total_steps.is_multiple_of(cfg.num_envs as u64) || cfg.total_steps == 0 {
        return Err(LearnerError::Config {
            key: "teacher.total_steps",
            reason: format!(
                "{} is not a positive multiple of num_envs = {}: the distributed learner meets the \
                 budget exactly, one env column per step",
                cfg.total_steps, cfg.num_envs
            ),
        });
    }
    Ok(())
}

pub(super) fn io_err(path: &Path, e: impl ToString) -> LearnerError {
    LearnerError::Checkpoint { path: path.display().to_string(), reason: e.to_string() }
}

pub(super) fn load_or_new(
    cfg: &TeacherConfig,
    dir: &Path,
    device: &Device,
) -> Result<(PpoLearner, ServiceState), LearnerError> {
    let ckpt = dir.join("checkpoint");
    let state_path = ckpt.join("service.json");
    if state_path.exists() {
        let learner = PpoLearner::load(&ckpt, device)?;
        let bytes = fs::read(&state_path).map_err(|e| io_err(&state_path, e))?;
        let mut state: ServiceState = serde_json::from_slice(&bytes).map_err(|e| io_err(&state_path, e))?;
        state.restarts += 1;
        tracing::info!(
            accepted = state.accepted,
            version = state.published(&learner),
            "resumed from checkpoint"
        );
        return Ok((learner, state));
    }
    let learner = PpoLearner::new(
        cfg.ppo.clone(),
        cfg.actor.clone(),
        cfg.critic.clone(),
        cfg.num_envs,
        cfg.seed,
        device,
    )?;
    Ok((learner, ServiceState::default()))
}

fn save(dir: &Path, learner: &PpoLearner, state: &ServiceState) -> Result<(), LearnerError> {
    let mut files = learner.checkpoint_files()?;
    files.push(("service.json", serde_json::to_vec_pretty(state).map_err(|e| io_err(dir, e))?));
    write_dir_atomic(&dir.join("checkpoint"), &files)
}

pub(super) struct Trainer {
    pub(super) cfg: TeacherConfig,
    pub(super) svc: LearnerServiceConfig,
    pub(super) dir: PathBuf,
    pub(super) learner: PpoLearner,
    pub(super) state: ServiceState,
    pub(super) source: GrpcSource,
    pub(super) progress: Progress,
}

impl Trainer {
    fn report(&self, wall: f64, done: bool) {
        let (accepted, iterations, restarts) =
            (self.state.accepted, self.state.iterations, self.state.restarts);
        let version = self.state.published(&self.learner);
        let hyper = self.learner.hyper.clone();
        self.progress.update(|p| {
            p.accepted_samples = accepted;
            p.iterations = iterations;
            p.policy_version = version;
            p.phase_done = done;
            p.lr_actor = hyper.lr_actor;
            p.lr_critic = hyper.lr_critic;
            p.clip_epsilon = f64::from(hyper.clip);
            p.restarts = restarts;
            p.samples_per_second = accepted as f64 / wall.max(1e-9);
            p.updates_per_second = iterations as f64 / wall.max(1e-9);
        });
    }

    fn metrics(
        &self,
        batch: &RolloutBatch,
        update: &crate::UpdateStats,
        wait_s: f64,
        update_s: f64,
        sps: f64,
    ) {
        let ep = EpisodeSummary::from_batch(batch);
        let lag = self.state.published(&self.learner).saturating_sub(1 + batch.meta.policy_version);
        let mut values = std::collections::HashMap::new();
        let mut put = |k: &str, v: f64| {
            if v.is_finite() {
                values.insert(k.to_string(), v);
            }
        };
        if ep.episodes > 0 {
            put("charts/episodic_return", ep.mean_return);
            put("charts/episodic_length", ep.mean_length);
            put("charts/gates_passed", ep.mean_gates);
            put("charts/crash_rate", ep.crash_rate);
        }
        put("charts/learning_rate", self.learner.hyper.lr_actor);
        put("charts/SPS", sps);
        put("losses/policy_loss", f64::from(update.policy_loss));
        put("losses/value_loss", f64::from(update.value_loss));
        put("losses/entropy", f64::from(update.entropy));
        put("losses/approx_kl", f64::from(update.approx_kl));
        put("losses/clipfrac", f64::from(update.clip_frac));
        put("losses/explained_variance", f64::from(update.explained_variance));
        put("perf/wait_s", wait_s);
        put("perf/update_s", update_s);
        put("perf/policy_lag", lag as f64);
        self.progress.push_metrics(IterationMetrics {
            iteration: self.state.iterations,
            global_step: self.state.accepted,
            values,
            ..IterationMetrics::default()
        });
    }

    /// The loop of `teacher::train`, fed by actors. Blocks (run it off the async runtime).
    pub(super) fn run(mut self) -> Result<ServiceOutcome, LearnerError> {
        let budget = self.cfg.total_steps;
        let started = Instant::now();
        let accepted0 = self.state.accepted;
        let mut batch = RolloutBatch::default();
        self.report(1.0, false);
        while self.state.accepted < budget {
            if self.cfg.anneal_lr {
                let frac = 1.0 - self.state.accepted as f64 / budget as f64;
                self.learner.hyper.lr_actor = self.cfg.ppo.lr_actor * frac;
                self.learner.hyper.lr_critic = self.cfg.ppo.lr_critic * frac;
            }
            let version = self.state.published(&self.learner);
            self.source.set_policy(&self.learner.policy()?, version)?;
            let t0 = Instant::now();
            self.source.next_rollout(&mut batch)?;
            let t1 = Instant::now();
            self.state.accepted += batch.len() as u64;
            if self.state.warmed {
                let update = self.learner.update(&batch)?;
                self.state.iterations += 1;
                let wall = started.elapsed().as_secs_f64();
                let sps = (self.state.accepted - accepted0) as f64 / wall.max(1e-9);
                self.metrics(&batch, &update, (t1 - t0).as_secs_f64(), t1.elapsed().as_secs_f64(), sps);
            } else {
                // Warm up the observation statistics before the first gradient step, as the
                // in-process loop does (those samples count).
                self.learner.update_normalizers(&batch)?;
                self.state.warmed = true;
            }
            let every = self.svc.checkpoint_every.max(1);
            if self.state.iterations.is_multiple_of(every) || self.state.accepted >= budget {
                save(&self.dir, &self.learner, &self.state)?;
            }
            self.report(started.elapsed().as_secs_f64(), false);
        }
        let policy = self.learner.policy()?;
        let version = self.state.published(&self.learner);
        self.source.set_policy(&policy, version)?;
        save(&self.dir, &self.learner, &self.state)?;
        let p = self.dir.join("policy.bin");
        fs::write(&p, policy.to_bytes()?).map_err(|e| io_err(&p, e))?;
        self.report(started.elapsed().as_secs_f64().max(1e-9), true);
        tracing::info!(accepted = self.state.accepted, version, "phase budget reached");
        Ok(ServiceOutcome {
            accepted_samples: self.state.accepted,
            iterations: self.state.iterations,
            policy_version: version,
            restarts: self.state.restarts,
        })
    }
}

/// What Phase I batches look like on the wire and in the trainer: privileged state in, the same
/// state for the critic, `num_envs × rollout_steps` per update.
pub(crate) fn teacher_wire(cfg: &TeacherConfig) -> (BatchShape, SourceSpec) {
    let d = sim::TEACHER_OBS_DIM;
    let shape = BatchShape {
        phase: Phase::Teacher,
        obs_mode: ObsMode::State,
        obs_dim: d,
        critic_input: CriticInput::Obs,
        action_dim: 4,
        steps: cfg.rollout_steps,
        history_len: 0,
    };
    let spec = SourceSpec {
        n_envs: cfg.num_envs,
        t_len: cfg.rollout_steps,
        actor_obs_dim: d,
        critic_obs_dim: d,
        action_dim: 4,
    };
    (shape, spec)
}

/// Serves Phase I on `listener` until the budget is reached and then until the coordinator's
/// `Control { stop }` or `shutdown`. Returns what was trained.
pub async fn run_teacher(
    cfg: &TeacherConfig,
    svc: &LearnerServiceConfig,
    listener: TcpListener,
    token: Option<AuthToken>,
    run_dir: &Path,
    device: Device,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<ServiceOutcome, LearnerError> {
    validate_for_service(cfg)?;
    fs::create_dir_all(run_dir).map_err(|e| io_err(run_dir, e))?;
    crate::checkpoint::recover_interrupted(run_dir)?;
    let toml = toml::to_string_pretty(cfg).map_err(|e| io_err(run_dir, e))?;
    let p = run_dir.join("config.toml");
    fs::write(&p, toml).map_err(|e| io_err(&p, e))?;

    let (learner, state) = load_or_new(cfg, run_dir, &device)?;
    let d = sim::TEACHER_OBS_DIM;
    let (shape, spec) = teacher_wire(cfg);
    let version = VersionCell::default();
    let published = state.published(&learner);
    version.set(published);
    let initial = learner.policy()?;
    let hub = PolicyHub::new(PolicyHub::snapshot(
        (published, state.accepted),
        Phase::Teacher,
        ObsMode::State,
        (d, 0, 4),
        initial.to_bytes()?,
    ));
    let ledger = Ledger::new(cfg.total_steps, state.accepted, cfg.num_envs, cfg.rollout_steps);
    let (tx, rx) = mpsc::channel(svc.queue_batches.max(1));
    let (pacing, position) = pacing(svc.max_policy_lag);
    let sink = LearnerSink::new(shape, version.clone(), ledger, (tx, pacing));
    let sink_handle = sink.clone();
    let ingest = IngestService::new(sink, svc.ingest_config());
    let progress = Progress::new(
        LearnerProgress {
            phase: v1::Phase::Teacher.into(),
            algorithm: "ppo".into(),
            accepted_samples: state.accepted,
            budget_samples: cfg.total_steps,
            policy_version: published,
            iterations: state.iterations,
            restarts: state.restarts,
            ..LearnerProgress::default()
        },
        svc.keep_metrics,
    );
    let control = LearnerControl { progress: progress.clone(), stop: Arc::new(Notify::new()) };

    let meta = (Phase::Teacher, ObsMode::State, 0);
    let source = GrpcSource::new(spec, meta, (rx, position), (version, state.accepted), hub.clone());
    let trainer = Trainer {
        cfg: cfg.clone(),
        svc: svc.clone(),
        dir: run_dir.to_path_buf(),
        learner,
        state,
        source,
        progress,
    };

    let interrupted =
        "stopped before the phase budget was reached (the checkpoint is kept: restart to resume)";
    let serve = Serving { svc, token, listener, ingest, sink: sink_handle, hub, control, shutdown };
    let outcome = serve.while_training(interrupted, move || trainer.run().map(Some)).await?;
    outcome.ok_or_else(|| LearnerError::Source(interrupted.into()))
}

/// The learner's three services (ingest, policy, progress/control) on one listener.
pub(crate) struct Serving<'a, S> {
    pub svc: &'a LearnerServiceConfig,
    pub token: Option<AuthToken>,
    pub listener: TcpListener,
    pub ingest: IngestService<LearnerSink>,
    /// The sink `ingest` feeds (shut when the server stops first, see `while_training`).
    pub sink: LearnerSink,
    pub hub: PolicyHub,
    pub control: LearnerControl,
    pub shutdown: S,
}

impl<S: Future<Output = ()> + Send> Serving<'_, S> {
    /// Serves while `train` runs on a blocking thread, then goes on serving (the final policy
    /// and progress) until the coordinator's `Control { stop }` or `shutdown`. `train` returns
    /// `None` when it was stopped before its job was done. The server ending first (shutdown) is
    /// the error `interrupted`, unless `train` then returns its finished job: the coordinator
    /// stops the run as soon as the learner reports its last phase done, which can be before the
    /// thread has returned.
    pub async fn while_training<T: Send + 'static>(
        self,
        interrupted: &str,
        train: impl FnOnce() -> Result<Option<T>, LearnerError> + Send + 'static,
    ) -> Result<Option<T>, LearnerError> {
        let stop = self.control.stop.clone();
        let (sink, progress) = (self.sink, self.control.progress.clone());
        let shutdown = self.shutdown;
        let server = GrpcServer::new(self.svc.server_config(), self.token)
            .add_service(self.ingest.into_server())
            .add_service(self.hub.into_server())
            .add_service(self.control.into_server());
        let serve = server.serve(self.listener, async move {
            tokio::select! {
                () = shutdown => {}
                () = stop.notified() => {}
            }
        });
        tokio::pin!(serve);
        let mut train = tokio::task::spawn_blocking(train);
        let outcome = tokio::select! {
            biased;
            t = &mut train => t.map_err(|e| LearnerError::Source(format!("training thread: {e}")))??,
            r = &mut serve => {
                // The trainer may be waiting for the coordinator (α, a phase start) or for pieces
                // (its queue's sender lives in the sink): end both waits and let it return, else
                // the runtime's drop would wait for its thread forever. What it keeps is its last
                // checkpoint (every `checkpoint_every` updates). The coordinator's waits first: an
                // accept left open by the server can hold the sink's lock while it waits for queue
                // room, which the trainer frees by draining or by dropping its queue on the way out.
                progress.stop_waits();
                let bound = Duration::from_secs(30);
                if tokio::time::timeout(bound, sink.shut()).await.is_err() {
                    tracing::warn!("the sink stayed locked for {bound:?}");
                }
                // Only a finished job is kept: anything else it returns now is the interruption's
                // result (a plan's `None`, an error from its emptied queue).
                let finished = match tokio::time::timeout(bound, &mut train).await {
                    Ok(Ok(Ok(Some(done)))) => Some(done),
                    Ok(_) => None,
                    Err(_) => {
                        tracing::warn!("the training thread did not stop within {bound:?}; leaving it");
                        None
                    }
                };
                r.map_err(|e| LearnerError::Source(e.to_string()))?;
                return match finished {
                    Some(done) => Ok(Some(done)),
                    None => Err(LearnerError::Source(interrupted.into())),
                };
            }
        };
        serve.await.map_err(|e| LearnerError::Source(e.to_string()))?;
        Ok(outcome)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `train` under a learner server whose `Control { stop }` the job itself sends, as the
    /// coordinator does once the learner reports its last phase done.
    async fn serve_stopped_by(
        job: impl FnOnce() -> Result<Option<u32>, LearnerError> + Send + 'static,
    ) -> Result<Option<u32>, LearnerError> {
        let svc = LearnerServiceConfig::default();
        let sink = LearnerSink::idle(VersionCell::default());
        let control = LearnerControl {
            progress: Progress::new(LearnerProgress::default(), 8),
            stop: Arc::new(Notify::new()),
        };
        let stop = control.stop.clone();
        let serving = Serving {
            svc: &svc,
            token: None,
            listener: TcpListener::bind("127.0.0.1:0").await.unwrap(),
            ingest: IngestService::new(sink.clone(), svc.ingest_config()),
            sink,
            hub: PolicyHub::empty(),
            control,
            shutdown: std::future::pending(),
        };
        serving
            .while_training("interrupted", move || {
                stop.notify_one();
                // The server is gone before the job returns.
                std::thread::sleep(Duration::from_millis(200));
                job()
            })
            .await
    }

    /// A job that finishes after the server has stopped is kept; one that returns `None` (it was
    /// stopped first) is the interruption.
    #[tokio::test]
    async fn a_job_finished_as_the_stop_arrives_is_not_an_interruption() {
        assert_eq!(serve_stopped_by(|| Ok(Some(7))).await.unwrap(), Some(7));
        let r = serve_stopped_by(|| Ok(None)).await;
        assert!(matches!(&r, Err(LearnerError::Source(m)) if m == "interrupted"), "{r:?}");
    }
}
