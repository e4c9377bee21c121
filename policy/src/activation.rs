//! Hidden-layer activations, chosen in config rather than hard-wired per network.

use burn::tensor::Tensor;
use burn::tensor::activation;
use serde::{Deserialize, Serialize};

/// A pointwise activation for hidden layers.
///
/// CleanRL's continuous-control PPO uses `tanh`; ReLU/ELU are kept for the TCN and for experiments.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    #[default]
    Tanh,
    Relu,
    Elu,
}

impl Activation {
    pub fn apply<const D: usize>(self, x: Tensor<D>) -> Tensor<D> {
        match self {
            Activation::Tanh => x.tanh(),
            Activation::Relu => activation::relu(x),
            Activation::Elu => activation::elu(x, 1.0),
        }
    }
}
