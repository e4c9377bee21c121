//! The student's temporal convolutional network (Lea et al. 2016; paper §3, appendix).
//!
//! Input: a flat `[B, H·F]` history, oldest frame first, each frame `F` floats (e.g. 32 corner
//! coordinates, or corners ‖ a 128-d image embedding). Each *stream* — a contiguous slice of the
//! frame — gets its own stack of **causal** 1-D convolutions over time (kernel `k`, per-layer
//! dilation and stride; optionally per-layer kernels, a kernel-1 layer acting on each frame alone),
//! then the final `[C, L]` feature map is flattened into a fixed-size embedding. Flattening
//! (rather than taking the last step) makes the whole window visible whatever the receptive
//! field; causality keeps each feature "what was known at its step".
//!
//! Strides: a stride-2 layer halves the time axis, growing the receptive field like a dilation of
//! 2 would, at half the cost. The paper's 3 layers as `strides = [2, 2, 2]` cost ≈ 3.6× fewer
//! multiply-adds than stride-1 dilations `[1, 2, 4]` at H = 32 (measured in `learner/benches`).
//! Padding is on the left only and sized so that the *last* output of every layer ends exactly at
//! the newest input: no output ever sees a later frame, and the newest frame is never dropped.
//! Each layer runs as one matmul over the unrolled windows (im2col) on a time-major map.
//! The default ([`TcnConfig::corners`]) makes the first layer per-frame (kernel 1, stride 1) and
//! strides the two after it; [`TcnConfig::paper_strided`] is the all-kernel-3 layout.

use burn::module::Module;
use burn::nn::conv::Conv1d;
use burn::nn::{Linear, PaddingConfig1d};
use burn::tensor::{Device, Tensor, TensorData, s};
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
    /// Kernel size of every conv, unless `kernels` is given.
    pub kernel: usize,
    /// Optional per-layer kernel sizes (same length as `dilations`), overriding `kernel`; e.g.
    /// `[1, 3, 3]` puts a per-frame layer in front of two temporal ones. Empty: `kernel`
    /// everywhere (and not written, so files without it are unchanged).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub kernels: Vec<usize>,
    /// One dilation per conv layer; the paper's TCN has 3 layers.
    pub dilations: Vec<usize>,
    /// One stride per conv layer (same length as `dilations`); must not exceed the kernel's span
    /// `(kernel - 1)·dilation + 1`, or frames would fall between windows.
    pub strides: Vec<usize>,
    /// Width of each stream's temporal embedding (paper: 128).
    pub embed: usize,
    pub activation: Activation,
}

impl TcnConfig {
    /// The default corner student: H frames of 32 corner coordinates, 3 causal conv layers × 64
    /// channels — one per-frame layer (kernel 1), then two temporal ones (kernel 3, stride 2) —
    /// and a 128-d embedding. A state estimate from one frame is a nonlinear function of its
    /// corners, so the first layer reads each frame before any mixing in time; at the paper's
    /// 5M DAgger this beat [`paper_strided`](Self::paper_strided) on two seeds each
    /// (docs/results.md, "A per-frame layer in front of the TCN").
    pub fn corners(history: usize) -> Self {
        Self { kernels: vec![1, 3, 3], strides: vec![1, 2, 2], ..Self::paper_strided(history) }
    }

    /// The paper's layout as first built: 3 causal conv layers × 64 channels, all kernel 3 and
    /// stride 2, 128-d embedding (the student of Table 1 and of the earlier results).
    pub fn paper_strided(history: usize) -> Self {
        Self {
            history,
            streams: vec![32],
            channels: 64,
            kernel: 3,
            kernels: Vec::new(),
            dilations: vec![1, 1, 1],
            strides: vec![2, 2, 2],
            embed: 128,
            activation: Activation::Relu,
        }
    }

