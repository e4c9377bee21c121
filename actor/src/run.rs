//! The actor's life: register → (heartbeat ∥ watch policy ∥ roll out and stream) → until STOP.

use std::future::Future;
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use learner::imitation::RollIn;
use policy::Policy;
use policy::burn::tensor::Device;
use proto::Phase;
use proto::v1::actor_service_client::ActorServiceClient;
use proto::v1::policy_service_client::PolicyServiceClient;
use proto::v1::transition_service_client::TransitionServiceClient;
use proto::v1::{
    Assignment, HeartbeatAction, HeartbeatRequest, RegisterRequest, RegisterResponse, WatchPolicyRequest,
};
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tonic::Code;
use transport::ingest::NOT_COLLECTING_KEY;
use transport::{AuthChannel, AuthToken, ClientConfig};

use crate::backoff::Backoff;
use crate::error::ActorError;
use crate::hold::Hold;
use crate::rollout::{Snapshot, Worker};

/// How to reach the coordinator, and who this actor is.
#[derive(Clone, Debug)]
pub struct ActorOptions {
    /// e.g. `http://127.0.0.1:50051`
    pub coordinator: String,
    pub token: Option<AuthToken>,
    pub name: String,
    pub threads: u32,
    pub client: ClientConfig,
    /// Where the policies and a pixel student's encoder run (the binary picks the backend).
    pub device: Device,
}

/// What an actor did before it was told to stop.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ActorSummary {
    pub registrations: u64,
    pub batches_sent: u64,
    pub samples_sent: u64,
}

const STOP: u8 = 1;
const REGISTER_AGAIN: u8 = 2;
const REASSIGN: u8 = 3;

/// Shared with the heartbeat task.
#[derive(Default)]
struct Shared {
    signal: AtomicU8,
    policy_version: AtomicU64,
    samples_sent: AtomicU64,
    batches_sent: AtomicU64,
    assignment_id: AtomicU64,
    /// The coordinator's new assignment (phase switch), taken by the rollout loop.
    reassigned: Mutex<Option<Assignment>>,
}

fn uri(addr: &str) -> String {
    if addr.contains("://") { addr.to_string() } else { format!("http://{addr}") }
}

/// Runs until the coordinator says STOP (Ok) or `shutdown` completes.
pub async fn run(opts: ActorOptions, shutdown: impl Future<Output = ()>) -> Result<ActorSummary, ActorError> {
    tokio::pin!(shutdown);
    let mut summary = ActorSummary::default();
    let coord = transport::client::connect_lazy(&uri(&opts.coordinator), &opts.client, opts.token.as_ref())?;
    let mut backoff =
        Backoff::new(Duration::from_millis(100), Duration::from_secs(5), u64::from(std::process::id()));
    loop {
        let reg = tokio::select! {
            r = register(&coord, &opts, &mut backoff) => r,
            () = &mut shutdown => return Ok(summary),
        };
        summary.registrations += 1;
        tracing::info!(actor_id = reg.actor_id, learner = %reg.learner_addr, "registered");
        let done = tokio::select! {
            r = serve_assignment(&opts, &coord, reg, &mut summary) => r?,
            () = &mut shutdown => true,
        };
        if done {
            return Ok(summary);
        }
    }
}

async fn register(coord: &AuthChannel, opts: &ActorOptions, backoff: &mut Backoff) -> RegisterResponse {
    let mut client = ActorServiceClient::new(coord.clone());
    loop {
        let req = RegisterRequest {
            name: opts.name.clone(),
            pid: std::process::id(),
            build: concat!(env!("CARGO_PKG_NAME"), " ", env!("CARGO_PKG_VERSION")).into(),
            threads: opts.threads,
        };
        match client.register(opts.client.unary(req)).await {
            Ok(r) => {
                backoff.reset();
                return r.into_inner();
            }
            Err(s) => {
                let d = backoff.next_delay();
                tracing::debug!(code = ?s.code(), retry_in = ?d, "register failed");
                tokio::time::sleep(d).await;
            }
        }
    }
}

fn spawn_heartbeats(
    coord: AuthChannel,
    cfg: ClientConfig,
    actor_id: u64,
    every: Duration,
    shared: Arc<Shared>,
) -> JoinHandle<()> {
    tokio::spawn(async move {
        let mut client = ActorServiceClient::new(coord);
        let started = Instant::now();
        let mut tick = tokio::time::interval(every);
        loop {
            tick.tick().await;
            let samples = shared.samples_sent.load(Ordering::Relaxed);
            let req = HeartbeatRequest {
                actor_id,
                assignment_id: shared.assignment_id.load(Ordering::Relaxed),
                policy_version: shared.policy_version.load(Ordering::Relaxed),
                samples_sent: samples,
                batches_sent: shared.batches_sent.load(Ordering::Relaxed),
                samples_per_second: samples as f64 / started.elapsed().as_secs_f64().max(1e-9),
            };
            // An unreachable coordinator is not fatal: keep rolling out, keep trying.
            let Ok(r) = client.heartbeat(cfg.unary(req)).await else { continue };
            let r = r.into_inner();
            match r.action() {
                HeartbeatAction::Stop => shared.signal.store(STOP, Ordering::Release),
                HeartbeatAction::Reassign if r.assignment.is_some() => {
                    shared
                        .assignment_id
                        .store(r.assignment.as_ref().map_or(0, |a| a.assignment_id), Ordering::Relaxed);
                    *shared.reassigned.lock().unwrap_or_else(|p| p.into_inner()) = r.assignment;
                    shared.signal.store(REASSIGN, Ordering::Release);
                }
                HeartbeatAction::RegisterAgain | HeartbeatAction::Reassign => {
                    shared.signal.store(REGISTER_AGAIN, Ordering::Release)
                }
                HeartbeatAction::Continue | HeartbeatAction::Unspecified => {}
            }
        }
    })
}

