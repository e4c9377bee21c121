//! Algorithm 1 of the paper: performance-adaptive learning rates and clip range.
//!
//! Execute the pretrained policy to get r_init; freeze the actor and train only the critic for N
//! iterations; then every N iterations evaluate, set α = r_rollout / r_init and
//!
//! ```text
//! LR_π ← min(LR_π + max(α − 1, 0)·c_π, LR_π,max)     (the actor speeds up as it improves)
//! LR_V ← max(LR_V − max(α − 1, 0)·c_V, LR_V,min)     (the critic slows down)
//! ε    ← min(ε    + max(α − 1, 0)·c_ε, ε_max)
//! ```
//!
//! The printed algorithm writes c_V in the LR_π line and c_π in the LR_V line; the text says each
//! constant belongs to its own rate, which is what this follows.
//!
//! **Guard for r_init ≤ 0 or tiny.** r_rollout / r_init flips sign (an improvement from −50 to −25
//! gives 0.5) or explodes when r_init is near 0. bootfly uses
//! α = 1 + (r_rollout − r_init) / max(|r_init|, r_floor),
//! which *equals* r_rollout / r_init whenever r_init ≥ r_floor > 0, and otherwise still reads
//! "α − 1 = relative improvement over the start", with the scale floored at `r_floor`.

use serde::{Deserialize, Serialize};

use crate::error::LearnerError;

/// Where r_init and r_rollout come from. The paper's wording allows both ("execute π_pre to
/// collect r_init", "evaluate policy to collect r_rollout").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum AlphaSource {
    /// Mean return of a separate evaluation with the mean action (`rl.eval`): r_init before the
    /// critic warm-up, r_rollout every N iterations.
    #[default]
    Eval,
    /// Mean return of the training episodes (the exploring policy PPO optimises): r_init over the
    /// N frozen warm-up iterations, r_rollout over the N iterations before each update of α.
    /// No extra simulation; an interval without a finished episode leaves α unchanged.
    /// Needs N × `rl.rollout_steps` ≥ `env.max_steps` ([`AdaptiveConfig::check_rollout_window`]).
    Rollout,
}

/// Constants of Algorithm 1 (the paper does not publish them; these are bootfly's defaults).
///
/// The gains c are small next to the starting rates (α = 1.5 adds half of LR_π's start): the rule
/// only ever raises the rates, so one lucky evaluation with gains of 1e-4 / 0.05 lifted LR_π
/// tenfold for good and the policy steps outgrew σ 0.01 (KL 0.06 per update); with 1e-5 / 0.01
/// and 32 evaluation trials the same 1M-sample run kept its init, and 5M samples from it cost 6 %
/// of its return instead of 45 % (docs/results.md, "Algorithm 1 with small gains").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdaptiveConfig {
    /// N: critic-only iterations at the start, then iterations between evaluations.
    pub interval: usize,
    pub lr_actor: f64,
    pub lr_actor_max: f64,
    pub lr_critic: f64,
    pub lr_critic_min: f64,
    pub clip: f64,
    pub clip_max: f64,
    pub c_actor: f64,
    pub c_critic: f64,
    pub c_clip: f64,
    /// Floor of |r_init| in the ratio (see the module docs).
    pub r_floor: f64,
    pub alpha_source: AlphaSource,
}

impl Default for AdaptiveConfig {
    fn default() -> Self {
        Self {
            interval: 10,
            lr_actor: 1e-5,
            lr_actor_max: 3e-4,
            lr_critic: 5e-4,
            lr_critic_min: 1e-4,
            clip: 0.05,
            clip_max: 0.2,
            c_actor: 1e-5,
            c_critic: 1e-5,
            c_clip: 0.01,
            r_floor: 1.0,
            alpha_source: AlphaSource::Eval,
        }
    }
}

