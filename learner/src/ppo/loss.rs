//! PPO's loss terms as functions of tensors, so they can be checked on hand-built batches.

use burn::tensor::Tensor;
use policy::burn;

/// Clipped surrogate (to minimise) and diagnostics.
pub struct PolicyLoss {
    /// `mean(max(-Â·r, -Â·clip(r, 1-ε, 1+ε)))`.
    pub loss: Tensor<1>,
    /// `mean((r - 1) - log r)` — Schulman's low-variance KL estimator (CleanRL `approx_kl`).
    pub approx_kl: Tensor<1>,
    /// Fraction of samples with `|r - 1| > ε`.
    pub clip_frac: Tensor<1>,
}

/// The clipped surrogate objective of PPO, negated.
pub fn policy_loss(new_logp: Tensor<1>, old_logp: Tensor<1>, advantages: Tensor<1>, clip: f32) -> PolicyLoss {
    let log_ratio = new_logp - old_logp;
    let ratio = log_ratio.clone().exp();
    let unclipped = advantages.clone().neg() * ratio.clone();
    let clipped = advantages.neg() * ratio.clone().clamp(1.0 - clip, 1.0 + clip);
    let loss = unclipped.max_pair(clipped).mean();
    // Diagnostics do not take part in the gradient.
    let log_ratio = log_ratio.detach();
    let ratio = ratio.detach();
    let approx_kl = (ratio.clone().sub_scalar(1.0) - log_ratio).mean();
    let clip_frac = ratio.sub_scalar(1.0).abs().greater_scalar(clip).float().mean();
    PolicyLoss { loss, approx_kl, clip_frac }
}

/// `½·mean((V - R)²)`, or with `clip = Some(ε)` CleanRL's clipped variant
/// `½·mean(max((V - R)², (V_old + clip(V - V_old, -ε, ε) - R)²))`.
pub fn value_loss(
    values: Tensor<1>,
    old_values: Tensor<1>,
    returns: Tensor<1>,
    clip: Option<f32>,
) -> Tensor<1> {
    let unclipped = (values.clone() - returns.clone()).square();
    let per_sample = match clip {
        None => unclipped,
        Some(eps) => {
            let clipped = old_values.clone() + (values - old_values).clamp(-eps, eps);
            unclipped.max_pair((clipped - returns).square())
        }
    };
    per_sample.mean().mul_scalar(0.5)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    fn t(v: &[f32], d: &Device) -> Tensor<1> {
        Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), d)
    }

    fn s(x: Tensor<1>) -> f32 {
        x.into_scalar()
    }

    /// Four samples chosen to hit each branch of the clipped objective with ε = 0.2:
    /// ratios 1.5 (A>0, clipped to 1.2), 0.5 (A>0, unclipped 0.5 is lower), 1.5 (A<0: the
    /// unclipped -(-1)·1.5 is larger), 0.9 (inside the range).
    #[test]
    fn hand_built_batch() {
        let d = Device::flex();
        let ratios = [1.5f32, 0.5, 1.5, 0.9];
        let adv = [2.0f32, 1.0, -1.0, 3.0];
        let old: Vec<f32> = vec![-1.0, -2.0, -0.5, 0.3];
        let new: Vec<f32> = old.iter().zip(&ratios).map(|(o, r)| o + r.ln()).collect();
        let pl = policy_loss(t(&new, &d), t(&old, &d), t(&adv, &d), 0.2);
        // Per-sample max(-A r, -A clip(r)): -2.4, -0.5, 1.5, -2.7 → mean -1.025.
        assert!((s(pl.loss) - (-1.025)).abs() < 1e-5);
        // clip fraction: |r-1| > 0.2 for 3 of 4.
        assert!((s(pl.clip_frac) - 0.75).abs() < 1e-6);
        let kl: f32 = ratios.iter().map(|r| (r - 1.0) - r.ln()).sum::<f32>() / 4.0;
        assert!((s(pl.approx_kl) - kl).abs() < 1e-5);

        let v = [1.0f32, 2.0, 3.0];
        let v_old = [0.0f32, 2.5, 3.0];
        let ret = [2.0f32, 0.0, 4.0];
        let plain = value_loss(t(&v, &d), t(&v_old, &d), t(&ret, &d), None);
        // ½ · mean(1, 4, 1) = 1.
        assert!((s(plain) - 1.0).abs() < 1e-6);
        let clipped = value_loss(t(&v, &d), t(&v_old, &d), t(&ret, &d), Some(0.2));
        // Clipped values: 0.2, 2.3, 3.0 → sq err 3.24, 5.29, 1 ; max with 1, 4, 1 → 3.24, 5.29, 1.
        assert!((s(clipped) - 0.5 * (3.24 + 5.29 + 1.0) / 3.0).abs() < 1e-5);
    }

    #[test]
    fn gradient_is_zero_where_clipped() {
        let d = Device::flex().autodiff();
        let old = t(&[0.0, 0.0], &d);
        // ratio e^0.5 ≈ 1.65 > 1.2 with A > 0: clipped, no gradient. ratio 1 with A > 0: gradient -A/2.
        let new = t(&[0.5, 0.0], &d).require_grad();
        let adv = t(&[1.0, 1.0], &d);
        let pl = policy_loss(new.clone(), old, adv, 0.2);
        let grads = pl.loss.backward();
        let g = new.grad(&grads).unwrap().into_data().try_into_vec::<f32>().unwrap();
        assert_eq!(g[0], 0.0);
        assert!((g[1] - (-0.5)).abs() < 1e-6);
    }
}
