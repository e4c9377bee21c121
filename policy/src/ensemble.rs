//! Joining trained policies into one ensemble policy (e.g. the round-end snapshots of one DAgger
//! run): every network of every part becomes a member whose tanh output is averaged.

use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::tensor::Tensor;
use sim::Rng;

use crate::actor::{Actor, ActorConfig};
use crate::error::PolicyError;
use crate::policy::Policy;

/// Gives every parameter a new id from a seeded stream: snapshots of one trainer share ids, and
/// an optimiser keys its state by id, so the members of a joined policy must not.
struct FreshIds(Rng);

impl ModuleMapper for FreshIds {
    fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.id = ParamId::from(self.0.next_u64());
        param
    }
}

impl Policy {
    /// One policy whose members are all the networks of `parts`, in order (the first part's
    /// first network stays the first member). The parts must share everything but their weights
    /// and ensemble size: architecture, action settings and the observation statistics, since an
    /// ensemble normalises its input once. The log-std is the first part's.
    ///
    /// Its parameters get fresh ids (a fixed seeded stream, so joining is deterministic), even
    /// when the parts are snapshots of one trainer whose parameters share ids, so it can be
    /// trained further.
    pub fn ensemble_of(parts: &[Policy]) -> Result<Policy, PolicyError> {
        let (first, rest) = parts.split_first().ok_or_else(|| PolicyError::Config {
            key: "ensemble.parts",
            reason: "needs at least one policy".into(),
        })?;
        let base = ActorConfig { ensemble: 1, ..first.config().clone() };
        for (i, p) in rest.iter().enumerate() {
            if (ActorConfig { ensemble: 1, ..p.config().clone() }) != base {
                return Err(PolicyError::Config {
                    key: "ensemble.parts",
                    reason: format!("part {} has another architecture or action settings than part 0", i + 1),
                });
            }
            if !p.obs_norm().same_statistics(first.obs_norm()) {
                return Err(PolicyError::Config {
                    key: "ensemble.parts",
                    reason: format!("part {} normalises its input with other statistics than part 0", i + 1),
                });
            }
        }
        let first_actor = first.actor().clone();
        let members = first_actor
            .members
            .into_iter()
            .chain(
                rest.iter()
                    .flat_map(|p| std::iter::once(p.actor().net.clone()).chain(p.actor().members.clone())),
            )
            .collect::<Vec<_>>();
        let config = ActorConfig { ensemble: 1 + members.len(), ..base };
        let actor = Actor { net: first_actor.net, log_std: first_actor.log_std, members }
            .map(&mut FreshIds(Rng::derive(0xe45e_b1e5, 0)));
        Policy::from_parts(config, actor, first.obs_norm().clone())
    }
}

#[cfg(test)]
mod tests {
    use burn::module::{Module, ModuleVisitor, Param};
    use burn::tensor::{Device, Tensor};

    use crate::actor::ActorConfig;
    use crate::policy::Policy;

    fn student(seed: u64, ensemble: usize) -> Policy {
        let cfg = ActorConfig { ensemble, ..ActorConfig::student_corners(4) };
        Policy::new(&cfg, seed, &Device::flex()).unwrap()
    }

    struct CollectIds<'a>(&'a mut Vec<u64>);

    impl ModuleVisitor for CollectIds<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.push(param.id.val());
        }
    }

    fn means(p: &Policy, obs: &[f32], n: usize) -> Vec<f32> {
        let mut out = vec![0.0; n * p.action_dim()];
        p.gaussian_means(obs, n, &mut out).unwrap();
        out
    }

    #[test]
    fn joined_mean_is_the_weighted_mean_of_the_parts() {
        let (a, b) = (student(1, 1), student(2, 2));
        let n = 3;
        let obs: Vec<f32> = (0..n * a.obs_dim()).map(|i| ((i * 37 % 101) as f32 / 101.0) - 0.5).collect();
        let joined = Policy::ensemble_of(&[a.clone(), b.clone()]).unwrap();
        assert_eq!(joined.config().ensemble, 3);
        let (ma, mb, mj) = (means(&a, &obs, n), means(&b, &obs, n), means(&joined, &obs, n));
        for ((x, y), z) in ma.iter().zip(&mb).zip(&mj) {
            let want = (x + 2.0 * y) / 3.0;
            assert!((z - want).abs() < 1e-5, "{z} vs {want}");
        }
        // Survives the file format; every parameter has its own id, also when the parts share theirs.
        let back = Policy::from_bytes(&joined.to_bytes().unwrap(), &Device::flex()).unwrap();
        assert_eq!(means(&back, &obs, n), mj);
        let twice = Policy::ensemble_of(&[a.clone(), a.clone()]).unwrap();
        let mut ids = Vec::new();
        twice.actor().visit(&mut CollectIds(&mut ids));
        let n_ids = ids.len();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), n_ids, "duplicate parameter ids");
    }

    #[test]
    fn parts_that_differ_are_refused() {
        let a = student(1, 1);
        let other_arch = Policy::new(&ActorConfig::student_corners(8), 2, &Device::flex()).unwrap();
        let e = Policy::ensemble_of(&[a.clone(), other_arch]).unwrap_err().to_string();
        assert!(e.contains("architecture"), "{e}");
        let mut norm = a.obs_norm().clone();
        norm.update(&vec![0.5; a.obs_dim()], 1).unwrap();
        let other_stats = Policy::from_parts(a.config().clone(), a.actor().clone(), norm).unwrap();
        let e = Policy::ensemble_of(&[a, other_stats]).unwrap_err().to_string();
        assert!(e.contains("statistics"), "{e}");
        assert!(Policy::ensemble_of(&[]).is_err());
    }
}
