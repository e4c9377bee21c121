//! Supervised regression of the student's action mean onto the teacher's actions (MSE), with
//! Adam, gradient-norm clipping and the student's (frozen) input statistics.

use std::path::Path;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use policy::burn;
use policy::{Actor, ActorConfig, Policy, RunningNorm};
use sim::Rng;

use crate::checkpoint::write_dir_atomic;
use crate::error::LearnerError;
use crate::imitation::dataset::FrameDataset;
use crate::imitation::parallel::{shard_copy, sharded_grads};
use crate::ppo::grad::clip_global_norm;

/// Rows per batch when the normaliser absorbs windows (bounds the temporary buffer).
const NORM_CHUNK: usize = 4096;

/// The student being imitated into: actor, optimiser, observation statistics.
pub struct StudentTrainer {
    cfg: ActorConfig,
    actor: Actor,
    opt: ModuleOptimizer,
    norm: RunningNorm,
    device: Device,
    threads: usize,
    max_grad_norm: f32,
    scratch: Vec<f32>,
}

fn adam() -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(1e-8).init()
}

impl StudentTrainer {
    /// A fresh student (orthogonal init from `seed`). `device` is the plain device; training
    /// runs on `device.autodiff()`. `max_grad_norm ≤ 0` disables clipping.
    pub fn new(
        cfg: &ActorConfig,
        seed: u64,
        device: &Device,
        threads: usize,
        max_grad_norm: f32,
    ) -> Result<Self, LearnerError> {
        let actor = Actor::new(cfg, &mut Rng::derive(seed, 0x1a17_0001), device)?;
        Self::from_parts(
            cfg.clone(),
            actor,
            RunningNorm::new(cfg.obs_dim()),
            adam(),
            device,
            threads,
            max_grad_norm,
        )
    }

    fn from_parts(
        cfg: ActorConfig,
        actor: Actor,
        norm: RunningNorm,
        opt: ModuleOptimizer,
        device: &Device,
        threads: usize,
        max_grad_norm: f32,
    ) -> Result<Self, LearnerError> {
        if threads == 0 {
            return Err(LearnerError::Config { key: "il.threads", reason: "must be ≥ 1".into() });
        }
        let train = device.clone().autodiff();
        Ok(Self {
            cfg,
            // Through the plain device first: `train()` on modules that already track gradients
            // panics in burn 0.22.
            actor: actor.valid().to_device(&train).train(),
            opt,
            norm,
            device: train,
            threads,
            max_grad_norm,
            scratch: Vec::new(),
        })
    }

    pub fn config(&self) -> &ActorConfig {
        &self.cfg
    }

    pub fn norm(&self) -> &RunningNorm {
        &self.norm
    }

    /// Fits the input statistics on the windows of `idx` and freezes them: the inputs of the
    /// regression must not drift while it trains, and fine-tuning keeps them.
    pub fn fit_normalizer(
        &mut self,
        data: &FrameDataset,
        idx: &[usize],
        history: usize,
    ) -> Result<(), LearnerError> {
        if !self.cfg.normalize_obs || self.norm.frozen {
            return Ok(());
        }
        let mut buf = Vec::new();
        for chunk in idx.chunks(NORM_CHUNK) {
            data.gather_windows(chunk, history, &mut buf);
            self.norm.update(&buf, chunk.len())?;
        }
        self.norm.frozen = true;
        Ok(())
    }

    /// One Adam step on the MSE between the student's mean action and `labels` for `rows` raw
    /// windows; returns the loss before the step.
    pub fn step(
        &mut self,
        windows: &[f32],
        labels: &[f32],
        rows: usize,
        lr: f64,
    ) -> Result<f32, LearnerError> {
        let d = self.cfg.obs_dim();
        let a = self.cfg.action_dim;
        if windows.len() != rows * d || labels.len() != rows * a || rows == 0 {
            return Err(LearnerError::Batch(format!(
                "imitation minibatch: {} window floats and {} labels for {rows} rows",
                windows.len(),
                labels.len()
            )));
        }
        let x: &[f32] = if self.cfg.normalize_obs {
            self.scratch.resize(windows.len(), 0.0);
            self.norm.normalize_into(windows, &mut self.scratch)?;
            &self.scratch
        } else {
            windows
        };
        let (actor, device) = (&self.actor, &self.device);
        let sharded = self.threads > 1 && rows > 1;
        let (mut grads, loss) = sharded_grads(actor, rows, self.threads, |r| {
            let local;
            let actor = if sharded {
                local = shard_copy(actor, device);
                &local
            } else {
                actor
            };
            let m = r.len();
            let xs =
                Tensor::<2>::from_data(TensorData::new(x[r.start * d..r.end * d].to_vec(), [m, d]), device);
            let ys = Tensor::<2>::from_data(
                TensorData::new(labels[r.start * a..r.end * a].to_vec(), [m, a]),
                device,
            );
            let loss = (actor.mean(xs) - ys).square().mean();
            let value = loss.clone().into_scalar::<f32>() as f64;
            let mut g = loss.backward();
            (GradientsParams::from_module(&mut g, actor), value)
        });
        if self.max_grad_norm > 0.0 {
            clip_global_norm(&self.actor, &mut grads, self.max_grad_norm);
        }
        self.actor = self.opt.step(lr, self.actor.clone(), grads);
        Ok(loss as f32)
    }

