//! Where validated batches go: the learner implements [`BatchSink`] over its rollout buffer.

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use proto::ValidatedBatch;
use tokio::sync::mpsc;

/// What the sink took.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Accepted {
    /// Samples counted towards the budget. May be fewer than the batch's T·E: a sink that is
    /// about to reach its phase budget can take only the part it still needs.
    pub samples: u64,
    /// The oldest policy version the sink would still train a next batch of (0: any); see
    /// `IngestSummary.next_useful_version`.
    pub next_useful_version: u64,
}

/// Why a valid batch was refused by the sink.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SinkRejection {
    /// Valid on the wire, but not what this learner trains (dims, obs mode, phase): the sender's
    /// fault, INVALID_ARGUMENT.
    #[error("{0}")]
    Mismatch(String),
    /// The learner is not taking batches now (shutting down, switching phase): UNAVAILABLE, try
    /// again later.
    #[error("{0}")]
    Unavailable(String),
    /// The batch would be trained on more than `max_policy_lag` versions after the policy that
    /// collected it (batches queued ahead of it age while they wait): dropped and counted as
    /// stale, as at arrival, not the sender's error.
    #[error("{0}")]
    Stale(String),
}

/// The learner's side of ingest. `accept` is async so that a full buffer can make the stream
/// wait: the server stops reading, HTTP/2 flow control stops the actor, and nothing piles up in
/// memory.
pub trait BatchSink: Send + Sync + 'static {
    /// The learner's current policy version, against which the lag is measured.
    fn policy_version(&self) -> u64;

    fn accept(&self, batch: ValidatedBatch) -> impl Future<Output = Result<Accepted, SinkRejection>> + Send;
}

/// The learner's published policy version, shared between the training loop (which bumps it)
/// and the sink (which reads it for every batch).
#[derive(Clone, Debug, Default)]
pub struct VersionCell(Arc<AtomicU64>);

impl VersionCell {
    pub fn get(&self) -> u64 {
        self.0.load(Ordering::Acquire)
    }

    pub fn set(&self, version: u64) {
        self.0.store(version, Ordering::Release);
    }
}

/// Hands batches to a consumer through a bounded channel: the consumer (a training loop) owns
/// the buffer; a full channel back-pressures the actors.
#[derive(Clone, Debug)]
pub struct ChannelSink {
    tx: mpsc::Sender<ValidatedBatch>,
    version: VersionCell,
}

impl ChannelSink {
    pub fn new(capacity: usize, version: VersionCell) -> (Self, mpsc::Receiver<ValidatedBatch>) {
        let (tx, rx) = mpsc::channel(capacity);
        (Self { tx, version }, rx)
    }
}

impl BatchSink for ChannelSink {
    fn policy_version(&self) -> u64 {
        self.version.get()
    }

    async fn accept(&self, batch: ValidatedBatch) -> Result<Accepted, SinkRejection> {
        let samples = batch.samples() as u64;
        self.tx
            .send(batch)
            .await
            .map_err(|_| SinkRejection::Unavailable("the learner has stopped taking batches".into()))?;
        Ok(Accepted { samples, next_useful_version: 0 })
    }
}

/// Accepts and drops everything: for measuring the transport alone.
#[derive(Clone, Debug, Default)]
pub struct NoopSink {
    pub version: VersionCell,
}

impl BatchSink for NoopSink {
    fn policy_version(&self) -> u64 {
        self.version.get()
    }

    async fn accept(&self, batch: ValidatedBatch) -> Result<Accepted, SinkRejection> {
        Ok(Accepted { samples: batch.samples() as u64, next_useful_version: 0 })
    }
}
