//! bootfly's compact frame encoder: strided convs over the normalised RGB frame, then a linear
//! layer to the embedding.
//!
//! Every conv has stride 2 and "same"-style padding `k / 2`, so each layer halves the image (96×64
//! → 48×32 → 24×16 → 12×8 → 6×4 with the default four layers). Striding instead of pooling keeps
//! the network to convs and one matmul, the operations burn's CPU backend is fastest at. Both the
//! convs and the final linear layer are followed by ReLU, so embeddings are ≥ 0 — which leaves −1
//! free as the "no frame yet" padding of the student's history, as for corners.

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
    /// Output channels of each stride-2 conv layer, first layer first.
    pub channels: Vec<usize>,
    /// Kernel size (square, odd) of each conv layer; same length as `channels`.
    pub kernels: Vec<usize>,
    /// Embedding width (paper: 128).
    pub embed: usize,
}

impl EncoderConfig {
    /// The default network at a resolution: 4 layers of 16/32/64/64 channels, a 5×5 first kernel
    /// (a wider first view is cheap on 3 input channels) and 3×3 after, 128-d embedding.
    pub fn compact(width: usize, height: usize) -> Self {
        Self { width, height, channels: vec![16, 32, 64, 64], kernels: vec![5, 3, 3, 3], embed: 128 }
    }

    /// (height, width) after every conv layer, input first.
    pub fn feature_sizes(&self) -> Vec<(usize, usize)> {
        let mut sizes = vec![(self.height, self.width)];
        for &k in &self.kernels {
            let (h, w) = *sizes.last().expect("non-empty");
            let out = |l: usize| (l + 2 * (k / 2) - k) / 2 + 1;
            sizes.push((out(h), out(w)));
        }
        sizes
    }

    /// Floats entering the final linear layer.
    pub fn flat_dim(&self) -> usize {
        let (h, w) = *self.feature_sizes().last().expect("non-empty");
        h * w * self.channels.last().copied().unwrap_or(3)
    }

    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |key, reason: &str| Err(PolicyError::Config { key, reason: reason.to_string() });
        if !(1..=MAX_SIDE).contains(&self.width) || !(1..=MAX_SIDE).contains(&self.height) {
            return bad("encoder.width", "width and height must be in 1..=4096");
        }
        if self.channels.is_empty() || self.channels.contains(&0) {
            return bad("encoder.channels", "needs at least one conv layer, each ≥ 1 channel");
        }
        if self.kernels.len() != self.channels.len() || self.kernels.iter().any(|k| k % 2 == 0) {
            return bad("encoder.kernels", "one odd kernel size per conv layer");
        }
        if self.embed == 0 {
            return bad("encoder.embed", "must be ≥ 1");
        }
        // Each layer needs at least one output pixel; a too-deep stack on a tiny image would not.
        for (k, (h, w)) in self.kernels.iter().zip(self.feature_sizes()) {
            if h + 2 * (k / 2) < *k || w + 2 * (k / 2) < *k {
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

fn conv(c_in: usize, c_out: usize, k: usize, rng: &mut Rng, device: &Device) -> Conv2d {
    // Orthogonal over the flattened [c_out, c_in·k·k] weight, as torch's orthogonal_ does.
    let w = init::orthogonal(c_out, c_in * k * k, init::HIDDEN_GAIN, rng);
    let p = k / 2;
    Conv2d {
        weight: init::param(Tensor::from_data(TensorData::new(w, [c_out, c_in, k, k]), device), rng),
        bias: Some(init::param(Tensor::zeros([c_out], device), rng)),
        stride: [2, 2],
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
        let mut c_in = 3;
        let mut convs = Vec::with_capacity(cfg.channels.len());
        for (&c, &k) in cfg.channels.iter().zip(&cfg.kernels) {
            convs.push(conv(c_in, c, k, rng, device));
            c_in = c;
        }
        let embed = init::linear(cfg.flat_dim(), cfg.embed, init::HIDDEN_GAIN, rng, device);
        Ok(Self { convs, embed })
    }

    /// `[B, 3, H, W]` (normalised) → `[B, embed]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let mut h = x;
        for c in &self.convs {
            h = relu(c.forward(h));
        }
        relu(self.embed.forward(h.flatten(1, 3)))
    }
}
