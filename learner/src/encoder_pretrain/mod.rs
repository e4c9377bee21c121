//! Pretraining the frozen image encoder (DESIGN.md §5): regress privileged targets (next gates'
//! noise-free corners, next gate's relative pose, the up direction) from rendered frames through a
//! small head, then keep only the encoder, frozen.
//!
//! The paper uses an ImageNet ResNet50; with no downloadable weights, bootfly trains its own
//! compact CNN on what the renderer draws. The targets are exactly what a racing policy needs to
//! see in a frame — where the gates are, and which way is up — so the 128-d embedding is pushed
//! to carry them.
//! Train and held-out frames come from different flights (different seeds), so the held-out loss
//! measures generalisation to new views rather than to neighbouring frames.

mod data;

pub use data::{FrameSet, ViewSampling, render_frames, write_targets};

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use policy::PolicyError;
use policy::burn;
use policy::encoder::{EncoderConfig, EncoderHead, FrozenEncoder, InputNorm};
use serde::{Deserialize, Serialize};
use sim::{EnvConfig, RenderConfig, Rng, Track};

use crate::error::LearnerError;

/// Frames per forward pass when evaluating a loss (bounds memory).
const EVAL_CHUNK: usize = 256;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PretrainConfig {
    /// training frames
    pub frames: usize,
    /// held-out frames (rendered from other flights)
    pub heldout: usize,
    /// Adam steps
    pub steps: usize,
    /// frames per minibatch
    pub batch: usize,
    pub lr: f64,
    /// hidden width of the regression head (discarded after pretraining)
    pub head_hidden: usize,
    /// losses are evaluated every this many steps (and at the end)
    pub eval_every: usize,
    /// threads for rendering the frames
    pub threads: usize,
    pub views: ViewSampling,
    /// the encoder's architecture (see `policy::EncoderConfig`; default `compact`); the
    /// resolution always comes from the render config
    pub patch: usize,
    pub channels: Vec<usize>,
    pub kernels: Vec<usize>,
    pub strides: Vec<usize>,
    pub embed: usize,
}

impl Default for PretrainConfig {
    fn default() -> Self {
        let c = EncoderConfig::compact(96, 64);
        Self {
            frames: 8192,
            heldout: 512,
            steps: 600,
            batch: 64,
            lr: 1e-3,
            head_hidden: 128,
            eval_every: 50,
            threads: 2,
            views: ViewSampling::default(),
            patch: c.patch,
            channels: c.channels,
            kernels: c.kernels,
            strides: c.strides,
            embed: c.embed,
        }
    }
}

impl PretrainConfig {
    /// The encoder architecture at the render resolution.
    pub fn encoder(&self, render: &RenderConfig) -> EncoderConfig {
        EncoderConfig {
            width: render.width as usize,
            height: render.height as usize,
            patch: self.patch,
            channels: self.channels.clone(),
            kernels: self.kernels.clone(),
            strides: self.strides.clone(),
            embed: self.embed,
        }
    }

    pub fn validate(&self, render: &RenderConfig) -> Result<(), LearnerError> {
        let bad = |key, reason: &str| Err(LearnerError::Config { key, reason: reason.into() });
        if self.frames == 0 {
            return bad("pretrain.frames", "must be ≥ 1");
        }
        if self.heldout == 0 {
            return bad("pretrain.heldout", "must be ≥ 1");
        }
        if self.batch == 0 {
            return bad("pretrain.batch", "must be ≥ 1");
        }
        if self.eval_every == 0 {
            return bad("pretrain.eval_every", "must be ≥ 1");
        }
        if self.threads == 0 {
            return bad("pretrain.threads", "must be ≥ 1");
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("pretrain.lr", "must be finite and > 0");
        }
        if self.head_hidden == 0 {
            return bad("pretrain.head_hidden", "must be ≥ 1");
        }
        self.views.validate()?;
        // The architecture's own errors name `encoder.*` keys; report them as config errors too.
        self.encoder(render).validate().map_err(|e| match e {
            PolicyError::Config { key, reason } => LearnerError::Config { key, reason },
            other => other.into(),
        })
    }
}

