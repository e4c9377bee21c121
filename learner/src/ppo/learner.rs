//! The PPO learner: owns actor, critic, their optimisers and normalisers, and turns rollout
//! batches into parameter updates.

use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use policy::burn;
use policy::{Actor, ActorConfig, Critic, CriticConfig, Policy, RunningNorm};
use serde::{Deserialize, Serialize};
use sim::Rng;

use crate::error::LearnerError;
use crate::gae::{GaeInput, gae};
use crate::ppo::config::{PpoConfig, PpoHyper};
use crate::ppo::grad::clip_global_norm;
use crate::ppo::minibatch::{Minibatch, ShardSpec, minibatch_grads};
use crate::reward_norm::RewardNorm;
use crate::rollout::RolloutBatch;

/// Rows per critic forward when evaluating values for a whole batch (bounds peak memory).
const VALUE_CHUNK: usize = 8192;

/// What one update did, CleanRL metric names in comments.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// losses/policy_loss
    pub policy_loss: f32,
    /// losses/value_loss
    pub value_loss: f32,
    /// losses/entropy
    pub entropy: f32,
    /// losses/approx_kl
    pub approx_kl: f32,
    /// losses/clipfrac
    pub clip_frac: f32,
    /// losses/explained_variance
    pub explained_variance: f32,
    pub actor_grad_norm: f32,
    pub critic_grad_norm: f32,
    /// Divisor applied to rewards (1 without reward normalisation).
    pub reward_scale: f32,
    pub epochs_run: usize,
    pub minibatch_steps: usize,
    pub mean_value: f32,
    pub mean_return_target: f32,
    pub action_std: f32,
}

/// Everything PPO trains, and how.
pub struct PpoLearner {
    config: PpoConfig,
    pub hyper: PpoHyper,
    actor_cfg: ActorConfig,
    critic_cfg: CriticConfig,
    pub(crate) actor: Actor,
    pub(crate) critic: Critic,
    pub(crate) opt_actor: ModuleOptimizer,
    pub(crate) opt_critic: ModuleOptimizer,
    pub(crate) actor_norm: RunningNorm,
    pub(crate) critic_norm: RunningNorm,
    pub(crate) reward_norm: Option<RewardNorm>,
    pub(crate) rng: Rng,
    device: Device,
    infer_device: Device,
    pub(crate) version: u64,
    n_envs: usize,
    scratch: Scratch,
}

#[derive(Default)]
struct Scratch {
    rewards: Vec<f32>,
    values: Vec<f32>,
    final_values: Vec<f32>,
    last_values: Vec<f32>,
    adv: Vec<f32>,
    ret: Vec<f32>,
    perm: Vec<usize>,
}

fn adam(cfg: &PpoConfig) -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(cfg.adam_eps).init()
}

fn gather(src: &[f32], dim: usize, idx: &[usize]) -> Vec<f32> {
    let mut out = Vec::with_capacity(idx.len() * dim);
    for &i in idx {
        out.extend_from_slice(&src[i * dim..(i + 1) * dim]);
    }
    out
}

fn tensor2(v: Vec<f32>, rows: usize, cols: usize, d: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, [rows, cols]), d)
}

impl PpoLearner {
    /// Fresh networks from `seed`. `device` is the plain device; the learner trains on
    /// `device.autodiff()`.
    pub fn new(
        config: PpoConfig,
        actor_cfg: ActorConfig,
        critic_cfg: CriticConfig,
        n_envs: usize,
        seed: u64,
        device: &Device,
    ) -> Result<Self, LearnerError> {
        let mut rng = Rng::derive(seed, 0x0a17_0001);
        let actor = Actor::new(&actor_cfg, &mut rng, device)?;
        let critic = Critic::new(&critic_cfg, &mut rng, device)?;
        let policy = Policy::from_parts(actor_cfg.clone(), actor, RunningNorm::new(actor_cfg.obs_dim()))?;
        Self::from_policy(config, &policy, critic_cfg, critic, n_envs, seed, device)
    }

    /// Start from a trained policy — its actor, log-std and observation normaliser (a DAgger student
    /// to fine-tune, a teacher to train on, a checkpoint to resume) — and the given critic.
    pub fn from_policy(
        config: PpoConfig,
        policy: &Policy,
        critic_cfg: CriticConfig,
        critic: Critic,
        n_envs: usize,
        seed: u64,
        device: &Device,
    ) -> Result<Self, LearnerError> {
        config.validate()?;
        let actor_cfg = policy.config().clone();
        let actor = policy.actor().clone();
        let actor_norm = policy.obs_norm().clone();
        let train_device = device.clone().autodiff();
        let infer_device = device.clone().inner();
        let reward_norm =
            config.normalize_reward.then(|| RewardNorm::new(n_envs, config.gamma, config.reward_clip));
        Ok(Self {
            hyper: config.initial_hyper(),
            opt_actor: adam(&config),
            opt_critic: adam(&config),
            critic_norm: RunningNorm::new(critic_cfg.obs_dim()),
            // Through the plain device first: `train()` on modules that already track gradients
            // panics in burn 0.22, and callers may hand in either kind.
            actor: actor.valid().to_device(&train_device).train(),
            critic: critic.valid().to_device(&train_device).train(),
            config,
            actor_cfg,
            critic_cfg,
            actor_norm,
            reward_norm,
            rng: Rng::derive(seed, 0x0a17_0002),
            device: train_device,
            infer_device,
            version: 0,
            n_envs,
            scratch: Scratch::default(),
        })
    }

