//! `actor` — bootfly's stateless rollout worker.
//!
//! An actor registers with the coordinator and gets an [`Assignment`](proto::v1::Assignment)
//! (phase, track, env config, seeds, E envs × T steps), watches the learner's policy
//! (`WatchPolicy`), rolls out a `sim::VecEnv` with batched inference (the learner crate's
//! `VecEnvSource`, the same rollout code the in-process loop uses), and streams every batch
//! tagged with (actor id, policy version, seq, env seeds). It heartbeats, obeys STOP and
//! REGISTER_AGAIN, and retries with exponential backoff when a peer is UNAVAILABLE or says its
//! policy is out of date (FAILED_PRECONDITION). When the learner says it is not collecting (it
//! trains a DAgger round, switches phase), the actor holds its next rollout until a new policy
//! arrives (or 1–8 s pass) instead of rolling out batches that would be refused.
//!
//! Invariant: nothing an actor holds matters. Killed at any moment, it loses only the batch it
//! had not finished sending, which the learner never counted; a new actor registers afresh.

mod backoff;
mod error;
mod hold;
mod rollout;
mod run;

pub use backoff::Backoff;
pub use error::ActorError;
pub use rollout::{MixedEnvs, Snapshot, Worker, to_batch_data, to_frame_batch};
pub use run::{ActorOptions, ActorSummary, run};
