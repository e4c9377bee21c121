//! The coordinator's gRPC services: `ActorService` (register, heartbeat) and `StatusService`.

use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use proto::v1::actor_service_server::{ActorService, ActorServiceServer};
use proto::v1::status_service_server::{StatusService, StatusServiceServer};
use proto::v1::{
    Assignment, CriticInput, GetStatusRequest, HeartbeatAction, HeartbeatRequest, HeartbeatResponse, ObsMode,
    Phase, RegisterRequest, RegisterResponse, RunStatus, WatchStatusRequest,
};
use tokio::sync::{mpsc, watch};
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use crate::config::RunConfig;
use crate::registry::Registry;

/// State shared by the services and the run loop; clones share it.
#[derive(Clone)]
pub struct CoordinatorService {
    cfg: Arc<RunConfig>,
    learner_addr: Arc<str>,
    env_toml: Arc<str>,
    /// The pixel student's encoder artifact, handed to actors of student phases (empty: corners).
    encoder: Arc<[u8]>,
    pub registry: Arc<Mutex<Registry>>,
    /// The latest status snapshot (without the live actor list, added per request).
    pub status: Arc<watch::Sender<RunStatus>>,
    pub finished: Arc<AtomicBool>,
    /// The phase actors are assigned to (`Phase` as i32); the run loop moves it on.
    pub phase: Arc<AtomicI32>,
}

impl CoordinatorService {
    /// `start`: how many times the coordinator started for this run before (see [`Registry::new`]).
    pub fn new(cfg: RunConfig, learner_addr: String, initial: RunStatus, start: u32) -> Self {
        let first = crate::config::first_phase(&cfg);
        let lease = Duration::from_millis(u64::from(cfg.service.lease_ms));
        // plain data with string keys: serialising it cannot fail (sim's round-trip test covers it)
        let env_toml = toml::to_string(&cfg.teacher.env).expect("an EnvConfig serialises to TOML");
        // `RunConfig::validate` read it already; an artifact gone since reaches actors empty and
        // they refuse the assignment, naming the field.
        let encoder = cfg.plan.encoder.as_ref().and_then(|p| std::fs::read(p).ok()).unwrap_or_default();
        Self {
            cfg: Arc::new(cfg),
            learner_addr: learner_addr.into(),
            env_toml: env_toml.into(),
            encoder: encoder.into(),
            registry: Arc::new(Mutex::new(Registry::new(lease, start))),
            status: Arc::new(watch::channel(initial).0),
            finished: Arc::new(AtomicBool::new(false)),
            phase: Arc::new(AtomicI32::new(first.into())),
        }
    }

    /// The phase actors roll out from now on: every actor is reassigned on its next heartbeat.
    pub fn set_phase(&self, phase: Phase) {
        if self.phase.swap(phase.into(), Ordering::AcqRel) != i32::from(phase) {
            tracing::info!(phase = crate::eval::phase_name(phase), "actors reassigned");
        }
    }

    pub fn current_phase(&self) -> Phase {
        Phase::try_from(self.phase.load(Ordering::Acquire)).unwrap_or(Phase::Teacher)
    }

    pub fn registry(&self) -> std::sync::MutexGuard<'_, Registry> {
        self.registry.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The latest snapshot with the live actor list.
    pub fn current_status(&self) -> RunStatus {
        let mut s = self.status.borrow().clone();
        s.actors = self.registry().status(Instant::now());
        s
    }

