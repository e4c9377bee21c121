//! The encoder with a small regression head, trained together while pretraining; only the encoder
//! is kept (frozen) afterwards.

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use sim::Rng;

use crate::activation::Activation;
use crate::encoder::cnn::{ConvEncoder, EncoderConfig};
use crate::error::PolicyError;
use crate::mlp::Mlp;

#[derive(Module, Debug)]
pub struct EncoderHead {
    pub encoder: ConvEncoder,
    /// `embed → hidden → targets`, linear output (the targets are unbounded regressions).
    pub head: Mlp,
}

impl EncoderHead {
    pub fn new(
        cfg: &EncoderConfig,
        hidden: usize,
        targets: usize,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Self, PolicyError> {
        if hidden == 0 || targets == 0 {
            return Err(PolicyError::Config {
                key: "pretrain.head",
                reason: "hidden and target widths must be ≥ 1".into(),
            });
        }
        let encoder = ConvEncoder::new(cfg, rng, device)?;
        let head = Mlp::new(cfg.embed, &[hidden], targets, Activation::Relu, 1.0, rng, device);
        Ok(Self { encoder, head })
    }

    /// `[B, 3, H, W]` (normalised) → `[B, targets]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        self.head.forward(self.encoder.forward(x))
    }
}
