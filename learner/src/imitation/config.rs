//! Phase II settings and the quantities derived from them (round sizes, gradient steps).

use serde::{Deserialize, Serialize};
use sim::EvalConfig;

use crate::error::LearnerError;
use crate::imitation::mixer::RollIn;
use crate::imitation::schedule::{BetaSchedule, LinearThenConstant};

/// Which imitation algorithm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum IlMethod {
    /// Teacher rollouts only (β ≡ 1).
    Bc,
    /// β-mixed rollouts over rounds, aggregated (Ross et al. 2011).
    #[default]
    Dagger,
}

/// What the student's action regression minimises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ActionLoss {
    /// Mean squared error per action component (the paper's text: "mean square error").
    #[default]
    Mse,
    /// Mean Euclidean norm ‖π_student − π_teacher‖ per sample (the paper's equation, which has no
    /// square). Its gradient does not vanish as an error gets small, so small corrections keep
    /// their weight against large ones.
    Norm,
}

/// Phase II. The budget is in env steps; the paper's "5M samples, batch 512, ~100 epochs, lr
/// 1e-3 → 1e-5 over the first 50 epochs" maps to `total_steps = 5e6`, `batch_size = 512`,
/// `epochs = 100`, `lr_decay_fraction = 0.5`.
///
/// **Epochs.** One epoch is `total_steps` training samples (a pass over the final dataset's
/// size). With DAgger the dataset grows, so the `epochs × total_steps / batch_size` gradient
/// steps are spread over the rounds in proportion to the aggregate's size after each round
/// (every round trains the same number of passes over what it has). The learning rate decays
/// over the first `lr_decay_fraction` of those steps, then stays at `lr_end`. The paper's 100
/// epochs of a 5M dataset are ~10⁶ steps, far beyond 2 CPU cores, so presets use fewer epochs;
/// the schedule's shape is kept.
///
/// BC collects its data in `rounds` chunks too (all β = 1) so the two share checkpoints and
/// curves; with β ≡ 1 that is the same data distribution as one big collection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImitationConfig {
    pub method: IlMethod,
    /// Env steps collected in total.
    pub total_steps: u64,
    pub num_envs: usize,
    pub rounds: usize,
    /// β_i of DAgger (ignored by BC).
    pub beta: BetaSchedule,
    /// The teacher flies the first steps of some episodes before the β-mixture takes over
    /// (`[il.rollin]`, off by default; see `imitation::mixer`).
    pub rollin: RollIn,
    /// Training passes, in units of `total_steps` samples (see above).
    pub epochs: f64,
    pub batch_size: usize,
    pub lr_start: f64,
    pub lr_end: f64,
    pub lr_decay_fraction: f64,
    /// Restart the decay in every DAgger round (over that round's share of the steps) instead of
    /// once over the whole phase. With one global decay the last rounds — the most on-policy
    /// data, and most of the gradient steps, since steps follow the aggregate's size — train at
    /// `lr_end` only (10 rounds, fraction 0.5: rounds 7–10 at 1e-5).
    pub lr_per_round: bool,
    /// The regression loss (logs report the MSE either way, so runs compare).
    pub loss: ActionLoss,
    /// Global gradient-norm clip (≤ 0: off).
    pub max_grad_norm: f32,
    /// Weight of the auxiliary loss that regresses the privileged attitude, velocity and body
    /// rates from the student's TCN embedding (0: off; see `imitation::aux_target`). Training
    /// only: the deployed student still sees its own input alone.
    pub aux_weight: f32,
    /// Row shards per minibatch gradient (threads).
    pub threads: usize,
    /// Samples of the first round the input statistics are fitted on (then frozen).
    pub norm_samples: usize,
    /// Gradient steps per `losses/bc_loss` line.
    pub log_every: usize,
    /// Evaluation after every round (`trials = 0`: none).
    pub eval: EvalConfig,
    /// Keep the per-round data files after the phase finished (they are needed only to resume).
    pub keep_data: bool,
    /// Add the students of the last `snapshots` round ends before the final one to the final
    /// student as ensemble members (a snapshot ensemble, 0: off). With `lr_per_round` every
    /// round restarts at `lr_start` and settles at `lr_end`, so each round ends in its own
    /// minimum: the snapshots cost no gradient steps or samples, only inference. DAgger's own
    /// rollouts use the network being trained.
    pub snapshots: usize,
}