/// A snapshot's weights (and, in phase IL, the teacher's) decoded.
fn decode(snap: &proto::v1::PolicySnapshot, device: &Device) -> Result<Snapshot, String> {
    let phase = Phase::from_wire("phase", snap.phase).map_err(|e| e.to_string())?;
    let policy = Policy::from_bytes(&snap.weights, device).map_err(|e| e.to_string())?;
    let teacher = if snap.teacher_weights.is_empty() {
        None
    } else {
        Some(Arc::new(Policy::from_bytes(&snap.teacher_weights, device).map_err(|e| e.to_string())?))
    };
    Ok(Snapshot {
        version: snap.version,
        phase,
        policy: Arc::new(policy),
        teacher,
        beta: snap.teacher_execute_prob,
        rollin: RollIn { prob: snap.teacher_rollin_prob, max_steps: snap.teacher_rollin_max_steps },
    })
}

/// Follows `WatchPolicy`, reconnecting with backoff; publishes each decoded policy.
fn spawn_policy_watch(
    learner: AuthChannel,
    tx: watch::Sender<Option<Snapshot>>,
    device: Device,
) -> JoinHandle<()> {
    tokio::spawn(async move {
        let mut client = PolicyServiceClient::new(learner).max_decoding_message_size(64 << 20);
        let mut backoff =
            Backoff::new(Duration::from_millis(50), Duration::from_secs(2), u64::from(std::process::id()));
        loop {
            // No `known_version` on a (re)connect: a restarted learner may be back at an older
            // version, and that one is the policy to act with.
            match client.watch_policy(WatchPolicyRequest { known_version: None }).await {
                Ok(stream) => {
                    let mut stream = stream.into_inner();
                    while let Ok(Some(snap)) = stream.message().await {
                        backoff.reset();
                        if snap.unchanged {
                            continue;
                        }
                        match decode(&snap, &device) {
                            Ok(s) => {
                                tx.send_replace(Some(s));
                            }
                            Err(e) => {
                                tracing::warn!(version = snap.version, error = %e, "undecodable policy")
                            }
                        }
                    }
                }
                Err(s) => tracing::debug!(code = ?s.code(), "watch_policy failed"),
            }
            tokio::time::sleep(backoff.next_delay()).await;
        }
    })
}

type SendResult = Result<proto::v1::IngestSummary, tonic::Status>;

/// One stream per batch: the learner's answer (accepted, stale, error) is known per batch, and no
/// stream ever lives near the server's request timeout. The actor awaits each answer before its
/// next rollout: a batch the learner holds back holds the actor too.
fn spawn_send(
    mut client: TransitionServiceClient<AuthChannel>,
    batch: proto::BatchData,
) -> JoinHandle<SendResult> {
    tokio::spawn(async move {
        let msg: proto::v1::TransitionBatch = batch.into();
        let r = client.stream_transitions(tokio_stream::iter([msg])).await?;
        Ok(r.into_inner())
    })
}