    /// The default layout for a stream kind: the per-frame-first [`corners`](Self::corners) for
    /// raw frames such as corners, the all-kernel-3 [`paper_strided`](Self::paper_strided) for
    /// image embeddings, which are already a nonlinear per-frame encoding (at 1M pixel DAgger the
    /// per-frame layer lost, docs/results.md). Width, channels and embedding are kept.
    pub fn with_default_layout(&self, embeddings: bool) -> Self {
        let l = if embeddings { Self::paper_strided(self.history) } else { Self::corners(self.history) };
        Self {
            kernel: l.kernel,
            kernels: l.kernels,
            dilations: l.dilations,
            strides: l.strides,
            ..self.clone()
        }
    }

    /// Whether the conv layers (kernel sizes, dilations, strides) are those of `other`.
    pub fn same_layout(&self, other: &Self) -> bool {
        self.dilations == other.dilations
            && self.strides == other.strides
            && (0..self.dilations.len()).all(|l| self.kernel_of(l) == other.kernel_of(l))
    }

    /// Kernel size of conv layer `l`.
    pub fn kernel_of(&self, l: usize) -> usize {
        self.kernels.get(l).copied().unwrap_or(self.kernel)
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

    /// Time-axis length after every layer (`ceil(L / stride)`), input first.
    pub fn lengths(&self) -> Vec<usize> {
        let mut l = vec![self.history];
        for &s in &self.strides {
            let last = *l.last().expect("non-empty");
            l.push(last.div_ceil(s));
        }
        l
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
        if !self.kernels.is_empty()
            && (self.kernels.len() != self.dilations.len() || self.kernels.contains(&0))
        {
            return bad("tcn.kernels", "one kernel size ≥ 1 per layer (same length as dilations), or none");
        }
        if self.dilations.is_empty() || self.dilations.contains(&0) {
            return bad("tcn.dilations", "needs at least one layer, each dilation ≥ 1");
        }
        if self.strides.len() != self.dilations.len() || self.strides.contains(&0) {
            return bad("tcn.strides", "one stride ≥ 1 per layer (same length as dilations)");
        }
        for (l, (&s, &d)) in self.strides.iter().zip(&self.dilations).enumerate() {
            if s > (self.kernel_of(l) - 1) * d + 1 {
                return bad("tcn.strides", "a stride larger than the kernel span skips frames");
            }
        }
        Ok(())
    }
}

/// One stream: causal convs over its slice of every frame, then a flatten + linear embed.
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

/// Left padding that makes the last window of a layer end at its last input:
/// `(L_out - 1)·s + (k - 1)·d - (L_in - 1)` (non-negative when `s ≤ (k-1)·d + 1`).
fn left_padding(l_in: usize, s: usize, k: usize, d: usize) -> usize {
    let l_out = l_in.div_ceil(s);
    (l_out - 1) * s + (k - 1) * d + 1 - l_in
}

#[allow(clippy::too_many_arguments)]
fn causal_conv(
    c_in: usize,
    c_out: usize,
    kernel: usize,
    dilation: usize,
    stride: usize,
    l_in: usize,
    rng: &mut Rng,
    device: &Device,
) -> Conv1d {
    // torch's orthogonal_ flattens a conv weight to [c_out, c_in·k]; burn's layout is the same.
    let w = init::orthogonal(c_out, c_in * kernel, init::HIDDEN_GAIN, rng);
    Conv1d {
        weight: init::param(Tensor::from_data(TensorData::new(w, [c_out, c_in, kernel]), device), rng),
        bias: Some(init::param(Tensor::zeros([c_out], device), rng)),
        stride,
        kernel_size: kernel,
        dilation,
        groups: 1,
        padding: PaddingConfig1d::Explicit(left_padding(l_in, stride, kernel, dilation), 0),
    }
}

/// One causal conv layer as a single matmul (im2col): `[B, L, C_in]` → `[B, L_out, C_out]`.
///
/// Same result as `conv.forward` on the channels-first layout (tests below), but the student's
/// PPO update and inference run ≈ 1.4× faster on CPU with it (`cargo bench -p learner --bench
/// ppo`, docs/results.md): on these small maps burn 0.22's conv1d spends most of its time outside
/// the multiply-adds. The `Conv1d` module stays the parameter container, so weights and
/// checkpoints are unchanged.
fn causal_conv_forward(conv: &Conv1d, h: Tensor<3>) -> Tensor<3> {
    let [b, l_in, c_in] = h.dims();
    let weight = conv.weight.val(); // [C_out, C_in, k]
    let [c_out, _, k] = weight.dims();
    let (s, d) = (conv.stride, conv.dilation);
    let pad = left_padding(l_in, s, k, d);
    let l_out = l_in.div_ceil(s);
    let cols: Tensor<2> = if k == 1 && s == 1 {
        // A per-frame layer: the map already is its own column matrix, so there is nothing to
        // unroll (the slice and the one-tap concatenation would only copy it).
        h.reshape([b * l_in, c_in])
    } else {
        let h = if pad > 0 { Tensor::cat(vec![Tensor::zeros([b, pad, c_in], &h.device()), h], 1) } else { h };
        // Tap j of output t reads padded frame t·s + j·d.
        let taps: Vec<Tensor<3>> = (0..k)
            .map(|j| h.clone().slice(s![.., j * d..j * d + (l_out - 1) * s + 1; s as isize, ..]))
            .collect();
        Tensor::cat(taps, 2).reshape([b * l_out, k * c_in])
    };
    // Rows of the unrolled weight in the columns' order: tap-major, then input channel.
    let w: Tensor<2> = weight.permute([2, 1, 0]).reshape([k * c_in, c_out]);
    let mut y = cols.matmul(w);
    if let Some(bias) = &conv.bias {
        y = y + bias.val().reshape([1, c_out]);
    }
    y.reshape([b, l_out, c_out])
}

impl TcnEncoder {
    pub fn new(cfg: &TcnConfig, rng: &mut Rng, device: &Device) -> Result<Self, PolicyError> {
        cfg.validate()?;
        let lengths = cfg.lengths();
        let l_final = *lengths.last().expect("non-empty");
        let mut streams = Vec::with_capacity(cfg.streams.len());
        let mut offset = 0;
        for &width in &cfg.streams {
            let mut convs = Vec::with_capacity(cfg.dilations.len());
            let mut c_in = width;
            for (l, (&d, &s)) in cfg.dilations.iter().zip(&cfg.strides).enumerate() {
                convs.push(causal_conv(c_in, cfg.channels, cfg.kernel_of(l), d, s, lengths[l], rng, device));
                c_in = cfg.channels;
            }
            let embed = init::linear(cfg.channels * l_final, cfg.embed, init::HIDDEN_GAIN, rng, device);
            streams.push(TcnStream { convs, embed, offset, width, activation: cfg.activation });
            offset += width;
        }
        Ok(Self { streams, history: cfg.history, frame_dim: offset })
    }

