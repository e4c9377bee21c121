//! Phase III — RL fine-tuning of the student, and the RL baselines.
//!
//! - [`adaptive`]: Algorithm 1's α-driven LR_π / LR_V / ε update (a pure state machine).
//! - [`pirlnav`]: PIRLNav's critic warm-up and actor learning-rate ramp (a pure function).
//! - [`config`]: [`RlMethod`] (ours, pirlnav, vanilla, scratch) and the phase's settings.
//! - [`run`]: the PPO loop on the corner student with an asymmetric critic on the privileged
//!   state, checkpoints and exact resume.

pub mod adaptive;
pub mod config;
pub mod pirlnav;
pub mod run;

pub use adaptive::{AdaptiveConfig, AdaptiveState, AlphaSource};
pub use config::{FinetuneConfig, RlMethod, SELECT_SEED};
pub use pirlnav::{PirlnavConfig, PirlnavRates};
pub use run::{RlOutcome, RlSetup, rewind_metrics, run_finetune};
