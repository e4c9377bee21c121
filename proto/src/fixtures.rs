//! Deterministic, valid example batches shaped like the real ones, for tests, benches and wire-size
//! measurements in this and other crates.

use crate::batch::{BatchData, BatchTag, EpisodeSummary};
use crate::domain::{CriticInput, ObsMode, Phase};

/// Width of the teacher's privileged state (`sim::TEACHER_OBS_DIM`).
pub const STATE_DIM: usize = 34;
/// One gate-corner frame: 16 corners × (u, v).
pub const CORNER_FRAME_DIM: usize = 32;
pub const ACTION_DIM: usize = 4;

/// Phase I: state observations, the critic sees them too.
pub fn teacher_batch(steps: usize, envs: usize, seed: u64) -> BatchData {
    build(Shape { steps, envs, mode: ObsMode::State, obs_dim: STATE_DIM, history: 0 }, seed, false)
}

/// Phase III: one corner frame per step, an H-frame context and an asymmetric critic.
pub fn student_batch(steps: usize, envs: usize, history: usize, seed: u64) -> BatchData {
    let shape = Shape { steps, envs, mode: ObsMode::CornerFrames, obs_dim: CORNER_FRAME_DIM, history };
    build(shape, seed, false)
}

/// Phase IL: student frames with teacher labels and no critic.
pub fn labelled_student_batch(steps: usize, envs: usize, history: usize, seed: u64) -> BatchData {
    let shape = Shape { steps, envs, mode: ObsMode::CornerFrames, obs_dim: CORNER_FRAME_DIM, history };
    build(shape, seed, true)
}

struct Shape {
    steps: usize,
    envs: usize,
    mode: ObsMode,
    obs_dim: usize,
    history: usize,
}

/// xorshift: fixtures need variety, not quality.
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }

    fn fill(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.next() * 2.0 - 1.0).collect()
    }
}

fn build(s: Shape, seed: u64, labelled: bool) -> BatchData {
    let mut rng = Noise(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    let n = s.steps * s.envs;
    let critic_input = match (s.mode, labelled) {
        (ObsMode::State, _) => CriticInput::Obs,
        (_, true) => CriticInput::None,
        (_, false) => CriticInput::Privileged { dim: STATE_DIM },
    };
    let dc = critic_input.dim(s.obs_dim);
    // Every 50th step of env 0 ends by the time limit, every 70th of env 1 by a crash.
    let truncated: Vec<bool> = (0..n).map(|i| i % s.envs == 0 && (i / s.envs) % 50 == 49).collect();
    let terminated: Vec<bool> = (0..n).map(|i| i % s.envs == 1 % s.envs && (i / s.envs) % 70 == 69).collect();
    let final_index: Vec<u32> =
        if dc == 0 { Vec::new() } else { (0..n as u32).filter(|&i| truncated[i as usize]).collect() };
    let episodes = (0..n)
        .filter(|&i| truncated[i] || terminated[i])
        .map(|i| EpisodeSummary {
            env: (i % s.envs) as u32,
            episode_return: 10.0 + f64::from(rng.next()),
            length: 50,
            gates_passed: 3,
            laps: 0,
            crashed: terminated[i],
        })
        .collect();
    BatchData {
        tag: BatchTag {
            actor_id: 1,
            policy_version: 0,
            seq: 0,
            assignment_id: 1,
            phase: if labelled {
                Phase::Il
            } else if s.mode == ObsMode::State {
                Phase::Teacher
            } else {
                Phase::Rl
            },
            env_seeds: (0..s.envs as u64).map(|e| seed ^ (e << 32)).collect(),
        },
        steps: s.steps,
        envs: s.envs,
        obs_mode: s.mode,
        obs_dim: s.obs_dim,
        obs: rng.fill(n * s.obs_dim),
        history_len: s.history,
        history_context: rng.fill(s.envs * s.history.saturating_sub(1) * s.obs_dim),
        critic_input,
        privileged_obs: match critic_input {
            CriticInput::Privileged { dim } => rng.fill(n * dim),
            CriticInput::None | CriticInput::Obs => Vec::new(),
        },
        action_dim: ACTION_DIM,
        actions: rng.fill(n * ACTION_DIM),
        log_probs: rng.fill(n),
        rewards: rng.fill(n),
        terminated,
        truncated,
        teacher_actions: labelled.then(|| rng.fill(n * ACTION_DIM)),
        final_critic_obs: rng.fill(final_index.len() * dc),
        final_index,
        last_critic_obs: rng.fill(s.envs * dc),
        episodes,
    }
}
