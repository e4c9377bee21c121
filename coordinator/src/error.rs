//! The coordinator's error type.

#[derive(Debug, thiserror::Error)]
pub enum CoordinatorError {
    /// A bad run config; `key` is the TOML path of the offending value.
    #[error("invalid run config `{key}`: {reason}")]
    Config { key: String, reason: String },
    #[error(transparent)]
    Transport(#[from] transport::TransportError),
    #[error(transparent)]
    Learner(#[from] learner::LearnerError),
    #[error("MCAP log: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("i/o error on {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("learner: {0}")]
    LearnerRpc(String),
}
