//! Versioned policy bytes and the `PolicyService` that serves them (`GetPolicy`, `WatchPolicy`).

use std::pin::Pin;
use std::sync::Arc;

use proto::v1::policy_service_server::{PolicyService, PolicyServiceServer};
use proto::v1::{GetPolicyRequest, PolicySnapshot, WatchPolicyRequest};
use proto::{ObsMode, Phase, v1};
use tokio::sync::{mpsc, watch};
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

/// The byte format tag of [`policy::Policy::to_bytes`] that snapshots carry.
pub const POLICY_FORMAT: &str = "bootfly.policy/1";

/// Holds the newest published snapshot. Watchers only ever see the newest one: a slow watcher
/// skips versions instead of queueing them.
#[derive(Clone)]
pub struct PolicyHub {
    tx: Arc<watch::Sender<Arc<PolicySnapshot>>>,
}

impl PolicyHub {
    pub fn new(initial: PolicySnapshot) -> Self {
        Self { tx: Arc::new(watch::channel(Arc::new(initial)).0) }
    }

    /// A snapshot for `weights` (bytes of a `Policy`) at `version`, trained on `trained_samples`
    /// of the phase's env steps.
    pub fn snapshot(
        (version, trained_samples): (u64, u64),
        phase: Phase,
        obs_mode: ObsMode,
        dims: (usize, usize, usize),
        weights: Vec<u8>,
    ) -> PolicySnapshot {
        PolicySnapshot {
            version,
            trained_samples,
            unchanged: false,
            phase: v1::Phase::from(phase).into(),
            obs_mode: v1::ObsMode::from(obs_mode).into(),
            obs_dim: dims.0 as u32,
            history_len: dims.1 as u32,
            action_dim: dims.2 as u32,
            format: POLICY_FORMAT.into(),
            weights,
            ..PolicySnapshot::default()
        }
    }

    /// A hub with nothing to serve yet (a multi-phase learner before its first phase publishes):
    /// `GetPolicy` answers `unchanged` and watchers wait.
    pub fn empty() -> Self {
        Self::new(unchanged(0))
    }

    /// Whether something real has been published.
    pub fn has_policy(&self) -> bool {
        !self.current().unchanged
    }

    pub fn publish(&self, snapshot: PolicySnapshot) {
        self.tx.send_replace(Arc::new(snapshot));
    }

    pub fn current(&self) -> Arc<PolicySnapshot> {
        self.tx.borrow().clone()
    }

    pub fn into_server(self) -> PolicyServiceServer<Self> {
        // Teacher weights are ≈ 100 kB, a student's a few MB: well above tonic's 4 MB default
        // only for large students, so lift the limit for the sender side.
        PolicyServiceServer::new(self).max_encoding_message_size(64 << 20)
    }
}

fn unchanged(version: u64) -> PolicySnapshot {
    PolicySnapshot { version, unchanged: true, ..PolicySnapshot::default() }
}

#[tonic::async_trait]
impl PolicyService for PolicyHub {
    async fn get_policy(
        &self,
        request: Request<GetPolicyRequest>,
    ) -> Result<Response<PolicySnapshot>, Status> {
        let cur = self.current();
        Ok(Response::new(match request.into_inner().known_version {
            Some(k) if k >= cur.version => unchanged(cur.version),
            _ => (*cur).clone(),
        }))
    }

    type WatchPolicyStream = Pin<Box<dyn Stream<Item = Result<PolicySnapshot, Status>> + Send>>;

    async fn watch_policy(
        &self,
        request: Request<WatchPolicyRequest>,
    ) -> Result<Response<Self::WatchPolicyStream>, Status> {
        let known = request.into_inner().known_version;
        let mut rx = self.tx.subscribe();
        // Capacity 1 and the newest value read at send time: a slow reader skips versions.
        let (out, stream) = mpsc::channel(1);
        tokio::spawn(async move {
            let mut last = known;
            loop {
                let snap = rx.borrow_and_update().clone();
                if !snap.unchanged && last.is_none_or(|k| snap.version > k) {
                    last = Some(snap.version);
                    if out.send(Ok((*snap).clone())).await.is_err() {
                        return;
                    }
                }
                tokio::select! {
                    changed = rx.changed() => if changed.is_err() { return },
                    () = out.closed() => return,
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(stream))))
    }
}