    pub fn config(&self) -> &PpoConfig {
        &self.config
    }

    pub fn actor_config(&self) -> &ActorConfig {
        &self.actor_cfg
    }

    /// How published policies act deterministically; no effect on training, so a resumed run
    /// may change it.
    pub fn set_deterministic(&mut self, mode: policy::DeterministicAction) {
        self.actor_cfg.deterministic = mode;
    }

    pub fn critic_config(&self) -> &CriticConfig {
        &self.critic_cfg
    }

    /// Completed updates; the version of the policy [`policy`](Self::policy) returns.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Envs per batch the reward normaliser tracks.
    pub fn n_envs(&self) -> usize {
        self.n_envs
    }

    pub fn actor(&self) -> &Actor {
        &self.actor
    }

    pub fn critic(&self) -> &Critic {
        &self.critic
    }

    pub fn actor_norm(&self) -> &RunningNorm {
        &self.actor_norm
    }

    pub fn actor_norm_mut(&mut self) -> &mut RunningNorm {
        &mut self.actor_norm
    }

    pub fn critic_norm(&self) -> &RunningNorm {
        &self.critic_norm
    }

    pub fn critic_norm_mut(&mut self) -> &mut RunningNorm {
        &mut self.critic_norm
    }

    /// Replace the actor's log-std (Phase III starts from a small exploration noise).
    pub fn set_log_std(&mut self, values: &[f32]) -> Result<(), LearnerError> {
        self.actor = self.actor.clone().with_log_std(values)?;
        Ok(())
    }

    /// The current behaviour policy, detached for inference.
    pub fn policy(&self) -> Result<Policy, LearnerError> {
        Ok(Policy::from_parts(self.actor_cfg.clone(), self.actor.clone(), self.actor_norm.clone())?)
    }

    /// Merge the raw observations of a batch into both normalisers (call before training on
    /// the first batch to warm them up; [`update`](Self::update) does it after optimising).
    pub fn update_normalizers(&mut self, batch: &RolloutBatch) -> Result<(), LearnerError> {
        if self.actor_cfg.normalize_obs {
            self.actor_norm.update(&batch.actor_obs, batch.len())?;
        }
        if self.critic_cfg.normalize_obs {
            self.critic_norm.update(&batch.critic_obs, batch.len())?;
        }
        Ok(())
    }

    fn normalized_critic(&self, raw: &[f32]) -> Result<Vec<f32>, LearnerError> {
        Ok(if self.critic_cfg.normalize_obs { self.critic_norm.normalize(raw)? } else { raw.to_vec() })
    }

    /// Critic values of raw privileged observations, without autodiff.
    pub fn values(&self, raw: &[f32], out: &mut Vec<f32>) -> Result<(), LearnerError> {
        let d = self.critic_cfg.obs_dim();
        out.clear();
        if raw.is_empty() {
            return Ok(());
        }
        if !raw.len().is_multiple_of(d) {
            return Err(LearnerError::Batch(format!(
                "critic input of {} floats is not a multiple of {d}",
                raw.len()
            )));
        }
        let critic = self.critic.valid();
        for chunk in raw.chunks(VALUE_CHUNK * d) {
            let rows = chunk.len() / d;
            let x = tensor2(self.normalized_critic(chunk)?, rows, d, &self.infer_device);
            let v = critic.value(x).into_data();
            out.extend_from_slice(
                v.as_slice::<f32>().map_err(|e| LearnerError::Batch(format!("values: {e:?}")))?,
            );
        }
        Ok(())
    }

    fn check_batch(&self, batch: &RolloutBatch) -> Result<(), LearnerError> {
        batch.validate()?;
        let want = (self.actor_cfg.obs_dim(), self.critic_cfg.obs_dim(), self.actor_cfg.action_dim);
        let got = (batch.actor_obs_dim, batch.critic_obs_dim, batch.action_dim);
        if want != got {
            return Err(LearnerError::Batch(format!(
                "batch dims (actor obs, critic obs, action) {got:?}, learner expects {want:?}"
            )));
        }
        Ok(())
    }

