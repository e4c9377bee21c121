//! The PIRLNav fine-tuning schedule (Ramrakhya et al. 2023, public defaults): a BC-initialised
//! actor stays frozen while the critic learns; the actor's learning rate then ramps linearly from
//! 0 to the fine-tuning rate while the critic's decays to it. No performance feedback.
//!
//! Public defaults, in PPO updates out of 40 000: critic lr held until 500 then decayed until
//! 1000; actor frozen until 750 then ramped until 1500; fine-tuning lr 1.5e-5. bootfly scales the
//! four milestones by `total_updates / 40 000` (keeping at least one critic-only update).

use serde::{Deserialize, Serialize};

use crate::error::LearnerError;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PirlnavConfig {
    /// The schedule's reference length and milestones, in updates.
    pub reference_updates: u64,
    pub critic_decay_start: u64,
    pub critic_decay_end: u64,
    pub actor_warmup_start: u64,
    pub actor_warmup_end: u64,
    /// The rate both networks end at.
    pub lr_finetune: f64,
    /// The critic's rate during its warm-up.
    pub lr_critic: f64,
    pub clip: f64,
}

impl Default for PirlnavConfig {
    fn default() -> Self {
        Self {
            reference_updates: 40_000,
            critic_decay_start: 500,
            critic_decay_end: 1000,
            actor_warmup_start: 750,
            actor_warmup_end: 1500,
            lr_finetune: 1.5e-5,
            lr_critic: 2.5e-4,
            clip: 0.2,
        }
    }
}

/// Learning rates of one update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PirlnavRates {
    pub lr_actor: f64,
    pub lr_critic: f64,
    pub train_actor: bool,
}

impl PirlnavConfig {
    pub fn validate(&self) -> Result<(), LearnerError> {
        let ok = self.reference_updates > 0
            && self.critic_decay_start <= self.critic_decay_end
            && self.actor_warmup_start <= self.actor_warmup_end
            && self.lr_finetune.is_finite()
            && self.lr_finetune >= 0.0
            && self.lr_critic.is_finite()
            && self.lr_critic >= 0.0
            && self.clip.is_finite()
            && self.clip > 0.0;
        if ok {
            Ok(())
        } else {
            Err(LearnerError::Config {
                key: "rl.pirlnav",
                reason: "milestones must be ordered, rates ≥ 0, clip > 0, reference_updates > 0".into(),
            })
        }
    }

    fn scaled(&self, milestone: u64, total: u64) -> u64 {
        (milestone as u128 * total as u128 / self.reference_updates as u128) as u64
    }

    /// The milestones scaled to a run of `total_updates`: (critic start, critic end, actor start,
    /// actor end).
    pub fn milestones(&self, total_updates: u64) -> [u64; 4] {
        let a0 = self.scaled(self.actor_warmup_start, total_updates).max(1);
        [
            self.scaled(self.critic_decay_start, total_updates),
            self.scaled(self.critic_decay_end, total_updates),
            a0,
            self.scaled(self.actor_warmup_end, total_updates).max(a0),
        ]
    }

    /// Rates of update `k` (0-based) of `total_updates`.
    pub fn rates(&self, k: u64, total_updates: u64) -> PirlnavRates {
        let [c0, c1, a0, a1] = self.milestones(total_updates);
        let ramp = |k: u64, s: u64, e: u64| {
            if e <= s { 1.0 } else { ((k.saturating_sub(s)) as f64 / (e - s) as f64).min(1.0) }
        };
        let f = ramp(k, c0, c1);
        let lr_critic = if k < c0 {
            self.lr_critic
        } else if f >= 1.0 {
            self.lr_finetune
        } else {
            self.lr_critic + (self.lr_finetune - self.lr_critic) * f
        };
        let train_actor = k >= a0;
        let lr_actor = if train_actor { self.lr_finetune * ramp(k, a0, a1) } else { 0.0 };
        PirlnavRates { lr_actor, lr_critic, train_actor }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn public_defaults_at_full_length() {
        let c = PirlnavConfig::default();
        assert_eq!(c.milestones(40_000), [500, 1000, 750, 1500]);
        let r = c.rates(0, 40_000);
        assert_eq!((r.lr_actor, r.lr_critic, r.train_actor), (0.0, 2.5e-4, false));
        assert!(!c.rates(749, 40_000).train_actor);
        let r = c.rates(750, 40_000);
        assert!(r.train_actor && r.lr_actor == 0.0, "the ramp starts at 0");
        assert!((c.rates(1125, 40_000).lr_actor - 0.75e-5).abs() < 1e-15);
        assert!((c.rates(750, 40_000).lr_critic - (2.5e-4 + (1.5e-5 - 2.5e-4) * 0.5)).abs() < 1e-15);
        let end = c.rates(1500, 40_000);
        assert_eq!((end.lr_actor, end.lr_critic), (1.5e-5, 1.5e-5));
        assert_eq!(c.rates(39_999, 40_000).lr_actor, 1.5e-5);
    }

    #[test]
    fn milestones_scale_with_the_budget() {
        let c = PirlnavConfig::default();
        // 400 updates: 1/100 of the reference.
        assert_eq!(c.milestones(400), [5, 10, 7, 15]);
        // Tiny runs keep one critic-only update.
        assert_eq!(c.milestones(10)[2], 1);
        assert!(!c.rates(0, 10).train_actor);
        assert!(c.rates(1, 10).train_actor);
        let rates: Vec<f64> = (0..20).map(|k| c.rates(k, 400).lr_actor).collect();
        assert!(rates.windows(2).all(|w| w[1] >= w[0]), "the actor rate only ramps up: {rates:?}");
    }
}
