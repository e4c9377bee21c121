//! Phase IL over the wire: the part of a labelled actor batch that the ledger took
//! ([`LabelledPiece`]) and the aggregation of a round's pieces into the [`FrameDataset`] that
//! the in-process DAgger trains on ([`RoundAssembler`]).
//!
//! Actors keep their environments running from batch to batch within a round (and start fresh
//! ones each round, as the in-process collector does), so an episode spans several batches of
//! the same actor. The dataset links each frame to the previous frame of its episode; across a
//! batch boundary the link goes to the last frame of the same env in that actor's previous
//! batch (seq − 1). When that batch was not taken (lost in flight, cut by the ledger), the frame
//! starts a new chain: its training windows are padded where the actor's had history, which is
//! counted (`unlinked`) rather than hidden.

use std::collections::HashMap;

use proto::{BatchData, EpisodeSummary};
use sim::{CrashCause, EpisodeStats, Outcome};

use crate::imitation::{CollectOutput, FrameDataset};
use crate::service::convert::Cut;

/// Frames, labels and executed actions of steps `0..steps` of envs `0..envs` of one batch.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelledPiece {
    pub actor_id: u64,
    pub assignment_id: u64,
    pub seq: u64,
    pub steps: usize,
    pub envs: usize,
    /// The batch's own T: a piece cut in time ends its actor's chain.
    pub batch_steps: usize,
    pub frame_dim: usize,
    pub action_dim: usize,
    /// `[steps·envs·frame_dim]`, time-major.
    pub frames: Vec<f32>,
    /// `[steps·envs·action_dim]` the teacher's labels ...
    pub labels: Vec<f32>,
    /// ... and the actions executed (the teacher's with probability β).
    pub executed: Vec<f32>,
    /// `[steps·envs]` terminated or truncated.
    pub done: Vec<bool>,
    /// Whether env e's window at step 0 held frames from before the batch.
    pub had_context: Vec<bool>,
    pub episodes: Vec<EpisodeSummary>,
}

impl LabelledPiece {
    /// # Panics
    /// If the batch has no labels or `cut` is outside it (the sink checks both).
    pub fn from_batch(b: &BatchData, cut: Cut) -> Self {
        let labels = b.teacher_actions.as_ref().expect("the sink checks imitation batches for labels");
        let (d, a, e_in) = (b.obs_dim, b.action_dim, b.envs);
        let mut p = LabelledPiece {
            actor_id: b.tag.actor_id,
            assignment_id: b.tag.assignment_id,
            seq: b.tag.seq,
            steps: cut.steps,
            envs: cut.envs,
            batch_steps: b.steps,
            frame_dim: d,
            action_dim: a,
            frames: Vec::with_capacity(cut.steps * cut.envs * d),
            labels: Vec::with_capacity(cut.steps * cut.envs * a),
            executed: Vec::with_capacity(cut.steps * cut.envs * a),
            done: Vec::with_capacity(cut.steps * cut.envs),
            had_context: Vec::with_capacity(cut.envs),
            episodes: b.episodes.iter().filter(|ep| (ep.env as usize) < cut.envs).cloned().collect(),
        };
        for t in 0..cut.steps {
            let r = t * e_in..t * e_in + cut.envs;
            p.frames.extend_from_slice(&b.obs[r.start * d..r.end * d]);
            p.labels.extend_from_slice(&labels[r.start * a..r.end * a]);
            p.executed.extend_from_slice(&b.actions[r.start * a..r.end * a]);
            p.done.extend(r.map(|i| b.terminated[i] || b.truncated[i]));
        }
        let ctx = b.history_len.saturating_sub(1) * d;
        let fill = b.obs_mode.fill();
        for e in 0..cut.envs {
            let c = &b.history_context[e * ctx..(e + 1) * ctx];
            p.had_context.push(c.iter().any(|&x| x != fill));
        }
        p
    }

    pub fn samples(&self) -> usize {
        self.steps * self.envs
    }
}

/// Per (actor, assignment) of a round: the seq of its last piece and, per env, its last frame's
/// index in the dataset (None after an episode end).
type Chains = HashMap<(u64, u64), (u64, Vec<Option<usize>>)>;

/// A round's pieces, in arrival order, as the in-process collector's output.
pub struct RoundAssembler {
    out: CollectOutput,
    chains: Chains,
    /// Frames whose actor-side window had history that the dataset cannot link to.
    pub unlinked: u64,
}

