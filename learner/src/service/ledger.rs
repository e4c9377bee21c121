//! The budget ledger: decides, batch by batch and in arrival order, how much of each actor batch
//! the learner takes, so the phase ends with exactly `budget` accepted samples.

/// Every iteration trains on `num_envs` columns of `steps` steps; the last iteration's `steps`
/// shrinks to what is left. Requires `budget` to be a multiple of `num_envs` (checked by the
/// caller's config validation) and `accepted` to be a whole number of iterations' columns.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Ledger {
    budget: u64,
    accepted: u64,
    num_envs: usize,
    t_len: usize,
    /// Columns already claimed in the iteration being filled.
    filled: usize,
    /// Steps per column of the iteration being filled.
    iter_steps: usize,
    /// Iterations completely claimed since this ledger was made: the index of the one being
    /// filled.
    iteration: u64,
}

impl Ledger {
    /// Starts at `accepted` (a resumed learner starts from its checkpoint's count).
    pub fn new(budget: u64, accepted: u64, num_envs: usize, t_len: usize) -> Self {
        let mut l = Self { budget, accepted, num_envs, t_len, filled: 0, iter_steps: 0, iteration: 0 };
        l.iter_steps = l.steps_for_next_iteration();
        l
    }

    fn steps_for_next_iteration(&self) -> usize {
        let left = self.budget.saturating_sub(self.accepted) / self.num_envs as u64;
        left.min(self.t_len as u64) as usize
    }

    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    /// The index, from this ledger's start, of the iteration the next claim goes into.
    pub fn iteration(&self) -> u64 {
        self.iteration
    }

    /// Columns the iteration being filled still takes.
    pub fn room(&self) -> usize {
        self.num_envs - self.filled
    }

    pub fn done(&self) -> bool {
        self.iter_steps == 0
    }

    /// Claims the leading part of a batch of `envs` columns (of `t_len` steps): `(columns,
    /// steps)` to keep, or `None` once the budget is met.
    pub fn claim(&mut self, envs: usize) -> Option<(usize, usize)> {
        if self.done() || envs == 0 {
            return None;
        }
        let cols = envs.min(self.num_envs - self.filled);
        let steps = self.iter_steps;
        self.filled += cols;
        self.accepted += (cols * steps) as u64;
        if self.filled == self.num_envs {
            self.filled = 0;
            self.iteration += 1;
            self.iter_steps = self.steps_for_next_iteration();
        }
        Some((cols, steps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_of_any_width_meet_the_budget_exactly() {
        // 8 envs × 16 steps per iteration, budget 3.5 iterations; actor batches of 3 envs.
        let mut l = Ledger::new(8 * 16 * 3 + 8 * 8, 0, 8, 16);
        let mut per_iter = Vec::new();
        let mut cols = 0;
        while let Some((c, s)) = l.claim(3) {
            cols += c;
            if cols == 8 {
                per_iter.push(s);
                cols = 0;
            }
        }
        assert_eq!(per_iter, vec![16, 16, 16, 8]);
        assert_eq!(l.iteration(), 4);
        assert_eq!(l.accepted(), 8 * 16 * 3 + 8 * 8);
        assert!(l.done());
    }

    #[test]
    fn a_resumed_ledger_continues_from_its_count() {
        let mut l = Ledger::new(64, 32, 4, 8);
        assert_eq!(l.claim(4), Some((4, 8)));
        assert_eq!(l.claim(4), None);
        assert_eq!(l.accepted(), 64);
    }
}
