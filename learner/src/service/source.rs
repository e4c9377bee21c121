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
    version: VersionCell,
    hub: PolicyHub,
    pieces: Vec<RolloutBatch>,
}

impl GrpcSource {
    pub fn new(
        spec: SourceSpec,
        (phase, obs_mode, history_len): (proto::Phase, ObsMode, usize),
        (rx, position): (mpsc::Receiver<Piece>, TrainerPosition),
        version: VersionCell,
        hub: PolicyHub,
    ) -> Self {
        let pieces = Vec::new();
        Self { spec, phase, obs_mode, history_len, rx, position, iteration: 0, version, hub, pieces }
    }
}

impl RolloutSource for GrpcSource {
    fn spec(&self) -> SourceSpec {
        self.spec
    }

    /// Publishes the weights (a repeated version is already out). The version cell moves first, so an actor that already fetched the
    /// new version can never be told that its batches come from the future.
    fn set_policy(&mut self, policy: &Policy, version: u64) -> Result<(), LearnerError> {
        // The next iteration is trained under `version`: from the phase's first publish on, not
        // only from its first rollout (Algorithm 1 evaluates r_init between the two, while the
        // actors fill the queue).
        self.position.receiving(self.iteration, version);
        if version == self.hub.current().version && self.hub.has_policy() {
            return Ok(());
        }
        let dims = (policy.obs_dim() / self.history_len.max(1), self.history_len, policy.action_dim());
        let snap = PolicyHub::snapshot(version, self.phase, self.obs_mode, dims, policy.to_bytes()?);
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
        Ok(())
    }
}
