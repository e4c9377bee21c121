//! The learner's [`BatchSink`]: checks that a valid batch is what the current phase trains, lets
//! the [`Ledger`] decide how much of it counts, converts that part and queues it for the trainer.
//! A run of several phases switches the sink to each phase's shape, ledger and queue in turn;
//! between phases (and between DAgger rounds) it takes nothing.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use proto::{CriticInput, ObsMode, Phase, ValidatedBatch};
use tokio::sync::{Mutex, mpsc, watch};
use transport::ingest::{Accepted, BatchSink, SinkRejection, VersionCell};

use crate::rollout::RolloutBatch;
use crate::service::convert::{Cut, to_rollout};
use crate::service::labelled::LabelledPiece;
use crate::service::ledger::Ledger;

/// What the phase trains on; anything else is the sender's mistake (INVALID_ARGUMENT), except a
/// batch of another phase, which is UNAVAILABLE (the actor has not been reassigned yet).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BatchShape {
    pub phase: Phase,
    pub obs_mode: ObsMode,
    pub obs_dim: usize,
    pub critic_input: CriticInput,
    pub action_dim: usize,
    /// T of every batch (the assignment's `rollout_steps`).
    pub steps: usize,
    /// H of every frame window (0 in state mode): the trainer cuts windows of H frames, so a batch
    /// of another H would be misread or break the update.
    pub history_len: usize,
}

/// What the trainer receives: PPO pieces, or labelled imitation frames (phase IL).
#[derive(Debug)]
pub enum Piece {
    Rollout(RolloutBatch),
    Labelled(LabelledPiece),
}

/// Which batches of a valid shape a phase takes, by the policy version that collected them.
#[derive(Debug)]
pub enum Admission {
    /// Only batches of exactly the current version (a DAgger round's data must come from that
    /// round's student and β).
    ExactVersion,
    /// PPO: batches no more than the pacing's `max_lag` versions old when they are trained on.
    Paced(Pacing),
}

/// The PPO trainer's position, which the sink paces batches by. The ingest checks a batch's lag
/// when it arrives, but a batch then waits in the queue behind whole iterations, and each
/// iteration's update publishes one more version: with actors faster than the update, the
/// teacher phase trained on data 4 versions old under `max_policy_lag = 1`. Made by [`pacing`].
#[derive(Debug)]
pub struct Pacing {
    /// (index of the iteration the trainer trains next or is training, counted from the
    /// phase's ledger's start; the version that iteration updates)
    position: watch::Receiver<(u64, u64)>,
    max_lag: u64,
    /// The actors that sent a batch in the last [`SENDING_WITHIN`]: (actor id, columns of its
    /// last batch, when it came). Their next batches are expected before the next one of the
    /// actor being answered.
    senders: Vec<(u64, usize, Instant)>,
}

/// An actor that sent a batch this recently counts as one that will send another.
const SENDING_WITHIN: Duration = Duration::from_secs(10);

/// The trainer's side of [`Pacing`], held by the [`GrpcSource`](super::source::GrpcSource).
/// Dropping it (the trainer is gone) releases any batch the sink holds back.
#[derive(Debug)]
pub struct TrainerPosition(watch::Sender<(u64, u64)>);

/// A pacing of PPO batches at `max_lag` versions, and the position the trainer reports to it.
pub fn pacing(max_lag: u64) -> (Pacing, TrainerPosition) {
    let (tx, rx) = watch::channel((0, 0));
    (Pacing { position: rx, max_lag, senders: Vec::new() }, TrainerPosition(tx))
}

impl TrainerPosition {
    /// The trainer's next (or current) iteration is `index`, trained under `version`.
    pub fn receiving(&self, index: u64, version: u64) {
        self.0.send_replace((index, version));
    }
}

impl Pacing {
    /// The version iteration `index` will update: each iteration before it publishes one.
    fn trained_under(&self, index: u64) -> i64 {
        let (at, version) = *self.position.borrow();
        version as i64 + (index as i64 - at as i64)
    }

    /// Versions between a batch of `batch_version` and the policy it will update in iteration
    /// `index`. Negative for an actor that already holds a version the trainer has published but
    /// not yet reported its position under.
    fn lag_when_trained(&self, batch_version: u64, index: u64) -> i64 {
        self.trained_under(index) - batch_version as i64
    }

