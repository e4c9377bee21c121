//! A plain multi-layer perceptron: the teacher actor, the critics and the student's head.

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::{Device, Tensor};
use sim::Rng;

use crate::activation::Activation;
use crate::init;

/// `d_in → hidden[0] → … → hidden[n-1] → d_out`, activation after every hidden layer, none after
/// the output layer (heads add their own squashing).
#[derive(Module, Debug)]
pub struct Mlp {
    pub layers: Vec<Linear>,
    #[module(skip)]
    pub activation: Activation,
}

impl Mlp {
    /// Orthogonal init: `√2` on hidden layers, `head_gain` on the output layer, zero biases.
    pub fn new(
        d_in: usize,
        hidden: &[usize],
        d_out: usize,
        activation: Activation,
        head_gain: f64,
        rng: &mut Rng,
        device: &Device,
    ) -> Self {
        let mut layers = Vec::with_capacity(hidden.len() + 1);
        let mut prev = d_in;
        for &h in hidden {
            layers.push(init::linear(prev, h, init::HIDDEN_GAIN, rng, device));
            prev = h;
        }
        layers.push(init::linear(prev, d_out, head_gain, rng, device));
        Self { layers, activation }
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        let mut h = x;
        for (i, layer) in self.layers.iter().enumerate() {
            h = layer.forward(h);
            if i < last {
                h = self.activation.apply(h);
            }
        }
        h
    }

    pub fn d_in(&self) -> usize {
        self.layers[0].weight.dims()[0]
    }

    pub fn d_out(&self) -> usize {
        self.layers[self.layers.len() - 1].weight.dims()[1]
    }
}
