//! The snapshot ensemble of `il.snapshots`: the students of the last round ends before the final
//! one, kept (and written under `snapshots/`, so a resumed run still has them) and joined with
//! the final student into one ensemble policy.

use std::fs;
use std::path::{Path, PathBuf};

use policy::Policy;
use policy::burn::tensor::Device;

use crate::checkpoint::write_file_atomic;
use crate::error::LearnerError;

/// The snapshots of one imitation run.
pub struct Snapshots {
    /// Round ends (rounds done) whose students become members, oldest first.
    member_rounds: std::ops::Range<usize>,
    kept: Vec<Policy>,
}

fn path(dir: &Path, rounds_done: usize) -> PathBuf {
    dir.join("snapshots").join(format!("round-{rounds_done:03}.bin"))
}

impl Snapshots {
    /// `keep` snapshots of a `rounds`-round run (`keep < rounds`, checked by the config); the
    /// ones a resumed run took before `rounds_done` are read back from `dir`.
    pub fn new(
        keep: usize,
        rounds: usize,
        rounds_done: usize,
        dir: Option<&Path>,
        device: &Device,
    ) -> Result<Self, LearnerError> {
        let member_rounds = rounds - keep..rounds;
        let mut kept = Vec::new();
        if let Some(dir) = dir {
            for r in member_rounds.clone().filter(|&r| r <= rounds_done) {
                let p = path(dir, r);
                let bytes = fs::read(&p).map_err(|e| LearnerError::io(&p, e))?;
                kept.push(Policy::from_bytes(&bytes, device)?);
            }
        }
        Ok(Self { member_rounds, kept })
    }

    /// After a round: keep the student when this round end is a member.
    pub fn after_round(
        &mut self,
        rounds_done: usize,
        student: impl FnOnce() -> Result<Policy, LearnerError>,
        dir: Option<&Path>,
    ) -> Result<(), LearnerError> {
        if !self.member_rounds.contains(&rounds_done) {
            return Ok(());
        }
        let policy = student()?;
        if let Some(dir) = dir {
            write_file_atomic(&path(dir, rounds_done), &policy.to_bytes()?)?;
        }
        self.kept.push(policy);
        Ok(())
    }

    /// The final student with the snapshots as further members (unchanged without snapshots).
    pub fn join(self, last: Policy) -> Result<Policy, LearnerError> {
        if self.kept.is_empty() {
            return Ok(last);
        }
        let parts: Vec<Policy> = std::iter::once(last).chain(self.kept).collect();
        Ok(Policy::ensemble_of(&parts)?)
    }
}
