//! Phase III settings: which method, its budget and schedules.

use serde::{Deserialize, Serialize};
use sim::EvalConfig;

use crate::error::LearnerError;
use crate::finetune::adaptive::AdaptiveConfig;
use crate::finetune::pirlnav::PirlnavConfig;
use crate::ppo::PpoConfig;

/// How the student is trained with RL.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RlMethod {
    /// Algorithm 1: DAgger init, critic warm-up, α-adaptive LR_π / LR_V / ε.
    #[default]
    Ours,
    /// BC init, critic warm-up with a frozen actor, then a linear actor-lr ramp (no α).
    Pirlnav,
    /// DAgger init, plain PPO with the phase-I hyper-parameters.
    Vanilla,
    /// A fresh student and PPO for the whole budget.
    Scratch,
}

impl RlMethod {
    /// Starts from an imitation-trained student.
    pub fn needs_init(self) -> bool {
        !matches!(self, RlMethod::Scratch)
    }
}

/// Phase III (and the RL-from-scratch baseline).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FinetuneConfig {
    /// Env steps of training rollouts (evaluations are not counted).
    pub total_steps: u64,
    pub num_envs: usize,
    pub rollout_steps: usize,
    /// The phase-I PPO settings: used as they are by `vanilla` and `scratch`; `ours` and
    /// `pirlnav` take epochs, minibatches, γ, λ, … from here and set rates and ε themselves.
    /// A partial `[ppo]` table overlays this struct's default (see [`crate::overlay`]).
    #[serde(deserialize_with = "finetune_ppo")]
    pub ppo: PpoConfig,
    /// Linear decay of the learning rates to 0 over the budget (`vanilla`, `scratch`; as phase I).
    pub anneal_lr: bool,
    /// Log-std the pretrained actor starts fine-tuning with (small, so exploration does not wreck
    /// it; the IL regression never trains the log-std). `scratch` keeps its config's init.
    /// −4.6 (σ ≈ 0.01): from an SR-100 % student σ 0.1 (−2.3) cut the SR to 6 % within 500k
    /// samples, σ 0.03 kept it at 100 % (docs/results.md, "Fine-tuning noise, the previous action, …");
    /// from the corner students, which crash within a lap, σ 0.03 training episodes return about
    /// half of what the evaluated (deterministic) student does, σ 0.01 episodes nearly all of it.
    pub init_log_std: f32,
    pub adaptive: AdaptiveConfig,
    pub pirlnav: PirlnavConfig,
    /// Evaluation protocol for r_init / r_rollout and for curves.
    pub eval: EvalConfig,
    /// The protocol that ranks the phase's evaluated policies for `best_policy.bin`, run after
    /// each `eval` on its own starts (`seed`): picking the best of ≈ 60 evaluations on `eval`'s
    /// 32 trials, which are also the first 32 of the final table's, chose a policy that was lucky
    /// on those starts (seed 2 of the paper preset: 104.8 there, below its init on five
    /// disjoint seeds). `trials = 0` ranks by `eval` itself. A partial `[select]` table overlays
    /// this default, so it keeps its own seed. Its trials are as long as the final table's (3000
    /// steps): on 1500 (about 3 of the 10 laps) a realistic-mode student's selection kept a policy
    /// that flies the first laps and crashes in later ones, 93.6 % against its init's 98.0 % on
    /// the final protocol; ranked on 3000 steps, the same run kept one at 98.2 %
    /// (docs/results.md, "Selecting on the whole trial").
    #[serde(deserialize_with = "finetune_select")]
    pub select: EvalConfig,
    /// Iterations between curve evaluations of the non-adaptive methods (0: none).
    pub eval_every: usize,
    /// Iterations per checkpoint. The environments restart at every checkpoint (fresh episodes
    /// from a seed derived from the segment), which is what makes a resumed run identical to an
    /// uninterrupted one.
    pub checkpoint_every: usize,
}

/// The starts of the best-policy selection: not those of `EvalConfig::default()` (the final
/// table's, seed 1 000 003) nor of `bootfly eval --seed` 7, 11–14 used in docs/results.md.
pub const SELECT_SEED: u64 = 2_000_003;