impl RoundAssembler {
    pub fn new(frame_dim: usize, action_dim: usize, pad: f32) -> Self {
        Self {
            out: CollectOutput {
                data: FrameDataset::new(frame_dim, action_dim, pad),
                ..CollectOutput::default()
            },
            chains: HashMap::new(),
            unlinked: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.out.data.len()
    }

    pub fn is_empty(&self) -> bool {
        self.out.data.is_empty()
    }

    pub fn add(&mut self, p: &LabelledPiece) {
        let key = (p.actor_id, p.assignment_id);
        let mut prev: Vec<Option<usize>> = match self.chains.remove(&key) {
            Some((seq, last)) if seq + 1 == p.seq && last.len() >= p.envs => last[..p.envs].to_vec(),
            _ => vec![None; p.envs],
        };
        for (e, &ctx) in p.had_context.iter().enumerate() {
            if ctx && prev[e].is_none() {
                self.unlinked += 1;
            }
        }
        let (f, a) = (p.frame_dim, p.action_dim);
        for t in 0..p.steps {
            for (e, link) in prev.iter_mut().enumerate() {
                let i = t * p.envs + e;
                let label = &p.labels[i * a..(i + 1) * a];
                let idx = self.out.data.push(&p.frames[i * f..(i + 1) * f], label, *link);
                // The teacher acted exactly when its label was executed (the student's mean action
                // never equals it to the bit).
                self.out.teacher_acted.push(&p.executed[i * a..(i + 1) * a] == label);
                *link = if p.done[i] { None } else { Some(idx) };
            }
        }
        if p.steps == p.batch_steps {
            self.chains.insert(key, (p.seq, prev));
        }
        self.out.episodes.extend(p.episodes.iter().map(|ep| EpisodeStats {
            env_index: ep.env as usize,
            episode_return: ep.episode_return,
            length: ep.length,
            gates_passed: ep.gates_passed,
            laps: ep.laps,
            // The wire keeps only "crashed"; the cause is not needed by the round's metrics.
            outcome: if ep.crashed { Outcome::Crashed(CrashCause::Ground) } else { Outcome::TimeLimit },
            first_lap_time: None,
            later_lap_time_sum: 0.0,
            later_laps: 0,
            gate_error_sum: 0.0,
            gate_errors: 0,
            reward_terms: [0.0; 6],
        }));
    }

    pub fn finish(self) -> CollectOutput {
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn piece(seq: u64, steps: usize, done_at: Option<usize>, ctx: bool) -> LabelledPiece {
        let (envs, f, a) = (2, 2, 1);
        let n = steps * envs;
        LabelledPiece {
            actor_id: 7,
            assignment_id: 1,
            seq,
            steps,
            envs,
            batch_steps: 3,
            frame_dim: f,
            action_dim: a,
            frames: (0..n * f).map(|i| (seq * 100 + i as u64) as f32).collect(),
            labels: vec![0.5; n],
            executed: (0..n).map(|i| if i % 2 == 0 { 0.5 } else { 0.1 }).collect(),
            done: (0..n).map(|i| Some(i / envs) == done_at && i % envs == 0).collect(),
            had_context: vec![ctx; envs],
            episodes: Vec::new(),
        }
    }

    #[test]
    fn consecutive_pieces_of_an_actor_link_their_episodes() {
        let mut r = RoundAssembler::new(2, 1, -1.0);
        r.add(&piece(1, 3, None, false));
        // Env 0's episode ends at step 0 of the second piece: its step 1 starts a new chain.
        r.add(&piece(2, 3, Some(0), true));
        assert_eq!(r.unlinked, 0);
        // Seq 4 follows a missing seq 3: its frames start new chains and are counted.
        r.add(&piece(4, 3, None, true));
        assert_eq!(r.unlinked, 2);
        let out = r.finish();
        let d = &out.data;
        assert_eq!(d.len(), 18);
        // Piece 2, step 0, env 1 (index 6 + 1) links to piece 1, step 2, env 1 (index 5).
        assert_eq!(d.prev(7), Some(5));
        assert_eq!(d.prev(6), Some(4));
        // Env 0 ended at piece 2's step 0 (index 6): step 1 (index 8) starts afresh.
        assert_eq!(d.prev(8), None);
        assert_eq!(d.prev(12), None);
        assert_eq!(out.teacher_acted.iter().filter(|t| **t).count(), 9);
    }
}
