//! Training-time actuation noise: a first-order Gauss–Markov (Ornstein–Uhlenbeck) process added
//! to every executed action, per env, invisible to the agent.
//!
//! Why: a PPO teacher that only ever flew its own near-deterministic actions (σ ≈ 0.1 after
//! training) has no recovery margin — replacing one action in ten by the hover command crashes it
//! (`learner/examples/teacher_margin.rs`). An imitating student's errors are small but
//! *correlated* in time, exactly what this process models; a teacher trained under it must learn
//! to recover from them, and DAgger's labels are only useful where the teacher can recover.
//! Off (`std = 0`) by default, so the nominal environment is unchanged; evaluation
//! (`crate::eval_env_config`) always switches it off.

use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::rng::Rng;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActionNoise {
    /// Stationary standard deviation, in normalised action units ([−1, 1] per axis).
    pub std: f64,
    /// Correlation time, s: the noise forgets its past as exp(−t / tau).
    pub tau: f64,
}

impl Default for ActionNoise {
    fn default() -> Self {
        Self { std: 0.0, tau: 0.1 }
    }
}

impl ActionNoise {
    pub fn is_on(&self) -> bool {
        self.std > 0.0
    }

    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |key: &str, reason: &str| SimError::Invalid { key: key.into(), reason: reason.into() };
        if !(self.std.is_finite() && self.std >= 0.0) {
            return Err(bad("env.action_noise.std", "must be ≥ 0"));
        }
        if !(self.tau.is_finite() && self.tau > 0.0) {
            return Err(bad("env.action_noise.tau", "must be > 0"));
        }
        Ok(())
    }

    /// A draw from the stationary distribution (an episode's first value).
    pub fn initial(&self, rng: &mut Rng) -> [f32; 4] {
        std::array::from_fn(|_| (self.std * rng.normal()) as f32)
    }

    /// The next value after one control step of `dt` s; the stationary std stays `std`.
    pub fn advance(&self, noise: &mut [f32; 4], dt: f64, rng: &mut Rng) {
        let rho = (-dt / self.tau).exp();
        let kick = self.std * (1.0 - rho * rho).sqrt();
        for n in noise.iter_mut() {
            *n = (rho * *n as f64 + kick * rng.normal()) as f32;
        }
    }
}

/// `action + noise`, clamped to the action box.
pub fn perturb(action: &[f32; 4], noise: &[f32; 4]) -> [f32; 4] {
    std::array::from_fn(|i| (action[i] + noise[i]).clamp(-1.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_process_keeps_its_std_and_correlation_time() {
        let cfg = ActionNoise { std: 0.2, tau: 0.1 };
        let dt = 1.0 / 60.0;
        let mut rng = Rng::new(5);
        let mut n = cfg.initial(&mut rng);
        let (mut sq, mut lag, steps) = (0.0f64, 0.0f64, 200_000);
        let lag_steps = 6; // exp(−6/60 / 0.1) = e⁻¹
        let mut past = std::collections::VecDeque::new();
        for _ in 0..steps {
            cfg.advance(&mut n, dt, &mut rng);
            sq += (n[0] as f64).powi(2);
            past.push_back(n[0] as f64);
            if past.len() > lag_steps {
                lag += past.pop_front().unwrap() * n[0] as f64;
            }
        }
        let var = sq / steps as f64;
        let corr = lag / (steps - lag_steps) as f64 / var;
        assert!((var.sqrt() - 0.2).abs() < 0.01, "std {}", var.sqrt());
        assert!((corr - (-1.0f64).exp()).abs() < 0.05, "autocorrelation at tau {corr}");
    }

    #[test]
    fn perturbed_actions_stay_in_the_box_and_bad_configs_name_their_key() {
        assert_eq!(perturb(&[0.9, -0.9, 0.0, 0.5], &[0.5, -0.5, 0.1, 0.0]), [1.0, -1.0, 0.1, 0.5]);
        let e = ActionNoise { std: -1.0, tau: 0.1 }.validate().unwrap_err().to_string();
        assert!(e.contains("env.action_noise.std"), "{e}");
        let e = ActionNoise { std: 0.1, tau: 0.0 }.validate().unwrap_err().to_string();
        assert!(e.contains("env.action_noise.tau"), "{e}");
        assert!(!ActionNoise::default().is_on());
        let noisy =
            crate::EnvConfig { action_noise: ActionNoise { std: 0.1, tau: 0.05 }, ..Default::default() };
        let eval = crate::eval_env_config(&noisy, &crate::EvalConfig::default());
        assert!(!eval.action_noise.is_on(), "evaluation flies without actuation noise");
    }
}