fn finetune_ppo<'de, D: serde::Deserializer<'de>>(d: D) -> Result<PpoConfig, D::Error> {
    crate::overlay::overlay(d, FinetuneConfig::default().ppo)
}

fn finetune_select<'de, D: serde::Deserializer<'de>>(d: D) -> Result<EvalConfig, D::Error> {
    crate::overlay::overlay(d, FinetuneConfig::default().select)
}

impl Default for FinetuneConfig {
    fn default() -> Self {
        Self {
            total_steps: 5_000_000,
            num_envs: 64,
            rollout_steps: 128,
            ppo: PpoConfig { epochs: 5, minibatches: 4, ..PpoConfig::default() },
            anneal_lr: true,
            init_log_std: -4.6,
            adaptive: AdaptiveConfig::default(),
            pirlnav: PirlnavConfig::default(),
            // 32 trials: α from 16 was noisy enough to trigger the rate rule by luck.
            eval: EvalConfig { trials: 32, max_steps: 1500, ..EvalConfig::default() },
            select: EvalConfig { trials: 100, max_steps: 3000, seed: SELECT_SEED, ..EvalConfig::default() },
            eval_every: 10,
            checkpoint_every: 25,
        }
    }
}

impl FinetuneConfig {
    pub fn validate(&self) -> Result<(), LearnerError> {
        let bad = |key, reason: &str| Err(LearnerError::Config { key, reason: reason.to_string() });
        if self.num_envs == 0 || self.rollout_steps == 0 {
            return bad("rl.num_envs", "num_envs and rollout_steps must be ≥ 1");
        }
        if self.checkpoint_every == 0 {
            return bad("rl.checkpoint_every", "must be ≥ 1");
        }
        if !self.init_log_std.is_finite() {
            return bad("rl.init_log_std", "must be finite");
        }
        self.ppo.validate()?;
        self.adaptive.validate()?;
        self.pirlnav.validate()
    }

    pub fn batch_size(&self) -> u64 {
        (self.num_envs * self.rollout_steps) as u64
    }

    /// PPO updates of a run (the first rollout warms up the normalisers and is not an update).
    pub fn planned_updates(&self) -> u64 {
        self.total_steps.saturating_sub(self.batch_size()).div_ceil(self.batch_size()).max(1)
    }

    /// The PPO config a method trains with.
    pub fn ppo_for(&self, method: RlMethod) -> PpoConfig {
        match method {
            RlMethod::Vanilla | RlMethod::Scratch => self.ppo.clone(),
            // The critic is new and ε starts small under Algorithm 1: CleanRL's value clipping
            // with the same ε would throttle exactly the critic warm-up both methods rely on.
            RlMethod::Ours | RlMethod::Pirlnav => PpoConfig { clip_value_loss: false, ..self.ppo.clone() },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A partial `[select]` table keeps the selection's own starts, not `EvalConfig`'s default
    /// (the final table's).
    #[test]
    fn a_partial_select_table_keeps_its_seed() {
        let cfg: FinetuneConfig = toml::from_str("[select]\ntrials = 8\n").unwrap();
        assert_eq!(cfg.select.trials, 8);
        assert_eq!(cfg.select.seed, SELECT_SEED);
        assert_ne!(SELECT_SEED, EvalConfig::default().seed);
        assert_eq!(cfg.select.max_steps, FinetuneConfig::default().select.max_steps);
    }

    /// A partial `[ppo]` table overlays the fine-tuning defaults, not `PpoConfig::default()`'s.
    #[test]
    fn a_partial_ppo_table_keeps_the_finetune_defaults() {
        let cfg: FinetuneConfig = toml::from_str("[ppo]\nclip = 0.1\n").unwrap();
        let d = FinetuneConfig::default();
        assert_ne!(
            d.ppo.minibatches,
            PpoConfig::default().minibatches,
            "the test needs the defaults to differ"
        );
        assert_eq!(cfg.ppo, PpoConfig { clip: 0.1, ..d.ppo });
    }
}