    /// The oldest policy version a batch filling iteration `index` may have.
    fn oldest_useful(&self, index: u64) -> u64 {
        (self.trained_under(index) - self.max_lag as i64).max(0) as u64
    }

    /// The oldest policy version that `actor`'s next batch may have, answered when its batch of
    /// `envs` columns has just been claimed. The other actors that are sending are counted ahead
    /// of it: with two actors whose batches each fill half an iteration, the first of a pair would
    /// otherwise be told that its policy still fits, roll out a batch, and find the iteration
    /// filled by the second actor's batch (in the paper preset's fine-tuning, one stale batch for
    /// every update). Counting them moves the answer one iteration on at most, and only with a
    /// lag limit of at least 1: the version that iteration needs is then published once the
    /// iterations already filled are trained, whoever sends, so an actor told to wait for it
    /// never waits on a batch another actor fails to send. (At lag 0 that version would need
    /// the iteration being filled, which may wait on the answered actor's own next batch.)
    fn next_useful(&mut self, actor: u64, envs: usize, ledger: &Ledger, now: Instant) -> u64 {
        self.senders.retain(|s| s.0 != actor && now.duration_since(s.2) < SENDING_WITHIN);
        let ahead: usize = self.senders.iter().map(|s| s.1).sum();
        self.senders.push((actor, envs, now));
        let bump = self.max_lag > 0 && ahead >= ledger.room();
        self.oldest_useful(ledger.iteration() + u64::from(bump))
    }

    /// Waits until a batch of the trainer's newest policy would fit iteration `index`; false when
    /// the trainer has gone. Holding back a stale batch holds back its actor, which would
    /// otherwise collect batch after batch that cannot be used (the lag of a queued slot does not
    /// shrink as the trainer moves: the version moves with it).
    async fn wait_for_room(&mut self, index: u64) -> bool {
        loop {
            let at = self.position.borrow_and_update().0;
            if index.saturating_sub(at) <= self.max_lag {
                return true;
            }
            if self.position.changed().await.is_err() {
                return false;
            }
        }
    }
}

struct Active {
    shape: BatchShape,
    ledger: Ledger,
    tx: mpsc::Sender<Piece>,
    admission: Admission,
}

/// Clones share the state: the ingest service holds one, the phase driver switches another.
#[derive(Clone)]
pub struct LearnerSink {
    version: VersionCell,
    /// Held across the queue send, so pieces enter the queue in the order the ledger claimed
    /// them (the trainer relies on it to find iteration boundaries).
    active: Arc<Mutex<Option<Active>>>,
    /// Set by [`shut`](Self::shut): the server is gone, so no later phase or round opens.
    shut: Arc<AtomicBool>,
}

impl LearnerSink {
    /// A sink serving one PPO phase (Phase I's learner).
    pub fn new(
        shape: BatchShape,
        version: VersionCell,
        ledger: Ledger,
        (tx, pacing): (mpsc::Sender<Piece>, Pacing),
    ) -> Self {
        let s = Self::idle(version);
        let admission = Admission::Paced(pacing);
        *s.active.try_lock().expect("new") = Some(Active { shape, ledger, tx, admission });
        s
    }

    /// A sink that takes nothing until [`switch`](Self::switch).
    pub fn idle(version: VersionCell) -> Self {
        Self { version, active: Arc::new(Mutex::new(None)), shut: Arc::default() }
    }

    /// From now on take batches of `shape` into `tx` until `ledger` is done. Call from the
    /// training thread (blocking).
    pub fn switch(&self, shape: BatchShape, ledger: Ledger, tx: mpsc::Sender<Piece>, admission: Admission) {
        let mut active = self.active.blocking_lock();
        if !self.shut.load(Ordering::Acquire) {
            *active = Some(Active { shape, ledger, tx, admission });
        }
    }

    /// Take nothing, for good (the server has stopped): drops the trainer's queue sender, so a
    /// trainer waiting for pieces gets none and ends, and makes later `switch`es no-ops. Async,
    /// for the server's side.
    pub async fn shut(&self) {
        let mut active = self.active.lock().await;
        self.shut.store(true, Ordering::Release);
        *active = None;
    }

    /// Take nothing (between phases and rounds). Blocking, like `switch`.
    pub fn close(&self) {
        *self.active.blocking_lock() = None;
    }