/// Losses at one point of the run (MSE per target float).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossPoint {
    pub step: usize,
    /// on a fixed subset of the training frames (the same frames every time)
    pub train: f64,
    pub heldout: f64,
}

/// The final held-out loss of one part of the target row (`ViewSampling::target_groups`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroupLoss {
    pub name: String,
    pub heldout: f64,
    /// predicting the training targets' mean for this part
    pub baseline: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PretrainReport {
    pub curve: Vec<LossPoint>,
    /// held-out MSE of always predicting the training targets' mean: the loss to beat
    pub heldout_baseline: f64,
    /// the final held-out loss part by part, so one can see what the embedding learned to carry
    pub heldout_groups: Vec<GroupLoss>,
    pub train_frames: usize,
    pub heldout_frames: usize,
    pub render_seconds: f64,
    pub train_seconds: f64,
}

pub struct PretrainOutcome {
    pub encoder: FrozenEncoder,
    pub report: PretrainReport,
}

/// Renders the datasets and pretrains; `on_point` sees each loss point as it is measured.
#[allow(clippy::too_many_arguments)]
pub fn pretrain(
    cfg: &PretrainConfig,
    env: &EnvConfig,
    track: &Track,
    render: &RenderConfig,
    seed: u64,
    device: &Device,
    mut on_point: impl FnMut(&LossPoint),
) -> Result<PretrainOutcome, LearnerError> {
    cfg.validate(render)?;
    let t0 = std::time::Instant::now();
    let train = render_frames(env, track, render, &cfg.views, cfg.frames, seed, cfg.threads)?;
    let held = render_frames(env, track, render, &cfg.views, cfg.heldout, seed ^ 0x9e37_79b9, cfg.threads)?;
    let render_seconds = t0.elapsed().as_secs_f64();
    let enc_cfg = cfg.encoder(render);
    let norm = train.input_norm();
    let baseline_se = mean_baseline_se(&train, &held);
    let heldout_baseline = mean_se(&baseline_se, held.len());

    let t1 = std::time::Instant::now();
    let ad = device.clone().autodiff();
    let mut rng = Rng::derive(seed, 0xe2c0_0002);
    let net = EncoderHead::new(&enc_cfg, cfg.head_hidden, train.target_dim, &mut rng, device)?;
    let mut net = net.to_device(&ad).train();
    let mut opt = AdamConfig::new().init();
    let probe: Vec<usize> = (0..train.len().min(held.len().max(EVAL_CHUNK))).collect();
    let held_idx: Vec<usize> = (0..held.len()).collect();
    let mut curve = Vec::new();
    let mut idx = vec![0usize; cfg.batch];
    let (w, h) = (enc_cfg.width, enc_cfg.height);
    let mut frames = Vec::with_capacity(cfg.batch * train.frame_len);
    let mut targets = Vec::with_capacity(cfg.batch * train.target_dim);
    // The held-out error per column at the latest loss point; the last one gives the report's parts.
    let mut held_se = Vec::new();
    for step in 0..=cfg.steps {
        if step % cfg.eval_every == 0 || step == cfg.steps {
            let valid = net.valid();
            let train_se = column_se(&valid, &norm, &train, &probe, &enc_cfg, device)?;
            held_se = column_se(&valid, &norm, &held, &held_idx, &enc_cfg, device)?;
            let p = LossPoint {
                step,
                train: mean_se(&train_se, probe.len()),
                heldout: mean_se(&held_se, held.len()),
            };
            on_point(&p);
            curve.push(p);
        }
        if step == cfg.steps {
            break;
        }
        for i in idx.iter_mut() {
            *i = rng.below(train.len() as u64) as usize;
        }
        gather(&train, &idx, &mut frames, &mut targets);
        let x = norm.to_tensor(&frames, idx.len(), (w, h), enc_cfg.patch, &ad)?;
        let y = Tensor::<2>::from_data(TensorData::new(targets.clone(), [idx.len(), train.target_dim]), &ad);
        let loss = (net.forward(x) - y).square().mean();
        let mut g = loss.backward();
        let grads = GradientsParams::from_module(&mut g, &net);
        net = opt.step(cfg.lr, net, grads);
    }
    let train_seconds = t1.elapsed().as_secs_f64();
    let heldout_groups = cfg
        .views
        .target_groups()
        .into_iter()
        .map(|(name, cols)| {
            let n = (held.len() * cols.len()).max(1) as f64;
            GroupLoss {
                name: name.into(),
                heldout: held_se[cols.clone()].iter().sum::<f64>() / n,
                baseline: baseline_se[cols].iter().sum::<f64>() / n,
            }
        })
        .collect();
    let encoder = FrozenEncoder::from_parts(enc_cfg, norm, net.valid().encoder)?;
    let report = PretrainReport {
        curve,
        heldout_baseline,
        heldout_groups,
        train_frames: train.len(),
        heldout_frames: held.len(),
        render_seconds,
        train_seconds,
    };
    Ok(PretrainOutcome { encoder, report })
}

