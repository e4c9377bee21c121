//! Supervised regression of the student's action mean onto the teacher's actions (MSE, or the
//! per-sample Euclidean norm of [`ActionLoss::Norm`]), with
//! Adam, gradient-norm clipping and the student's (frozen) input statistics; optionally with the
//! auxiliary odometry loss on the TCN embedding ([`crate::imitation::aux_target`]).

use std::path::Path;

use burn::module::Module;
use burn::nn::Linear;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use policy::burn;
use policy::{Actor, ActorConfig, NetConfig, Policy, RunningNorm, init, module_from_bytes, module_to_bytes};
use sim::Rng;

use crate::checkpoint::write_dir_atomic;
use crate::error::LearnerError;
use crate::imitation::aux_target::{self, AUX_DIM};
use crate::imitation::config::ActionLoss;
use crate::imitation::dataset::FrameDataset;
use crate::imitation::parallel::{shard_copy, sharded_grads};
use crate::ppo::grad::clip_global_norm;

/// Rows per batch when the normaliser absorbs windows (bounds the temporary buffer).
const NORM_CHUNK: usize = 4096;

/// Checkpoint file of the auxiliary head (only written when the loss is on).
const AUX_FILE: &str = "aux.bpk";

/// What the optimiser updates: the student and, with the auxiliary loss on, the linear head that
/// reads the odometry off its embedding (trained with it, never deployed).
#[derive(Module, Debug)]
struct Imitator {
    actor: Actor,
    aux: Option<Linear>,
}

/// Mean losses of one minibatch, before the step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepLoss {
    /// MSE between the student's mean action and the teacher's (an ensemble's: the mean of its
    /// members' MSEs, which is what it trains on).
    pub action: f32,
    /// MSE of the auxiliary odometry head (`None` when the loss is off).
    pub aux: Option<f32>,
}

