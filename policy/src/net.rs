//! Network bodies shared by actors and critics: an MLP on flat features, or the TCN student.

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};
use sim::Rng;

use crate::activation::Activation;
use crate::error::PolicyError;
use crate::mlp::Mlp;
use crate::tcn::{TcnConfig, TcnEncoder};

/// Which body a network has. Serialised with the weights, so a loader knows what to build.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum NetConfig {
    /// Flat input → MLP (teacher actor, critics).
    Mlp { input_dim: usize, hidden: Vec<usize>, activation: Activation },
    /// H-frame history → TCN embedding → MLP (student).
    Tcn { tcn: TcnConfig, hidden: Vec<usize>, activation: Activation },
}

impl NetConfig {
    /// The paper's teacher / critic body: `input_dim → 256 → 256`. ReLU rather than CleanRL's
    /// tanh: burn's CPU tanh is a scalar libm call and made PPO updates 3× slower (measured).
    pub fn mlp(input_dim: usize) -> Self {
        NetConfig::Mlp { input_dim, hidden: vec![256, 256], activation: Activation::Relu }
    }

    /// The student body: 3-layer TCN over H corner frames ([`TcnConfig::corners`]) → 128 →
    /// 2-layer MLP.
    pub fn tcn_corners(history: usize) -> Self {
        NetConfig::Tcn {
            tcn: TcnConfig::corners(history),
            hidden: vec![256, 256],
            activation: Activation::Relu,
        }
    }

    /// Width of the flat observation this body consumes.
    pub fn input_dim(&self) -> usize {
        match self {
            NetConfig::Mlp { input_dim, .. } => *input_dim,
            NetConfig::Tcn { tcn, .. } => tcn.input_dim(),
        }
    }

    pub fn validate(&self) -> Result<(), PolicyError> {
        match self {
            NetConfig::Mlp { input_dim, hidden, .. } => {
                if *input_dim == 0 || hidden.contains(&0) {
                    return Err(PolicyError::Config {
                        key: "net.mlp",
                        reason: "input and hidden widths must be ≥ 1".into(),
                    });
                }
                Ok(())
            }
            NetConfig::Tcn { tcn, hidden, .. } => {
                if hidden.contains(&0) {
                    return Err(PolicyError::Config {
                        key: "net.hidden",
                        reason: "hidden widths must be ≥ 1".into(),
                    });
                }
                tcn.validate()
            }
        }
    }
}

/// The TCN encoder and the MLP on its embedding.
#[derive(Module, Debug)]
pub struct TcnNet {
    pub encoder: TcnEncoder,
    pub head: Mlp,
}

/// A network body with its output layer (`d_out` wide, no squashing).
#[derive(Module, Debug)]
pub enum Net {
    Mlp(Mlp),
    Tcn(TcnNet),
}

impl Net {
    pub fn new(
        cfg: &NetConfig,
        d_out: usize,
        head_gain: f64,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Self, PolicyError> {
        cfg.validate()?;
        Ok(match cfg {
            NetConfig::Mlp { input_dim, hidden, activation } => {
                Net::Mlp(Mlp::new(*input_dim, hidden, d_out, *activation, head_gain, rng, device))
            }
            NetConfig::Tcn { tcn, hidden, activation } => {
                let encoder = TcnEncoder::new(tcn, rng, device)?;
                let head = Mlp::new(tcn.output_dim(), hidden, d_out, *activation, head_gain, rng, device);
                Net::Tcn(TcnNet { encoder, head })
            }
        })
    }

    /// `[B, input_dim]` → `[B, d_out]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.forward_with_embedding(x).0
    }

    /// [`forward`](Self::forward) and, for a TCN body, the encoder's embedding it was computed
    /// from (`[B, embed · streams]`), for losses that shape the embedding itself.
    pub fn forward_with_embedding(&self, x: Tensor<2>) -> (Tensor<2>, Option<Tensor<2>>) {
        match self {
            Net::Mlp(m) => (m.forward(x), None),
            Net::Tcn(t) => {
                let e = t.encoder.forward(x);
                (t.head.forward(e.clone()), Some(e))
            }
        }
    }
}