    fn check(&self, a: &Active, b: &ValidatedBatch) -> Result<(), SinkRejection> {
        let s = &a.shape;
        if b.tag.phase != s.phase {
            return Err(SinkRejection::Unavailable(format!(
                "batch of phase {:?}, the learner is in phase {:?}",
                b.tag.phase, s.phase
            )));
        }
        if matches!(a.admission, Admission::ExactVersion) && b.tag.policy_version != self.version.get() {
            return Err(SinkRejection::Unavailable(format!(
                "batch of policy v{}, this round collects with v{} only",
                b.tag.policy_version,
                self.version.get()
            )));
        }
        let got = (b.obs_mode, b.obs_dim, b.critic_input, b.action_dim, b.steps, b.history_len);
        let want = (s.obs_mode, s.obs_dim, s.critic_input, s.action_dim, s.steps, s.history_len);
        if got != want {
            return Err(SinkRejection::Mismatch(format!(
                "batch is (obs, obs_dim, critic, action_dim, T, H) = {got:?}, the learner trains {want:?}"
            )));
        }
        if s.phase == Phase::Il && b.teacher_actions.is_none() {
            return Err(SinkRejection::Mismatch("an imitation batch needs teacher labels".into()));
        }
        Ok(())
    }
}

impl BatchSink for LearnerSink {
    fn policy_version(&self) -> u64 {
        self.version.get()
    }

    async fn accept(&self, batch: ValidatedBatch) -> Result<Accepted, SinkRejection> {
        let mut guard = self.active.lock().await;
        let Some(active) = guard.as_mut() else {
            return Err(SinkRejection::Unavailable("the learner is between phases".into()));
        };
        self.check(active, &batch)?;
        if active.ledger.done() {
            return Err(SinkRejection::Unavailable("the phase budget is reached".into()));
        }
        // The queue slot first, the claim after: this future is dropped mid-await when the
        // sender's stream dies (an actor killed while the queue is full). A claim made before
        // that await would count columns the trainer never receives, and it would wait for
        // them forever. From the claim on nothing awaits.
        let Ok(slot) = active.tx.reserve().await else {
            // the trainer is gone; nothing it did not train on is reported as accepted
            return Err(SinkRejection::Unavailable("the learner has stopped taking batches".into()));
        };
        // After the wait, when the trainer has moved on as far as it will before this claim.
        let index = active.ledger.iteration();
        if let Admission::Paced(p) = &mut active.admission {
            let v = batch.tag.policy_version;
            let lag = p.lag_when_trained(v, index);
            if lag > p.max_lag as i64 {
                if !p.wait_for_room(index).await {
                    return Err(SinkRejection::Unavailable("the learner has stopped taking batches".into()));
                }
                return Err(SinkRejection::Stale(format!(
                    "batch of policy v{v} would be trained {lag} versions later, in iteration {index}"
                )));
            }
        }
        let Some((envs, steps)) = active.ledger.claim(batch.envs) else {
            return Err(SinkRejection::Unavailable("the phase budget is reached".into()));
        };
        let cut = Cut { envs, steps };
        let piece = if active.shape.phase == Phase::Il {
            Piece::Labelled(LabelledPiece::from_batch(&batch, cut))
        } else {
            Piece::Rollout(to_rollout(&batch, cut))
        };
        slot.send(piece);
        let next_useful_version = match &mut active.admission {
            Admission::Paced(p) => {
                p.next_useful(batch.tag.actor_id, batch.envs, &active.ledger, Instant::now())
            }
            Admission::ExactVersion => 0,
        };
        Ok(Accepted { samples: (envs * steps) as u64, next_useful_version })
    }
}

#[cfg(test)]
mod tests {
    use std::future::Future;
    use std::pin::pin;
    use std::task::{Context, Poll, Waker};

    use super::*;

    /// A sink that trains batches shaped like `b` (of its version, the learner's) into a queue of
    /// `queue` pieces: iterations of 4 columns (two batches of 2 envs × 4 steps), a budget of
    /// `iterations`, PPO's admission with `max_policy_lag` 1.
    fn sink_taking(
        b: &ValidatedBatch,
        queue: usize,
        iterations: u64,
    ) -> (LearnerSink, mpsc::Receiver<Piece>, TrainerPosition) {
        let shape = BatchShape {
            phase: b.tag.phase,
            obs_mode: b.obs_mode,
            obs_dim: b.obs_dim,
            critic_input: b.critic_input,
            action_dim: b.action_dim,
            steps: b.steps,
            history_len: b.history_len,
        };
        let (tx, rx) = mpsc::channel(queue);
        let version = VersionCell::default();
        version.set(b.tag.policy_version);
        let (pacing, position) = pacing(1);
        position.receiving(0, b.tag.policy_version);
        let ledger = Ledger::new(16 * iterations, 0, 4, 4);
        (LearnerSink::new(shape, version, ledger, (tx, pacing)), rx, position)
    }

