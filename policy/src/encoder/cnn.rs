//! bootfly's compact frame encoder: a space-to-depth stem, a few convs, then a linear layer to the
//! embedding.
//!
//! **Stem.** The RGB frame is first cut into `patch × patch` blocks that become channels
//! (space-to-depth: 96×64×3 → 24×16×48 with the default `patch = 4`), done while the bytes are
//! normalised, so it costs nothing. The reason is burn's CPU backend: a strided conv straight on
//! 3 full-resolution channels was the slowest layer by far (≈ 270 ms of ≈ 600 ms for 256 frames,
//! measured with a 5×5/16-channel first layer), while the same pixels as 48 channels feed a 1×1
//! conv that is a plain GEMM (≈ 7 ms). Gate frames are large, high-contrast shapes at these
//! resolutions, so nothing is lost that the next 3×3 layers cannot see.
//!
//! **Body.** Each conv has its own kernel (odd) and stride, padding `k / 2`; the default
//! `[1×1, 3×3/2, 3×3/2]` with 32/64/64 channels maps 24×16 → 24×16 → 12×8 → 6×4. Both the convs
//! and the final linear layer are followed by ReLU, so embeddings are ≥ 0 — which leaves −1 free
//! as the "no frame yet" padding of the student's history, as for corners.

use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::nn::{Linear, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use sim::Rng;

use crate::error::PolicyError;
use crate::init;

/// Largest accepted input side, px (the renderer's own limit).
const MAX_SIDE: usize = 4096;

/// Shape of the [`ConvEncoder`]. Saved in the artifact, so a loader rebuilds the same network.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderConfig {
    /// Input width, px (must equal the renderer's).
    pub width: usize,
    /// Input height, px.
    pub height: usize,
    /// Space-to-depth block side of the stem (1 = none); must divide width and height.
    pub patch: usize,
    /// Output channels of each conv layer, first layer first.
    pub channels: Vec<usize>,
    /// Kernel size (square, odd) of each conv layer; same length as `channels`.
    pub kernels: Vec<usize>,
    /// Stride of each conv layer; same length as `channels`.
    pub strides: Vec<usize>,
    /// Embedding width (paper: 128).
    pub embed: usize,
}

impl EncoderConfig {
    /// The default network at a resolution: 4×4 space-to-depth, a 1×1 conv to 32 channels, two
    /// 3×3 stride-2 convs of 64, 128-d embedding.
    pub fn compact(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            patch: 4,
            channels: vec![32, 64, 64],
            kernels: vec![1, 3, 3],
            strides: vec![1, 2, 2],
            embed: 128,
        }
    }

    /// Channels entering the first conv: `3 · patch²`.
    pub fn stem_channels(&self) -> usize {
        3 * self.patch * self.patch
    }

    /// (height, width) after the stem and after every conv layer.
    pub fn feature_sizes(&self) -> Vec<(usize, usize)> {
        let p = self.patch.max(1);
        let mut sizes = vec![(self.height / p, self.width / p)];
        for (&k, &s) in self.kernels.iter().zip(&self.strides) {
            let (h, w) = *sizes.last().expect("non-empty");
            let out = |l: usize| (l + 2 * (k / 2)).saturating_sub(k) / s.max(1) + 1;
            sizes.push((out(h), out(w)));
        }
        sizes
    }

    /// Floats entering the final linear layer.
    pub fn flat_dim(&self) -> usize {
        let (h, w) = *self.feature_sizes().last().expect("non-empty");
        h * w * self.channels.last().copied().unwrap_or(self.stem_channels())
    }

    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |key, reason: &str| Err(PolicyError::Config { key, reason: reason.to_string() });
        if !(1..=MAX_SIDE).contains(&self.width) || !(1..=MAX_SIDE).contains(&self.height) {
            return bad("encoder.width", "width and height must be in 1..=4096");
        }
        if self.channels.is_empty() || self.channels.contains(&0) {
            return bad("encoder.channels", "needs at least one conv layer, each ≥ 1 channel");
        }
        if self.patch == 0
            || !self.width.is_multiple_of(self.patch)
            || !self.height.is_multiple_of(self.patch)
        {
            return bad("encoder.patch", "must be ≥ 1 and divide the width and the height");
        }
        if self.kernels.len() != self.channels.len() || self.kernels.iter().any(|k| k % 2 == 0) {
            return bad("encoder.kernels", "one odd kernel size per conv layer");
        }
        if self.strides.len() != self.channels.len() || self.strides.contains(&0) {
            return bad("encoder.strides", "one stride ≥ 1 per conv layer");
        }
        if self.embed == 0 {
            return bad("encoder.embed", "must be ≥ 1");
        }
        // Each layer needs a whole kernel window (padding included) to produce any output.
        for (k, (h, w)) in self.kernels.iter().zip(self.feature_sizes()) {
            if h == 0 || w == 0 || h + 2 * (k / 2) < *k || w + 2 * (k / 2) < *k {
                return bad("encoder.kernels", "the image is too small for this many layers");
            }
        }
        Ok(())
    }
}

/// Strided convs + linear embedding; see the module docs.
#[derive(Module, Debug)]
pub struct ConvEncoder {
    pub convs: Vec<Conv2d>,
    pub embed: Linear,
}

fn conv(c_in: usize, c_out: usize, k: usize, stride: usize, rng: &mut Rng, device: &Device) -> Conv2d {
    // Orthogonal over the flattened [c_out, c_in·k·k] weight, as torch's orthogonal_ does.
    let w = init::orthogonal(c_out, c_in * k * k, init::HIDDEN_GAIN, rng);
    let p = k / 2;
    Conv2d {
        weight: init::param(Tensor::from_data(TensorData::new(w, [c_out, c_in, k, k]), device), rng),
        bias: Some(init::param(Tensor::zeros([c_out], device), rng)),
        stride: [stride, stride],
        kernel_size: [k, k],
        dilation: [1, 1],
        groups: 1,
        padding: PaddingConfig2d::Explicit(p, p, p, p),
    }
}

impl ConvEncoder {
    /// A seeded, orthogonally initialised encoder.
    pub fn new(cfg: &EncoderConfig, rng: &mut Rng, device: &Device) -> Result<Self, PolicyError> {
        cfg.validate()?;
        let mut c_in = cfg.stem_channels();
        let mut convs = Vec::with_capacity(cfg.channels.len());
        for ((&c, &k), &s) in cfg.channels.iter().zip(&cfg.kernels).zip(&cfg.strides) {
            convs.push(conv(c_in, c, k, s, rng, device));
            c_in = c;
        }
        let embed = init::linear(cfg.flat_dim(), cfg.embed, init::HIDDEN_GAIN, rng, device);
        Ok(Self { convs, embed })
    }

    /// `[B, 3·patch², H/patch, W/patch]` (normalised, see `InputNorm::to_tensor`) → `[B, embed]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let mut h = x;
        for c in &self.convs {
            h = relu(c.forward(h));
        }
        relu(self.embed.forward(h.flatten(1, 3)))
    }
}
