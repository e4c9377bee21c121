//! Side-by-side merge of pieces (same `T`, any number of envs each) into one time-major batch,
//! so batches from several actors make one update of the configured `num_envs`.

use crate::rollout::{BatchMeta, RolloutBatch};

/// `pieces` become columns `0..e₀`, `e₀..e₀+e₁`, … of `out` (cleared first). All pieces must
/// share `t_len` and dims.
pub fn merge_columns(pieces: &[RolloutBatch], out: &mut RolloutBatch) {
    let first = &pieces[0];
    let (t_len, da, dc, a) = (first.t_len, first.actor_obs_dim, first.critic_obs_dim, first.action_dim);
    let n: usize = pieces.iter().map(|p| p.n_envs).sum();
    out.clear();
    out.t_len = t_len;
    out.n_envs = n;
    out.actor_obs_dim = da;
    out.critic_obs_dim = dc;
    out.action_dim = a;
    for t in 0..t_len {
        for p in pieces {
            assert_eq!(p.t_len, t_len, "pieces of one update share T");
            let r = t * p.n_envs..(t + 1) * p.n_envs;
            out.actor_obs.extend_from_slice(&p.actor_obs[r.start * da..r.end * da]);
            out.critic_obs.extend_from_slice(&p.critic_obs[r.start * dc..r.end * dc]);
            out.actions.extend_from_slice(&p.actions[r.start * a..r.end * a]);
            out.logp.extend_from_slice(&p.logp[r.clone()]);
            out.rewards.extend_from_slice(&p.rewards[r.clone()]);
            out.terminated.extend_from_slice(&p.terminated[r.clone()]);
            out.truncated.extend_from_slice(&p.truncated[r]);
        }
    }
    // Final observations in increasing index order, as the in-process source produces them.
    let mut finals: Vec<(u32, &[f32])> = Vec::new();
    let mut offset = 0;
    for p in pieces {
        for (k, &i) in p.final_index.iter().enumerate() {
            let (t, e) = (i as usize / p.n_envs, i as usize % p.n_envs);
            finals.push(((t * n + offset + e) as u32, &p.final_critic_obs[k * dc..(k + 1) * dc]));
        }
        out.last_critic_obs.extend_from_slice(&p.last_critic_obs);
        out.episodes.extend_from_slice(&p.episodes);
        offset += p.n_envs;
    }
    finals.sort_by_key(|f| f.0);
    for (i, obs) in finals {
        out.final_index.push(i);
        out.final_critic_obs.extend_from_slice(obs);
    }
    // The oldest version in the update: what the policy-lag statistics should blame.
    let oldest = pieces.iter().map(|p| p.meta.policy_version).min().unwrap_or(0);
    out.meta = BatchMeta { policy_version: oldest, ..first.meta.clone() };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::convert::{Cut, to_rollout};

    /// Every per-sample column of a merge is its pieces' columns side by side, row by row.
    #[test]
    fn merged_pieces_sit_side_by_side_in_every_row() {
        let b = proto::fixtures::teacher_batch(6, 4, 9);
        let left = to_rollout(&b, Cut { envs: 2, steps: 6 });
        let whole = to_rollout(&b, Cut { envs: 4, steps: 6 });
        let mut one = RolloutBatch::default();
        merge_columns(std::slice::from_ref(&whole), &mut one);
        assert_eq!((one.actor_obs.clone(), one.final_index.clone()), (whole.actor_obs, whole.final_index));
        let other = to_rollout(&proto::fixtures::teacher_batch(6, 2, 10), Cut { envs: 2, steps: 6 });
        let mut two = RolloutBatch::default();
        merge_columns(&[left.clone(), other.clone()], &mut two);
        two.validate().unwrap();
        assert_eq!(two.n_envs, 4);
        let (d, c, a) = (b.obs_dim, two.critic_obs_dim, two.action_dim);
        for t in 0..6 {
            for (k, p) in [&left, &other].into_iter().enumerate() {
                for e in 0..2 {
                    let (i, j) = (t * 4 + 2 * k + e, t * 2 + e);
                    assert_eq!(two.actor_obs[i * d..(i + 1) * d], p.actor_obs[j * d..(j + 1) * d]);
                    assert_eq!(two.critic_obs[i * c..(i + 1) * c], p.critic_obs[j * c..(j + 1) * c]);
                    assert_eq!(two.actions[i * a..(i + 1) * a], p.actions[j * a..(j + 1) * a]);
                    let row = |b: &RolloutBatch, i: usize| {
                        (b.logp[i], b.rewards[i], b.terminated[i], b.truncated[i])
                    };
                    assert_eq!(row(&two, i), row(p, j), "step {t}, piece {k}, env {e}");
                }
            }
        }
        assert_eq!(
            two.last_critic_obs,
            [left.last_critic_obs.clone(), other.last_critic_obs.clone()].concat()
        );
    }
}
