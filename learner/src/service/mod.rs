//! The learner as a gRPC service: the same algorithms, fed by remote actors.
//!
//! - [`LearnerSink`] (a `transport` [`BatchSink`](transport::ingest::BatchSink)): turns every
//!   validated wire batch into a [`RolloutBatch`](crate::RolloutBatch) piece, cut to what the phase
//!   budget still takes (the [`Ledger`]), and queues it.
//! - [`GrpcSource`]: a [`RolloutSource`](crate::RolloutSource) over that queue. It merges pieces
//!   from any number of actors into one `num_envs × T` batch, so `PpoLearner::update` sees the
//!   same batch shape as with the in-process `VecEnvSource`; `set_policy` publishes the weights.
//! - [`PolicyHub`]: the versioned policy bytes behind `PolicyService` (`GetPolicy`, `WatchPolicy`).
//! - [`Progress`]: what `LearnerService.GetProgress` reports to the coordinator (accepted samples
//!   against the budget, version, metrics); `Control` stops the learner at the end of the run.
//! - [`run_teacher`]: Phase I served over gRPC, with checkpoints and resume.
//! - [`run_plan`]: teacher → imitation → RL from one process and port ([`ServicePlan`]): the
//!   imitation phase runs `imitation::run_imitation_with` with rounds collected by actors
//!   ([`GrpcRounds`], labelled frames aggregated into the same `FrameDataset`), the RL phase the
//!   fine-tuning schedule of `finetune` over [`GrpcSource`]; phases switch when the coordinator
//!   says so, and Algorithm 1's α comes from the coordinator's evaluations (`Control`).
//!
//! Budget rule (how the last batch is handled): every update trains on exactly `num_envs`
//! env columns of `T` steps, so a budget that is a multiple of `num_envs` is met to the sample:
//! the last iteration shortens `T` to `(budget − accepted) / num_envs` steps, each actor batch
//! contributes only its first columns/steps that the iteration still needs (`Accepted.samples`
//! says how many), and batches after the budget are refused with UNAVAILABLE. Only what the
//! learner trains on is counted.

mod convert;
mod hub;
mod il;
mod labelled;
mod ledger;
mod merge;
mod plan;
mod progress;
mod rl;
mod run;
mod sink;
mod source;

pub use convert::{Cut, to_rollout};
pub use hub::PolicyHub;
pub use il::{GrpcRounds, il_snapshot, round_version};
pub use labelled::{LabelledPiece, RoundAssembler};
pub use ledger::Ledger;
pub use merge::merge_columns;
pub use plan::{ServicePlan, run_plan};
pub use progress::{LearnerControl, Progress};
pub use rl::algorithm as rl_algorithm;
pub use run::{LearnerServiceConfig, ServiceOutcome, run_teacher, validate_for_service};
pub use sink::{BatchShape, LearnerSink, Piece};
pub use source::GrpcSource;
