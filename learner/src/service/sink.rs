//! The learner's [`BatchSink`]: checks that a valid batch is what this phase trains, lets the
//! [`Ledger`] decide how much of it counts, converts that part and queues it for the trainer.

use proto::{CriticInput, ObsMode, Phase, ValidatedBatch};
use tokio::sync::{Mutex, mpsc};
use transport::ingest::{Accepted, BatchSink, SinkRejection, VersionCell};

use crate::rollout::RolloutBatch;
use crate::service::convert::{Cut, to_rollout};
use crate::service::ledger::Ledger;

/// What the phase trains on; anything else is the sender's mistake (INVALID_ARGUMENT).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BatchShape {
    pub phase: Phase,
    pub obs_mode: ObsMode,
    pub obs_dim: usize,
    pub critic_input: CriticInput,
    pub action_dim: usize,
    /// T of every batch (the assignment's `rollout_steps`).
    pub steps: usize,
}

pub struct LearnerSink {
    shape: BatchShape,
    version: VersionCell,
    /// Held across the queue send, so pieces enter the queue in the order the ledger claimed
    /// them (the trainer relies on it to find iteration boundaries).
    ledger: Mutex<Ledger>,
    tx: mpsc::Sender<RolloutBatch>,
}

impl LearnerSink {
    pub fn new(
        shape: BatchShape,
        version: VersionCell,
        ledger: Ledger,
        tx: mpsc::Sender<RolloutBatch>,
    ) -> Self {
        Self { shape, version, ledger: Mutex::new(ledger), tx }
    }

    fn check(&self, b: &ValidatedBatch) -> Result<(), SinkRejection> {
        let s = &self.shape;
        let got = (b.tag.phase, b.obs_mode, b.obs_dim, b.critic_input, b.action_dim, b.steps);
        let want = (s.phase, s.obs_mode, s.obs_dim, s.critic_input, s.action_dim, s.steps);
        if got != want {
            return Err(SinkRejection::Mismatch(format!(
                "batch is (phase, obs, obs_dim, critic, action_dim, T) = {got:?}, the learner trains {want:?}"
            )));
        }
        Ok(())
    }
}

impl BatchSink for LearnerSink {
    fn policy_version(&self) -> u64 {
        self.version.get()
    }

    async fn accept(&self, batch: ValidatedBatch) -> Result<Accepted, SinkRejection> {
        self.check(&batch)?;
        let mut ledger = self.ledger.lock().await;
        let Some((envs, steps)) = ledger.claim(batch.envs) else {
            return Err(SinkRejection::Unavailable("the phase budget is reached".into()));
        };
        let piece = to_rollout(&batch, Cut { envs, steps });
        if self.tx.send(piece).await.is_err() {
            // Claimed but not delivered: the trainer is gone, and nothing it did not train on is
            // reported as accepted.
            return Err(SinkRejection::Unavailable("the learner has stopped taking batches".into()));
        }
        Ok(Accepted { samples: (envs * steps) as u64 })
    }
}
