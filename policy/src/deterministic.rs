//! What a policy's deterministic action (evaluation, teacher labels for imitation) is.
//!
//! The simulator clamps every executed action to [-1, 1], and exploration adds Gaussian noise to
//! the tanh mean *before* that clamp (see [`gaussian`](crate::gaussian)). Where the mean is near
//! a bound — a racing teacher's collective sits at ≈ 1 most of the time — the action the env
//! executes on average, `E[clamp(μ + σ·ε)]`, is pulled inside the bound by up to ≈ 0.4σ, so a PPO
//! policy has learned to fly *that* average, not μ. Flying μ itself then over-commits: the
//! Figure 8 teacher of docs/results.md crashed in 61 of 70 ended 50-s flights at μ and in none of
//! 32 at its executed mean (its σ ≈ 0.2). [`DeterministicAction::ExecutedMean`] evaluates the clamped
//! Gaussian's mean in closed form; it is right for policies whose σ was *learned* by PPO with the
//! clamp in the loop (teachers), and wrong for imitation students, whose σ was never trained.

use serde::{Deserialize, Serialize};

/// How [`Policy::mean_actions`](crate::Policy::mean_actions) turns the Gaussian into one action.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DeterministicAction {
    /// The Gaussian's centre, the tanh-squashed network output. Imitation students (their σ is
    /// an untrained placeholder), and every policy file written before this choice existed.
    #[default]
    Mean,
    /// `E[clamp(μ + σ·ε, -1, 1)]`, ε ~ N(0, 1) per dimension: the mean of the action the
    /// simulator executes under the policy's own noise. PPO-trained teachers.
    ExecutedMean,
}

/// `E[clamp(mu + sigma·ε, -1, 1)]` for ε ~ N(0, 1), in closed form:
/// `-Φ(α) + (1 - Φ(β)) + μ(Φ(β) - Φ(α)) + σ(φ(α) - φ(β))` with `α = (-1 - μ)/σ`,
/// `β = (1 - μ)/σ`. `sigma ≤ 0` (or not finite) degenerates to `clamp(mu)`.
pub fn executed_mean(mu: f32, sigma: f32) -> f32 {
    let (mu, sigma) = (mu as f64, sigma as f64);
    if !(sigma > 0.0 && sigma.is_finite()) {
        return mu.clamp(-1.0, 1.0) as f32;
    }
    let alpha = (-1.0 - mu) / sigma;
    let beta = (1.0 - mu) / sigma;
    let (cdf_a, cdf_b) = (normal_cdf(alpha), normal_cdf(beta));
    let e = -cdf_a + (1.0 - cdf_b) + mu * (cdf_b - cdf_a) + sigma * (normal_pdf(alpha) - normal_pdf(beta));
    e.clamp(-1.0, 1.0) as f32
}

fn normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

fn normal_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim::Rng;

    #[test]
    fn matches_a_monte_carlo_estimate_of_the_clamped_gaussian() {
        let mut rng = Rng::new(5);
        for &(mu, sigma) in &[(0.0f32, 0.2f32), (0.95, 0.2), (1.0, 0.2), (-0.99, 0.1), (0.5, 1.0), (1.3, 0.3)]
        {
            let n = 200_000;
            let mc: f64 =
                (0..n).map(|_| (mu as f64 + sigma as f64 * rng.normal()).clamp(-1.0, 1.0)).sum::<f64>()
                    / n as f64;
            let got = executed_mean(mu, sigma) as f64;
            // Monte Carlo standard error ≤ σ/√n ≈ 0.0022 at σ = 1.
            assert!((got - mc).abs() < 0.008, "mu {mu} sigma {sigma}: {got} vs {mc}");
        }
    }

    #[test]
    fn is_the_mean_inside_the_bounds_and_pulls_in_at_them() {
        // Far from the bounds the clamp never acts.
        assert!((executed_mean(0.3, 0.05) - 0.3).abs() < 1e-6);
        // At the bound, half the draws are clamped: E = 1 - σ/√(2π).
        let want = 1.0 - 0.2 / (2.0 * std::f64::consts::PI).sqrt();
        assert!((executed_mean(1.0, 0.2) as f64 - want).abs() < 1e-6);
        // Symmetric, and no noise means the clamped mean itself.
        assert_eq!(executed_mean(-0.9, 0.3), -executed_mean(0.9, 0.3));
        assert_eq!(executed_mean(1.5, 0.0), 1.0);
        assert_eq!(executed_mean(0.2, f32::NAN), 0.2);
    }
}
