//! `coordinator` — owns a run: the plan and its budgets, the actors, evaluations, status and logs.
//!
//! - [`RunConfig`]: the run's TOML (`[plan]`, `[service]`, `[learner]`, `[teacher]`), validated
//!   with the offending key named.
//! - [`Registry`]: actors, their assignments and heartbeats; an actor silent for `lease_ms` is
//!   declared dead and forgotten (its unsent batches were never counted).
//! - [`CoordinatorService`]: `ActorService` (register, heartbeat) and `StatusService`
//!   (`GetStatus`, `WatchStatus`).
//! - [`RunLog`]: one MCAP file per run (resolved config, `charts/…`/`losses/…`/`perf/…` metrics,
//!   evaluation summaries, status snapshots, and evaluation flights as `foxglove.SceneUpdate` /
//!   `foxglove.FrameTransform`, optionally with the camera's view as `foxglove.CompressedImage`
//!   and the projected corners as `foxglove.ImageAnnotations`), JSON messages with JSON schemas.
//! - [`run`](run::run): polls the learner's progress (budgets come from what the learner
//!   accepted), evaluates the current policy every K samples and at the phase end with
//!   `sim::evaluate`, and ends the run.
//!
//! - `checkpoint`: `coordinator.json` (run id, phases released, evaluations); a restarted
//!   coordinator resumes the run, follows the learner's phase and writes a new MCAP segment.
//!
//! Invariant: the coordinator never counts samples itself; every budget number is the learner's.

mod camera_log;
mod checkpoint;
mod config;
mod error;
mod eval;
mod mcap_log;
mod registry;
pub mod run;
mod scene;
mod schedule;
mod service;

pub use config::{PlanConfig, RunConfig, ServiceSection, first_phase};
pub use error::CoordinatorError;
pub use eval::phase_name;
pub use mcap_log::RunLog;
pub use registry::Registry;
pub use run::{CoordinatorOptions, RunOutcome, best_rl_dir};
pub use service::CoordinatorService;
