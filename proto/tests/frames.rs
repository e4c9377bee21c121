//! Sending frames loses nothing: the windows the learner rebuilds equal the windows a `sim`-style
//! frame history (reset to fill at episode start, push one frame per step) gave the policy.

use proptest::prelude::*;
use proto::BatchData;
use proto::fixtures::student_batch;

/// The actor's side: a ring of the last `h` frames per env, reset at every episode start.
struct History {
    frames: Vec<Vec<f32>>,
    fill: f32,
    dim: usize,
}

impl History {
    fn new(h: usize, dim: usize, fill: f32) -> Self {
        Self { frames: vec![vec![fill; dim]; h], fill, dim }
    }

    fn reset(&mut self) {
        for f in &mut self.frames {
            f.fill(self.fill);
        }
    }

    fn push(&mut self, frame: &[f32]) {
        self.frames.remove(0);
        self.frames.push(frame.to_vec());
        assert_eq!(frame.len(), self.dim);
    }

    fn window(&self) -> Vec<f32> {
        self.frames.concat()
    }
}

/// Plays `warmup` steps before the batch and `t` inside it with episodes ending where `ends`
/// says; returns the batch the actor sends and the windows its policy saw.
fn rollout(t: usize, e: usize, h: usize, warmup: usize, ends: &[bool]) -> (BatchData, Vec<f32>) {
    let mut b = student_batch(t, e, h, 5);
    let d = b.obs_dim;
    let fill = b.obs_mode.fill();
    let frame =
        |s: usize, env: usize| -> Vec<f32> { (0..d).map(|j| (s * 1000 + env * 10 + j) as f32).collect() };
    let ended = |s: usize, env: usize| ends[(s * e + env) % ends.len()];
    let mut seen = Vec::new();
    b.history_context.clear();
    let mut hist: Vec<History> = (0..e).map(|_| History::new(h, d, fill)).collect();
    for s in 0..warmup + t {
        for (env, hs) in hist.iter_mut().enumerate() {
            if s > 0 && ended(s - 1, env) {
                hs.reset();
            }
            hs.push(&frame(s, env));
            if s == warmup {
                // The context the actor sends: the window at step 0 without step 0's own frame.
                let w = hs.window();
                b.history_context.extend_from_slice(&w[..(h - 1) * d]);
            }
            if s >= warmup {
                let i = ((s - warmup) * e + env) * d;
                b.obs[i..i + d].copy_from_slice(&frame(s, env));
                let k = (s - warmup) * e + env;
                b.terminated[k] = ended(s, env);
                b.truncated[k] = false;
            }
        }
        if s >= warmup {
            // Windows in batch order (t-major) are collected after all envs stepped.
            for hs in &hist {
                seen.extend(hs.window());
            }
        }
    }
    b.final_index.clear();
    b.final_critic_obs.clear();
    (b, seen)
}

#[test]
fn windows_match_the_actors_history_across_episode_ends_and_the_batch_start() {
    // Ends every 3rd step of env 0 and never in env 1; the batch starts mid-episode.
    let ends: Vec<bool> = (0..2 * 9).map(|i| i % 2 == 0 && (i / 2) % 3 == 2).collect();
    let (b, seen) = rollout(9, 2, 4, 5, &ends);
    assert_eq!(b.windows(), seen);
}

#[test]
fn a_validated_batch_rebuilds_the_same_windows() {
    let (b, seen) = rollout(6, 3, 8, 2, &[false, false, true, false, false]);
    let v = b.validate(&proto::BatchLimits::default()).unwrap();
    assert_eq!(v.windows(), seen);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn windows_always_match(
        t in 1usize..10, e in 1usize..4, h in 1usize..7, warmup in 0usize..8,
        ends in prop::collection::vec(prop::bool::weighted(0.2), 1..40),
    ) {
        let (b, seen) = rollout(t, e, h, warmup, &ends);
        prop_assert_eq!(b.windows(), seen);
    }
}
