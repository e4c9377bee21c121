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
    /// A learner RPC that may succeed when tried again (the learner restarting, a deadline).
    #[error("learner unreachable: {0}")]
    LearnerUnreachable(String),
}

impl CoordinatorError {
    /// A failed learner RPC: [`LearnerUnreachable`](Self::LearnerUnreachable) for the codes a
    /// restarting or busy learner gives, else [`LearnerRpc`](Self::LearnerRpc) (a refusal that
    /// will not change, such as a reply over the size limit).
    pub fn from_learner(status: &tonic::Status) -> Self {
        use tonic::Code;
        match status.code() {
            Code::Unavailable | Code::DeadlineExceeded | Code::Cancelled | Code::Aborted => {
                Self::LearnerUnreachable(status.to_string())
            }
            _ => Self::LearnerRpc(status.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Only what a restarting or busy learner answers is retried; a refusal ends the run.
    #[test]
    fn only_transient_learner_failures_are_retried() {
        let retried = |s: tonic::Status| {
            matches!(CoordinatorError::from_learner(&s), CoordinatorError::LearnerUnreachable(_))
        };
        assert!(retried(tonic::Status::unavailable("connection refused")));
        assert!(retried(tonic::Status::deadline_exceeded("slow")));
        assert!(!retried(tonic::Status::out_of_range("reply over the decode limit")));
        assert!(!retried(tonic::Status::unimplemented("no such method")));
        assert!(!retried(tonic::Status::unauthenticated("bad token")));
    }
}
