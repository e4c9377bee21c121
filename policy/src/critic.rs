//! The value function. In phases I and III it sees the privileged state (asymmetric critic in III).

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};
use sim::Rng;

use crate::error::PolicyError;
use crate::init;
use crate::net::{Net, NetConfig};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CriticConfig {
    pub net: NetConfig,
    pub normalize_obs: bool,
}

impl CriticConfig {
    /// The paper's critic: MLP 2×256 → 1 on the privileged state.
    pub fn privileged(obs_dim: usize) -> Self {
        Self { net: NetConfig::mlp(obs_dim), normalize_obs: true }
    }

    pub fn obs_dim(&self) -> usize {
        self.net.input_dim()
    }
}

#[derive(Module, Debug)]
pub struct Critic {
    pub net: Net,
}

impl Critic {
    pub fn new(cfg: &CriticConfig, rng: &mut Rng, device: &Device) -> Result<Self, PolicyError> {
        Ok(Self { net: Net::new(&cfg.net, 1, init::VALUE_HEAD_GAIN, rng, device)? })
    }

    /// `[B, obs_dim]` (normalised) → `[B]`.
    pub fn value(&self, obs: Tensor<2>) -> Tensor<1> {
        self.net.forward(obs).squeeze_dim(1)
    }
}