    /// Mean squared error on `rows` raw windows without a gradient step.
    pub fn loss(&self, windows: &[f32], labels: &[f32], rows: usize) -> Result<f32, LearnerError> {
        let p = self.policy()?;
        let mut out = vec![0.0; labels.len()];
        p.mean_actions(windows, rows, &mut out)?;
        let se: f64 = out.iter().zip(labels).map(|(o, l)| ((o - l) as f64).powi(2)).sum();
        Ok((se / labels.len().max(1) as f64) as f32)
    }

    /// The student as a deployable policy (detached).
    pub fn policy(&self) -> Result<Policy, LearnerError> {
        Ok(Policy::from_parts(self.cfg.clone(), self.actor.clone(), self.norm.clone())?)
    }

    /// `student.bin` (policy with statistics) and `optim.bpk` (Adam moments).
    pub fn checkpoint_files(&self) -> Result<Vec<(&'static str, Vec<u8>)>, LearnerError> {
        let opt = self
            .opt
            .into_bytes()
            .map_err(|e| LearnerError::Checkpoint { path: "optim.bpk".into(), reason: e.to_string() })?;
        Ok(vec![("student.bin", self.policy()?.to_bytes()?), ("optim.bpk", opt.to_vec())])
    }

    pub fn save(&self, dir: &Path) -> Result<(), LearnerError> {
        write_dir_atomic(dir, &self.checkpoint_files()?)
    }

    /// Restores what [`checkpoint_files`](Self::checkpoint_files) wrote into `dir`.
    pub fn load(
        dir: &Path,
        device: &Device,
        threads: usize,
        max_grad_norm: f32,
    ) -> Result<Self, LearnerError> {
        let read = |name: &str| {
            let p = dir.join(name);
            std::fs::read(&p).map_err(|e| LearnerError::io(&p, e))
        };
        let policy = Policy::from_bytes(&read("student.bin")?, device)?;
        let opt = adam().from_bytes(Bytes::from_bytes_vec(read("optim.bpk")?)).map_err(|e| {
            LearnerError::Checkpoint {
                path: dir.join("optim.bpk").display().to_string(),
                reason: e.to_string(),
            }
        })?;
        Self::from_parts(
            policy.config().clone(),
            policy.actor().clone(),
            policy.obs_norm().clone(),
            opt,
            device,
            threads,
            max_grad_norm,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use policy::NetConfig;

    /// A small student regresses 16 fixed windows onto arbitrary labels far below the loss of
    /// predicting their mean: the regression is wired end to end (windows → TCN → tanh → MSE → Adam).
    #[test]
    fn overfits_a_tiny_dataset() {
        let h = 4;
        let mut cfg = ActorConfig::student_corners(h);
        if let NetConfig::Tcn { tcn, hidden, .. } = &mut cfg.net {
            tcn.channels = 16;
            tcn.embed = 32;
            *hidden = vec![64, 64];
        }
        let mut rng = Rng::new(5);
        let mut data = FrameDataset::new(32, 4, -1.0);
        let mut prev = None;
        for i in 0..16 {
            let frame: Vec<f32> = (0..32).map(|_| rng.uniform() as f32).collect();
            let label: Vec<f32> = (0..4).map(|_| rng.range(-0.8, 0.8) as f32).collect();
            prev = Some(data.push(&frame, &label, if i % 5 == 0 { None } else { prev }));
        }
        let idx: Vec<usize> = (0..16).collect();
        let (mut w, mut l) = (Vec::new(), Vec::new());
        data.gather_windows(&idx, h, &mut w);
        data.gather_labels(&idx, &mut l);
        let mean: Vec<f32> = (0..4).map(|k| l.iter().skip(k).step_by(4).sum::<f32>() / 16.0).collect();
        let baseline =
            l.iter().enumerate().map(|(i, y)| (y - mean[i % 4]).powi(2)).sum::<f32>() / l.len() as f32;

        let mut t = StudentTrainer::new(&cfg, 1, &Device::flex(), 2, 1.0).unwrap();
        t.fit_normalizer(&data, &idx, h).unwrap();
        assert!(t.norm().frozen);
        let first = t.loss(&w, &l, 16).unwrap();
        for _ in 0..300 {
            t.step(&w, &l, 16, 3e-3).unwrap();
        }
        let last = t.loss(&w, &l, 16).unwrap();
        assert!(first > 0.5 * baseline, "an untrained student predicts ~0: {first} vs {baseline}");
        assert!(last < 0.02 * baseline, "loss {first} → {last}, baseline {baseline}");
    }
}
