//! Data-parallel gradients of a mean loss: split the rows into fixed shards, run forward and
//! backward of each shard on its own thread (separate autodiff graphs over the same parameters)
//! and sum the shard gradients weighted by shard size.
//!
//! burn's CPU backend runs each op on one core at these sizes, so this is how a minibatch uses
//! both cores. The shard count is fixed per run, so results are deterministic for a setting.
//!
//! Each shard must build its graph on its **own copy** of the parameters ([`shard_copy`]: same
//! `ParamId`s, fresh autodiff leaves). burn 0.22 merges the graphs of ops that share leaf
//! tensors, and it takes the graph locator's lock and then a graph's lock while merging, but a
//! graph's lock and then the locator's lock in `backward` — one shard merging into the graph
//! another shard is running backward on deadlocks (observed: a PPO update hung with zero CPU).

use std::ops::Range;

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;
use policy::burn;

/// `Σ wᵢ·gᵢ` parameter by parameter, into the first set.
struct WeightedSum<'a> {
    parts: &'a mut [GradientsParams],
    weights: &'a [f32],
}

impl ModuleVisitor for WeightedSum<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let mut acc: Option<Tensor<D>> = None;
        for (g, &w) in self.parts.iter_mut().zip(self.weights) {
            if let Some(t) = g.remove::<D>(param.id) {
                let t = t.mul_scalar(w);
                acc = Some(match acc {
                    Some(a) => a + t,
                    None => t,
                });
            }
        }
        if let Some(a) = acc {
            self.parts[0].register(param.id, a);
        }
    }
}

/// `module` with the same parameter ids and values but fresh autodiff leaves, so that a shard's
/// graph is its own (see the module docs). `device` is the autodiff device.
pub(crate) fn shard_copy<M: Module>(module: &M, device: &burn::tensor::Device) -> M {
    module.clone().valid().to_device(device).train()
}

/// Gradients and mean losses over `rows` rows, with `shard(range)` computing one shard's
/// gradients and its `K` mean losses (e.g. a loss and its terms). Shard boundaries depend only on
/// `rows` and `threads`.
pub(crate) fn sharded_grads<M, F, const K: usize>(
    module: &M,
    rows: usize,
    threads: usize,
    shard: F,
) -> (GradientsParams, [f64; K])
where
    M: Module + Sync,
    F: Fn(Range<usize>) -> (GradientsParams, [f64; K]) + Sync,
{
    let shards = threads.clamp(1, rows.max(1));
    if shards == 1 {
        return shard(0..rows);
    }
    let bounds: Vec<Range<usize>> =
        (0..shards).map(|k| (k * rows / shards)..((k + 1) * rows / shards)).collect();
    let outs: Vec<(GradientsParams, [f64; K])> = std::thread::scope(|scope| {
        let shard = &shard;
        let handles: Vec<_> = bounds[1..]
            .iter()
            .map(|r| {
                let r = r.clone();
                scope.spawn(move || shard(r))
            })
            .collect();
        // The calling thread takes the first shard instead of idling.
        let mut outs = vec![shard(bounds[0].clone())];
        outs.extend(handles.into_iter().map(|h| h.join().expect("gradient shard panicked")));
        outs
    });
    let weights: Vec<f32> = bounds.iter().map(|r| r.len() as f32 / rows as f32).collect();
    let mut loss = [0.0; K];
    for (o, &w) in outs.iter().zip(&weights) {
        for (l, v) in loss.iter_mut().zip(o.1) {
            *l += v * w as f64;
        }
    }
    let mut parts: Vec<GradientsParams> = outs.into_iter().map(|o| o.0).collect();
    module.visit(&mut WeightedSum { parts: &mut parts, weights: &weights });
    (parts.swap_remove(0), loss)
}
