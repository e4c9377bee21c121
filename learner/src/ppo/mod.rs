//! Proximal policy optimisation (Schulman et al. 2017), after CleanRL's `ppo_continuous_action`.

pub mod config;
pub mod grad;
pub mod learner;
pub mod loss;
mod minibatch;

pub use config::{PpoConfig, PpoHyper};
pub use learner::{PpoLearner, UpdateStats};
