//! The actor's error type.

#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    #[error("invalid assignment `{key}`: {reason}")]
    Assignment { key: &'static str, reason: String },
    #[error(transparent)]
    Transport(#[from] transport::TransportError),
    #[error(transparent)]
    Learner(#[from] learner::LearnerError),
    #[error(transparent)]
    Policy(#[from] policy::PolicyError),
    #[error("rollout task failed: {0}")]
    Task(String),
}
