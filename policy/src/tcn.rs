//! The student's temporal convolutional network (Lea et al. 2016; paper §3, appendix).
//!
//! Input: a flat `[B, H·F]` history, oldest frame first, each frame `F` floats (e.g. 32 corner
//! coordinates, or corners ‖ a 128-d image embedding). Each *stream* — a contiguous slice of the
//! frame — gets its own stack of dilated **causal** 1-D convolutions over time, then the whole
//! `[C, H]` feature map is flattened into a fixed-size embedding. Flattening (rather than taking
//! the last step) makes the full window visible whatever the receptive field of the conv stack;
//! causality keeps the per-step features meaningful as "what was known at step t".

use burn::module::{Module, Param};
use burn::nn::conv::Conv1d;
use burn::nn::{Linear, PaddingConfig1d};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use sim::Rng;

use crate::activation::Activation;
use crate::error::PolicyError;
use crate::init;

/// Shape of the TCN encoder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TcnConfig {
    /// H, the number of frames in the history.
    pub history: usize,
    /// Per-frame width of each stream, in frame order (corners only: `[32]`).
    pub streams: Vec<usize>,
    /// Conv channels (all layers).
    pub channels: usize,
    /// Kernel size of every conv.
    pub kernel: usize,
    /// One dilation per conv layer; the paper's TCN has 3 layers.
    pub dilations: Vec<usize>,
    /// Width of each stream's temporal embedding (paper: 128).
    pub embed: usize,
    pub activation: Activation,
}

impl TcnConfig {
    /// The paper's corner student: H frames of 32 corner coordinates, 3 layers × 64 channels.
    pub fn corners(history: usize) -> Self {
        Self {
            history,
            streams: vec![32],
            channels: 64,
            kernel: 3,
            dilations: vec![1, 2, 4],
            embed: 128,
            activation: Activation::Relu,
        }
    }

    pub fn frame_dim(&self) -> usize {
        self.streams.iter().sum()
    }

    /// Flat input width, `H · F`.
    pub fn input_dim(&self) -> usize {
        self.history * self.frame_dim()
    }

    /// Output width: one embedding per stream, concatenated.
    pub fn output_dim(&self) -> usize {
        self.embed * self.streams.len()
    }

    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |key, reason: &str| Err(PolicyError::Config { key, reason: reason.to_string() });
        if self.history == 0 {
            return bad("tcn.history", "must be ≥ 1");
        }
        if self.streams.is_empty() || self.streams.contains(&0) {
            return bad("tcn.streams", "needs at least one stream, each ≥ 1 wide");
        }
        if self.channels == 0 || self.kernel == 0 || self.embed == 0 {
            return bad("tcn", "channels, kernel and embed must be ≥ 1");
        }
        if self.dilations.is_empty() || self.dilations.contains(&0) {
            return bad("tcn.dilations", "needs at least one layer, each dilation ≥ 1");
        }
        Ok(())
    }
}

/// One stream: causal dilated convs over its slice of every frame, then a flatten + linear embed.
#[derive(Module, Debug)]
pub struct TcnStream {
    pub convs: Vec<Conv1d>,
    pub embed: Linear,
    /// Where this stream's features start inside a frame, and how many there are.
    pub offset: usize,
    pub width: usize,
    #[module(skip)]
    pub activation: Activation,
}

/// All streams of the encoder.
#[derive(Module, Debug)]
pub struct TcnEncoder {
    pub streams: Vec<TcnStream>,
    pub history: usize,
    pub frame_dim: usize,
}

fn causal_conv(
    c_in: usize,
    c_out: usize,
    kernel: usize,
    dilation: usize,
    rng: &mut Rng,
    device: &Device,
) -> Conv1d {
    // torch's orthogonal_ flattens a conv weight to [c_out, c_in·k]; burn's layout is the same.
    let w = init::orthogonal(c_out, c_in * kernel, init::HIDDEN_GAIN, rng);
    Conv1d {
        weight: Param::from_tensor(Tensor::from_data(TensorData::new(w, [c_out, c_in, kernel]), device)),
        bias: Some(Param::from_tensor(Tensor::zeros([c_out], device))),
        stride: 1,
        kernel_size: kernel,
        dilation,
        groups: 1,
        // Left-only padding: output step t sees inputs t-(k-1)d ..= t and nothing later.
        padding: PaddingConfig1d::Explicit((kernel - 1) * dilation, 0),
    }
}

impl TcnEncoder {
    pub fn new(cfg: &TcnConfig, rng: &mut Rng, device: &Device) -> Result<Self, PolicyError> {
        cfg.validate()?;
        let mut streams = Vec::with_capacity(cfg.streams.len());
        let mut offset = 0;
        for &width in &cfg.streams {
            let mut convs = Vec::with_capacity(cfg.dilations.len());
            let mut c_in = width;
            for &d in &cfg.dilations {
                convs.push(causal_conv(c_in, cfg.channels, cfg.kernel, d, rng, device));
                c_in = cfg.channels;
            }
            let embed = init::linear(cfg.channels * cfg.history, cfg.embed, init::HIDDEN_GAIN, rng, device);
            streams.push(TcnStream { convs, embed, offset, width, activation: cfg.activation });
            offset += width;
        }
        Ok(Self { streams, history: cfg.history, frame_dim: offset })
    }

    /// The conv feature map `[B, C, H]` of one stream (exposed for the causality test).
    pub fn conv_features(&self, stream: usize, obs: Tensor<2>) -> Tensor<3> {
        let [b, _] = obs.dims();
        let frames: Tensor<3> = obs.reshape([b, self.history, self.frame_dim]);
        self.stream_features(&self.streams[stream], frames)
    }

    fn stream_features(&self, s: &TcnStream, frames: Tensor<3>) -> Tensor<3> {
        // [B, H, F] → this stream's slice → channels-first [B, width, H] for conv1d.
        let x = frames.narrow(2, s.offset, s.width).swap_dims(1, 2);
        let mut h = x;
        for conv in &s.convs {
            h = s.activation.apply(conv.forward(h));
        }
        h
    }

    /// `[B, H·F]` → `[B, embed · streams]`.
    pub fn forward(&self, obs: Tensor<2>) -> Tensor<2> {
        let [b, _] = obs.dims();
        let frames: Tensor<3> = obs.reshape([b, self.history, self.frame_dim]);
        let embeds: Vec<Tensor<2>> = self
            .streams
            .iter()
            .map(|s| {
                let h = self.stream_features(s, frames.clone());
                let flat: Tensor<2> = h.flatten(1, 2);
                s.activation.apply(s.embed.forward(flat))
            })
            .collect();
        if embeds.len() == 1 {
            embeds.into_iter().next().expect("one stream")
        } else {
            Tensor::cat(embeds, 1)
        }
    }
}
