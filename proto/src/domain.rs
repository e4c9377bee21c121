//! Domain enums and their conversions from the wire's `i32` enums (which admit "unspecified" and
//! unknown values; the domain types do not).

use crate::error::EnumError;
use crate::v1;

/// A stage of the run plan (DESIGN.md §2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Phase {
    Teacher,
    Il,
    Rl,
    Eval,
}

/// What `obs` holds per step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ObsMode {
    /// The privileged state vector.
    State,
    /// The newest gate-corner frame; the learner builds H-frame windows.
    CornerFrames,
    /// The newest image-embedding frame; windows as for corners.
    EmbeddingFrames,
}

impl ObsMode {
    /// Whether `obs` holds single frames that the learner stacks into windows.
    pub fn is_frames(self) -> bool {
        !matches!(self, ObsMode::State)
    }

    /// Padding for window slots before an episode's first frame (matches `sim`'s frame history:
    /// −1 is an empty corner slot; embeddings pad with 0).
    pub fn fill(self) -> f32 {
        match self {
            ObsMode::CornerFrames => -1.0,
            ObsMode::State | ObsMode::EmbeddingFrames => 0.0,
        }
    }
}

/// What the critic is fed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CriticInput {
    /// No critic (BC, DAgger).
    None,
    /// The critic sees `obs` (state mode only).
    Obs,
    /// The critic sees a separate privileged state of the given width.
    Privileged { dim: usize },
}

impl CriticInput {
    /// Floats per step the critic sees, given the batch's `obs_dim`.
    pub fn dim(self, obs_dim: usize) -> usize {
        match self {
            CriticInput::None => 0,
            CriticInput::Obs => obs_dim,
            CriticInput::Privileged { dim } => dim,
        }
    }
}

fn decode<W: TryFrom<i32>>(field: &'static str, raw: i32) -> Result<W, EnumError> {
    W::try_from(raw).map_err(|_| EnumError { field, value: raw })
}

impl Phase {
    /// `field` names the wire field, for the error message.
    pub fn from_wire(field: &'static str, raw: i32) -> Result<Self, EnumError> {
        match decode::<v1::Phase>(field, raw)? {
            v1::Phase::Unspecified => Err(EnumError { field, value: raw }),
            v1::Phase::Teacher => Ok(Phase::Teacher),
            v1::Phase::Il => Ok(Phase::Il),
            v1::Phase::Rl => Ok(Phase::Rl),
            v1::Phase::Eval => Ok(Phase::Eval),
        }
    }
}

impl From<Phase> for v1::Phase {
    fn from(p: Phase) -> Self {
        match p {
            Phase::Teacher => v1::Phase::Teacher,
            Phase::Il => v1::Phase::Il,
            Phase::Rl => v1::Phase::Rl,
            Phase::Eval => v1::Phase::Eval,
        }
    }
}

impl ObsMode {
    pub fn from_wire(field: &'static str, raw: i32) -> Result<Self, EnumError> {
        match decode::<v1::ObsMode>(field, raw)? {
            v1::ObsMode::Unspecified => Err(EnumError { field, value: raw }),
            v1::ObsMode::State => Ok(ObsMode::State),
            v1::ObsMode::CornerFrames => Ok(ObsMode::CornerFrames),
            v1::ObsMode::EmbeddingFrames => Ok(ObsMode::EmbeddingFrames),
        }
    }
}

impl From<ObsMode> for v1::ObsMode {
    fn from(m: ObsMode) -> Self {
        match m {
            ObsMode::State => v1::ObsMode::State,
            ObsMode::CornerFrames => v1::ObsMode::CornerFrames,
            ObsMode::EmbeddingFrames => v1::ObsMode::EmbeddingFrames,
        }
    }
}

impl CriticInput {
    /// The wire splits the critic input into an enum and a width (`privileged_dim`).
    pub fn from_wire(field: &'static str, raw: i32, privileged_dim: u32) -> Result<Self, EnumError> {
        match decode::<v1::CriticInput>(field, raw)? {
            v1::CriticInput::Unspecified => Err(EnumError { field, value: raw }),
            v1::CriticInput::None => Ok(CriticInput::None),
            v1::CriticInput::Obs => Ok(CriticInput::Obs),
            v1::CriticInput::Privileged => Ok(CriticInput::Privileged { dim: privileged_dim as usize }),
        }
    }

    /// `(enum, privileged_dim)` as the wire carries them.
    pub fn to_wire(self) -> (v1::CriticInput, u32) {
        match self {
            CriticInput::None => (v1::CriticInput::None, 0),
            CriticInput::Obs => (v1::CriticInput::Obs, 0),
            CriticInput::Privileged { dim } => (v1::CriticInput::Privileged, saturating_u32(dim)),
        }
    }
}

/// Oversized values saturate so the receiver rejects them instead of seeing a wrapped small number.
pub(crate) fn saturating_u32(v: usize) -> u32 {
    u32::try_from(v).unwrap_or(u32::MAX)
}
