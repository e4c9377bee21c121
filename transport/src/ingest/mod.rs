//! The learner's transition-ingest service: validates every streamed batch, drops stale ones,
//! hands the rest to a [`BatchSink`], and counts everything for the status API.
//!
//! Stream semantics (also in `transitions.proto`): a stale batch, or a repeat of a seq already
//! accepted from the same actor and assignment, is dropped and counted, and the stream goes on; the first invalid batch ends the call with INVALID_ARGUMENT (FAILED_PRECONDITION for a
//! version the learner has not published, UNAVAILABLE when the sink is not collecting, marked
//! with `bootfly-not-collecting` metadata so an actor can tell it from a transport failure). Ending the call
//! rather than skipping the batch is deliberate: an actor that produced one bad batch (a policy
//! that diverged to NaN, a build with other dims) will produce more, so it should stop, log the
//! message, and start over from a fresh policy. What was accepted before stays accepted; the
//! error carries the counts in `bootfly-accepted-batches` / `bootfly-accepted-samples` metadata.

mod config;
mod sink;
mod stats;

pub use config::IngestConfig;
pub use sink::{Accepted, BatchSink, ChannelSink, NoopSink, SinkRejection, VersionCell};
pub use stats::{IngestCounters, StreamEnd, StreamGuard, VERSION_DIFF_BUCKETS};

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use proto::v1::transition_service_server::{TransitionService, TransitionServiceServer};
use proto::v1::{GetIngestStatsRequest, IngestStats, IngestSummary, TransitionBatch};
use proto::{RejectReason, ValidatedBatch};
use tonic::{Code, Request, Response, Status, Streaming};

/// Metadata keys on a stream's error status: what the stream had accepted before it ended.
pub const ACCEPTED_BATCHES_KEY: &str = "bootfly-accepted-batches";
pub const ACCEPTED_SAMPLES_KEY: &str = "bootfly-accepted-samples";
/// Metadata key on an UNAVAILABLE that the learner's sink gave (it is not collecting now: between
/// DAgger rounds or phases, or its budget is reached), as opposed to a transport failure: the
/// server is up, so an actor should wait for the next policy rather than roll out again.
pub const NOT_COLLECTING_KEY: &str = "bootfly-not-collecting";

/// Generic over the sink so the learner plugs in its buffer; clones share sink and counters.
pub struct IngestService<S> {
    sink: Arc<S>,
    config: Arc<IngestConfig>,
    counters: Arc<IngestCounters>,
    /// Highest accepted seq per (actor_id, assignment_id). One small entry per actor and
    /// assignment; a learner restart forgets them, which is safe because a restarted learner
    /// counts from its checkpoint and rejects the old policy versions anyway.
    last_seq: Arc<Mutex<HashMap<(u64, u64), u64>>>,
}

impl<S> Clone for IngestService<S> {
    fn clone(&self) -> Self {
        Self {
            sink: self.sink.clone(),
            config: self.config.clone(),
            counters: self.counters.clone(),
            last_seq: self.last_seq.clone(),
        }
    }
}

impl<S: BatchSink> IngestService<S> {
    pub fn new(sink: S, config: IngestConfig) -> Self {
        Self {
            sink: Arc::new(sink),
            config: Arc::new(config),
            counters: Arc::default(),
            last_seq: Arc::default(),
        }
    }

    /// The live counters (e.g. for the learner's own metrics).
    pub fn counters(&self) -> Arc<IngestCounters> {
        self.counters.clone()
    }

    pub fn stats(&self) -> IngestStats {
        self.counters.snapshot(self.sink.policy_version())
    }

    /// The tonic service, with the decode limit set to `limits.max_bytes`.
    pub fn into_server(self) -> TransitionServiceServer<Self> {
        let limit = self.config.limits.max_bytes;
        TransitionServiceServer::new(self).max_decoding_message_size(limit)
    }

