//! Seeded orthogonal initialisation (Saxe et al. 2014), the CleanRL/PPO default.
//!
//! burn has an `Orthogonal` initializer, but it draws from the backend's global RNG; bootfly draws
//! from its own seeded stream so that "same seed → same network" holds on every backend and
//! across burn releases.

use burn::module::{Param, ParamId};
use burn::nn::Linear;
use burn::tensor::{Device, Tensor, TensorData};
use sim::Rng;

/// Gain for hidden layers followed by tanh/ReLU (CleanRL: √2).
pub const HIDDEN_GAIN: f64 = std::f64::consts::SQRT_2;
/// Gain for the policy mean head: near-zero outputs make the initial policy ~N(0, σ²).
pub const POLICY_HEAD_GAIN: f64 = 0.01;
/// Gain for the value head.
pub const VALUE_HEAD_GAIN: f64 = 1.0;

/// A `rows × cols` matrix (row-major) whose rows (if `rows ≤ cols`) or columns (otherwise) are
/// orthonormal, scaled by `gain`.
///
/// Gram–Schmidt on a Gaussian matrix, applied twice for numerical orthogonality. Its `R` has a
/// positive diagonal by construction, which is the sign convention that makes `Q` Haar-distributed
/// (what `torch.nn.init.orthogonal_` achieves with its sign fix).
pub fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut Rng) -> Vec<f32> {
    // Work on a tall matrix (n ≥ k) stored column-major: k columns of length n.
    let (n, k) = if rows >= cols { (rows, cols) } else { (cols, rows) };
    let mut q: Vec<f64> = (0..n * k).map(|_| rng.normal()).collect();
    for j in 0..k {
        for _pass in 0..2 {
            for i in 0..j {
                let (done, rest) = q.split_at_mut(j * n);
                let qi = &done[i * n..(i + 1) * n];
                let qj = &mut rest[..n];
                let dot: f64 = qi.iter().zip(qj.iter()).map(|(a, b)| a * b).sum();
                qj.iter_mut().zip(qi).for_each(|(b, a)| *b -= dot * a);
            }
        }
        let col = &mut q[j * n..(j + 1) * n];
        let norm = col.iter().map(|v| v * v).sum::<f64>().sqrt();
        // A zero column has probability zero for Gaussian draws with k ≤ n.
        col.iter_mut().for_each(|v| *v /= norm);
    }
    let mut out = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            // Tall case: element (r, c) is column c, entry r. Wide case: transpose.
            let v = if rows >= cols { q[c * n + r] } else { q[r * n + c] };
            out[r * cols + c] = (gain * v) as f32;
        }
    }
    out
}

/// A trainable parameter whose id is drawn from `rng` rather than burn's random generator, so a
/// seeded network serialises to identical bytes (ids travel with the weights and key optimiser
/// state). Ids only need to be unique within one network.
pub fn param<const D: usize>(value: Tensor<D>, rng: &mut Rng) -> Param<Tensor<D>> {
    let mut p = Param::from_tensor(value);
    p.id = ParamId::from(rng.next_u64());
    p
}

/// A burn `Linear` (row layout: weight `[d_in, d_out]`) with orthogonal weight and zero bias.
pub fn linear(d_in: usize, d_out: usize, gain: f64, rng: &mut Rng, device: &Device) -> Linear {
    let w = orthogonal(d_in, d_out, gain, rng);
    Linear {
        weight: param(Tensor::from_data(TensorData::new(w, [d_in, d_out]), device), rng),
        bias: Some(param(Tensor::zeros([d_out], device), rng)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gram(m: &[f32], rows: usize, cols: usize, by_rows: bool) -> Vec<f64> {
        let k = if by_rows { rows } else { cols };
        let mut g = vec![0.0; k * k];
        for a in 0..k {
            for b in 0..k {
                let mut s = 0.0;
                if by_rows {
                    for c in 0..cols {
                        s += m[a * cols + c] as f64 * m[b * cols + c] as f64;
                    }
                } else {
                    for r in 0..rows {
                        s += m[r * cols + a] as f64 * m[r * cols + b] as f64;
                    }
                }
                g[a * k + b] = s;
            }
        }
        g
    }

    #[test]
    fn orthogonal_is_orthonormal_and_scaled() {
        let mut rng = Rng::new(7);
        for &(rows, cols) in &[(34usize, 256usize), (256, 256), (256, 4), (64, 96)] {
            let gain = 1.7;
            let m = orthogonal(rows, cols, gain, &mut rng);
            let by_rows = rows <= cols;
            let g = gram(&m, rows, cols, by_rows);
            let k = rows.min(cols);
            for a in 0..k {
                for b in 0..k {
                    let want = if a == b { gain * gain } else { 0.0 };
                    assert!((g[a * k + b] - want).abs() < 1e-4, "{rows}x{cols} ({a},{b})");
                }
            }
        }
    }

    #[test]
    fn orthogonal_is_seeded() {
        let a = orthogonal(8, 5, 1.0, &mut Rng::new(3));
        let b = orthogonal(8, 5, 1.0, &mut Rng::new(3));
        let c = orthogonal(8, 5, 1.0, &mut Rng::new(4));
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}
