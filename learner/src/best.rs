//! The best periodic evaluation of a training run and its policy, kept beside the rolling
//! checkpoint because PPO can lose a good policy late: a Kidney teacher lost a lapping policy at
//! 13M of 25M steps, and an adaptive fine-tuning run peaked at update 111 of 610 and ended below
//! its start. Under the run's directory: `best_policy.bin` + `best.json`.

use std::fs;
use std::path::Path;

use policy::Policy;
use serde::{Deserialize, Serialize};
use sim::EvalReport;

use crate::checkpoint::write_file_atomic;
use crate::error::LearnerError;

/// Ranked by mean return, what PPO maximises: it grows with every gate flown and loses the rest
/// of the episode at a crash. Not by success rate, which counts a hover to the time limit as a
/// success (a Kidney run scored SR 40 % with return 14.7 at 1.2M steps, before it could lap).
/// Ties keep the earlier policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BestSoFar {
    /// Updates done when it was evaluated (0: the policy a fine-tuning run started from); in
    /// the distributed service's `rl/best.json`, the learner's policy version.
    pub iteration: u64,
    pub env_steps: u64,
    pub success_rate: f64,
    pub mean_return: f64,
}

impl BestSoFar {
    pub fn of(iteration: u64, env_steps: u64, r: &EvalReport) -> Self {
        Self { iteration, env_steps, success_rate: r.success_rate, mean_return: r.mean_return }
    }

    /// Whether `self` ranks strictly above `other`.
    pub fn beats(&self, other: &Self) -> bool {
        self.mean_return > other.mean_return
    }

    /// Record `candidate` (evaluated `policy`) when it beats `best`: the pair is written under
    /// `dir` (each file atomically, so a kill leaves the previous pair) before `best` changes.
    pub fn offer(
        best: &mut Option<Self>,
        candidate: Self,
        policy: &Policy,
        dir: Option<&Path>,
    ) -> Result<(), LearnerError> {
        Self::offer_with(best, candidate, |c| match dir {
            Some(dir) => save(dir, &policy.to_bytes()?, c),
            None => Ok(()),
        })
    }

    /// [`Self::offer`] for a policy already serialised (the bytes of [`Policy::to_bytes`]), as
    /// the coordinator holds the weights it fetched from the learner to evaluate.
    pub fn offer_bytes(
        best: &mut Option<Self>,
        candidate: Self,
        policy_bytes: &[u8],
        dir: &Path,
    ) -> Result<(), LearnerError> {
        Self::offer_with(best, candidate, |c| save(dir, policy_bytes, c))
    }

    /// The one rule of both offers: `persist` runs, and must succeed, before `best` changes.
    fn offer_with(
        best: &mut Option<Self>,
        candidate: Self,
        persist: impl FnOnce(&Self) -> Result<(), LearnerError>,
    ) -> Result<(), LearnerError> {
        if best.as_ref().is_none_or(|b| candidate.beats(b)) {
            persist(&candidate)?;
            *best = Some(candidate);
        }
        Ok(())
    }

    /// A resumed run's best: the one saved with its checkpoint, or the one on disk when that
    /// ranks higher (found after the checkpoint; the re-run stretch finds it again but, being
    /// equal, does not rewrite it).
    pub fn reconcile(saved: Option<Self>, dir: Option<&Path>) -> Option<Self> {
        match (saved, dir.and_then(read)) {
            (Some(s), Some(d)) if !d.beats(&s) => Some(s),
            (_, Some(d)) => Some(d),
            (s, None) => s,
        }
    }
}

/// `best.json` of a run directory, if it has a readable one.
pub fn read(dir: &Path) -> Option<BestSoFar> {
    serde_json::from_slice(&fs::read(dir.join("best.json")).ok()?).ok()
}

fn save(dir: &Path, policy_bytes: &[u8], best: &BestSoFar) -> Result<(), LearnerError> {
    let json = serde_json::to_vec_pretty(best)
        .map_err(|e| LearnerError::Checkpoint { path: "best.json".into(), reason: e.to_string() })?;
    fs::create_dir_all(dir).map_err(|e| LearnerError::io(dir, e))?;
    write_file_atomic(&dir.join("best_policy.bin"), policy_bytes)?;
    write_file_atomic(&dir.join("best.json"), &json)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(success_rate: f64, mean_return: f64) -> BestSoFar {
        BestSoFar { iteration: 0, env_steps: 0, success_rate, mean_return }
    }

    #[test]
    fn best_so_far_ranks_by_return_not_by_success_rate() {
        assert!(b(39.0, 537.0).beats(&b(40.0, 14.7)), "lapping beats hovering to the time limit");
        assert!(b(90.0, 11.0).beats(&b(90.0, 10.0)));
        assert!(!b(100.0, 10.0).beats(&b(90.0, 10.0)), "a tie keeps the earlier policy");
    }

    #[test]
    fn a_resumed_run_keeps_the_higher_of_checkpoint_and_disk() {
        let dir = std::env::temp_dir().join(format!("bootfly-best-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        fs::write(dir.join("best.json"), serde_json::to_vec(&b(0.0, 5.0)).unwrap()).unwrap();
        assert_eq!(BestSoFar::reconcile(Some(b(0.0, 4.0)), Some(&dir)), Some(b(0.0, 5.0)));
        assert_eq!(BestSoFar::reconcile(Some(b(0.0, 6.0)), Some(&dir)), Some(b(0.0, 6.0)));
        assert_eq!(BestSoFar::reconcile(None, Some(&dir)), Some(b(0.0, 5.0)));
        fs::remove_dir_all(&dir).unwrap();
        assert_eq!(BestSoFar::reconcile(Some(b(0.0, 4.0)), Some(&dir)), Some(b(0.0, 4.0)));
        assert_eq!(BestSoFar::reconcile(None, None), None);
    }
}
