//! The pipeline: teacher (train or load) → imitation (BC or DAgger) → RL (the method) for one
//! track, observation mode, H, budgets and seed, into a run directory:
//!
//! ```text
//! <run>/config.toml        the resolved PipelineConfig (a resumed run must match it)
//! <run>/metrics.jsonl      every phase's metrics, CleanRL names (see crate::metrics)
//! <run>/encoder/         pixel students without a given encoder: encoder.bin, report.json
//! <run>/teacher/           Phase I run (config, metrics, checkpoint/, policy.bin) unless loaded
//! <run>/il/                Phase II: checkpoint/, data/ (while running), student.bin
//! <run>/rl/                Phase III: checkpoint/, policy.bin
//! <run>/student.bin        the final student
//! <run>/eval.json, eval.md final evaluation table (SR / MGE / LT) with sim's protocol
//! <run>/plots/*.svg        training curves
//! <run>/summary.json       env steps and wall time per phase
//! ```

pub mod config;
pub mod report;
pub mod run;
pub mod svg;

pub use config::{Method, ObsMode, PipelineConfig, PixelsConfig, TeacherPhase};
pub use report::{EvalRow, EvalTable};
pub use run::{PipelineOutcome, RunOptions, RunSummary, Stop, run_pipeline};