    /// A batch whose accept is dropped while it waits for a full queue (its actor died) claims
    /// nothing: the next batch fills the iteration and the trainer gets whole iterations.
    #[test]
    fn an_accept_dropped_while_the_queue_is_full_claims_nothing() {
        let batch = |seed| {
            proto::fixtures::teacher_batch(4, 2, seed).validate(&proto::BatchLimits::default()).unwrap()
        };
        let (sink, mut rx, ..) = sink_taking(&batch(1), 1, 2);
        let mut cx = Context::from_waker(Waker::noop());
        let mut poll_once = |b| match pin!(sink.accept(b)).poll(&mut cx) {
            Poll::Ready(r) => Some(r.map(|a| a.samples)),
            Poll::Pending => None,
        };
        assert_eq!(poll_once(batch(2)), Some(Ok(8)), "the queue has room for one piece");
        assert_eq!(poll_once(batch(3)), None, "the queue is full: it waits, and is dropped");
        assert!(rx.try_recv().is_ok());
        for seed in 4..7 {
            assert_eq!(poll_once(batch(seed)), Some(Ok(8)));
            assert!(rx.try_recv().is_ok());
        }
        assert!(matches!(poll_once(batch(7)), Some(Err(SinkRejection::Unavailable(_)))), "budget met");
    }

    /// A student batch whose windows are of another H is refused (INVALID_ARGUMENT on the wire)
    /// and claims nothing; one of the learner's H is trained on.
    #[test]
    fn a_batch_of_another_history_length_is_a_mismatch() {
        let batch = |h, seed| {
            proto::fixtures::student_batch(4, 2, h, seed).validate(&proto::BatchLimits::default()).unwrap()
        };
        let (sink, mut rx, ..) = sink_taking(&batch(8, 1), 4, 2);
        let mut cx = Context::from_waker(Waker::noop());
        let mut poll_once = |b| match pin!(sink.accept(b)).poll(&mut cx) {
            Poll::Ready(r) => r.map(|a| a.samples),
            Poll::Pending => panic!("the queue has room"),
        };
        for h in [4, 16] {
            let r = poll_once(batch(h, 2));
            assert!(matches!(&r, Err(SinkRejection::Mismatch(m)) if m.contains("H)")), "H {h}: {r:?}");
        }
        assert!(rx.try_recv().is_err(), "nothing reached the trainer");
        assert_eq!(poll_once(batch(8, 3)), Ok(8), "the first accepted batch claims from zero");
    }

    /// A batch that would wait in the queue behind whole iterations, and be trained on more than
    /// `max_policy_lag` versions after its policy, is held back (and its actor with it) until the
    /// trainer moves on, then refused as stale, claiming nothing; a batch of the new version then
    /// fills that iteration. A held batch is released when the trainer goes.
    #[test]
    fn a_batch_queued_past_the_policy_lag_is_held_then_stale() {
        let batch = |version, seed| {
            let mut b = proto::fixtures::teacher_batch(4, 2, seed);
            b.tag.policy_version = version;
            b.validate(&proto::BatchLimits::default()).unwrap()
        };
        fn poll<F: Future>(f: std::pin::Pin<&mut F>) -> Poll<F::Output> {
            f.poll(&mut Context::from_waker(Waker::noop()))
        }
        let (sink, mut rx, position) = sink_taking(&batch(5, 1), 8, 4);
        let accept = |b| match poll(pin!(sink.accept(b))) {
            Poll::Ready(r) => r.map(|a| (a.samples, a.next_useful_version)),
            Poll::Pending => panic!("the queue has room and the batch is fresh"),
        };
        let accept_now = |b| accept(b).map(|(samples, _)| samples);
        // The trainer receives iteration 0 under v5: iterations 0 and 1 take v5 (lag 0 and 1).
        // Each answer names the oldest policy the next batch may have: once iteration 1 is full,
        // iteration 2 needs v6, and the actors wait for it.
        for (seed, next_useful) in [(2, 4), (3, 5), (4, 5), (5, 6)] {
            assert_eq!(accept(batch(5, seed)), Ok((8, next_useful)), "seed {seed}");
        }
        let mut held = pin!(sink.accept(batch(5, 6)));
        assert!(poll(held.as_mut()).is_pending(), "iteration 2 would train v5 two versions later");
        position.receiving(1, 6);
        let r = poll(held.as_mut());
        assert!(matches!(&r, Poll::Ready(Err(SinkRejection::Stale(m))) if m.contains("2 versions")), "{r:?}");
        assert_eq!(accept_now(batch(6, 7)), Ok(8), "iteration 2 starts with v6, lag 1");
        assert_eq!(accept_now(batch(6, 8)), Ok(8));
        let mut held = pin!(sink.accept(batch(6, 9)));
        assert!(poll(held.as_mut()).is_pending(), "iteration 3 would train v6 two versions later");
        drop(position);
        assert!(matches!(poll(held.as_mut()), Poll::Ready(Err(SinkRejection::Unavailable(_)))));
        assert_eq!(std::iter::from_fn(|| rx.try_recv().ok()).count(), 6, "only accepted batches queued");
    }

