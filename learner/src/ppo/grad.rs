//! Global gradient-norm clipping (`torch.nn.utils.clip_grad_norm_` over a whole network).
//!
//! burn's built-in clipping works per parameter tensor; PPO implementations clip the norm of
//! the concatenation of all gradients, which keeps the update direction intact.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;
use policy::burn;

struct SumSquares<'a> {
    grads: &'a GradientsParams,
    acc: Option<Tensor<1>>,
}

impl ModuleVisitor for SumSquares<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let s = g.square().sum();
            self.acc = Some(match self.acc.take() {
                Some(a) => a + s,
                None => s,
            });
        }
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    coef: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.coef));
        }
    }
}

/// The global L2 norm of `module`'s gradients in `grads`.
pub fn global_norm<M: Module>(module: &M, grads: &GradientsParams) -> f32 {
    let mut v = SumSquares { grads, acc: None };
    module.visit(&mut v);
    v.acc.map_or(0.0, |a| a.sqrt().into_scalar::<f32>())
}

/// Scale `grads` so their global norm is at most `max_norm`; returns the norm before clipping.
pub fn clip_global_norm<M: Module>(module: &M, grads: &mut GradientsParams, max_norm: f32) -> f32 {
    let norm = global_norm(module, grads);
    // Same epsilon as torch, so tiny gradients are left alone.
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        module.visit(&mut Scale { grads, coef });
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};
    use policy::{Net, NetConfig};
    use sim::Rng;

    #[test]
    fn clips_to_the_global_norm() {
        let d = Device::flex().autodiff();
        let net = Net::new(&NetConfig::mlp(3), 2, 1.0, &mut Rng::new(1), &d).unwrap();
        let x = Tensor::<2>::from_data(TensorData::new(vec![1.0f32; 12], [4, 3]), &d);
        let loss = net.forward(x).sum().mul_scalar(100.0);
        let mut grads = GradientsParams::from_grads(loss.backward(), &net);
        let before = global_norm(&net, &grads);
        assert!(before > 1.0, "{before}");
        let reported = clip_global_norm(&net, &mut grads, 0.5);
        assert_eq!(reported, before);
        let after = global_norm(&net, &grads);
        assert!((after - 0.5).abs() < 1e-4, "{after}");
        // Under the limit: untouched.
        let again = clip_global_norm(&net, &mut grads, 10.0);
        assert!((global_norm(&net, &grads) - again).abs() < 1e-6);
    }
}