    /// For each step of the final conv feature map, the newest input frame it has seen.
    pub fn output_times(&self) -> Vec<usize> {
        let mut times: Vec<usize> = (0..self.history).collect();
        for conv in &self.streams[0].convs {
            let l_in = times.len();
            let l_out = l_in.div_ceil(conv.stride);
            // Output j's window ends at input index l_in-1 - (l_out-1-j)·stride.
            times = (0..l_out).map(|j| times[l_in - 1 - (l_out - 1 - j) * conv.stride]).collect();
        }
        times
    }

    /// The final conv feature map `[B, C, L]` of one stream (exposed for the causality test).
    pub fn conv_features(&self, stream: usize, obs: Tensor<2>) -> Tensor<3> {
        let [b, _] = obs.dims();
        let frames: Tensor<3> = obs.reshape([b, self.history, self.frame_dim]);
        self.stream_features(&self.streams[stream], frames).swap_dims(1, 2)
    }

    /// This stream's conv stack on `[B, H, F]` frames, time-major: `[B, L, C]`.
    fn stream_features(&self, s: &TcnStream, frames: Tensor<3>) -> Tensor<3> {
        let mut h = if s.width == self.frame_dim { frames } else { frames.narrow(2, s.offset, s.width) };
        for conv in &s.convs {
            h = s.activation.apply(causal_conv_forward(conv, h));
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
                // Channel-major flatten (c·L + t), the layout the embedding's weights were
                // trained with when the stack ran on burn's channels-first conv1d.
                let flat: Tensor<2> = self.stream_features(s, frames.clone()).swap_dims(1, 2).flatten(1, 2);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padding_aligns_the_last_window_with_the_newest_frame() {
        for (l, s, k, d) in [(32, 2, 3, 1), (31, 2, 3, 1), (1, 2, 3, 1), (32, 1, 3, 4), (7, 3, 3, 1)] {
            let p = left_padding(l, s, k, d);
            let l_out = l.div_ceil(s);
            // Padded length must yield exactly l_out windows, the last ending at the last input.
            assert_eq!((l + p - (k - 1) * d - 1) / s + 1, l_out, "{l} {s} {k} {d}");
            assert_eq!((l_out - 1) * s + (k - 1) * d, l + p - 1);
        }
    }

    fn ramp(n: usize, seed: usize) -> Vec<f32> {
        (0..n).map(|i| ((i * 7919 + seed * 104_729) % 1000) as f32 / 500.0 - 1.0).collect()
    }

    /// burn's channels-first conv1d: the reference the matmul layer must reproduce.
    fn reference_features(enc: &TcnEncoder, stream: usize, obs: Tensor<2>) -> Tensor<3> {
        let [b, _] = obs.dims();
        let s = &enc.streams[stream];
        let frames: Tensor<3> = obs.reshape([b, enc.history, enc.frame_dim]);
        let mut h = frames.narrow(2, s.offset, s.width).swap_dims(1, 2);
        for conv in &s.convs {
            h = s.activation.apply(conv.forward(h));
        }
        h
    }

    fn max_abs_diff(a: Tensor<3>, b: Tensor<3>) -> f32 {
        assert_eq!(a.dims(), b.dims());
        let (a, b) = (a.into_data().try_to_vec::<f32>().unwrap(), b.into_data().try_to_vec::<f32>().unwrap());
        a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    #[test]
    fn matmul_layers_reproduce_burn_conv1d() {
        let device = Device::flex();
        // (H, streams, kernel, per-layer kernels, dilations, strides)
        let shapes = [
            (32, vec![32], 3, vec![], vec![1, 1, 1], vec![2, 2, 2]),
            (31, vec![5, 3], 3, vec![], vec![1, 2, 4], vec![1, 1, 1]),
            (16, vec![4], 2, vec![], vec![1, 2], vec![2, 1]),
            (7, vec![3], 3, vec![], vec![1], vec![3]),
            (1, vec![6], 3, vec![], vec![1, 1, 1], vec![2, 2, 2]),
            (32, vec![32], 3, vec![1, 3, 3], vec![1, 1, 1], vec![1, 2, 2]),
        ];
        for (history, streams, kernel, kernels, dilations, strides) in shapes {
            let cfg = TcnConfig {
                history,
                streams,
                channels: 8,
                kernel,
                kernels,
                dilations,
                strides,
                ..TcnConfig::corners(1)
            };
            let enc = TcnEncoder::new(&cfg, &mut Rng::new(3), &device).unwrap();
            let b = 5;
            let obs = || {
                Tensor::<2>::from_data(
                    TensorData::new(ramp(b * cfg.input_dim(), 1), [b, cfg.input_dim()]),
                    &device,
                )
            };
            for stream in 0..cfg.streams.len() {
                let d =
                    max_abs_diff(enc.conv_features(stream, obs()), reference_features(&enc, stream, obs()));
                assert!(d < 1e-5, "{cfg:?} stream {stream}: {d}");
            }
        }
    }

    #[test]
    fn matmul_layers_give_burn_conv1d_gradients() {
        let device = Device::flex().autodiff();
        let dilated =
            TcnConfig { dilations: vec![1, 2, 4], strides: vec![1, 1, 1], ..TcnConfig::paper_strided(16) };
        for cfg in [TcnConfig::corners(32), TcnConfig::paper_strided(32), dilated] {
            let enc = TcnEncoder::new(&cfg, &mut Rng::new(5), &device).unwrap();
            let obs = || {
                Tensor::<2>::from_data(
                    TensorData::new(ramp(4 * cfg.input_dim(), 2), [4, cfg.input_dim()]),
                    &device,
                )
            };
            let ours = enc.conv_features(0, obs()).powi_scalar(2).sum().backward();
            let theirs = reference_features(&enc, 0, obs()).powi_scalar(2).sum().backward();
            for conv in &enc.streams[0].convs {
                let grad = |g| conv.weight.val().grad(g).unwrap();
                let (a, b) = (grad(&ours), grad(&theirs));
                let scale = b.clone().abs().max().into_scalar::<f32>().max(1.0);
                let d = max_abs_diff(a.unsqueeze(), b.unsqueeze());
                assert!(d <= 1e-5 * scale, "{cfg:?}: weight gradient differs by {d} (scale {scale})");
            }
        }
    }

    #[test]
    fn strides_beyond_the_kernel_span_are_rejected() {
        assert!(TcnConfig::paper_strided(8).validate().is_ok());
        let cfg = TcnConfig { kernel: 2, strides: vec![3, 1, 1], ..TcnConfig::paper_strided(8) };
        assert!(cfg.validate().is_err());
        let cfg = TcnConfig { strides: vec![2, 2], ..TcnConfig::paper_strided(8) };
        assert!(cfg.validate().is_err());
        // A per-frame (kernel 1) layer cannot stride: it would skip every other frame.
        let cfg = TcnConfig { kernels: vec![1, 3, 3], ..TcnConfig::paper_strided(8) };
        assert!(cfg.validate().is_err());
    }

    #[test]
    fn per_layer_kernels_need_one_size_per_layer() {
        let cfg = TcnConfig { kernels: vec![1, 3], ..TcnConfig::corners(8) };
        assert!(cfg.validate().is_err());
        let cfg = TcnConfig { kernels: vec![1, 0, 3], ..TcnConfig::corners(8) };
        assert!(cfg.validate().is_err());
        let cfg = TcnConfig::corners(8);
        assert!(cfg.validate().is_ok());
        assert_eq!((cfg.kernel_of(0), cfg.kernel_of(2)), (1, 3));
        assert_eq!(TcnConfig::paper_strided(8).kernel_of(0), 3, "no per-layer kernels: `kernel`");
    }

    #[test]
    fn default_layouts_per_stream_kind() {
        let wide = TcnConfig { streams: vec![128], channels: 16, ..TcnConfig::corners(8) };
        let pixels = wide.with_default_layout(true);
        assert!(pixels.same_layout(&TcnConfig::paper_strided(8)));
        assert_eq!((pixels.streams.clone(), pixels.channels), (vec![128], 16), "widths are kept");
        assert!(pixels.with_default_layout(false).same_layout(&TcnConfig::corners(8)));
        assert!(!pixels.same_layout(&wide));
        // `kernels = [3, 3, 3]` is the same layout as `kernel = 3` alone.
        let explicit = TcnConfig { kernels: vec![3, 3, 3], ..TcnConfig::paper_strided(8) };
        assert!(explicit.same_layout(&TcnConfig::paper_strided(8)));
    }
}
