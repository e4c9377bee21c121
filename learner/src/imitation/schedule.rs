//! Schedules of Phase II: the learning rate over gradient steps and DAgger's mixing β over rounds.

use serde::{Deserialize, Serialize};

/// The paper's imitation learning rate: linear from `start` to `end` over the first
/// `decay_fraction` of the planned gradient steps, then constant (paper: 1e-3 → 1e-5 over the
/// first 50 of ~100 epochs, i.e. `decay_fraction = 0.5`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinearThenConstant {
    pub start: f64,
    pub end: f64,
    /// Gradient steps over which the rate decays.
    pub decay_steps: u64,
}

impl LinearThenConstant {
    pub fn at(&self, step: u64) -> f64 {
        if self.decay_steps == 0 || step >= self.decay_steps {
            return self.end;
        }
        let f = step as f64 / self.decay_steps as f64;
        self.start + (self.end - self.start) * f
    }
}

/// β_i, the probability that the teacher (rather than the student) acts in round i, per env per
/// step: β_0 = `initial` (1: the first round is pure teacher data, i.e. BC), then
/// β_i = `initial` · `decay`^i, floored at `min` (Ross et al. 2011 suggest β_i = p^(i−1)).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BetaSchedule {
    pub initial: f64,
    pub decay: f64,
    pub min: f64,
}

impl Default for BetaSchedule {
    fn default() -> Self {
        Self { initial: 1.0, decay: 0.5, min: 0.0 }
    }
}

impl BetaSchedule {
    /// Behaviour cloning: the teacher always acts.
    pub const TEACHER_ONLY: Self = Self { initial: 1.0, decay: 1.0, min: 1.0 };

    pub fn beta(&self, round: usize) -> f64 {
        let b = self.initial * self.decay.powi(round.min(i32::MAX as usize) as i32);
        b.max(self.min).clamp(0.0, 1.0)
    }

    pub fn is_valid(&self) -> bool {
        let unit = |x: f64| (0.0..=1.0).contains(&x);
        unit(self.initial) && unit(self.decay) && unit(self.min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lr_decays_linearly_then_holds() {
        let s = LinearThenConstant { start: 1e-3, end: 1e-5, decay_steps: 100 };
        assert_eq!(s.at(0), 1e-3);
        assert!((s.at(50) - (1e-3 + 1e-5) / 2.0).abs() < 1e-12);
        assert_eq!(s.at(100), 1e-5);
        assert_eq!(s.at(10_000), 1e-5);
        assert_eq!(LinearThenConstant { decay_steps: 0, ..s }.at(0), 1e-5);
    }

    #[test]
    fn beta_starts_with_the_teacher_and_decays() {
        let b = BetaSchedule::default();
        assert_eq!(b.beta(0), 1.0);
        assert_eq!(b.beta(1), 0.5);
        assert_eq!(b.beta(3), 0.125);
        assert_eq!(BetaSchedule { min: 0.2, ..b }.beta(5), 0.2);
        assert!((0..10).all(|r| BetaSchedule::TEACHER_ONLY.beta(r) == 1.0));
        assert!(!BetaSchedule { decay: 1.5, ..b }.is_valid());
    }

    /// A config may name only the field it changes; the others keep their defaults.
    #[test]
    fn a_partial_beta_table_keeps_the_other_defaults() {
        let b: BetaSchedule = toml::from_str("decay = 0.8").unwrap();
        assert_eq!(b, BetaSchedule { decay: 0.8, ..BetaSchedule::default() });
        assert!(toml::from_str::<BetaSchedule>("deacy = 0.8").is_err(), "unknown keys are still refused");
    }
}
