//! The plain domain form of a transition batch.

use std::ops::Deref;

use crate::domain::{CriticInput, ObsMode, Phase};

/// Provenance of a batch (DESIGN.md §1).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BatchTag {
    pub actor_id: u64,
    pub policy_version: u64,
    pub seq: u64,
    pub assignment_id: u64,
    pub phase: Phase,
    /// `[E]` the seed of each env's random stream.
    pub env_seeds: Vec<u64>,
}

/// One episode that finished inside a batch.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeSummary {
    pub env: u32,
    pub episode_return: f64,
    pub length: u32,
    pub gates_passed: u32,
    pub laps: u32,
    pub crashed: bool,
}

/// `steps` (T) consecutive steps of `envs` (E) environments, time-major (`index = t·E + e`), as
/// the wire carries them. Unchecked: actors build one and send it; the learner only ever sees the
/// [`ValidatedBatch`] that [`BatchData::validate`] makes of it.
///
/// In the frame modes `obs` holds one frame per step and `history_context` the `H − 1` frames
/// before step 0 per env (`[E·(H−1)·obs_dim]`, oldest first, fill-padded); the window for step t
/// is the last H frames of that env up to t, restarted with [`ObsMode::fill`] padding after a
/// terminated or truncated step.
#[derive(Clone, Debug, PartialEq)]
pub struct BatchData {
    pub tag: BatchTag,
    pub steps: usize,
    pub envs: usize,
    pub obs_mode: ObsMode,
    pub obs_dim: usize,
    /// `[T·E·obs_dim]`
    pub obs: Vec<f32>,
    /// H for the frame modes; 0 in state mode.
    pub history_len: usize,
    /// `[E·(H−1)·obs_dim]` in the frame modes, empty in state mode.
    pub history_context: Vec<f32>,
    pub critic_input: CriticInput,
    /// `[T·E·Dc]` for [`CriticInput::Privileged`], empty otherwise.
    pub privileged_obs: Vec<f32>,
    pub action_dim: usize,
    /// `[T·E·A]`
    pub actions: Vec<f32>,
    /// `[T·E]`
    pub log_probs: Vec<f32>,
    /// `[T·E]`
    pub rewards: Vec<f32>,
    /// `[T·E]`
    pub terminated: Vec<bool>,
    /// `[T·E]`
    pub truncated: Vec<bool>,
    /// `[T·E·A]` teacher labels (phase IL), if any.
    pub teacher_actions: Option<Vec<f32>>,
    /// Increasing indices of truncated steps ...
    pub final_index: Vec<u32>,
    /// ... and the critic's observation at each of those episode ends, `[k·Dc]`.
    pub final_critic_obs: Vec<f32>,
    /// `[E·Dc]` the critic's observation after the last step.
    pub last_critic_obs: Vec<f32>,
    pub episodes: Vec<EpisodeSummary>,
}

impl BatchData {
    /// Number of samples (env steps), T·E.
    pub fn samples(&self) -> usize {
        self.steps * self.envs
    }

    /// Floats per step the critic sees (0 without a critic).
    pub fn critic_dim(&self) -> usize {
        self.critic_input.dim(self.obs_dim)
    }

    /// The critic's per-step input: `privileged_obs`, or `obs` itself for [`CriticInput::Obs`]
    /// (it is not sent twice), or empty without a critic.
    pub fn critic_obs(&self) -> &[f32] {
        match self.critic_input {
            CriticInput::Obs => &self.obs,
            CriticInput::None | CriticInput::Privileged { .. } => &self.privileged_obs,
        }
    }
}

/// A batch that passed every check of [`BatchData::validate`]: tags, shapes, finiteness, limits.
/// Read it through `Deref` (fields of [`BatchData`]); take the buffers with
/// [`into_data`](Self::into_data). There is no `DerefMut`, so it cannot be changed and still
/// claim to be valid.
#[derive(Clone, Debug, PartialEq)]
pub struct ValidatedBatch {
    data: BatchData,
}

impl ValidatedBatch {
    /// Only the validator builds one.
    pub(crate) fn new_unchecked(data: BatchData) -> Self {
        Self { data }
    }

    pub fn into_data(self) -> BatchData {
        self.data
    }
}

impl Deref for ValidatedBatch {
    type Target = BatchData;

    fn deref(&self) -> &BatchData {
        &self.data
    }
}
