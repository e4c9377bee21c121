//! RGB8 frames → the encoder's normalised, channels-first input tensor.

use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::error::PolicyError;

/// Per-channel input normalisation: `x = (byte / 255 − mean[c]) / std[c]`.
///
/// Fitted on the pretraining frames and saved with the weights, so the frozen encoder sees inputs
/// on the scale it was trained on whatever the renderer's colours.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputNorm {
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

impl Default for InputNorm {
    /// The identity on [0, 1] pixel values.
    fn default() -> Self {
        Self { mean: [0.0; 3], std: [1.0; 3] }
    }
}

impl InputNorm {
    /// Mean and (population) standard deviation of each channel over `frames` (RGB8, any count).
    /// A constant channel gets std 1, so normalising never divides by zero.
    pub fn fit(frames: &[u8]) -> Self {
        let mut sum = [0.0f64; 3];
        let mut sq = [0.0f64; 3];
        for px in frames.chunks_exact(3) {
            for c in 0..3 {
                let v = px[c] as f64 / 255.0;
                sum[c] += v;
                sq[c] += v * v;
            }
        }
        let n = (frames.len() / 3).max(1) as f64;
        let mut out = Self::default();
        for c in 0..3 {
            let m = sum[c] / n;
            let var = (sq[c] / n - m * m).max(0.0);
            out.mean[c] = m as f32;
            out.std[c] = if var > 1e-12 { var.sqrt() as f32 } else { 1.0 };
        }
        out
    }

    pub fn validate(&self) -> Result<(), PolicyError> {
        let ok =
            self.mean.iter().all(|m| m.is_finite()) && self.std.iter().all(|s| s.is_finite() && *s > 0.0);
        if ok {
            Ok(())
        } else {
            Err(PolicyError::Config { key: "encoder.norm", reason: "mean finite, std finite and > 0".into() })
        }
    }

    /// `n` HWC RGB8 frames of `width × height` → normalised floats, space-to-depth by `patch`:
    /// `[n, 3·patch², height/patch, width/patch]`, where channel `(c·patch + dy)·patch + dx` holds
    /// colour `c` of the pixel at offset (dx, dy) inside each block (`patch = 1`: plain NCHW).
    pub fn to_tensor(
        &self,
        frames: &[u8],
        n: usize,
        (width, height): (usize, usize),
        patch: usize,
        device: &Device,
    ) -> Result<Tensor<4>, PolicyError> {
        let plane = width * height;
        PolicyError::check_len("frames", n * plane * 3, frames.len())?;
        if patch == 0 || width % patch != 0 || height % patch != 0 {
            return Err(PolicyError::Config {
                key: "encoder.patch",
                reason: format!("{patch} does not divide {width}×{height}"),
            });
        }
        let (wp, hp) = (width / patch, height / patch);
        let block = wp * hp;
        // Scale and shift folded into one multiply-add per byte.
        let scale: [f32; 3] = std::array::from_fn(|c| 1.0 / (255.0 * self.std[c]));
        let shift: [f32; 3] = std::array::from_fn(|c| -self.mean[c] / self.std[c]);
        let mut x = vec![0.0f32; n * 3 * plane];
        for (src, dst) in frames.chunks_exact(plane * 3).zip(x.chunks_exact_mut(plane * 3)) {
            for (y, row) in src.chunks_exact(width * 3).enumerate() {
                let (by, dy) = (y / patch, y % patch);
                for (xi, px) in row.chunks_exact(3).enumerate() {
                    let (bx, dx) = (xi / patch, xi % patch);
                    let at = by * wp + bx;
                    for c in 0..3 {
                        let ch = (c * patch + dy) * patch + dx;
                        dst[ch * block + at] = px[c] as f32 * scale[c] + shift[c];
                    }
                }
            }
        }
        Ok(Tensor::from_data(TensorData::new(x, [n, 3 * patch * patch, hp, wp]), device))
    }
}
