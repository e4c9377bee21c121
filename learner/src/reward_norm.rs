//! Reward scaling by the running standard deviation of the discounted return (gym's
//! `NormalizeReward`, which CleanRL's continuous-control PPO uses).
//!
//! Each env keeps its discounted return; the statistic is updated with the E returns after every
//! step, and a reward is divided by `sqrt(var + eps)` (not centred, so signs are preserved).
//! Env identity is the column of the batch: exact for the in-process source; remote sources
//! must keep an actor's envs in stable columns for the same behaviour.

use policy::RunningNorm;
use serde::{Deserialize, Serialize};

use crate::error::LearnerError;
use crate::rollout::RolloutBatch;

#[derive(Clone, Debug)]
pub struct RewardNorm {
    returns: Vec<f64>,
    stats: RunningNorm,
    gamma: f64,
    clip: f32,
    scratch: Vec<f32>,
}

/// Serialisable state for checkpoints.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RewardNormState {
    pub returns: Vec<f64>,
    pub stats: Vec<u8>,
}

impl RewardNorm {
    pub fn new(n_envs: usize, gamma: f32, clip: f32) -> Self {
        Self {
            returns: vec![0.0; n_envs],
            stats: RunningNorm::new(1),
            gamma: gamma as f64,
            clip,
            scratch: vec![0.0; n_envs],
        }
    }

    /// The divisor currently applied to rewards.
    pub fn scale(&self) -> f32 {
        (self.stats.var()[0] + 1e-8).sqrt() as f32
    }

    /// Write the scaled rewards of `batch` into `out`, advancing the statistics.
    pub fn apply(&mut self, batch: &RolloutBatch, out: &mut Vec<f32>) -> Result<(), LearnerError> {
        let e = batch.n_envs;
        if e != self.returns.len() {
            return Err(LearnerError::Batch(format!(
                "reward normaliser tracks {} envs, batch has {e}",
                self.returns.len()
            )));
        }
        out.clear();
        out.resize(batch.len(), 0.0);
        for t in 0..batch.t_len {
            let row = t * e..(t + 1) * e;
            for (j, i) in row.clone().enumerate() {
                self.returns[j] = self.returns[j] * self.gamma + batch.rewards[i] as f64;
                self.scratch[j] = self.returns[j] as f32;
            }
            self.stats.update(&self.scratch, e)?;
            let s = self.scale();
            for (j, i) in row.enumerate() {
                out[i] = (batch.rewards[i] / s).clamp(-self.clip, self.clip);
                if batch.terminated[i] || batch.truncated[i] {
                    self.returns[j] = 0.0;
                }
            }
        }
        Ok(())
    }

    pub fn state(&self) -> RewardNormState {
        let mut stats = Vec::new();
        self.stats.write_bytes(&mut stats);
        RewardNormState { returns: self.returns.clone(), stats }
    }

    pub fn restore(&mut self, state: &RewardNormState) -> Result<(), LearnerError> {
        if state.returns.len() != self.returns.len() {
            return Err(LearnerError::Checkpoint {
                path: "reward_norm".into(),
                reason: format!("{} env returns saved, {} envs now", state.returns.len(), self.returns.len()),
            });
        }
        self.returns.clone_from(&state.returns);
        self.stats = RunningNorm::read_bytes(&state.stats)?.0;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scales_by_return_std_and_resets_on_done() {
        let mut b = RolloutBatch::with_capacity(3, 2, 1, 1, 1);
        b.rewards = vec![1.0, 2.0, 1.0, 2.0, 1.0, 2.0];
        b.terminated = vec![false, true, false, false, false, false];
        b.truncated = vec![false; 6];
        let mut rn = RewardNorm::new(2, 0.5, 10.0);
        let mut out = Vec::new();
        rn.apply(&b, &mut out).unwrap();
        // Returns: t0 (1, 2) → env 1 resets; t1 (1.5, 2); t2 (1.75, 3).
        let all = [1.0f64, 2.0, 1.5, 2.0, 1.75, 3.0];
        let mean = all.iter().sum::<f64>() / 6.0;
        let var = all.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 6.0;
        let s = (var + 1e-8).sqrt() as f32;
        assert!((rn.scale() - s).abs() < 1e-6);
        assert!((out[5] - 2.0 / s).abs() < 1e-6);
        let st = rn.state();
        let mut rn2 = RewardNorm::new(2, 0.5, 10.0);
        rn2.restore(&st).unwrap();
        assert_eq!(rn2.state(), st);
    }
}
