//! Actors known to the coordinator: assignments, heartbeats, and dead-actor detection by lease.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use proto::v1::{ActorStatus, Assignment};

#[derive(Clone, Debug)]
struct Entry {
    name: String,
    assignment_id: u64,
    policy_version: u64,
    samples_sent: u64,
    samples_per_second: f64,
    last_seen: Instant,
}

/// Ids are never reused, so a batch tag names one actor process for the whole run, across
/// coordinator restarts too: the learner outlives a coordinator and drops a batch whose
/// (actor, assignment, seq) it has seen, so an id handed out again would make a new actor's
/// batches, numbered from 0, look like repeats until they passed the old actor's count.
#[derive(Debug)]
pub struct Registry {
    lease: Duration,
    next_id: u64,
    actors: BTreeMap<u64, Entry>,
    /// Actors declared dead (lease expired) so far.
    pub dead: u64,
}

impl Registry {
    /// The registry of the coordinator's start number `start` of a run (0 for the first): its ids
    /// are `start · 2³² + 1, + 2, …`, disjoint from every earlier start's.
    pub fn new(lease: Duration, start: u32) -> Self {
        Self { lease, next_id: (u64::from(start) << 32) + 1, actors: BTreeMap::new(), dead: 0 }
    }

    /// A new actor id and its assignment from `make(actor_id)`.
    pub fn register(&mut self, name: &str, make: impl FnOnce(u64) -> Assignment) -> (u64, Assignment) {
        let id = self.next_id;
        self.next_id += 1;
        let a = make(id);
        self.actors.insert(
            id,
            Entry {
                name: name.to_string(),
                assignment_id: a.assignment_id,
                policy_version: 0,
                samples_sent: 0,
                samples_per_second: 0.0,
                last_seen: Instant::now(),
            },
        );
        (id, a)
    }

    /// False if the actor is unknown (never registered, or its lease expired).
    pub fn heartbeat(&mut self, id: u64, policy_version: u64, samples_sent: u64, sps: f64) -> bool {
        let Some(e) = self.actors.get_mut(&id) else { return false };
        e.last_seen = Instant::now();
        e.policy_version = policy_version;
        e.samples_sent = samples_sent;
        e.samples_per_second = sps;
        true
    }

    /// Records a new assignment of a known actor (phase switch).
    pub fn reassign(&mut self, id: u64, assignment_id: u64) {
        if let Some(e) = self.actors.get_mut(&id) {
            e.assignment_id = assignment_id;
        }
    }

    /// Forgets actors whose lease expired; returns their ids.
    pub fn reap(&mut self, now: Instant) -> Vec<u64> {
        let dead: Vec<u64> = self
            .actors
            .iter()
            .filter(|(_, e)| now.duration_since(e.last_seen) > self.lease)
            .map(|(&id, _)| id)
            .collect();
        for id in &dead {
            self.actors.remove(id);
        }
        self.dead += dead.len() as u64;
        dead
    }

    pub fn len(&self) -> usize {
        self.actors.len()
    }

    pub fn is_empty(&self) -> bool {
        self.actors.is_empty()
    }

    pub fn status(&self, now: Instant) -> Vec<ActorStatus> {
        self.actors
            .iter()
            .map(|(&id, e)| ActorStatus {
                actor_id: id,
                name: e.name.clone(),
                assignment_id: e.assignment_id,
                policy_version: e.policy_version,
                samples_sent: e.samples_sent,
                samples_per_second: e.samples_per_second,
                heartbeat_age_ms: now.duration_since(e.last_seen).as_millis() as u64,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An actor whose heartbeats stop is reaped once its lease has run out; one that kept beating
    /// is not.
    #[test]
    fn silent_actors_are_reaped_after_their_lease() {
        let mut r = Registry::new(Duration::from_millis(400), 0);
        let (a, _) = r.register("a", |id| Assignment { assignment_id: id, ..Assignment::default() });
        let (b, _) = r.register("b", |id| Assignment { assignment_id: id, ..Assignment::default() });
        assert_ne!(a, b);
        assert!(r.reap(Instant::now()).is_empty(), "nobody is late yet");
        std::thread::sleep(Duration::from_millis(250));
        assert!(r.heartbeat(b, 1, 10, 1.0));
        // a was last seen ≥ 450 ms before this, b ≈ 200 ms.
        let dead = r.reap(Instant::now() + Duration::from_millis(200));
        assert_eq!(dead, [a]);
        assert_eq!((r.len(), r.dead), (1, 1));
        assert!(!r.heartbeat(a, 1, 10, 1.0), "a reaped actor must register again");
        assert!(r.heartbeat(b, 1, 10, 1.0));
    }

    #[test]
    fn a_restarted_coordinator_never_hands_out_an_earlier_starts_ids() {
        let make = |id| Assignment { assignment_id: id * 16, ..Assignment::default() };
        let lease = Duration::from_secs(1);
        let first: Vec<u64> = {
            let mut r = Registry::new(lease, 0);
            (0..3).map(|_| r.register("a", make).0).collect()
        };
        let mut again = Registry::new(lease, 1);
        let (id, a) = again.register("a", make);
        assert_eq!(first, [1, 2, 3]);
        assert!(id > 1 << 32 && !first.contains(&id), "{id}");
        assert!(a.assignment_id > first[2] * 16, "assignment ids stay disjoint too");
    }
}
