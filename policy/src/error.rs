//! The policy crate's error type.

/// What can go wrong building, running or (de)serialising a policy.
///
/// Inference itself only fails on caller mistakes (wrong slice lengths); bad bytes from a
/// checkpoint or the wire are reported, never panicked on.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("invalid policy config `{key}`: {reason}")]
    Config { key: &'static str, reason: String },
    #[error("shape mismatch for `{what}`: expected {expected} values, got {got}")]
    Shape { what: &'static str, expected: usize, got: usize },
    #[error("malformed policy bytes: {0}")]
    Format(String),
    #[error("burn record error: {0}")]
    Record(String),
}

impl PolicyError {
    pub(crate) fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), Self> {
        if expected == got { Ok(()) } else { Err(PolicyError::Shape { what, expected, got }) }
    }
}
