//! The diagonal Gaussian action distribution with a state-independent log-std.
//!
//! Actions are sampled around the tanh-squashed mean and *not* squashed again: the simulator
//! clamps to [-1, 1] (CleanRL's continuous-control convention), so log-probs stay exact Gaussian
//! log-densities and PPO's ratio needs no Jacobian correction.

use burn::tensor::Tensor;

/// ½·ln(2π).
pub const HALF_LN_2PI: f32 = 0.918_938_5;

/// Per-sample log-density `Σ_a log N(action_a; mean_a, exp(log_std_a)²)`: `[B, A]` → `[B]`.
pub fn log_prob(mean: Tensor<2>, log_std: Tensor<1>, actions: Tensor<2>) -> Tensor<1> {
    let ls: Tensor<2> = log_std.unsqueeze();
    let z = (actions - mean) * ls.clone().neg().exp();
    let per_dim = z.square().mul_scalar(-0.5) - ls - HALF_LN_2PI;
    per_dim.sum_dim(1).squeeze_dim(1)
}

/// Entropy of the distribution (the same for every state): `Σ_a (½ + ½ln 2π + log_std_a)`.
pub fn entropy(log_std: Tensor<1>) -> Tensor<1> {
    log_std.add_scalar(0.5 + HALF_LN_2PI).sum()
}

/// CPU log-density of one action given its standard-normal draw `eps` (action = mean + σ·eps).
#[inline]
pub fn log_prob_from_eps(eps: &[f32], log_std: &[f32]) -> f32 {
    eps.iter().zip(log_std).map(|(e, ls)| -0.5 * e * e - ls - HALF_LN_2PI).sum()
}

/// CPU log-density of `action` under `N(mean, exp(log_std)²)`.
#[inline]
pub fn log_prob_cpu(action: &[f32], mean: &[f32], log_std: &[f32]) -> f32 {
    action
        .iter()
        .zip(mean)
        .zip(log_std)
        .map(|((a, m), ls)| {
            let z = (a - m) * (-ls).exp();
            -0.5 * z * z - ls - HALF_LN_2PI
        })
        .sum()
}