impl AdaptiveConfig {
    pub fn validate(&self) -> Result<(), LearnerError> {
        let bad = |key, reason: &str| Err(LearnerError::Config { key, reason: reason.to_string() });
        if self.interval == 0 {
            return bad("rl.adaptive.interval", "must be ≥ 1");
        }
        let vals = [
            self.lr_actor,
            self.lr_actor_max,
            self.lr_critic,
            self.lr_critic_min,
            self.clip,
            self.clip_max,
            self.c_actor,
            self.c_critic,
            self.c_clip,
        ];
        if vals.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return bad("rl.adaptive", "rates, clips and constants must be finite and ≥ 0");
        }
        if self.lr_actor > self.lr_actor_max
            || self.lr_critic < self.lr_critic_min
            || self.clip > self.clip_max
        {
            return bad(
                "rl.adaptive",
                "need lr_actor ≤ lr_actor_max, lr_critic ≥ lr_critic_min, clip ≤ clip_max",
            );
        }
        if self.clip <= 0.0 {
            return bad("rl.adaptive.clip", "must be > 0");
        }
        if !(self.r_floor.is_finite() && self.r_floor > 0.0) {
            return bad("rl.adaptive.r_floor", "must be > 0");
        }
        Ok(())
    }

    /// With `AlphaSource::Rollout`, the window of N iterations must be long enough for an episode
    /// that reaches the step limit to end in it. Every env starts its first episode at the warm-up's
    /// first step, so a shorter warm-up window sees only the crashes: r_init came out at 150–160
    /// where the evaluations gave 336, the next windows that caught full-length episodes gave α 3–4,
    /// the rule (which only ever raises rates) lifted LR_π tenfold and the student was wrecked
    /// (docs/results.md, "Several RL seeds of Algorithm 1").
    pub fn check_rollout_window(&self, rollout_steps: usize, max_steps: u32) -> Result<(), LearnerError> {
        let window = self.interval.saturating_mul(rollout_steps);
        if self.alpha_source == AlphaSource::Rollout && window < max_steps as usize {
            return Err(LearnerError::Config {
                key: "rl.adaptive.alpha_source",
                reason: format!(
                    "`rollout` averages the episodes that end in a window of interval × rollout_steps = \
                     {window} steps, shorter than env.max_steps = {max_steps}: r_init would count only \
                     early crashes. Raise rl.adaptive.interval to ≥ {} or use `eval`",
                    (max_steps as usize).div_ceil(rollout_steps.max(1))
                ),
            });
        }
        Ok(())
    }

    /// Whether iteration `k` (0-based, counted from the start of fine-tuning) keeps the actor frozen.
    pub fn actor_frozen(&self, k: u64) -> bool {
        k < self.interval as u64
    }

    /// Whether α is re-evaluated before iteration `k`'s update (every N iterations after the warm-up).
    pub fn evaluates_at(&self, k: u64) -> bool {
        k >= self.interval as u64 && k.is_multiple_of(self.interval as u64)
    }
}

/// The schedule's state: checkpointed with the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveState {
    pub r_init: f64,
    pub alpha: f64,
    pub lr_actor: f64,
    pub lr_critic: f64,
    pub clip: f64,
    pub evaluations: u64,
}

impl AdaptiveState {
    pub fn new(cfg: &AdaptiveConfig, r_init: f64) -> Self {
        Self {
            r_init,
            alpha: 1.0,
            lr_actor: cfg.lr_actor,
            lr_critic: cfg.lr_critic,
            clip: cfg.clip,
            evaluations: 0,
        }
    }

    /// The guarded α (module docs).
    pub fn ratio(&self, cfg: &AdaptiveConfig, r_rollout: f64) -> f64 {
        1.0 + (r_rollout - self.r_init) / self.r_init.abs().max(cfg.r_floor)
    }

    /// One evaluation's update; returns α.
    pub fn observe(&mut self, cfg: &AdaptiveConfig, r_rollout: f64) -> f64 {
        let alpha = self.ratio(cfg, r_rollout);
        self.apply(cfg, alpha);
        alpha
    }