    /// Two actors whose batches each fill half an iteration: each answer counts the other
    /// actor's next batch ahead of the answered one's, so the first of a pair waits for the
    /// policy the iteration after needs (it used to be told v5 still fits, and its next batch
    /// found iteration 1 filled and was stale).
    #[test]
    fn the_other_actors_next_batches_are_counted_ahead() {
        let batch = |actor, seed| {
            let mut b = proto::fixtures::teacher_batch(4, 2, seed);
            (b.tag.actor_id, b.tag.policy_version) = (actor, 5);
            b.validate(&proto::BatchLimits::default()).unwrap()
        };
        let (sink, _rx, _position) = sink_taking(&batch(1, 1), 8, 4);
        let mut cx = Context::from_waker(Waker::noop());
        let mut answer = |b| match pin!(sink.accept(b)).poll(&mut cx) {
            Poll::Ready(r) => r.map(|a| a.next_useful_version),
            Poll::Pending => panic!("the queue has room and the batch is fresh"),
        };
        // (actor, the next batch's oldest useful version): iteration k is trained under v(5 + k).
        let answers: Vec<_> =
            [1, 2, 1, 2].into_iter().zip(2..).map(|(a, seed)| (a, answer(batch(a, seed)))).collect();
        assert_eq!(answers, [(1, Ok(4)), (2, Ok(5)), (1, Ok(6)), (2, Ok(6))]);
    }

    /// A pacing at `max_lag` whose trainer receives iteration 0 under v5, and a ledger of
    /// 4-column iterations whose first is half claimed (by actor 2, about to be answered).
    fn half_filled_by_actor_2(max_lag: u64) -> (Pacing, TrainerPosition, Ledger, Instant) {
        let (p, position) = pacing(max_lag);
        position.receiving(0, 5);
        let mut ledger = Ledger::new(64, 0, 4, 4);
        ledger.claim(2);
        (p, position, ledger, Instant::now())
    }

    /// An actor that has sent nothing for [`SENDING_WITHIN`] (it died, or was reassigned) is no
    /// longer counted ahead of the others.
    #[test]
    fn a_silent_actor_stops_counting_ahead() {
        let (mut p, _position, mut ledger, t0) = half_filled_by_actor_2(1);
        assert_eq!(p.next_useful(2, 2, &ledger, t0), 4);
        ledger.claim(2);
        ledger.claim(2);
        assert_eq!(p.next_useful(1, 2, &ledger, t0 + Duration::from_secs(1)), 6, "actor 2 fills iteration 1");
        ledger.claim(2);
        ledger.claim(2);
        let later = t0 + SENDING_WITHIN + Duration::from_secs(1);
        assert_eq!(p.next_useful(1, 2, &ledger, later), 6, "actor 2 is silent: iteration 2 has room");
    }

    /// At lag 0 the others are not counted ahead: the version of the iteration after the one
    /// being filled would wait on that iteration, and so perhaps on the answered actor's batch.
    #[test]
    fn at_lag_zero_no_batch_is_counted_ahead() {
        let (mut p, _position, mut ledger, t0) = half_filled_by_actor_2(0);
        assert_eq!(p.next_useful(2, 2, &ledger, t0), 5);
        ledger.claim(2);
        ledger.claim(2);
        assert_eq!(p.next_useful(1, 2, &ledger, t0), 6, "iteration 1, under v6, still has room");
    }
}
