//! When the coordinator evaluates a phase's policy while the phase runs: every
//! `plan.eval_every_samples` accepted samples. (The phase's final evaluation, and Algorithm 1's
//! α requests, are not on this schedule.)

use learner::finetune::RlMethod;
use proto::v1::Phase;

use crate::config::RunConfig;

/// Per phase, the accepted-sample count at which its next periodic evaluation is due.
pub struct EvalSchedule {
    /// `plan.eval_every_samples`; 0: no periodic evaluations.
    every: u64,
    rl: Option<RlMethod>,
    next: Vec<(Phase, u64)>,
}

/// An evaluation taken off the schedule; [`EvalSchedule::defer`] puts it back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Due {
    phase: Phase,
    at: u64,
}

impl EvalSchedule {
    pub fn new(cfg: &RunConfig) -> Self {
        Self { every: cfg.plan.eval_every_samples, rl: cfg.plan.rl, next: Vec::new() }
    }

    /// The accepted-sample count of a phase's first periodic evaluation. Vanilla fine-tuning,
    /// PIRLNav and RL from scratch evaluate their starting policy at once, as the first
    /// candidate of the phase's selection (as the in-process pipeline does: a fine-tuning that
    /// only loses keeps what it was given); Ours' starting policy is already evaluated, as
    /// r_init, when the learner asks for it.
    fn first(&self, phase: Phase) -> u64 {
        match (phase, self.rl) {
            (Phase::Rl, Some(m)) if m != RlMethod::Ours => 0,
            _ => self.every,
        }
    }

    /// Whether `phase`'s evaluation is due at `accepted` samples. If it is, the schedule moves
    /// to the first period after `accepted`: a learner that ran past several periods between two
    /// polls gets one evaluation, not one per period.
    pub fn take(&mut self, phase: Phase, accepted: u64) -> Option<Due> {
        if self.every == 0 {
            return None;
        }
        let i = match self.next.iter().position(|n| n.0 == phase) {
            Some(i) => i,
            None => {
                self.next.push((phase, self.first(phase)));
                self.next.len() - 1
            }
        };
        let next = &mut self.next[i].1;
        if accepted < *next {
            return None;
        }
        let due = Due { phase, at: *next };
        while *next <= accepted {
            *next = next.saturating_add(self.every);
        }
        Some(due)
    }

    /// An evaluation that could not run yet (the learner restarting, or still serving the
    /// previous phase's policy) is due again at the next poll.
    pub fn defer(&mut self, due: Due) {
        if let Some(n) = self.next.iter_mut().find(|n| n.0 == due.phase) {
            n.1 = due.at;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Vanilla fine-tuning and PIRLNav evaluate their starting policy as soon as the RL phase
    /// begins (their selection's first candidate); Ours does through r_init, and every other
    /// phase waits for its first period.
    #[test]
    fn only_a_fine_tuning_without_r_init_evaluates_its_start_at_once() {
        let mut cfg = RunConfig::default();
        cfg.plan.eval_every_samples = 1000;
        for (method, rl_first) in
            [(RlMethod::Ours, 1000), (RlMethod::Vanilla, 0), (RlMethod::Pirlnav, 0), (RlMethod::Scratch, 0)]
        {
            cfg.plan.rl = Some(method);
            let s = EvalSchedule::new(&cfg);
            assert_eq!(s.first(Phase::Rl), rl_first, "{method:?}");
            assert_eq!(s.first(Phase::Il), 1000, "{method:?}");
            assert_eq!(s.first(Phase::Teacher), 1000, "{method:?}");
        }
    }

    fn every_1000() -> EvalSchedule {
        let mut cfg = RunConfig::default();
        cfg.plan.eval_every_samples = 1000;
        cfg.plan.rl = Some(RlMethod::Vanilla);
        EvalSchedule::new(&cfg)
    }

    #[test]
    fn one_evaluation_per_period_however_far_the_learner_ran() {
        let mut s = every_1000();
        assert_eq!(s.take(Phase::Il, 999), None);
        assert!(s.take(Phase::Il, 1000).is_some());
        assert_eq!(s.take(Phase::Il, 1999), None, "the next one is at 2000");
        assert!(s.take(Phase::Il, 4500).is_some(), "2000–4000 passed between two polls");
        assert_eq!(s.take(Phase::Il, 4999), None, "one evaluation for them, the next at 5000");
        assert!(s.take(Phase::Il, 5000).is_some());
    }

    #[test]
    fn phases_keep_their_own_schedules() {
        let mut s = every_1000();
        assert!(s.take(Phase::Il, 1200).is_some());
        assert!(s.take(Phase::Rl, 0).is_some(), "the RL phase's start, at once");
        assert_eq!(s.take(Phase::Rl, 999), None);
        assert_eq!(s.take(Phase::Il, 1999), None, "IL's schedule did not move");
        assert!(s.take(Phase::Rl, 1000).is_some());
    }

    /// A deferred evaluation is due again at the same count, and taking it then moves the
    /// schedule on as if it had run the first time.
    #[test]
    fn a_deferred_evaluation_is_due_at_the_next_poll() {
        let mut s = every_1000();
        let due = s.take(Phase::Rl, 0).expect("due at the start");
        assert_eq!(s.take(Phase::Rl, 0), None, "taken");
        s.defer(due);
        assert_eq!(s.take(Phase::Rl, 0), Some(due), "due again, unchanged");
        assert_eq!(s.take(Phase::Rl, 999), None);
        let late = s.take(Phase::Rl, 2100).expect("due");
        s.defer(late);
        assert!(s.take(Phase::Rl, 2300).is_some(), "still due after more samples");
        assert_eq!(s.take(Phase::Rl, 2999), None);
    }

    #[test]
    fn no_periodic_evaluation_when_the_period_is_zero() {
        let mut cfg = RunConfig::default();
        cfg.plan.eval_every_samples = 0;
        cfg.plan.rl = Some(RlMethod::Vanilla);
        let mut s = EvalSchedule::new(&cfg);
        assert_eq!(s.take(Phase::Rl, 0), None, "not even the start");
        assert_eq!(s.take(Phase::Il, u64::MAX), None);
    }
}