    /// The update for an α computed elsewhere (the distributed coordinator evaluates and sends α).
    pub fn apply(&mut self, cfg: &AdaptiveConfig, alpha: f64) {
        let gain = (alpha - 1.0).max(0.0);
        self.lr_actor = (self.lr_actor + gain * cfg.c_actor).min(cfg.lr_actor_max);
        self.lr_critic = (self.lr_critic - gain * cfg.c_critic).max(cfg.lr_critic_min);
        self.clip = (self.clip + gain * cfg.c_clip).min(cfg.clip_max);
        self.alpha = alpha;
        self.evaluations += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> AdaptiveConfig {
        AdaptiveConfig {
            lr_actor: 1e-5,
            lr_actor_max: 1e-4,
            lr_critic: 1e-3,
            lr_critic_min: 5e-4,
            clip: 0.05,
            clip_max: 0.2,
            c_actor: 1e-4,
            c_critic: 1e-3,
            c_clip: 0.1,
            ..AdaptiveConfig::default()
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * (1.0 + b.abs())
    }

    #[test]
    fn rollout_alpha_needs_a_window_an_episode_can_end_in() {
        let rollout = AdaptiveConfig { alpha_source: AlphaSource::Rollout, ..AdaptiveConfig::default() };
        // The paper preset: 10 × 128 steps against episodes of up to 3000.
        match rollout.check_rollout_window(128, 3000) {
            Err(LearnerError::Config { key, reason }) => {
                assert_eq!(key, "rl.adaptive.alpha_source");
                assert!(reason.contains("≥ 24"), "{reason}");
            }
            other => panic!("{other:?}"),
        }
        let long = AdaptiveConfig { interval: 24, ..rollout.clone() };
        assert!(long.check_rollout_window(128, 3000).is_ok());
        // Evaluations are full episodes whatever the window.
        assert!(AdaptiveConfig::default().check_rollout_window(128, 3000).is_ok());
    }

    #[test]
    fn scripted_alphas_with_a_positive_start() {
        let c = cfg();
        let mut s = AdaptiveState::new(&c, 100.0);
        // α = 1: nothing moves.
        assert!(close(s.observe(&c, 100.0), 1.0));
        assert_eq!((s.lr_actor, s.lr_critic, s.clip), (1e-5, 1e-3, 0.05));
        // α = 1.2 → each moves by 0.2·c.
        assert!(close(s.observe(&c, 120.0), 1.2));
        assert!(close(s.lr_actor, 1e-5 + 0.2 * 1e-4));
        assert!(close(s.lr_critic, 1e-3 - 0.2 * 1e-3));
        assert!(close(s.clip, 0.05 + 0.2 * 0.1));
        // α < 1 (forgetting): the rule never moves back.
        let before = s.clone();
        assert!(close(s.observe(&c, 50.0), 0.5));
        assert_eq!((s.lr_actor, s.lr_critic, s.clip), (before.lr_actor, before.lr_critic, before.clip));
        // A large α saturates at the bounds.
        s.observe(&c, 1000.0);
        assert_eq!((s.lr_actor, s.lr_critic, s.clip), (1e-4, 5e-4, 0.2));
        assert_eq!(s.evaluations, 4);
        assert!(close(s.alpha, 10.0));
        // With r_init above the floor the guard is exactly r_rollout / r_init.
        let t = AdaptiveState::new(&c, 37.5);
        for r in [-10.0, 0.0, 12.0, 37.5, 80.0] {
            assert!(close(t.ratio(&c, r), r / 37.5), "{r}");
        }
    }

    #[test]
    fn non_positive_or_tiny_start_reads_improvement_as_alpha_above_one() {
        let c = AdaptiveConfig { r_floor: 10.0, ..cfg() };
        let mut s = AdaptiveState::new(&c, -50.0);
        // −50 → −25 is an improvement: α = 1.5 (the raw ratio would be 0.5).
        assert!(close(s.observe(&c, -25.0), 1.5));
        assert!(close(s.lr_actor, 1e-5 + 0.5 * 1e-4));
        // −50 → −75 is worse: α = 0.5 and nothing moves.
        let lr = s.lr_actor;
        assert!(close(s.observe(&c, -75.0), 0.5));
        assert_eq!(s.lr_actor, lr);
        // r_init = 0 or tiny: the floor sets the scale, no division by ~0.
        for r0 in [0.0, 1e-9, -1e-9] {
            let z = AdaptiveState::new(&c, r0);
            assert!(close(z.ratio(&c, 5.0), 1.0 + (5.0 - r0) / 10.0));
            assert!(z.ratio(&c, 5.0).is_finite());
        }
    }

    #[test]
    fn warm_up_and_evaluation_iterations() {
        let c = AdaptiveConfig { interval: 4, ..cfg() };
        let frozen: Vec<u64> = (0..10).filter(|&k| c.actor_frozen(k)).collect();
        let evals: Vec<u64> = (0..13).filter(|&k| c.evaluates_at(k)).collect();
        assert_eq!(frozen, [0, 1, 2, 3]);
        assert_eq!(evals, [4, 8, 12]);
        assert!(AdaptiveConfig { interval: 0, ..cfg() }.validate().is_err());
        assert!(AdaptiveConfig { lr_actor: 1.0, ..cfg() }.validate().is_err());
        assert!(cfg().validate().is_ok());
    }
}