impl Default for ImitationConfig {
    fn default() -> Self {
        Self {
            method: IlMethod::Dagger,
            total_steps: 5_000_000,
            num_envs: 64,
            rounds: 10,
            beta: BetaSchedule::default(),
            rollin: RollIn::default(),
            epochs: 4.0,
            batch_size: 512,
            lr_start: 1e-3,
            lr_end: 1e-5,
            lr_decay_fraction: 0.5,
            lr_per_round: false,
            loss: ActionLoss::Mse,
            max_grad_norm: 10.0,
            aux_weight: 0.0,
            threads: 2,
            norm_samples: 50_000,
            log_every: 50,
            eval: EvalConfig { trials: 16, max_steps: 1500, ..EvalConfig::default() },
            keep_data: false,
            snapshots: 0,
        }
    }
}

impl ImitationConfig {
    /// The `paper` preset's imitation: the defaults with the DAgger schedule that measured best
    /// on SplitS corners at 5M samples (docs/results.md, "The paper preset's DAgger schedule"):
    /// 20 rounds with β × 0.85 per round instead of 10 with β halving, and a learning rate that
    /// restarts every round, from 2e-3 down to `lr_end` over the round. The slower β keeps the
    /// teacher in the mixture long enough for the rounds to cover the whole track; the restart
    /// trains the last, most on-policy rounds at a useful rate.
    pub fn paper_schedule() -> Self {
        Self {
            rounds: 20,
            beta: BetaSchedule { decay: 0.85, ..BetaSchedule::default() },
            lr_start: 2e-3,
            lr_decay_fraction: 1.0,
            lr_per_round: true,
            ..Self::default()
        }
    }

    pub fn validate(&self) -> Result<(), LearnerError> {
        let bad = |key, reason: &str| Err(LearnerError::Config { key, reason: reason.to_string() });
        if self.total_steps == 0 {
            return bad("il.total_steps", "must be ≥ 1");
        }
        if self.num_envs == 0 {
            return bad("il.num_envs", "must be ≥ 1");
        }
        if self.rounds == 0 || self.rounds as u64 > self.steps_per_env_total() {
            return bad("il.rounds", "must be ≥ 1 and at most the steps per env");
        }
        if !self.beta.is_valid() {
            return bad("il.beta", "initial, decay and min must be in [0, 1]");
        }
        self.rollin.validate()?;
        if !(self.epochs.is_finite() && self.epochs >= 0.0) {
            return bad("il.epochs", "must be ≥ 0");
        }
        if self.batch_size == 0 {
            return bad("il.batch_size", "must be ≥ 1");
        }
        if !(self.lr_start.is_finite()
            && self.lr_end.is_finite()
            && self.lr_start >= 0.0
            && self.lr_end >= 0.0)
        {
            return bad("il.lr_start", "learning rates must be finite and ≥ 0");
        }
        if !(0.0..=1.0).contains(&self.lr_decay_fraction) {
            return bad("il.lr_decay_fraction", "must be in [0, 1]");
        }
        if !(self.aux_weight.is_finite() && self.aux_weight >= 0.0) {
            return bad("il.aux_weight", "must be finite and ≥ 0");
        }
        if self.threads == 0 {
            return bad("il.threads", "must be ≥ 1");
        }
        if self.log_every == 0 {
            return bad("il.log_every", "must be ≥ 1");
        }
        if self.snapshots >= self.rounds {
            return bad("il.snapshots", "must be below il.rounds (the final round is always a member)");
        }
        Ok(())
    }

    pub fn steps_per_env_total(&self) -> u64 {
        self.total_steps.div_ceil(self.num_envs.max(1) as u64)
    }

    /// β of round `r` for this method.
    pub fn beta_at(&self, round: usize) -> f64 {
        match self.method {
            IlMethod::Bc => 1.0,
            IlMethod::Dagger => self.beta.beta(round),
        }
    }

