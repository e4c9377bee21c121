//! When the learner says it is not collecting (its sink is closed: it trains a DAgger round, is
//! between phases, or its budget is reached), another rollout with the same policy would only be
//! refused too — and on two cores it takes CPU from the learner's training. The actor holds until
//! the policy watch delivers a snapshot (a new version, or the same one again after a learner
//! restart) or the hold times out, whichever is first. The timeout doubles from `initial` to `max`
//! while refusals repeat, so an actor whose learner resumed a round without publishing a new
//! snapshot still probes it within `max`.

use std::sync::Arc;
use std::time::{Duration, Instant};

use policy::Policy;

/// The hold's state: which delivered snapshot was refused, and until when to wait.
#[derive(Debug)]
pub struct Hold {
    initial: Duration,
    max: Duration,
    next: Duration,
    /// The refused snapshot's policy (each delivery decodes a new `Arc`), the deadline, and the
    /// oldest version that ends the hold (0: any new delivery).
    active: Option<(Arc<Policy>, Instant, u64)>,
}

impl Hold {
    pub fn new(initial: Duration, max: Duration) -> Self {
        Self { initial, max, next: initial, active: None }
    }

    /// The learner refused a batch rolled out with `policy`: hold from `now`.
    pub fn refused(&mut self, policy: &Arc<Policy>, now: Instant) {
        self.active = Some((policy.clone(), now + self.next, 0));
        self.next = (self.next * 2).min(self.max);
    }

    /// The learner took a batch but says the next one needs policy version `needed` or newer:
    /// hold until a delivery of that version, or `max` as a safety net, without lengthening
    /// later holds. The learner publishes it once the iterations already filled are trained
    /// (see the sink's pacing); that can take longer than `initial` (an update is 2.5 s in the
    /// paper preset's fine-tuning), and a rollout started when a shorter hold ran out would be
    /// refused as stale.
    pub fn superseded(&mut self, policy: &Arc<Policy>, needed: u64, now: Instant) {
        self.active = Some((policy.clone(), now + self.max, needed));
    }

    /// The learner took a batch: the next refusal holds for `initial` again.
    pub fn accepted(&mut self) {
        self.next = self.initial;
        self.active = None;
    }

    /// How much longer to wait before rolling out with `current` (of `version`), or `None` to
    /// roll out now (`current` is a newer delivery than the refused one, of at least the version
    /// a superseded hold waits for, or the deadline passed).
    pub fn remaining(&mut self, current: &Arc<Policy>, version: u64, now: Instant) -> Option<Duration> {
        let (refused, until, needed) = self.active.as_ref()?;
        if (!Arc::ptr_eq(refused, current) && version >= *needed) || now >= *until {
            self.active = None;
            return None;
        }
        Some(*until - now)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use policy::ActorConfig;
    use policy::burn::tensor::Device;

    fn policy(seed: u64) -> Arc<Policy> {
        Arc::new(Policy::new(&ActorConfig::teacher(8), seed, &Device::flex()).unwrap())
    }

    #[test]
    fn holds_the_refused_snapshot_until_a_new_delivery_or_the_deadline() {
        let (a, b) = (policy(1), policy(2));
        let t0 = Instant::now();
        let mut h = Hold::new(Duration::from_secs(1), Duration::from_secs(4));
        assert_eq!(h.remaining(&a, 1, t0), None, "nothing refused yet");
        h.refused(&a, t0);
        assert_eq!(h.remaining(&a, 1, t0 + Duration::from_millis(300)), Some(Duration::from_millis(700)));
        // A new delivery (even of the same version: another Arc) ends the hold at once.
        assert_eq!(h.remaining(&b, 2, t0 + Duration::from_millis(300)), None);
        assert_eq!(h.remaining(&a, 1, t0 + Duration::from_millis(300)), None, "the hold is over");
        h.refused(&a, t0);
        assert_eq!(h.remaining(&a, 1, t0 + Duration::from_secs(2)), None, "the deadline passed");
    }

    #[test]
    fn repeated_refusals_double_the_hold_up_to_max_and_an_accept_resets_it() {
        let a = policy(1);
        let t0 = Instant::now();
        let mut h = Hold::new(Duration::from_secs(1), Duration::from_secs(4));
        let mut holds = Vec::new();
        for _ in 0..4 {
            h.refused(&a, t0);
            holds.push(h.remaining(&a, 1, t0).unwrap().as_secs());
        }
        assert_eq!(holds, [1, 2, 4, 4]);
        h.accepted();
        assert_eq!(h.remaining(&a, 1, t0), None);
        h.refused(&a, t0);
        assert_eq!(h.remaining(&a, 1, t0), Some(Duration::from_secs(1)));
    }

    #[test]
    fn a_superseded_policy_holds_until_the_version_needed_without_lengthening_later_holds() {
        let (a, b, c) = (policy(1), policy(2), policy(3));
        let t0 = Instant::now();
        let t2 = t0 + Duration::from_secs(2);
        let mut h = Hold::new(Duration::from_secs(1), Duration::from_secs(4));
        for _ in 0..3 {
            h.superseded(&a, 3, t0);
            assert_eq!(h.remaining(&a, 1, t2), Some(Duration::from_secs(2)), "past initial");
        }
        assert_eq!(h.remaining(&b, 2, t2), Some(Duration::from_secs(2)), "a delivery older than needed");
        assert_eq!(h.remaining(&c, 3, t2), None, "the version needed ends it");
        h.superseded(&a, 3, t0);
        assert_eq!(h.remaining(&a, 1, t0 + Duration::from_secs(4)), None, "max is the safety net");
        h.refused(&a, t0);
        assert_eq!(h.remaining(&a, 1, t0), Some(Duration::from_secs(1)), "refusals still start at initial");
    }
}
