//! One minibatch's gradients, optionally computed data-parallel on several threads.
//!
//! burn's CPU backend runs each op on one core at these sizes, so the learner splits a minibatch
//! into row shards, runs forward + backward of each shard on its own thread (separate autodiff
//! graphs over the same parameters), and sums the shard gradients weighted by shard size — the
//! gradient of the full-minibatch mean loss. Each extra thread works on a fork of the networks
//! (new autodiff leaves with the same parameter ids), so the graphs stay independent. The shard
//! count is fixed per run, so results are
//! deterministic for a given `threads` setting.

use std::ops::Range;

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use policy::burn;
use policy::{Actor, Critic, gaussian};

use crate::ppo::loss::{policy_loss, value_loss};

/// The gathered rows of one minibatch (normalised inputs, normalised advantages).
pub(crate) struct Minibatch {
    pub rows: usize,
    pub a_obs: Vec<f32>,
    pub c_obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub old_logp: Vec<f32>,
    pub adv: Vec<f32>,
    pub ret: Vec<f32>,
    pub old_v: Vec<f32>,
}

/// Per-run settings a shard needs.
pub(crate) struct ShardSpec {
    pub da: usize,
    pub dc: usize,
    pub na: usize,
    pub clip: f32,
    pub clip_value: Option<f32>,
    pub ent_coef: f32,
    pub vf_coef: f32,
    pub train_actor: bool,
}

/// Gradients and loss statistics of a (part of a) minibatch.
pub(crate) struct MbGrads {
    pub actor: Option<GradientsParams>,
    pub critic: GradientsParams,
    /// policy loss, value loss, entropy, approx KL, clip fraction (means over the rows).
    pub stats: [f64; 5],
}

fn t2(v: &[f32], rows: usize, cols: usize, d: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v.to_vec(), [rows, cols]), d)
}

fn t1(v: &[f32], d: &Device) -> Tensor<1> {
    Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), d)
}

fn shard(
    actor: &Actor,
    critic: &Critic,
    mb: &Minibatch,
    r: Range<usize>,
    s: &ShardSpec,
    d: &Device,
) -> MbGrads {
    let m = r.len();
    let rows = |v: &[f32], w: usize| v[r.start * w..r.end * w].to_vec();
    let c_in = t2(&rows(&mb.c_obs, s.dc), m, s.dc, d);
    let v = critic.value(c_in);
    let vl = value_loss(v, t1(&mb.old_v[r.clone()], d), t1(&mb.ret[r.clone()], d), s.clip_value);
    let mut stats = [0.0f64; 5];
    let loss = if s.train_actor {
        let a_in = t2(&rows(&mb.a_obs, s.da), m, s.da, d);
        let acts = t2(&rows(&mb.actions, s.na), m, s.na, d);
        let log_std = actor.log_std();
        let lp = gaussian::log_prob(actor.mean(a_in), log_std.clone(), acts);
        let pl = policy_loss(lp, t1(&mb.old_logp[r.clone()], d), t1(&mb.adv[r.clone()], d), s.clip);
        let ent = gaussian::entropy(log_std);
        stats[0] = pl.loss.clone().into_scalar::<f32>() as f64;
        stats[2] = ent.clone().into_scalar::<f32>() as f64;
        stats[3] = pl.approx_kl.into_scalar::<f32>() as f64;
        stats[4] = pl.clip_frac.into_scalar::<f32>() as f64;
        pl.loss - ent.mul_scalar(s.ent_coef) + vl.clone().mul_scalar(s.vf_coef)
    } else {
        vl.clone().mul_scalar(s.vf_coef)
    };
    stats[1] = vl.into_scalar::<f32>() as f64;
    let mut grads = loss.backward();
    let critic_grads = GradientsParams::from_module(&mut grads, critic);
    let actor_grads = s.train_actor.then(|| GradientsParams::from_module(&mut grads, actor));
    MbGrads { actor: actor_grads, critic: critic_grads, stats }
}

/// `Σ wᵢ·gᵢ` parameter by parameter, into the first set.
struct Merge<'a> {
    parts: &'a mut [GradientsParams],
    weights: &'a [f32],
}

impl ModuleVisitor for Merge<'_> {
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

fn merge<M: Module>(module: &M, mut parts: Vec<GradientsParams>, weights: &[f32]) -> GradientsParams {
    if parts.len() > 1 {
        module.visit(&mut Merge { parts: &mut parts, weights });
    }
    parts.swap_remove(0)
}

/// Gradients of the minibatch loss, split over `threads` row shards.
pub(crate) fn minibatch_grads(
    actor: &Actor,
    critic: &Critic,
    mb: &Minibatch,
    spec: &ShardSpec,
    threads: usize,
    device: &Device,
) -> MbGrads {
    let shards = threads.clamp(1, mb.rows.max(1));
    if shards == 1 {
        return shard(actor, critic, mb, 0..mb.rows, spec, device);
    }
    let bounds: Vec<Range<usize>> =
        (0..shards).map(|k| (k * mb.rows / shards)..((k + 1) * mb.rows / shards)).collect();
    let outs: Vec<MbGrads> = std::thread::scope(|scope| {
        let handles: Vec<_> = bounds[1..]
            .iter()
            .map(|r| {
                let r = r.clone();
                scope.spawn(move || {
                    // Fresh autodiff leaves (same parameter ids): burn merges graphs that share
                    // nodes under one lock, and two threads backpropagating through shared
                    // leaves deadlock in burn 0.22.
                    let a = actor.clone().fork(device);
                    let c = critic.clone().fork(device);
                    shard(&a, &c, mb, r, spec, device)
                })
            })
            .collect();
        // The calling thread takes the first shard instead of idling.
        let first = shard(actor, critic, mb, bounds[0].clone(), spec, device);
        let mut outs = vec![first];
        outs.extend(handles.into_iter().map(|h| h.join().expect("gradient shard panicked")));
        outs
    });
    let weights: Vec<f32> = bounds.iter().map(|r| r.len() as f32 / mb.rows as f32).collect();
    let mut stats = [0.0f64; 5];
    for (o, &w) in outs.iter().zip(&weights) {
        for (s, v) in stats.iter_mut().zip(o.stats) {
            *s += w as f64 * v;
        }
    }
    // Entropy does not depend on the rows: keep it exact rather than a weighted average.
    stats[2] = outs[0].stats[2];
    let mut critic_parts = Vec::with_capacity(shards);
    let mut actor_parts = Vec::with_capacity(shards);
    for o in outs {
        critic_parts.push(o.critic);
        if let Some(a) = o.actor {
            actor_parts.push(a);
        }
    }
    MbGrads {
        critic: merge(critic, critic_parts, &weights),
        actor: (!actor_parts.is_empty()).then(|| merge(actor, actor_parts, &weights)),
        stats,
    }
}
