//! [`GrpcSource`]: the [`RolloutSource`] that remote actors feed. The training loop pulls from it
//! exactly as it pulls from the in-process `VecEnvSource`.

use policy::Policy;
use proto::ObsMode;
use tokio::sync::mpsc;
use transport::ingest::VersionCell;

use crate::error::LearnerError;
use crate::rollout::{RolloutBatch, RolloutSource, SourceSpec};
use crate::service::hub::PolicyHub;
use crate::service::merge::merge_columns;
use crate::service::sink::{Piece, TrainerPosition};

pub struct GrpcSource {
    spec: SourceSpec,
    phase: proto::Phase,
    obs_mode: ObsMode,
    history_len: usize,
    rx: mpsc::Receiver<Piece>,
    /// Told the index of each iteration as the trainer starts to receive it.
    position: TrainerPosition,
    iteration: u64,
    /// The phase's samples handed to the trainer so far (from the checkpoint's count on): what
    /// the next published policy was trained on.
    trained: u64,
    version: VersionCell,
    hub: PolicyHub,
    pieces: Vec<RolloutBatch>,
}

impl GrpcSource {
    /// `trained` is the phase's accepted count at (re)start, which the trainer's checkpoint
    /// covers.
    pub fn new(
        spec: SourceSpec,
        (phase, obs_mode, history_len): (proto::Phase, ObsMode, usize),
        (rx, position): (mpsc::Receiver<Piece>, TrainerPosition),
        (version, trained): (VersionCell, u64),
        hub: PolicyHub,
    ) -> Self {
        let pieces = Vec::new();
        Self { spec, phase, obs_mode, history_len, rx, position, iteration: 0, trained, version, hub, pieces }
    }
}

impl RolloutSource for GrpcSource {
    fn spec(&self) -> SourceSpec {
        self.spec
    }

    /// Publishes the weights (a repeated version is already out), tagged with the samples pulled
    /// so far: the trainer updates on each batch before it publishes again. The version cell
    /// moves first, so an actor that already fetched the new version can never be told that its
    /// batches come from the future.
    fn set_policy(&mut self, policy: &Policy, version: u64) -> Result<(), LearnerError> {
        // The next iteration is trained under `version`: from the phase's first publish on, not
        // only from its first rollout (Algorithm 1 evaluates r_init between the two, while the
        // actors fill the queue).
        self.position.receiving(self.iteration, version);
        if version == self.hub.current().version && self.hub.has_policy() {
            return Ok(());
        }
        let dims = (policy.obs_dim() / self.history_len.max(1), self.history_len, policy.action_dim());
        let tag = (version, self.trained);
        let snap = PolicyHub::snapshot(tag, self.phase, self.obs_mode, dims, policy.to_bytes()?);
        self.version.set(version);
        self.hub.publish(snap);
        Ok(())
    }

    /// Blocks until pieces covering `n_envs` columns arrived (the ledger sizes them so they add up
    /// exactly), then merges them. The last iteration of a phase may have fewer than `t_len` steps.
    fn next_rollout(&mut self, batch: &mut RolloutBatch) -> Result<(), LearnerError> {
        self.pieces.clear();
        self.position.receiving(self.iteration, self.version.get());
        self.iteration += 1;
        let mut cols = 0;
        while cols < self.spec.n_envs {
            let piece = match self.rx.blocking_recv() {
                Some(Piece::Rollout(p)) => p,
                Some(Piece::Labelled(_)) => {
                    return Err(LearnerError::Source("a labelled imitation piece in a PPO phase".into()));
                }
                None => return Err(LearnerError::Source("the ingest service has stopped".into())),
            };
            cols += piece.n_envs;
            self.pieces.push(piece);
        }
        merge_columns(&self.pieces, batch);
        self.trained += batch.len() as u64;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use policy::ActorConfig;
    use policy::burn::tensor::Device;

    use super::*;
    use crate::service::convert::{Cut, to_rollout};
    use crate::service::sink::pacing;

    /// Each published snapshot carries the phase's samples the trainer pulled before it, counted
    /// from the checkpoint's: what the coordinator places that policy's evaluation at.
    #[test]
    fn a_snapshot_carries_the_samples_its_policy_was_trained_on() {
        let b = proto::fixtures::teacher_batch(4, 2, 3);
        let spec = SourceSpec {
            n_envs: 2,
            t_len: 4,
            actor_obs_dim: b.obs_dim,
            critic_obs_dim: b.obs_dim,
            action_dim: 4,
        };
        let (tx, rx) = mpsc::channel(4);
        let (_pacing, position) = pacing(1);
        let hub = PolicyHub::empty();
        let meta = (proto::Phase::Teacher, ObsMode::State, 0);
        let mut source =
            GrpcSource::new(spec, meta, (rx, position), (VersionCell::default(), 100), hub.clone());
        let policy = Policy::new(&ActorConfig::teacher(b.obs_dim), 1, &Device::flex()).unwrap();
        let mut batch = RolloutBatch::default();
        source.set_policy(&policy, 5).unwrap();
        assert_eq!((hub.current().version, hub.current().trained_samples), (5, 100), "at restart");
        for _ in 0..2 {
            tx.try_send(Piece::Rollout(to_rollout(&b, Cut { envs: 2, steps: 4 }))).unwrap();
        }
        source.next_rollout(&mut batch).unwrap();
        source.set_policy(&policy, 5).unwrap();
        assert_eq!(hub.current().trained_samples, 100, "a repeated version is the one already out");
        source.set_policy(&policy, 6).unwrap();
        assert_eq!((hub.current().version, hub.current().trained_samples), (6, 108));
        source.next_rollout(&mut batch).unwrap();
        source.set_policy(&policy, 7).unwrap();
        assert_eq!(hub.current().trained_samples, 116);
    }
}