    /// Validates, applies the lag policy, and hands one batch to the sink.
    async fn ingest(&self, msg: TransitionBatch, summary: &mut IngestSummary) -> Result<(), Status> {
        let (actor, seq) = msg.tag.as_ref().map_or((0, 0), |t| (t.actor_id, t.seq));
        let claimed = u64::from(msg.steps) * u64::from(msg.envs);
        let batch = ValidatedBatch::from_wire(msg, &self.config.limits).map_err(|e| {
            self.counters.rejected(e.reason(), claimed);
            tracing::warn!(actor, seq, reason = %e.reason(), error = %e, "rejected a transition batch");
            Status::invalid_argument(format!(
                "batch seq {seq} from actor {actor} rejected ({}): {e}",
                e.reason()
            ))
        })?;
        let current = self.sink.policy_version();
        let version = batch.tag.policy_version;
        let Some(diff) = current.checked_sub(version) else {
            self.counters.rejected(RejectReason::FutureVersion, claimed);
            return Err(Status::failed_precondition(format!(
                "batch seq {seq} from actor {actor} has policy version {version}, newer than the \
                 learner's {current}; fetch the policy again"
            )));
        };
        self.counters.version_diff(diff);
        if diff > self.config.max_policy_lag {
            self.counters.rejected(RejectReason::Stale, claimed);
            summary.stale_batches += 1;
            summary.stale_samples += claimed;
            tracing::debug!(actor, seq, version, current, "dropped a stale transition batch");
            return Ok(());
        }
        if !self.claim_seq(batch.tag.actor_id, batch.tag.assignment_id, seq) {
            self.counters.rejected(RejectReason::Duplicate, claimed);
            summary.duplicate_batches += 1;
            tracing::debug!(actor, seq, "dropped a repeated transition batch");
            return Ok(());
        }
        match self.sink.accept(batch).await {
            Ok(a) => {
                self.counters.accepted(a.samples);
                summary.accepted_batches += 1;
                summary.accepted_samples += a.samples;
                summary.next_useful_version = summary.next_useful_version.max(a.next_useful_version);
                Ok(())
            }
            Err(SinkRejection::Stale(why)) => {
                self.counters.rejected(RejectReason::Stale, claimed);
                summary.stale_batches += 1;
                summary.stale_samples += claimed;
                tracing::debug!(actor, seq, %why, "dropped a transition batch that would train stale");
                Ok(())
            }
            Err(r) => {
                self.counters.rejected(RejectReason::Sink, claimed);
                let msg = format!("batch seq {seq} from actor {actor} refused by the learner: {r}");
                Err(match r {
                    SinkRejection::Mismatch(_) => Status::invalid_argument(msg),
                    // (Stale is answered above.)
                    SinkRejection::Unavailable(_) | SinkRejection::Stale(_) => {
                        let mut s = Status::unavailable(msg);
                        s.metadata_mut().insert(NOT_COLLECTING_KEY, "1".parse().expect("ascii"));
                        s
                    }
                })
            }
        }
    }
}

impl<S> IngestService<S> {
    /// Records `seq` as taken unless this actor and assignment already got it or a later one.
    /// Claimed before the sink runs, so two racing streams of one actor cannot both pass.
    fn claim_seq(&self, actor: u64, assignment: u64, seq: u64) -> bool {
        let mut last = self.last_seq.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        match last.get_mut(&(actor, assignment)) {
            Some(prev) if seq <= *prev => false,
            Some(prev) => {
                *prev = seq;
                true
            }
            None => {
                last.insert((actor, assignment), seq);
                true
            }
        }
    }
}

/// How `prost::DecodeError` displays, which tonic's codec puts in its status.
const PROST_DECODE_ERROR: &str = "failed to decode Protobuf message";

/// Puts the stream's progress on its error, so the actor can log what did count.
fn with_progress(mut status: Status, summary: &IngestSummary) -> Status {
    let md = status.metadata_mut();
    md.insert(ACCEPTED_BATCHES_KEY, summary.accepted_batches.into());
    md.insert(ACCEPTED_SAMPLES_KEY, summary.accepted_samples.into());
    status
}

#[tonic::async_trait]
impl<S: BatchSink> TransitionService for IngestService<S> {
    async fn stream_transitions(
        &self,
        request: Request<Streaming<TransitionBatch>>,
    ) -> Result<Response<IngestSummary>, Status> {
        let mut stream = request.into_inner();
        let mut guard = self.counters.open_stream();
        let mut summary = IngestSummary::default();
        let idle = self.config.idle_timeout;
        loop {
            let msg = match tokio::time::timeout(idle, stream.message()).await {
                Ok(Ok(Some(msg))) => msg,
                Ok(Ok(None)) => break,
                Err(_) => {
                    guard.end(StreamEnd::IdleTimeout);
                    let s = Status::deadline_exceeded(format!("no batch for {idle:?}; the stream is closed"));
                    return Err(with_progress(s, &summary));
                }
                // The decoder refuses a message over the limit from its length prefix.
                Ok(Err(s)) if s.code() == Code::OutOfRange => {
                    self.counters.rejected(RejectReason::TooLarge, 0);
                    guard.end(StreamEnd::Rejected);
                    let s = Status::invalid_argument(format!("batch rejected (too_large): {}", s.message()));
                    return Err(with_progress(s, &summary));
                }
                // Bytes that are not a TransitionBatch: bad input, not a broken stream (tonic's
                // prost codec reports them as INTERNAL, with prost's message).
                Ok(Err(s)) if s.code() == Code::Internal && s.message().starts_with(PROST_DECODE_ERROR) => {
                    self.counters.rejected(RejectReason::InvalidField, 0);
                    guard.end(StreamEnd::Rejected);
                    let s =
                        Status::invalid_argument(format!("batch rejected (invalid_field): {}", s.message()));
                    return Err(with_progress(s, &summary));
                }
                Ok(Err(s)) => {
                    guard.end(StreamEnd::Broken);
                    tracing::debug!(error = %s, "transition stream broke");
                    return Err(s);
                }
            };
            if let Err(s) = self.ingest(msg, &mut summary).await {
                guard.end(StreamEnd::Rejected);
                return Err(with_progress(s, &summary));
            }
        }
        guard.end(StreamEnd::Completed);
        summary.policy_version = self.sink.policy_version();
        Ok(Response::new(summary))
    }

    async fn get_ingest_stats(
        &self,
        _request: Request<GetIngestStatsRequest>,
    ) -> Result<Response<IngestStats>, Status> {
        Ok(Response::new(self.stats()))
    }
}
