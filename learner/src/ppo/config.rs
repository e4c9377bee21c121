//! PPO hyper-parameters (CleanRL's continuous-control defaults unless noted).

use serde::{Deserialize, Serialize};

use crate::error::LearnerError;

/// Fixed PPO settings for a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    pub gamma: f32,
    pub gae_lambda: f32,
    /// Passes over each batch.
    pub epochs: usize,
    /// Minibatches per epoch (batch is split evenly; a remainder joins the last minibatch).
    pub minibatches: usize,
    /// Initial clip range ε (Algorithm 1 may raise it at run time, see [`PpoHyper`]).
    pub clip: f32,
    /// Clip the value update around the old values with the same ε (CleanRL `clip_vloss`).
    pub clip_value_loss: bool,
    pub vf_coef: f32,
    pub ent_coef: f32,
    /// Global L2 norm each network's gradient is clipped to (actor and critic separately, since
    /// they have separate optimisers and learning rates).
    pub max_grad_norm: f32,
    pub lr_actor: f64,
    pub lr_critic: f64,
    pub adam_eps: f32,
    /// Normalise advantages per minibatch.
    pub norm_adv: bool,
    /// Stop the epochs early when the mean approximate KL of an epoch exceeds this.
    pub target_kl: Option<f32>,
    /// Scale rewards by the running std of the discounted return (gym's NormalizeReward).
    pub normalize_reward: bool,
    /// Clip of the scaled reward.
    pub reward_clip: f32,
    /// Threads each minibatch's gradient is computed on (row shards, see `ppo::minibatch`).
    /// Results are deterministic for a given value but differ in rounding between values.
    pub threads: usize,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            gae_lambda: 0.95,
            epochs: 10,
            minibatches: 32,
            clip: 0.2,
            clip_value_loss: true,
            vf_coef: 0.5,
            ent_coef: 0.0,
            max_grad_norm: 0.5,
            lr_actor: 3e-4,
            lr_critic: 3e-4,
            adam_eps: 1e-5,
            norm_adv: true,
            target_kl: None,
            normalize_reward: true,
            reward_clip: 10.0,
            threads: 2,
        }
    }
}

impl PpoConfig {
    pub fn validate(&self) -> Result<(), LearnerError> {
        let bad = |key, reason: &str| Err(LearnerError::Config { key, reason: reason.to_string() });
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("ppo.gamma", "must be in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.gae_lambda) {
            return bad("ppo.gae_lambda", "must be in [0, 1]");
        }
        if self.threads == 0 {
            return bad("ppo.threads", "must be ≥ 1");
        }
        if self.epochs == 0 || self.minibatches == 0 {
            return bad("ppo.epochs", "epochs and minibatches must be ≥ 1");
        }
        if !self.clip.is_finite() || self.clip <= 0.0 {
            return bad("ppo.clip", "must be > 0");
        }
        if !self.max_grad_norm.is_finite() || self.max_grad_norm <= 0.0 {
            return bad("ppo.max_grad_norm", "must be > 0");
        }
        if !(self.lr_actor.is_finite() && self.lr_critic.is_finite())
            || self.lr_actor < 0.0
            || self.lr_critic < 0.0
        {
            return bad("ppo.lr", "learning rates must be ≥ 0");
        }
        if !self.adam_eps.is_finite() || self.adam_eps <= 0.0 {
            return bad("ppo.adam_eps", "must be > 0");
        }
        Ok(())
    }

    /// The run-time values an update starts from.
    pub fn initial_hyper(&self) -> PpoHyper {
        PpoHyper {
            lr_actor: self.lr_actor,
            lr_critic: self.lr_critic,
            clip: self.clip,
            ent_coef: self.ent_coef,
            train_actor: true,
        }
    }
}

/// The knobs schedules change between updates: learning-rate annealing, Algorithm 1's
/// α-driven LR_π / LR_V / ε, PIRLNav's frozen-actor warm-up.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoHyper {
    pub lr_actor: f64,
    pub lr_critic: f64,
    pub clip: f32,
    pub ent_coef: f32,
    /// False freezes the actor: only the critic is optimised (the actor's loss is not even built).
    pub train_actor: bool,
}
