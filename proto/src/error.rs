//! Why a wire batch is not a [`ValidatedBatch`](crate::ValidatedBatch).

use crate::v1;

/// A wire enum field held "unspecified" or a value this build does not know.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{field}` is {value}, which is unspecified or unknown")]
pub struct EnumError {
    pub field: &'static str,
    pub value: i32,
}

/// A batch failed validation. Every variant names the field, so the actor's log says what to fix.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BatchError {
    #[error("`{field}` is missing or invalid: {reason}")]
    InvalidField { field: &'static str, reason: String },
    #[error(transparent)]
    Enum(#[from] EnumError),
    #[error("`{field}` has {got} values, expected {expected} = {rule}")]
    Length { field: &'static str, got: usize, expected: usize, rule: String },
    #[error("`{field}` = {value} is out of range: {rule}")]
    Range { field: &'static str, value: u64, rule: String },
    #[error("`{field}`[{index}] is {value} ({at}); every float must be finite")]
    NonFinite { field: &'static str, index: usize, value: f32, at: String },
    #[error("batch has {samples} samples (T {steps} × E {envs}); the limit is {limit}")]
    TooManySamples { samples: u64, steps: u32, envs: u32, limit: usize },
    #[error("batch is {bytes} bytes encoded; the limit is {limit}")]
    TooManyBytes { bytes: usize, limit: usize },
}

impl BatchError {
    /// The counter this error is reported under.
    pub fn reason(&self) -> RejectReason {
        match self {
            BatchError::InvalidField { .. } | BatchError::Enum(_) => RejectReason::InvalidField,
            BatchError::Length { .. } | BatchError::Range { .. } => RejectReason::Shape,
            BatchError::NonFinite { .. } => RejectReason::NonFinite,
            BatchError::TooManySamples { .. } | BatchError::TooManyBytes { .. } => RejectReason::TooLarge,
        }
    }
}

/// A bad batch is the sender's fault: INVALID_ARGUMENT, with the error as the message.
impl From<BatchError> for tonic::Status {
    fn from(e: BatchError) -> Self {
        tonic::Status::invalid_argument(e.to_string())
    }
}

/// Why a batch was not trained on (the status API's counters; mirrors [`v1::RejectReason`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RejectReason {
    Shape,
    NonFinite,
    TooLarge,
    InvalidField,
    Stale,
    FutureVersion,
    Sink,
    Duplicate,
}

impl RejectReason {
    pub const ALL: [RejectReason; 8] = [
        RejectReason::Shape,
        RejectReason::NonFinite,
        RejectReason::TooLarge,
        RejectReason::InvalidField,
        RejectReason::Stale,
        RejectReason::FutureVersion,
        RejectReason::Sink,
        RejectReason::Duplicate,
    ];

    /// Short snake-case name, shared by logs, metrics and the status display.
    pub fn as_str(self) -> &'static str {
        match self {
            RejectReason::Shape => "shape",
            RejectReason::NonFinite => "non_finite",
            RejectReason::TooLarge => "too_large",
            RejectReason::InvalidField => "invalid_field",
            RejectReason::Stale => "stale",
            RejectReason::FutureVersion => "future_version",
            RejectReason::Sink => "sink",
            RejectReason::Duplicate => "duplicate",
        }
    }
}

impl std::fmt::Display for RejectReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl From<RejectReason> for v1::RejectReason {
    fn from(r: RejectReason) -> Self {
        match r {
            RejectReason::Shape => v1::RejectReason::Shape,
            RejectReason::NonFinite => v1::RejectReason::NonFinite,
            RejectReason::TooLarge => v1::RejectReason::TooLarge,
            RejectReason::InvalidField => v1::RejectReason::InvalidField,
            RejectReason::Stale => v1::RejectReason::Stale,
            RejectReason::FutureVersion => v1::RejectReason::FutureVersion,
            RejectReason::Sink => v1::RejectReason::Sink,
            RejectReason::Duplicate => v1::RejectReason::Duplicate,
        }
    }
}