    /// The round plan: steps per env of every round (the remainder goes to the first rounds).
    pub fn steps_per_env(&self) -> Vec<usize> {
        let total = self.steps_per_env_total() as usize;
        let (base, rem) = (total / self.rounds, total % self.rounds);
        (0..self.rounds).map(|r| base + (r < rem) as usize).collect()
    }

    /// Total gradient steps of the phase.
    pub fn total_grad_steps(&self) -> u64 {
        let collected = self.steps_per_env_total() * self.num_envs as u64;
        (self.epochs * collected as f64 / self.batch_size as f64).ceil() as u64
    }

    /// Gradient steps after rounds `0..=r`, proportional to the cumulative aggregate size.
    pub fn grad_steps_through(&self, round: usize) -> u64 {
        let sizes = self.steps_per_env();
        let mut agg = 0u128;
        let mut cum = Vec::with_capacity(sizes.len());
        for s in &sizes {
            agg += *s as u128;
            cum.push(agg);
        }
        let total: u128 = cum.iter().sum();
        let upto: u128 = cum[..=round.min(cum.len() - 1)].iter().sum();
        (self.total_grad_steps() as u128 * upto / total.max(1)) as u64
    }

    /// The learning rate of gradient step `step` (counted over the phase), which round `round`
    /// takes (see [`lr_per_round`](Self::lr_per_round)).
    pub fn lr_at(&self, round: usize, step: u64) -> f64 {
        if !self.lr_per_round {
            return self.lr_schedule().at(step);
        }
        let begin = if round == 0 { 0 } else { self.grad_steps_through(round - 1) };
        let len = self.grad_steps_through(round).saturating_sub(begin);
        let decay_steps = (self.lr_decay_fraction * len as f64).round() as u64;
        LinearThenConstant { start: self.lr_start, end: self.lr_end, decay_steps }
            .at(step.saturating_sub(begin))
    }

    pub fn lr_schedule(&self) -> LinearThenConstant {
        LinearThenConstant {
            start: self.lr_start,
            end: self.lr_end,
            decay_steps: (self.lr_decay_fraction * self.total_grad_steps() as f64).round() as u64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_plan_covers_the_budget_and_spreads_steps_by_aggregate_size() {
        let c = ImitationConfig {
            total_steps: 1000,
            num_envs: 10,
            rounds: 3,
            epochs: 2.0,
            batch_size: 10,
            ..Default::default()
        };
        assert_eq!(c.steps_per_env(), [34, 33, 33]);
        assert_eq!(c.total_grad_steps(), 200);
        // aggregates 34, 67, 100 → shares 34/201, 101/201, 1
        assert_eq!(c.grad_steps_through(0), 200 * 34 / 201);
        assert_eq!(c.grad_steps_through(1), 200 * 101 / 201);
        assert_eq!(c.grad_steps_through(2), 200);
        assert_eq!(c.lr_schedule().decay_steps, 100);
        assert_eq!(c.beta_at(2), 0.25);
        assert_eq!(ImitationConfig { method: IlMethod::Bc, ..c.clone() }.beta_at(2), 1.0);
        assert!(ImitationConfig { rounds: 0, ..c.clone() }.validate().is_err());
        assert!(ImitationConfig { snapshots: 2, ..c.clone() }.validate().is_ok());
        assert!(ImitationConfig { snapshots: 3, ..c.clone() }.validate().is_err());
        // One decay over the phase, or one per round restarting at each round's first step.
        let (r1, r2) = (c.grad_steps_through(0), c.grad_steps_through(1));
        assert_eq!(c.lr_at(1, r1), c.lr_schedule().at(r1));
        let per = ImitationConfig { lr_per_round: true, ..c.clone() };
        assert_eq!(per.lr_at(0, 0), c.lr_start);
        assert_eq!(per.lr_at(1, r1), c.lr_start);
        let mid = r1 + (r2 - r1) / 4;
        assert!(per.lr_at(1, mid) < c.lr_start && per.lr_at(1, mid) > c.lr_end);
        assert_eq!(per.lr_at(1, r2 - 1), c.lr_end, "decayed by the round's middle");
        assert!(c.validate().is_ok());
    }
}
