//! Conversions between the wire [`v1::TransitionBatch`] and the domain batch types.

use prost::Message;

use crate::batch::{BatchData, BatchTag, EpisodeSummary, ValidatedBatch};
use crate::domain::{CriticInput, ObsMode, Phase, saturating_u32};
use crate::error::BatchError;
use crate::limits::BatchLimits;
use crate::v1;

impl ValidatedBatch {
    /// The one way from the wire to the learner: checks the encoded size and the header's sample
    /// count first (cheap, before touching the arrays), then converts and validates.
    pub fn from_wire(msg: v1::TransitionBatch, limits: &BatchLimits) -> Result<Self, BatchError> {
        let bytes = msg.encoded_len();
        if bytes > limits.max_bytes {
            return Err(BatchError::TooManyBytes { bytes, limit: limits.max_bytes });
        }
        let samples = u64::from(msg.steps) * u64::from(msg.envs);
        if samples > limits.max_samples as u64 {
            return Err(BatchError::TooManySamples {
                samples,
                steps: msg.steps,
                envs: msg.envs,
                limit: limits.max_samples,
            });
        }
        BatchData::try_from(msg)?.validate(limits)
    }
}

/// With [`BatchLimits::default`]; a server uses [`ValidatedBatch::from_wire`] with its own limits.
impl TryFrom<v1::TransitionBatch> for ValidatedBatch {
    type Error = BatchError;

    fn try_from(msg: v1::TransitionBatch) -> Result<Self, BatchError> {
        ValidatedBatch::from_wire(msg, &BatchLimits::default())
    }
}

/// Tags and enums only; shapes and values are [`BatchData::validate`]'s job.
impl TryFrom<v1::TransitionBatch> for BatchData {
    type Error = BatchError;

    fn try_from(m: v1::TransitionBatch) -> Result<Self, BatchError> {
        let tag = m.tag.ok_or(BatchError::InvalidField {
            field: "tag",
            reason: "every batch must carry actor_id, policy_version, seq and env_seeds".into(),
        })?;
        let tag = BatchTag {
            actor_id: tag.actor_id,
            policy_version: tag.policy_version,
            seq: tag.seq,
            assignment_id: tag.assignment_id,
            phase: Phase::from_wire("tag.phase", tag.phase)?,
            env_seeds: tag.env_seeds,
        };
        Ok(BatchData {
            tag,
            steps: m.steps as usize,
            envs: m.envs as usize,
            obs_mode: ObsMode::from_wire("obs_mode", m.obs_mode)?,
            obs_dim: m.obs_dim as usize,
            obs: m.obs,
            history_len: m.history_len as usize,
            history_context: m.history_context,
            critic_input: CriticInput::from_wire("critic_input", m.critic_input, m.privileged_dim)?,
            privileged_obs: m.privileged_obs,
            action_dim: m.action_dim as usize,
            actions: m.actions,
            log_probs: m.log_probs,
            rewards: m.rewards,
            terminated: m.terminated,
            truncated: m.truncated,
            // An unlabelled batch and an empty label array are the same thing on the wire.
            teacher_actions: (!m.teacher_actions.is_empty()).then_some(m.teacher_actions),
            final_index: m.final_index,
            final_critic_obs: m.final_critic_obs,
            last_critic_obs: m.last_critic_obs,
            episodes: m
                .episodes
                .into_iter()
                .map(|e| EpisodeSummary {
                    env: e.env,
                    episode_return: e.episode_return,
                    length: e.length,
                    gates_passed: e.gates_passed,
                    laps: e.laps,
                    crashed: e.crashed,
                })
                .collect(),
        })
    }
}

/// What an actor sends.
impl From<BatchData> for v1::TransitionBatch {
    fn from(b: BatchData) -> Self {
        let (critic_input, privileged_dim) = b.critic_input.to_wire();
        v1::TransitionBatch {
            tag: Some(v1::BatchTag {
                actor_id: b.tag.actor_id,
                policy_version: b.tag.policy_version,
                seq: b.tag.seq,
                env_seeds: b.tag.env_seeds,
                phase: v1::Phase::from(b.tag.phase).into(),
                assignment_id: b.tag.assignment_id,
            }),
            steps: saturating_u32(b.steps),
            envs: saturating_u32(b.envs),
            obs_mode: v1::ObsMode::from(b.obs_mode).into(),
            obs_dim: saturating_u32(b.obs_dim),
            obs: b.obs,
            history_len: saturating_u32(b.history_len),
            history_context: b.history_context,
            critic_input: critic_input.into(),
            privileged_dim,
            privileged_obs: b.privileged_obs,
            action_dim: saturating_u32(b.action_dim),
            actions: b.actions,
            log_probs: b.log_probs,
            rewards: b.rewards,
            terminated: b.terminated,
            truncated: b.truncated,
            teacher_actions: b.teacher_actions.unwrap_or_default(),
            final_index: b.final_index,
            final_critic_obs: b.final_critic_obs,
            last_critic_obs: b.last_critic_obs,
            episodes: b
                .episodes
                .into_iter()
                .map(|e| v1::EpisodeSummary {
                    env: e.env,
                    episode_return: e.episode_return,
                    length: e.length,
                    gates_passed: e.gates_passed,
                    laps: e.laps,
                    crashed: e.crashed,
                })
                .collect(),
        }
    }
}
