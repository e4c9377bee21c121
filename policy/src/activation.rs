//! Hidden-layer activations, chosen in config rather than hard-wired per network.

use burn::tensor::Tensor;
use burn::tensor::activation;
use serde::{Deserialize, Serialize};

/// A pointwise activation for hidden layers.
///
/// CleanRL's continuous-control PPO uses `tanh`; bootfly defaults to ReLU because burn's flex
/// backend evaluates tanh/ELU elementwise through libm, ~3× the cost of the whole PPO update
/// with ReLU at these sizes (`learner/benches/ppo.rs`). Tanh and ELU stay available.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    Tanh,
    #[default]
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