    /// The assignment of `actor_id` for `phase`; its id changes with the phase (batch tags name
    /// the assignment, and the learner's duplicate check is per assignment).
    fn assignment(&self, actor_id: u64, phase: Phase) -> Assignment {
        let t = &self.cfg.teacher;
        let e = self.cfg.actor_envs();
        let rank = phase as u64;
        // Distinct, reproducible streams per actor and phase: the run seed, the actor id, the phase.
        let seed = t
            .seed
            .wrapping_mul(1_000_003)
            .wrapping_add(actor_id.wrapping_mul(0x9E37_79B9_7F4A_7C15))
            .wrapping_add(rank.wrapping_mul(0xD1B5_4A32_D192_ED03));
        let frames =
            if self.cfg.plan.encoder.is_some() { ObsMode::EmbeddingFrames } else { ObsMode::CornerFrames };
        let (obs_mode, history_len, critic, steps) = match phase {
            Phase::Il => {
                (frames, self.cfg.plan.history, CriticInput::None, self.cfg.service.il_rollout_steps)
            }
            Phase::Rl => (frames, self.cfg.plan.history, CriticInput::Privileged, self.cfg.rl.rollout_steps),
            _ => (ObsMode::State, 0, CriticInput::Obs, t.rollout_steps),
        };
        Assignment {
            // wrapping: `actor_id` comes from the peer's heartbeat before it is checked as known
            assignment_id: actor_id.wrapping_mul(16).wrapping_add(rank),
            phase: phase.into(),
            track: t.env.track.clone(),
            obs_mode: obs_mode.into(),
            history_len: history_len as u32,
            critic_input: critic.into(),
            seed,
            // sim::VecEnv derives env e's stream from (seed, e); the tag records that pair.
            env_seeds: (0..e as u64).map(|i| seed ^ i).collect(),
            num_envs: e as u32,
            rollout_steps: steps as u32,
            label_teacher: phase == Phase::Il,
            // β changes per DAgger round: actors take it from the policy snapshot.
            teacher_execute_prob: 0.0,
            env_config: self.env_toml.to_string(),
            encoder: if obs_mode == ObsMode::EmbeddingFrames { self.encoder.to_vec() } else { Vec::new() },
        }
    }

    pub fn actor_server(&self) -> ActorServiceServer<Self> {
        ActorServiceServer::new(self.clone())
    }

    pub fn status_server(&self) -> StatusServiceServer<Self> {
        StatusServiceServer::new(self.clone())
    }
}

#[tonic::async_trait]
impl ActorService for CoordinatorService {
    async fn register(
        &self,
        request: Request<RegisterRequest>,
    ) -> Result<Response<RegisterResponse>, Status> {
        let req = request.into_inner();
        let name = format!("{}[{}]", req.name, req.pid);
        let phase = self.current_phase();
        let (actor_id, assignment) = self.registry().register(&name, |id| self.assignment(id, phase));
        tracing::info!(actor_id, %name, "actor registered");
        Ok(Response::new(RegisterResponse {
            actor_id,
            assignment: Some(assignment),
            learner_addr: self.learner_addr.to_string(),
            heartbeat_interval_ms: self.cfg.service.heartbeat_interval_ms,
            lease_ms: self.cfg.service.lease_ms,
        }))
    }

    async fn heartbeat(
        &self,
        request: Request<HeartbeatRequest>,
    ) -> Result<Response<HeartbeatResponse>, Status> {
        let r = request.into_inner();
        let known =
            self.registry().heartbeat(r.actor_id, r.policy_version, r.samples_sent, r.samples_per_second);
        let phase = self.current_phase();
        let want = self.assignment(r.actor_id, phase);
        let (action, assignment) = if self.finished.load(Ordering::Acquire) {
            (HeartbeatAction::Stop, None)
        } else if !known {
            (HeartbeatAction::RegisterAgain, None)
        } else if r.assignment_id != want.assignment_id {
            // A phase switch: the actor changes over after its current batch.
            self.registry().reassign(r.actor_id, want.assignment_id);
            (HeartbeatAction::Reassign, Some(want))
        } else {
            (HeartbeatAction::Continue, None)
        };
        Ok(Response::new(HeartbeatResponse { action: action.into(), assignment }))
    }
}

#[tonic::async_trait]
impl StatusService for CoordinatorService {
    async fn get_status(&self, _request: Request<GetStatusRequest>) -> Result<Response<RunStatus>, Status> {
        Ok(Response::new(self.current_status()))
    }

    type WatchStatusStream = Pin<Box<dyn Stream<Item = Result<RunStatus, Status>> + Send>>;

    async fn watch_status(
        &self,
        request: Request<WatchStatusRequest>,
    ) -> Result<Response<Self::WatchStatusStream>, Status> {
        let ms = match request.into_inner().interval_ms {
            0 => 1000,
            ms => ms.max(50),
        };
        let (tx, rx) = mpsc::channel(1);
        let me = self.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(u64::from(ms)));
            loop {
                tick.tick().await;
                let s = me.current_status();
                let done = s.finished;
                if tx.send(Ok(s)).await.is_err() || done {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }
}
