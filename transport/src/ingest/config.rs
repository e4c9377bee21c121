//! What the ingest server accepts.

use std::time::Duration;

use proto::BatchLimits;

#[derive(Clone, Debug, PartialEq)]
pub struct IngestConfig {
    /// Per-batch limits. `max_bytes` is also the transport's decode limit, so a larger message is
    /// refused from its length prefix, before its body is read or allocated.
    pub limits: BatchLimits,
    /// Batches more than this many versions behind the learner's current one are dropped and
    /// counted (0: only the current version is trained on, strict on-policy PPO).
    pub max_policy_lag: u64,
    /// A stream that delivers no batch for this long is ended with DEADLINE_EXCEEDED: it catches
    /// a client that stalls with its connection alive (which keepalive cannot see). Must exceed
    /// the time an actor takes to roll out one batch.
    pub idle_timeout: Duration,
}

impl Default for IngestConfig {
    fn default() -> Self {
        Self { limits: BatchLimits::default(), max_policy_lag: 1, idle_timeout: Duration::from_secs(60) }
    }
}