/// The student being imitated into: actor (with its auxiliary head), optimiser, observation
/// statistics.
pub struct StudentTrainer {
    cfg: ActorConfig,
    model: Imitator,
    aux_weight: f32,
    loss: ActionLoss,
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

/// A fresh auxiliary head on the student's TCN embedding.
fn aux_head(cfg: &ActorConfig, seed: u64, device: &Device) -> Result<Linear, LearnerError> {
    let NetConfig::Tcn { tcn, .. } = &cfg.net else {
        return Err(LearnerError::Config {
            key: "il.aux_weight",
            reason: "the auxiliary odometry loss needs a TCN student (it reads the TCN embedding)".into(),
        });
    };
    let mut rng = Rng::derive(seed, 0x1a17_0002);
    Ok(init::linear(tcn.output_dim(), AUX_DIM, init::VALUE_HEAD_GAIN, &mut rng, device))
}

impl StudentTrainer {
    /// A fresh student (orthogonal init from `seed`). `device` is the plain device; training
    /// runs on `device.autodiff()`. `max_grad_norm ≤ 0` disables clipping. `aux_weight > 0` adds
    /// the auxiliary odometry loss with that weight (labels then carry its targets).
    pub fn new(
        cfg: &ActorConfig,
        seed: u64,
        device: &Device,
        threads: usize,
        max_grad_norm: f32,
        aux_weight: f32,
    ) -> Result<Self, LearnerError> {
        let actor = Actor::new(cfg, &mut Rng::derive(seed, 0x1a17_0001), device)?;
        aux_target::check_ensemble(cfg.ensemble, aux_weight)?;
        let aux = if aux_weight > 0.0 { Some(aux_head(cfg, seed, device)?) } else { None };
        Self::from_parts(
            cfg.clone(),
            Imitator { actor, aux },
            aux_weight,
            RunningNorm::new(cfg.obs_dim()),
            adam(),
            device,
            threads,
            max_grad_norm,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn from_parts(
        cfg: ActorConfig,
        model: Imitator,
        aux_weight: f32,
        norm: RunningNorm,
        opt: ModuleOptimizer,
        device: &Device,
        threads: usize,
        max_grad_norm: f32,
    ) -> Result<Self, LearnerError> {
        if threads == 0 {
            return Err(LearnerError::Config { key: "il.threads", reason: "must be ≥ 1".into() });
        }
        if !(aux_weight.is_finite() && aux_weight >= 0.0) {
            return Err(LearnerError::Config {
                key: "il.aux_weight",
                reason: "must be finite and ≥ 0".into(),
            });
        }
        let train = device.clone().autodiff();
        Ok(Self {
            cfg,
            // Through the plain device first: `train()` on modules that already track gradients
            // panics in burn 0.22.
            model: model.valid().to_device(&train).train(),
            aux_weight,
            loss: ActionLoss::Mse,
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

    /// Floats per label: the action, then the auxiliary targets when that loss is on.
    pub fn label_dim(&self) -> usize {
        aux_target::label_dim(self.model.aux.is_some())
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

    /// Minimise `loss` instead of the MSE (the default).
    pub fn with_loss(mut self, loss: ActionLoss) -> Self {
        self.loss = loss;
        self
    }

    /// One Adam step on the MSE (or [`ActionLoss::Norm`]) between the student's mean action and
    /// the labels' actions (plus the weighted auxiliary MSE) for `rows` raw windows; returns the
    /// losses before the step (the action loss reported as the MSE either way).
    pub fn step(
        &mut self,
        windows: &[f32],
        labels: &[f32],
        rows: usize,
        lr: f64,
    ) -> Result<StepLoss, LearnerError> {
        let d = self.cfg.obs_dim();
        let (a, l) = (self.cfg.action_dim, self.label_dim());
        if windows.len() != rows * d || labels.len() != rows * l || rows == 0 {
            return Err(LearnerError::Batch(format!(
                "imitation minibatch: {} window floats and {} label floats ({l} a row) for {rows} rows",
                windows.len(),
                labels.len()
            )));
        }
        self.cfg.network_input_into(&self.norm, windows, &mut self.scratch)?;
        let x: &[f32] = &self.scratch;
        let (model, device, weight, kind) = (&self.model, &self.device, self.aux_weight, self.loss);
        let sharded = self.threads > 1 && rows > 1;
        let (mut grads, [action, aux]) = sharded_grads(model, rows, self.threads, |r| {
            let local;
            let model = if sharded {
                local = shard_copy(model, device);
                &local
            } else {
                model
            };
            let m = r.len();
            let xs =
                Tensor::<2>::from_data(TensorData::new(x[r.start * d..r.end * d].to_vec(), [m, d]), device);
            let ys = Tensor::<2>::from_data(
                TensorData::new(labels[r.start * l..r.end * l].to_vec(), [m, l]),
                device,
            );
            // Every member of an ensemble fits the labels on its own (the mean of their
            // losses), not their average: independent fits are what make their errors cancel.
            let members = model.actor.member_means_and_embeddings(xs);
            let k = members.len() as f64;
            let target = ys.clone().narrow(1, 0, a);
            let mut embed = None;
            let (mses, fits): (Vec<Tensor<1>>, Vec<Tensor<1>>) = members
                .into_iter()
                .map(|(mean, e)| {
                    embed = embed.take().or(e);
                    let squared = (mean - target.clone()).square();
                    let mse = squared.clone().mean();
                    let fit = match kind {
                        ActionLoss::Mse => mse.clone(),
                        // The epsilon keeps the gradient of √ finite at a perfect fit.
                        ActionLoss::Norm => squared.sum_dim(1).add_scalar(1e-8).sqrt().mean(),
                    };
                    (mse, fit)
                })
                .unzip();
            let sum = |v: Vec<Tensor<1>>| v.into_iter().reduce(|s, t| s + t).expect("≥ 1 member");
            let action_value = sum(mses).into_scalar::<f32>() as f64 / k;
            let action = sum(fits).div_scalar(k);
            let (loss, aux_value) = match (&model.aux, embed) {
                (Some(head), Some(e)) => {
                    let aux = (head.forward(e) - ys.narrow(1, a, AUX_DIM)).square().mean();
                    let v = aux.clone().into_scalar::<f32>() as f64;
                    (action + aux.mul_scalar(weight), v)
                }
                _ => (action, 0.0),
            };
            let mut g = loss.backward();
            (GradientsParams::from_module(&mut g, model), [action_value, aux_value])
        });
        if self.max_grad_norm > 0.0 {
            clip_global_norm(&self.model, &mut grads, self.max_grad_norm);
        }
        self.model = self.opt.step(lr, self.model.clone(), grads);
        Ok(StepLoss { action: action as f32, aux: self.model.aux.is_some().then_some(aux as f32) })
    }

    /// Mean squared error of the actions on `rows` raw windows (labels as in
    /// [`step`](Self::step)) without a gradient step.
    pub fn loss(&self, windows: &[f32], labels: &[f32], rows: usize) -> Result<f32, LearnerError> {
        let p = self.policy()?;
        let (a, l) = (self.cfg.action_dim, self.label_dim());
        if labels.len() != rows * l {
            return Err(LearnerError::Batch(format!("{} label floats for {rows} rows of {l}", labels.len())));
        }
        let mut out = vec![0.0; rows * a];
        p.mean_actions(windows, rows, &mut out)?;
        let se: f64 = out
            .chunks_exact(a)
            .zip(labels.chunks_exact(l))
            .flat_map(|(o, y)| o.iter().zip(y).map(|(o, y)| ((o - y) as f64).powi(2)))
            .sum();
        Ok((se / out.len().max(1) as f64) as f32)
    }

    /// The student as a deployable policy (detached; the auxiliary head stays behind).
    pub fn policy(&self) -> Result<Policy, LearnerError> {
        Ok(Policy::from_parts(self.cfg.clone(), self.model.actor.clone(), self.norm.clone())?)
    }

    /// `student.bin` (policy with statistics), `optim.bpk` (Adam moments) and, with the auxiliary
    /// loss on, `aux.bpk` (its head).
    pub fn checkpoint_files(&self) -> Result<Vec<(&'static str, Vec<u8>)>, LearnerError> {
        let opt = self
            .opt
            .into_bytes()
            .map_err(|e| LearnerError::Checkpoint { path: "optim.bpk".into(), reason: e.to_string() })?;
        let mut files = vec![("student.bin", self.policy()?.to_bytes()?), ("optim.bpk", opt.to_vec())];
        if let Some(head) = &self.model.aux {
            files.push((AUX_FILE, module_to_bytes(&head.clone().valid())?));
        }
        Ok(files)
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
        aux_weight: f32,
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
        let aux = if aux_weight > 0.0 {
            let fresh = aux_head(policy.config(), 0, device)?;
            Some(module_from_bytes(fresh, &read(AUX_FILE)?)?)
        } else {
            None
        };
        Self::from_parts(
            policy.config().clone(),
            Imitator { actor: policy.actor().clone(), aux },
            aux_weight,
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

    /// A corner student with a 16-channel TCN and a 32-d embedding: trains in milliseconds.
    fn small_student(h: usize, head: Vec<usize>) -> ActorConfig {
        let mut cfg = ActorConfig::student_corners(h);
        if let NetConfig::Tcn { tcn, hidden, .. } = &mut cfg.net {
            tcn.channels = 16;
            tcn.embed = 32;
            *hidden = head;
        }
        cfg
    }

    /// A small student regresses 16 fixed windows onto arbitrary labels far below the loss of
    /// predicting their mean: the regression is wired end to end (windows → TCN → tanh → MSE → Adam).
    #[test]
    fn overfits_a_tiny_dataset() {
        overfit(ActionLoss::Mse);
    }

    /// The paper's norm loss trains the same student to the same fit (the reported loss stays
    /// the MSE, so the bar is the same).
    #[test]
    fn overfits_a_tiny_dataset_with_the_norm_loss() {
        overfit(ActionLoss::Norm);
    }

    /// 16 random corner windows (H = `h`) with arbitrary action labels: the data, its windows
    /// and labels, and the MSE of predicting the labels' mean.
    fn tiny_dataset(h: usize) -> (FrameDataset, Vec<usize>, Vec<f32>, Vec<f32>, f32) {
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
        (data, idx, w, l, baseline)
    }

    fn overfit(loss: ActionLoss) {
        let h = 4;
        let cfg = small_student(h, vec![64, 64]);
        let (data, idx, w, l, baseline) = tiny_dataset(h);
        let mut t = StudentTrainer::new(&cfg, 1, &Device::flex(), 2, 1.0, 0.0).unwrap().with_loss(loss);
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

    /// Each member's own MSE on `rows` raw windows `w` against action labels `l`.
    fn member_mses(p: &Policy, w: &[f32], l: &[f32], rows: usize) -> Vec<f32> {
        let x = p.input_tensor(w, rows).unwrap();
        let y = Tensor::<2>::from_data(TensorData::new(l.to_vec(), [rows, 4]), p.device());
        let members = p.actor().member_means_and_embeddings(x);
        members.into_iter().map(|(m, _)| (m - y.clone()).square().mean().into_scalar::<f32>()).collect()
    }

    /// An ensemble of three trains every member to fit the labels itself (not merely their
    /// mean), from starts that differ; the deployed student acts as the members' mean, and a
    /// checkpoint restores all three. The auxiliary loss is refused for it.
    #[test]
    fn every_member_of_an_ensemble_fits() {
        let h = 4;
        let cfg = ActorConfig { ensemble: 3, ..small_student(h, vec![64, 64]) };
        let (data, idx, w, l, baseline) = tiny_dataset(h);
        let device = Device::flex();
        let mut t = StudentTrainer::new(&cfg, 1, &device, 2, 1.0, 0.0).unwrap();
        t.fit_normalizer(&data, &idx, h).unwrap();
        let start = t.policy().unwrap();
        assert_eq!(start.actor().ensemble_size(), 3);
        let outs: Vec<Vec<f32>> = start
            .actor()
            .member_means_and_embeddings(start.input_tensor(&w, 16).unwrap())
            .into_iter()
            .map(|(m, _)| m.into_data().try_into_vec::<f32>().unwrap())
            .collect();
        let gap = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
        assert!(gap(&outs[0], &outs[1]) > 1e-3 && gap(&outs[1], &outs[2]) > 1e-3, "members start apart");

        for _ in 0..300 {
            t.step(&w, &l, 16, 3e-3).unwrap();
        }
        let p = t.policy().unwrap();
        for (i, mse) in member_mses(&p, &w, &l, 16).into_iter().enumerate() {
            assert!(mse < 0.02 * baseline, "member {i}: MSE {mse}, baseline {baseline}");
        }
        let x = p.input_tensor(&w, 16).unwrap();
        let members = p.actor().member_means_and_embeddings(x);
        let mut averaged = vec![0.0f32; 16 * 4];
        for (m, _) in members {
            let m: Vec<f32> = m.into_data().try_into_vec::<f32>().unwrap();
            averaged.iter_mut().zip(&m).for_each(|(s, v)| *s += v / 3.0);
        }
        let mut acted = vec![0.0f32; 16 * 4];
        p.mean_actions(&w, 16, &mut acted).unwrap();
        assert!(gap(&acted, &averaged) < 1e-5, "the policy acts as the members' mean");

        let dir = std::env::temp_dir().join(format!("bootfly-ensemble-trainer-{}", std::process::id()));
        t.save(&dir).unwrap();
        let mut back = StudentTrainer::load(&dir, &device, 2, 1.0, 0.0).unwrap();
        assert_eq!(back.policy().unwrap().actor().ensemble_size(), 3);
        assert_eq!(t.step(&w, &l, 16, 1e-3).unwrap(), back.step(&w, &l, 16, 1e-3).unwrap());
        std::fs::remove_dir_all(&dir).unwrap();

        let aux = StudentTrainer::new(&cfg, 1, &device, 1, 1.0, 0.5);
        assert!(matches!(aux, Err(LearnerError::Config { key: "il.aux_weight", .. })));
    }

    /// With the auxiliary loss on, labels are action ‖ odometry targets: both losses fall, the
    /// deployed policy is the actor alone, and a checkpoint restores the head with the student.
    #[test]
    fn the_auxiliary_head_learns_and_round_trips() {
        let h = 4;
        let cfg = small_student(h, vec![32]);
        let rows = 16;
        let lw = aux_target::label_dim(true);
        let mut rng = Rng::new(8);
        let mut data = FrameDataset::new(32, lw, -1.0);
        for _ in 0..rows {
            let frame: Vec<f32> = (0..32).map(|_| rng.uniform() as f32).collect();
            let label: Vec<f32> = (0..lw).map(|_| rng.range(-0.8, 0.8) as f32).collect();
            data.push(&frame, &label, None);
        }
        let idx: Vec<usize> = (0..rows).collect();
        let (mut w, mut l) = (Vec::new(), Vec::new());
        data.gather_windows(&idx, h, &mut w);
        data.gather_labels(&idx, &mut l);

        let device = Device::flex();
        let mut t = StudentTrainer::new(&cfg, 1, &device, 2, 1.0, 0.5).unwrap();
        assert_eq!(t.label_dim(), lw);
        t.fit_normalizer(&data, &idx, h).unwrap();
        assert!(t.step(&w, &l[..rows * 4], rows, 1e-3).is_err(), "action-only labels are refused");
        let first = t.step(&w, &l, rows, 3e-3).unwrap();
        let mut last = first;
        for _ in 0..300 {
            last = t.step(&w, &l, rows, 3e-3).unwrap();
        }
        let (a0, x0) = (first.action, first.aux.expect("aux loss reported"));
        let (a1, x1) = (last.action, last.aux.unwrap());
        assert!(a1 < 0.1 * a0 && x1 < 0.2 * x0, "action {a0} → {a1}, aux {x0} → {x1}");
        assert_eq!(t.policy().unwrap().config(), &cfg, "the deployed student has no extra head");

        let dir = std::env::temp_dir().join(format!("bootfly-aux-trainer-{}", std::process::id()));
        t.save(&dir).unwrap();
        assert!(dir.join(AUX_FILE).is_file());
        let mut back = StudentTrainer::load(&dir, &device, 2, 1.0, 0.5).unwrap();
        for _ in 0..2 {
            // The second step's loss also depends on the restored Adam moments.
            assert_eq!(t.step(&w, &l, rows, 1e-3).unwrap(), back.step(&w, &l, rows, 1e-3).unwrap());
        }
        assert_eq!(StudentTrainer::load(&dir, &device, 2, 1.0, 0.0).unwrap().label_dim(), 4);
        std::fs::remove_file(dir.join(AUX_FILE)).unwrap();
        assert!(StudentTrainer::load(&dir, &device, 2, 1.0, 0.5).is_err(), "a missing head is an error");
        std::fs::remove_dir_all(&dir).unwrap();

        let mlp = ActorConfig::teacher(34);
        assert!(StudentTrainer::new(&mlp, 1, &device, 1, 1.0, 0.5).is_err(), "needs a TCN body");
    }
}
