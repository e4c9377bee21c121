//! Phase II — imitation: the corner student learns the teacher's actions.
//!
//! - [`dataset`]: frames + labels + episode links; H-frame windows built on demand.
//! - [`expert`]: the labeller — a Phase I teacher or the scripted pilot.
//! - [`collect`](mod@collect): β-mixed rollouts (teacher with probability β per env per step,
//!   student otherwise), always labelled with the teacher's action.
//! - [`mixer`]: who flies each env and step — the β coin, and the optional teacher roll-in at
//!   the start of episodes.
//! - [`trainer`]: MSE regression of the student's mean onto the labels (Adam, data-parallel).
//! - [`aux_target`]: the optional auxiliary loss's privileged odometry targets.
//! - [`schedule`]: the paper's linear-then-constant learning rate and DAgger's β_i.
//! - `snapshots`: `il.snapshots`, round-end students joined into the final one as an ensemble.
//! - [`config`] / [`run`]: BC and DAgger as rounds of collect → aggregate → train with
//!   checkpoints and exact resume at round boundaries.

pub mod aux_target;
pub mod collect;
pub mod config;
pub mod dataset;
pub mod expert;
pub mod mixer;
mod parallel;
pub mod run;
pub mod schedule;
mod snapshots;
pub mod trainer;

pub use collect::{CollectOutput, CollectSpec, collect};
pub use config::{ActionLoss, IlMethod, ImitationConfig};
pub use dataset::{EpisodeRecorder, FrameDataset};
pub use expert::Expert;
pub use mixer::{Mixer, RollIn};
pub use run::{
    IlOutcome, IlSetup, InProcessRounds, RoundSource, rewind_metrics, run_imitation, run_imitation_with,
};
pub use schedule::{BetaSchedule, LinearThenConstant};
pub use trainer::{StepLoss, StudentTrainer};
