//! A validated wire batch as a learner [`RolloutBatch`], optionally cut to its first env columns
//! and first steps (the part of a batch that the budget takes).

use proto::BatchData;

use crate::rollout::{BatchMeta, EpisodeInfo, RolloutBatch};

/// The part of a `T × E` batch that is kept: steps `0..steps` of envs `0..envs`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cut {
    pub envs: usize,
    pub steps: usize,
}

/// Frame-mode batches become H-frame windows (what the policy saw); the critic gets the
/// privileged state, or `obs` itself in state mode. Works for every phase's batch shape.
pub fn to_rollout(b: &BatchData, cut: Cut) -> RolloutBatch {
    assert!(cut.envs <= b.envs && cut.steps <= b.steps, "cut {cut:?} outside a {}×{} batch", b.steps, b.envs);
    let windows;
    let (actor_rows, da): (&[f32], usize) = if b.obs_mode.is_frames() {
        windows = b.windows();
        (&windows, b.history_len.max(1) * b.obs_dim)
    } else {
        (&b.obs, b.obs_dim)
    };
    let (critic_rows, dc) = (b.critic_obs(), b.critic_dim());
    let a = b.action_dim;
    let (e_in, e_out) = (b.envs, cut.envs);
    let mut out = RolloutBatch::with_capacity(cut.steps, e_out, da, dc, a);
    out.t_len = cut.steps;
    out.n_envs = e_out;
    for t in 0..cut.steps {
        let row = t * e_in..t * e_in + e_out;
        out.actor_obs.extend_from_slice(&actor_rows[row.start * da..row.end * da]);
        out.critic_obs.extend_from_slice(&critic_rows[row.start * dc..row.end * dc]);
        out.actions.extend_from_slice(&b.actions[row.start * a..row.end * a]);
        out.logp.extend_from_slice(&b.log_probs[row.clone()]);
        out.rewards.extend_from_slice(&b.rewards[row.clone()]);
        out.terminated.extend_from_slice(&b.terminated[row.clone()]);
        out.truncated.extend_from_slice(&b.truncated[row]);
    }
    for (k, &idx) in b.final_index.iter().enumerate() {
        let (t, e) = (idx as usize / e_in, idx as usize % e_in);
        if t < cut.steps && e < e_out {
            out.final_index.push((t * e_out + e) as u32);
            out.final_critic_obs.extend_from_slice(&b.final_critic_obs[k * dc..(k + 1) * dc]);
        }
    }
    if cut.steps == b.steps {
        out.last_critic_obs.extend_from_slice(&b.last_critic_obs[..e_out * dc]);
    } else {
        // Cut in time: the value after the last kept step bootstraps from the observation the
        // batch holds for the next step (after a done it is the reset state, and masked anyway).
        let s = cut.steps * e_in;
        out.last_critic_obs.extend_from_slice(&critic_rows[s * dc..(s + e_out) * dc]);
    }
    // Summaries carry no step index: a cut in time keeps every episode of the kept envs (they
    // only feed the `charts/` metrics, never the gradient).
    out.episodes = b
        .episodes
        .iter()
        .filter(|ep| (ep.env as usize) < e_out)
        .map(|ep| EpisodeInfo {
            ret: ep.episode_return,
            length: ep.length,
            gates_passed: ep.gates_passed,
            laps: ep.laps,
            crashed: ep.crashed,
        })
        .collect();
    out.meta = BatchMeta { policy_version: b.tag.policy_version, actor_id: b.tag.actor_id, seq: b.tag.seq };
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cut_keeps_the_leading_steps_and_columns_and_stays_valid() {
        let b = proto::fixtures::teacher_batch(8, 4, 3);
        let full = to_rollout(&b, Cut { envs: 4, steps: 8 });
        full.validate().unwrap();
        assert_eq!(full.actor_obs, b.obs);
        let cut = to_rollout(&b, Cut { envs: 3, steps: 5 });
        cut.validate().unwrap();
        assert_eq!((cut.t_len, cut.n_envs, cut.len()), (5, 3, 15));
        let d = b.obs_dim;
        // Step 2, env 1 of the cut is step 2, env 1 of the batch.
        assert_eq!(
            &cut.actor_obs[(2 * 3 + 1) * d..(2 * 3 + 2) * d],
            &b.obs[(2 * 4 + 1) * d..(2 * 4 + 2) * d]
        );
        assert_eq!(&cut.last_critic_obs[..d], &b.obs[5 * 4 * d..(5 * 4 + 1) * d]);
    }
}