    /// One PPO update on `batch`: values, GAE, `epochs × minibatches` gradient steps, then the
    /// normalisers absorb the batch and the version advances.
    pub fn update(&mut self, batch: &RolloutBatch) -> Result<UpdateStats, LearnerError> {
        self.check_batch(batch)?;
        let n = batch.len();
        let mut sc = std::mem::take(&mut self.scratch);
        let result = self.update_inner(batch, n, &mut sc);
        self.scratch = sc;
        result
    }

    fn update_inner(
        &mut self,
        batch: &RolloutBatch,
        n: usize,
        sc: &mut Scratch,
    ) -> Result<UpdateStats, LearnerError> {
        let mut stats = UpdateStats::default();
        // 1. Rewards in the units the critic learns.
        match &mut self.reward_norm {
            Some(rn) => {
                rn.apply(batch, &mut sc.rewards)?;
                stats.reward_scale = rn.scale();
            }
            None => {
                sc.rewards.clone_from(&batch.rewards);
                stats.reward_scale = 1.0;
            }
        }
        // 2. Values with the critic as it is now (the behaviour-time critic, in sync PPO).
        self.values(&batch.critic_obs, &mut sc.values)?;
        self.values(&batch.last_critic_obs, &mut sc.last_values)?;
        let mut finals = Vec::new();
        self.values(&batch.final_critic_obs, &mut finals)?;
        sc.final_values.clear();
        sc.final_values.resize(n, 0.0);
        for (&i, &v) in batch.final_index.iter().zip(&finals) {
            sc.final_values[i as usize] = v;
        }
        // 3. Advantages and value targets.
        sc.adv.resize(n, 0.0);
        sc.ret.resize(n, 0.0);
        gae(
            &GaeInput {
                t_len: batch.t_len,
                n_envs: batch.n_envs,
                rewards: &sc.rewards,
                values: &sc.values,
                terminated: &batch.terminated,
                truncated: &batch.truncated,
                final_values: &sc.final_values,
                last_values: &sc.last_values,
            },
            self.config.gamma,
            self.config.gae_lambda,
            &mut sc.adv,
            &mut sc.ret,
        )?;
        stats.explained_variance = explained_variance(&sc.values, &sc.ret);
        stats.mean_value = mean(&sc.values);
        stats.mean_return_target = mean(&sc.ret);

        // 4. Optimise. Inputs are normalised with the statistics the behaviour policy used.
        let da = self.actor_cfg.obs_dim();
        let dc = self.critic_cfg.obs_dim();
        let na = self.actor_cfg.action_dim;
        let mut a_obs = Vec::new();
        self.actor_cfg.network_input_into(&self.actor_norm, &batch.actor_obs, &mut a_obs)?;
        let c_obs = self.normalized_critic(&batch.critic_obs)?;
        let hyper = self.hyper.clone();
        let spec = ShardSpec {
            da,
            dc,
            na,
            clip: hyper.clip,
            clip_value: self.config.clip_value_loss.then_some(hyper.clip),
            ent_coef: hyper.ent_coef,
            vf_coef: self.config.vf_coef,
            train_actor: hyper.train_actor,
        };
        let mb_size = (n / self.config.minibatches).max(1);
        sc.perm.clear();
        sc.perm.extend(0..n);

        let mut actor = self.actor.clone();
        let mut critic = self.critic.clone();
        let mut sums = [0.0f64; 7];
        let mut count = 0usize;
        for _epoch in 0..self.config.epochs {
            shuffle(&mut sc.perm, &mut self.rng);
            let mut epoch_kl = 0.0f64;
            let mut epoch_mbs = 0usize;
            let n_mb = (n / mb_size).max(1);
            for k in 0..n_mb {
                // The remainder of an uneven split joins the last minibatch.
                let end = if k + 1 == n_mb { n } else { (k + 1) * mb_size };
                let idx = &sc.perm[k * mb_size..end];
                let mut adv: Vec<f32> = idx.iter().map(|&i| sc.adv[i]).collect();
                if self.config.norm_adv && idx.len() > 1 {
                    normalize_in_place(&mut adv);
                }
                let mb = Minibatch {
                    rows: idx.len(),
                    a_obs: if hyper.train_actor { gather(&a_obs, da, idx) } else { Vec::new() },
                    c_obs: gather(&c_obs, dc, idx),
                    actions: if hyper.train_actor { gather(&batch.actions, na, idx) } else { Vec::new() },
                    old_logp: idx.iter().map(|&i| batch.logp[i]).collect(),
                    adv,
                    ret: idx.iter().map(|&i| sc.ret[i]).collect(),
                    old_v: idx.iter().map(|&i| sc.values[i]).collect(),
                };
                let g = minibatch_grads(&actor, &critic, &mb, &spec, self.config.threads, &self.device);
                let mut mb_stats = [0.0f64; 7];
                mb_stats[..5].copy_from_slice(&g.stats);
                let mut gc = g.critic;
                mb_stats[6] = clip_global_norm(&critic, &mut gc, self.config.max_grad_norm) as f64;
                critic = self.opt_critic.step(hyper.lr_critic, critic, gc);
                if let Some(mut ga) = g.actor {
                    mb_stats[5] = clip_global_norm(&actor, &mut ga, self.config.max_grad_norm) as f64;
                    actor = self.opt_actor.step(hyper.lr_actor, actor, ga);
                }
                for (s, v) in sums.iter_mut().zip(mb_stats) {
                    *s += v;
                }
                count += 1;
                epoch_kl += mb_stats[3];
                epoch_mbs += 1;
            }
            stats.epochs_run += 1;
            if let Some(target) = self.config.target_kl
                && hyper.train_actor
                && epoch_kl / epoch_mbs as f64 > target as f64
            {
                break;
            }
        }
        if !hyper.train_actor {
            // A frozen actor keeps the same parameter tensors update after update, and burn's
            // autodiff bookkeeping of what is derived from them grows with every iteration (the
            // teacher's critic warm-up measured 0.3 s → 11 s per update in 34 iterations); new
            // leaves with the same ids, as an optimiser step makes, start it afresh.
            actor = actor.valid().to_device(&self.device).train();
        }
        self.actor = actor;
        self.critic = critic;
        let c = count.max(1) as f64;
        stats.policy_loss = (sums[0] / c) as f32;
        stats.value_loss = (sums[1] / c) as f32;
        stats.entropy = (sums[2] / c) as f32;
        stats.approx_kl = (sums[3] / c) as f32;
        stats.clip_frac = (sums[4] / c) as f32;
        stats.actor_grad_norm = (sums[5] / c) as f32;
        stats.critic_grad_norm = (sums[6] / c) as f32;
        stats.minibatch_steps = count;
        let ls = self.policy()?.log_std().to_vec();
        stats.action_std = ls.iter().map(|l| l.exp()).sum::<f32>() / ls.len().max(1) as f32;

        // 5. The next behaviour policy normalises with statistics that include this batch.
        self.update_normalizers(batch)?;
        self.version += 1;
        Ok(stats)
    }
}

