//! The learner crate's error type.

use policy::PolicyError;

#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    #[error("invalid learner config `{key}`: {reason}")]
    Config { key: &'static str, reason: String },
    /// A rollout that does not match what the learner expects (shape, non-finite values).
    /// Remote batches failing here are rejected, never trained on.
    #[error("invalid rollout batch: {0}")]
    Batch(String),
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// A simulator or environment error; keeps the sim's offending config key, if any.
    #[error("simulator: {0}")]
    Sim(#[from] sim::SimError),
    #[error("rollout source: {0}")]
    Source(String),
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: String, reason: String },
    #[error("i/o error on {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

impl LearnerError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        LearnerError::Io { path: path.display().to_string(), source }
    }
}