fn gather(set: &FrameSet, idx: &[usize], frames: &mut Vec<u8>, targets: &mut Vec<f32>) {
    frames.clear();
    targets.clear();
    for &i in idx {
        frames.extend_from_slice(set.frame(i));
        targets.extend_from_slice(set.target(i));
    }
}

/// MSE per target float from per-column squared errors summed over `rows` frames.
fn mean_se(column_se: &[f64], rows: usize) -> f64 {
    column_se.iter().sum::<f64>() / (rows * column_se.len()).max(1) as f64
}

/// Squared error of `net` on the frames `idx` of `set`, summed over the frames, per target column.
fn column_se(
    net: &EncoderHead,
    norm: &InputNorm,
    set: &FrameSet,
    idx: &[usize],
    cfg: &EncoderConfig,
    device: &Device,
) -> Result<Vec<f64>, LearnerError> {
    let (mut frames, mut targets) = (Vec::new(), Vec::new());
    let mut se = vec![0.0f64; set.target_dim];
    for chunk in idx.chunks(EVAL_CHUNK) {
        gather(set, chunk, &mut frames, &mut targets);
        let x = norm.to_tensor(&frames, chunk.len(), (cfg.width, cfg.height), cfg.patch, device)?;
        let y = net.forward(x).into_data();
        let y = y.as_slice::<f32>().map_err(|e| LearnerError::Batch(format!("pretrain output: {e:?}")))?;
        for (row, target) in y.chunks_exact(set.target_dim).zip(targets.chunks_exact(set.target_dim)) {
            for ((s, a), b) in se.iter_mut().zip(row).zip(target) {
                *s += ((a - b) as f64).powi(2);
            }
        }
    }
    Ok(se)
}

/// Squared error on `held`, per target column, of predicting the training targets' column means.
fn mean_baseline_se(train: &FrameSet, held: &FrameSet) -> Vec<f64> {
    let t = train.target_dim;
    let mut mean = vec![0.0f64; t];
    for row in train.targets.chunks_exact(t) {
        mean.iter_mut().zip(row).for_each(|(m, v)| *m += *v as f64);
    }
    mean.iter_mut().for_each(|m| *m /= train.len().max(1) as f64);
    let mut se = vec![0.0f64; t];
    for row in held.targets.chunks_exact(t) {
        for ((s, v), m) in se.iter_mut().zip(row).zip(&mean) {
            *s += (*v as f64 - m).powi(2);
        }
    }
    se
}

#[cfg(test)]
mod tests;
