//! Rollout buffers and the source/sink boundary between experience producers and algorithms.
//!
//! Algorithms only see [`RolloutBatch`]es coming out of a [`RolloutSource`]. The in-process
//! source steps a `sim::VecEnv`; a gRPC source (later) will decode batches sent by remote
//! actors into the same struct, so PPO, BC and DAgger are written once.

use crate::error::LearnerError;
use policy::Policy;

/// One finished episode, as reported by whoever ran it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeInfo {
    /// Undiscounted sum of the env's (unscaled) rewards.
    pub ret: f64,
    pub length: u32,
    pub gates_passed: u32,
    pub laps: u32,
    /// Ended by a crash or missed gate (as opposed to the time limit).
    pub crashed: bool,
}

/// Provenance of a batch (DESIGN §1: every experience message carries these).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BatchMeta {
    pub policy_version: u64,
    pub actor_id: u64,
    pub seq: u64,
}

/// `T` consecutive steps of `E` envs, time-major (`index = t * E + e`), produced by one policy
/// version. Observations are **raw** (unnormalised): the learner normalises with the statistics
/// of the policy version that acted.
#[derive(Clone, Debug, Default)]
pub struct RolloutBatch {
    pub t_len: usize,
    pub n_envs: usize,
    pub actor_obs_dim: usize,
    pub critic_obs_dim: usize,
    pub action_dim: usize,
    /// `[T·E·Da]` what the actor saw before acting.
    pub actor_obs: Vec<f32>,
    /// `[T·E·Dc]` what the critic sees at the same step (privileged state).
    pub critic_obs: Vec<f32>,
    /// `[T·E·A]` the actions taken, before the simulator's clamp (log-probs refer to these).
    pub actions: Vec<f32>,
    /// `[T·E]` behaviour log-probabilities.
    pub logp: Vec<f32>,
    pub rewards: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// Indices `t·E + e` of truncated steps and, in the same order, the critic observation at
    /// the end of each of those episodes (`[k·Dc]`), for bootstrapping.
    pub final_index: Vec<u32>,
    pub final_critic_obs: Vec<f32>,
    /// `[E·Dc]` the critic observation after the last step.
    pub last_critic_obs: Vec<f32>,
    pub episodes: Vec<EpisodeInfo>,
    pub meta: BatchMeta,
}

impl RolloutBatch {
    /// An empty batch with buffers sized for `t_len × n_envs` (reused across iterations).
    pub fn with_capacity(
        t_len: usize,
        n_envs: usize,
        actor_obs_dim: usize,
        critic_obs_dim: usize,
        action_dim: usize,
    ) -> Self {
        let n = t_len * n_envs;
        Self {
            t_len,
            n_envs,
            actor_obs_dim,
            critic_obs_dim,
            action_dim,
            actor_obs: Vec::with_capacity(n * actor_obs_dim),
            critic_obs: Vec::with_capacity(n * critic_obs_dim),
            actions: Vec::with_capacity(n * action_dim),
            logp: Vec::with_capacity(n),
            rewards: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            final_index: Vec::new(),
            final_critic_obs: Vec::new(),
            last_critic_obs: Vec::with_capacity(n_envs * critic_obs_dim),
            episodes: Vec::new(),
            meta: BatchMeta::default(),
        }
    }

    /// Number of samples (env steps).
    pub fn len(&self) -> usize {
        self.t_len * self.n_envs
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Empty every buffer, keeping capacity and dims.
    pub fn clear(&mut self) {
        self.actor_obs.clear();
        self.critic_obs.clear();
        self.actions.clear();
        self.logp.clear();
        self.rewards.clear();
        self.terminated.clear();
        self.truncated.clear();
        self.final_index.clear();
        self.final_critic_obs.clear();
        self.last_critic_obs.clear();
        self.episodes.clear();
    }

    /// Shapes agree with the dims, every float is finite, and final observations belong to
    /// truncated steps. What a learner checks before it trains on anything.
    pub fn validate(&self) -> Result<(), LearnerError> {
        let n = self.len();
        let check = |name: &str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(LearnerError::Batch(format!("`{name}` has {got} values, expected {want}")))
            }
        };
        if n == 0 {
            return Err(LearnerError::Batch("empty batch".into()));
        }
        check("actor_obs", self.actor_obs.len(), n * self.actor_obs_dim)?;
        check("critic_obs", self.critic_obs.len(), n * self.critic_obs_dim)?;
        check("actions", self.actions.len(), n * self.action_dim)?;
        check("logp", self.logp.len(), n)?;
        check("rewards", self.rewards.len(), n)?;
        check("terminated", self.terminated.len(), n)?;
        check("truncated", self.truncated.len(), n)?;
        check("final_critic_obs", self.final_critic_obs.len(), self.final_index.len() * self.critic_obs_dim)?;
        check("last_critic_obs", self.last_critic_obs.len(), self.n_envs * self.critic_obs_dim)?;
        for &i in &self.final_index {
            let i = i as usize;
            if i >= n || !self.truncated[i] {
                return Err(LearnerError::Batch(format!(
                    "final observation for step {i}, which is not a truncated step"
                )));
            }
        }
        let floats = [
            ("actor_obs", &self.actor_obs),
            ("critic_obs", &self.critic_obs),
            ("actions", &self.actions),
            ("logp", &self.logp),
            ("rewards", &self.rewards),
            ("final_critic_obs", &self.final_critic_obs),
            ("last_critic_obs", &self.last_critic_obs),
        ];
        for (name, v) in floats {
            if let Some(p) = v.iter().position(|x| !x.is_finite()) {
                return Err(LearnerError::Batch(format!("`{name}`[{p}] is not finite")));
            }
        }
        Ok(())
    }
}

/// Dimensions a source produces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SourceSpec {
    pub n_envs: usize,
    pub t_len: usize,
    pub actor_obs_dim: usize,
    pub critic_obs_dim: usize,
    pub action_dim: usize,
}

/// Where experience comes from. The algorithm publishes its behaviour policy with
/// [`set_policy`](Self::set_policy) and pulls batches with
/// [`next_rollout`](Self::next_rollout); in-process and remote sources look the same.
pub trait RolloutSource {
    fn spec(&self) -> SourceSpec;

    /// Make `policy` (tagged `version`) the behaviour policy for rollouts from now on.
    fn set_policy(&mut self, policy: &Policy, version: u64) -> Result<(), LearnerError>;

    /// Fill `batch` (cleared first) with the next rollout. On-policy algorithms call this once
    /// per update, after `set_policy`.
    fn next_rollout(&mut self, batch: &mut RolloutBatch) -> Result<(), LearnerError>;
}