/// Fisher–Yates with bootfly's RNG, so minibatch order is part of the seeded run.
fn shuffle(v: &mut [usize], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.below(i as u64 + 1) as usize;
        v.swap(i, j);
    }
}

fn mean(v: &[f32]) -> f32 {
    (v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64) as f32
}

/// `(x - mean) / (std + 1e-8)` with the unbiased std, as CleanRL (torch's `.std()`).
fn normalize_in_place(v: &mut [f32]) {
    let n = v.len() as f64;
    let m = v.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = v.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / (n - 1.0);
    let s = var.sqrt() + 1e-8;
    v.iter_mut().for_each(|x| *x = ((*x as f64 - m) / s) as f32);
}

/// `1 - Var(R - V) / Var(R)` (NaN-free: 0 when the targets are constant).
fn explained_variance(values: &[f32], returns: &[f32]) -> f32 {
    let n = returns.len().max(1) as f64;
    let var = |it: &mut dyn Iterator<Item = f64>| {
        let xs: Vec<f64> = it.collect();
        let m = xs.iter().sum::<f64>() / n;
        xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n
    };
    let vr = var(&mut returns.iter().map(|&r| r as f64));
    if vr <= 0.0 {
        return 0.0;
    }
    let vd = var(&mut returns.iter().zip(values).map(|(&r, &v)| (r - v) as f64));
    (1.0 - vd / vr) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shuffle_is_a_seeded_permutation() {
        let mut a: Vec<usize> = (0..100).collect();
        let mut b = a.clone();
        shuffle(&mut a, &mut Rng::new(1));
        shuffle(&mut b, &mut Rng::new(1));
        assert_eq!(a, b);
        let mut s = a.clone();
        s.sort();
        assert_eq!(s, (0..100).collect::<Vec<_>>());
        assert_ne!(a, s);
    }

    #[test]
    fn advantage_normalisation_and_explained_variance() {
        let mut v = vec![1.0f32, 2.0, 3.0, 4.0];
        normalize_in_place(&mut v);
        let m: f32 = v.iter().sum::<f32>() / 4.0;
        let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f32>() / 3.0).sqrt();
        assert!(m.abs() < 1e-6 && (s - 1.0).abs() < 1e-5);
        assert_eq!(explained_variance(&[1.0, 2.0], &[1.0, 2.0]), 1.0);
        assert_eq!(explained_variance(&[0.0, 0.0], &[1.0, 1.0]), 0.0);
        assert!(explained_variance(&[0.0, 0.0], &[1.0, 3.0]).abs() < 1e-6);
    }
}
