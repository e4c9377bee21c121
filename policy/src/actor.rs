//! The Gaussian actor: a network body whose tanh-squashed output is the action mean, plus a
//! learned, state-independent log-std.

use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use sim::Rng;

use crate::deterministic::DeterministicAction;
use crate::error::PolicyError;
use crate::init;
use crate::net::{Net, NetConfig};
use crate::normalizer::RunningNorm;

/// Everything needed to rebuild an actor's architecture.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorConfig {
    pub net: NetConfig,
    /// 4 for collective thrust + body rates.
    pub action_dim: usize,
    /// Initial log-std (CleanRL: 0). Fine-tuning starts small so exploration does not wreck a
    /// pretrained policy (DESIGN §8).
    pub init_log_std: f32,
    /// Normalise observations with running statistics before the network.
    pub normalize_obs: bool,
    /// The deterministic action of evaluation and imitation labels (files and configs written
    /// before it existed read as `mean`).
    #[serde(default)]
    pub deterministic: DeterministicAction,
    /// Input features the network never sees: their (normalised) value is 0 before the network,
    /// in training and in inference alike. Used for a teacher without its last action (the
    /// paper's teacher state has none), an input a corner student cannot observe. Empty in files
    /// written before it existed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub blind_inputs: Vec<usize>,
    /// K independently initialised networks of the same body whose tanh outputs are averaged
    /// into the action mean (one log-std for all). Imitation fits every member to the labels on
    /// its own, so their errors decorrelate and the mean's shrink; PPO then tunes the mean.
    /// 1 (a single network) in files written before it existed.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub ensemble: usize,
}

fn one() -> usize {
    1
}

fn is_one(k: &usize) -> bool {
    *k == 1
}

impl ActorConfig {
    /// The paper's teacher: MLP 2×256 on the privileged state. PPO learns its σ with the
    /// simulator's clamp in the loop, so it acts deterministically at its executed mean.
    pub fn teacher(obs_dim: usize) -> Self {
        Self {
            net: NetConfig::mlp(obs_dim),
            action_dim: 4,
            init_log_std: 0.0,
            normalize_obs: true,
            deterministic: DeterministicAction::ExecutedMean,
            blind_inputs: Vec::new(),
            ensemble: 1,
        }
    }

    /// The paper's corner student: TCN over `history` frames of 32 corner coordinates.
    pub fn student_corners(history: usize) -> Self {
        Self {
            net: NetConfig::tcn_corners(history),
            action_dim: 4,
            init_log_std: 0.0,
            normalize_obs: true,
            deterministic: DeterministicAction::Mean,
            blind_inputs: Vec::new(),
            ensemble: 1,
        }
    }

    pub fn obs_dim(&self) -> usize {
        self.net.input_dim()
    }

    /// The network's input for `raw` rows of `obs_dim` features, into `out`: normalised by `norm`
    /// when configured, blind features set to 0.
    pub fn network_input_into(
        &self,
        norm: &RunningNorm,
        raw: &[f32],
        out: &mut Vec<f32>,
    ) -> Result<(), PolicyError> {
        out.resize(raw.len(), 0.0);
        if self.normalize_obs {
            norm.normalize_into(raw, out)?;
        } else {
            out.copy_from_slice(raw);
        }
        if !self.blind_inputs.is_empty() {
            for row in out.chunks_exact_mut(self.obs_dim()) {
                self.blind_inputs.iter().for_each(|&i| row[i] = 0.0);
            }
        }
        Ok(())
    }

    pub fn validate(&self) -> Result<(), PolicyError> {
        if let Some(&i) = self.blind_inputs.iter().find(|&&i| i >= self.obs_dim()) {
            return Err(PolicyError::Config {
                key: "actor.blind_inputs",
                reason: format!("index {i} is outside the {}-feature input", self.obs_dim()),
            });
        }
        if self.ensemble == 0 {
            return Err(PolicyError::Config { key: "actor.ensemble", reason: "must be ≥ 1".into() });
        }
        if self.action_dim == 0 {
            return Err(PolicyError::Config { key: "actor.action_dim", reason: "must be ≥ 1".into() });
        }
        if !self.init_log_std.is_finite() {
            return Err(PolicyError::Config { key: "actor.init_log_std", reason: "must be finite".into() });
        }
        self.net.validate()
    }
}

#[derive(Module, Debug)]
pub struct Actor {
    /// The network (the first member of an ensemble).
    pub net: Net,
    pub log_std: Param<Tensor<1>>,
    /// Members 2..=K of an ensemble ([`ActorConfig::ensemble`]); empty for one network, so a
    /// single actor's weights keep the names they had before ensembles existed.
    pub members: Vec<Net>,
}

impl Actor {
    pub fn new(cfg: &ActorConfig, rng: &mut Rng, device: &Device) -> Result<Self, PolicyError> {
        cfg.validate()?;
        let net = Net::new(&cfg.net, cfg.action_dim, init::POLICY_HEAD_GAIN, rng, device)?;
        let log_std = init::param(Tensor::full([cfg.action_dim], cfg.init_log_std, device), rng);
        // Drawn after the first member and the log-std, so a one-network actor is initialised
        // exactly as before.
        let members = (1..cfg.ensemble)
            .map(|_| Net::new(&cfg.net, cfg.action_dim, init::POLICY_HEAD_GAIN, rng, device))
            .collect::<Result<_, _>>()?;
        Ok(Self { net, log_std, members })
    }

    /// How many networks are averaged (1 without an ensemble).
    pub fn ensemble_size(&self) -> usize {
        1 + self.members.len()
    }

    /// Action mean in [-1, 1]: `[B, obs_dim]` (normalised) → `[B, action_dim]`; an ensemble's
    /// is the mean of its members' squashed outputs.
    pub fn mean(&self, obs: Tensor<2>) -> Tensor<2> {
        let first = self.net.forward(obs.clone()).tanh();
        if self.members.is_empty() {
            return first;
        }
        let k = self.ensemble_size() as f64;
        self.members.iter().fold(first, |sum, m| sum + m.forward(obs.clone()).tanh()).div_scalar(k)
    }

    /// Every member's own action mean and the TCN embedding behind it (`None` for an MLP body),
    /// first member first: imitation fits each member separately.
    pub fn member_means_and_embeddings(&self, obs: Tensor<2>) -> Vec<(Tensor<2>, Option<Tensor<2>>)> {
        std::iter::once(&self.net)
            .chain(&self.members)
            .map(|net| {
                let (out, embed) = net.forward_with_embedding(obs.clone());
                (out.tanh(), embed)
            })
            .collect()
    }

    pub fn log_std(&self) -> Tensor<1> {
        self.log_std.val()
    }

    /// Replace the log-std (keeping its parameter id, so optimiser state stays attached).
    pub fn with_log_std(mut self, values: &[f32]) -> Result<Self, PolicyError> {
        let n = self.log_std.dims()[0];
        PolicyError::check_len("log_std", n, values.len())?;
        let data = TensorData::new(values.to_vec(), [n]);
        self.log_std = self.log_std.map(|old| {
            let require_grad = old.is_require_grad();
            Tensor::from_data(data, &old.device()).set_require_grad(require_grad)
        });
        Ok(self)
    }
}
