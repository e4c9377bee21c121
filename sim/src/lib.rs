//! `sim` — the pure quadrotor racing simulator of bootfly.
//!
//! Dynamics (17-state rigid body, RK4), the body-rate low-level controller, race tracks and gates,
//! the paper's reward, observations (privileged state, gate corners, history), a rayon vectorised
//! environment, the evaluation protocol, a scripted reference pilot and a CPU renderer of the camera view.
//!
//! Invariant: this crate does no I/O beyond parsing strings it is handed, and stepping never fails —
//! a crash or leaving the arena is an episode event, not an `Err`.

pub mod action_noise;
pub mod aero;
pub mod batch;
pub mod camera;
pub mod controller;
pub mod dynamics;
pub mod env;
pub mod estimator;
pub mod eval;
pub mod imu_noise;
pub mod obs_noise;
pub mod observation;
pub mod pilot;
pub mod randomization;
pub mod render;
pub mod reward;
pub mod rng;
mod toml_key;
pub mod track;
pub mod vec_env;
pub mod vehicle;

pub use action_noise::ActionNoise;
pub use aero::{AeroCoeffs, AeroModel};
pub use camera::{Camera, CameraConfig, CornerOrder};
pub use controller::Command;
pub use dynamics::QuadState;
pub use env::{CrashCause, Disturbances, Env, EnvConfig, EnvShared, EpisodeStats, Outcome, StepResult};
pub use estimator::{Estimator, FilterTuning, RateSource};
pub use eval::{
    BatchPolicy, EvalConfig, EvalReport, Flight, GateRecord, crash_cause_columns, eval_env_config, evaluate,
    evaluate_recorded, gate_records, gate_records_of_laps,
};
pub use imu_noise::ImuNoise;
pub use obs_noise::ObsNoise;
pub use observation::{FrameHistory, TEACHER_OBS_DIM, teacher_observation};
pub use pilot::ScriptedPilot;
pub use randomization::RandomizationConfig;
pub use render::{BatchScratch, RenderConfig, RenderScratch, Renderer, render_batch};
pub use reward::{RewardConfig, RewardInputs, RewardTerms};
pub use rng::Rng;
pub use toml_key::parse_error as toml_parse_error;
pub use track::{Aabb, Gate, GateGeometry, SegmentEvent, Track, TrackSpec};
pub use vec_env::VecEnv;
pub use vehicle::{ThrustLimit, Vehicle, VehicleParams};

/// Errors from building simulator objects out of configuration. Stepping never errors.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("invalid config `{key}`: {reason}")]
    Invalid { key: String, reason: String },
    #[error("config parse error{}: {message}", .key.as_ref().map(|k| format!(" at `{k}`")).unwrap_or_default())]
    Parse { key: Option<String>, message: String },
}

impl SimError {
    /// The offending config key, when known.
    pub fn key(&self) -> Option<&str> {
        match self {
            SimError::Invalid { key, .. } => Some(key),
            SimError::Parse { key, .. } => key.as_deref(),
        }
    }
}