/// Returns Ok(true) on STOP, Ok(false) to register again.
async fn serve_assignment(
    opts: &ActorOptions,
    coord: &AuthChannel,
    reg: RegisterResponse,
    summary: &mut ActorSummary,
) -> Result<bool, ActorError> {
    let assignment = reg.assignment.clone().unwrap_or_default();
    let shared = Arc::new(Shared::default());
    shared.assignment_id.store(assignment.assignment_id, Ordering::Relaxed);
    let every = Duration::from_millis(u64::from(reg.heartbeat_interval_ms.max(50)));
    let hb = spawn_heartbeats(coord.clone(), opts.client.clone(), reg.actor_id, every, shared.clone());
    let learner =
        transport::client::connect_lazy(&uri(&reg.learner_addr), &opts.client, opts.token.as_ref())?;
    let (ptx, mut prx) = watch::channel(None);
    let pw = spawn_policy_watch(learner.clone(), ptx, opts.device.clone());
    let _guard = AbortOnDrop(vec![hb, pw]);
    let sender = TransitionServiceClient::new(learner).max_encoding_message_size(64 << 20);

    let mut worker = Some(Worker::new(reg.actor_id, &assignment, &opts.device)?);
    let mut backoff = Backoff::new(Duration::from_millis(50), Duration::from_secs(2), reg.actor_id);
    let mut hold = Hold::new(Duration::from_secs(1), Duration::from_secs(8));
    loop {
        match shared.signal.load(Ordering::Acquire) {
            STOP => return Ok(true),
            REGISTER_AGAIN => return Ok(false),
            REASSIGN => {
                shared.signal.store(0, Ordering::Release);
                let next = shared.reassigned.lock().unwrap_or_else(|p| p.into_inner()).take();
                if let Some(a) = next {
                    tracing::info!(phase = a.phase, assignment = a.assignment_id, "reassigned");
                    worker = Some(Worker::new(reg.actor_id, &a, &opts.device)?);
                    // A hold was about the last assignment's policy.
                    hold.accepted();
                }
                continue;
            }
            _ => {}
        }
        let current = prx.borrow_and_update().clone();
        let phase = worker.as_ref().map(|w| w.phase);
        // Wait for a policy of this assignment's phase (after a phase switch the learner
        // publishes the new phase's policy shortly), but keep an eye on the heartbeat's signal.
        let Some(snap) = current.filter(|s| Some(s.phase) == phase) else {
            let _ = tokio::time::timeout(Duration::from_millis(200), prx.changed()).await;
            continue;
        };
        if let Some(left) = hold.remaining(&snap.policy, snap.version, Instant::now()) {
            let _ = tokio::time::timeout(left.min(Duration::from_millis(200)), prx.changed()).await;
            continue;
        }
        shared.policy_version.store(snap.version, Ordering::Relaxed);
        let (policy, used_version) = (snap.policy.clone(), snap.version);
        let mut w = worker.take().expect("worker is put back after every rollout");
        let (w, batch) = tokio::task::spawn_blocking(move || {
            let b = w.rollout(&snap);
            (w, b)
        })
        .await
        .map_err(|e| ActorError::Task(e.to_string()))?;
        worker = Some(w);
        let batch = batch?;
        let samples = batch.samples() as u64;
        let sent = spawn_send(sender.clone(), batch);
        shared.batches_sent.fetch_add(1, Ordering::Relaxed);
        shared.samples_sent.fetch_add(samples, Ordering::Relaxed);
        summary.batches_sent += 1;
        summary.samples_sent += samples;
        match handle_send(sent.await, &mut backoff).await {
            Answer::NotCollecting | Answer::Stale => hold.refused(&policy, Instant::now()),
            Answer::Accepted { next_useful_version } => {
                hold.accepted();
                if next_useful_version > used_version {
                    // The learner's next slot needs the policy after this one: wait for it.
                    hold.superseded(&policy, next_useful_version, Instant::now());
                }
            }
            Answer::Other => {}
        }
    }
}

/// What the learner's answer to one batch means for the next rollout.
enum Answer {
    /// Taken; a next batch needs a policy of at least this version to be trained on.
    Accepted {
        next_useful_version: u64,
    },
    /// The learner's sink is not collecting: hold (see [`Hold`]).
    NotCollecting,
    /// The batch was too old to train on: its policy has been superseded, so hold for the new
    /// one rather than roll out with it again.
    Stale,
    Other,
}

/// Learner answers that need the actor to wait: UNAVAILABLE from a sink that is not collecting
/// holds the next rollout; other UNAVAILABLEs (learner restarting, unreachable) back off;
/// FAILED_PRECONDITION (a restarted learner is behind this policy) backs off while the policy
/// watch reconnects and delivers the learner's current version; INVALID_ARGUMENT is logged (the
/// batch is lost, nothing was counted).
async fn handle_send(r: Result<SendResult, tokio::task::JoinError>, backoff: &mut Backoff) -> Answer {
    let s = match r {
        Ok(Ok(summary)) => {
            backoff.reset();
            return if summary.stale_batches > 0 {
                Answer::Stale
            } else {
                Answer::Accepted { next_useful_version: summary.next_useful_version }
            };
        }
        Ok(Err(s)) => s,
        Err(e) => {
            tracing::warn!(error = %e, "send task failed");
            return Answer::Other;
        }
    };
    match s.code() {
        Code::Unavailable if s.metadata().contains_key(NOT_COLLECTING_KEY) => {
            tracing::debug!(message = s.message(), "learner is not collecting; holding");
            return Answer::NotCollecting;
        }
        Code::FailedPrecondition => {
            tracing::info!(message = s.message(), "learner is behind this policy; refetching");
            tokio::time::sleep(backoff.next_delay()).await;
        }
        Code::InvalidArgument => tracing::warn!(message = s.message(), "learner rejected a batch"),
        code => {
            let d = backoff.next_delay();
            tracing::debug!(?code, message = s.message(), retry_in = ?d, "send failed");
            tokio::time::sleep(d).await;
        }
    }
    Answer::Other
}

struct AbortOnDrop(Vec<JoinHandle<()>>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        for h in &self.0 {
            h.abort();
        }
    }
}
