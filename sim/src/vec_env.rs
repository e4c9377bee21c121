//! E environments stepped in parallel with rayon into flat, preallocated buffers.
//!
//! Each environment owns its random stream (derived from the run seed and its index), so results do
//! not depend on how rayon schedules the work. Stepping allocates nothing.

use rayon::prelude::*;

use crate::SimError;
use crate::env::{Env, EnvConfig, EnvShared, EpisodeStats};
use crate::observation::TEACHER_OBS_DIM;
use crate::track::Track;

/// Environments per rayon task: one env step is a few microseconds, so tiny tasks would be mostly
/// scheduling overhead.
const MIN_ENVS_PER_TASK: usize = 16;

pub struct VecEnv {
    shared: EnvShared,
    envs: Vec<Env>,
    auto_reset: bool,
    done: Vec<bool>,
    teacher_obs: Vec<f32>,
    final_teacher_obs: Vec<f32>,
    student_obs: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    finished: Vec<Option<EpisodeStats>>,
}

impl VecEnv {
    /// `num_envs` environments on the builtin track `cfg.track`.
    pub fn new(cfg: &EnvConfig, num_envs: usize, seed: u64) -> Result<Self, SimError> {
        Self::with_track(cfg, Track::builtin(&cfg.track)?, num_envs, seed)
    }

    /// `num_envs` environments on an already-resolved track (e.g. read from a user's file).
    pub fn with_track(cfg: &EnvConfig, track: Track, num_envs: usize, seed: u64) -> Result<Self, SimError> {
        if num_envs == 0 {
            return Err(SimError::Invalid { key: "num_envs".into(), reason: "must be >= 1".into() });
        }
        let shared = EnvShared::new(cfg, track)?;
        let envs: Vec<Env> = (0..num_envs).map(|i| Env::new(&shared, i, seed)).collect();
        let sd = if cfg.student_obs { cfg.student_obs_dim() } else { 0 };
        let mut v = Self {
            envs,
            auto_reset: true,
            done: vec![false; num_envs],
            teacher_obs: vec![0.0; num_envs * TEACHER_OBS_DIM],
            final_teacher_obs: vec![0.0; num_envs * TEACHER_OBS_DIM],
            student_obs: vec![0.0; num_envs * sd.max(1)],
            rewards: vec![0.0; num_envs],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            finished: vec![None; num_envs],
            shared,
        };
        v.write_all_obs();
        Ok(v)
    }

    /// Evaluation mode: each environment runs exactly one episode and then stays done (its actions
    /// are ignored), so `num_envs` trials give `num_envs` episodes.
    pub fn single_episode(mut self) -> Self {
        self.auto_reset = false;
        self
    }

    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    pub fn config(&self) -> &EnvConfig {
        &self.shared.cfg
    }

    pub fn shared(&self) -> &EnvShared {
        &self.shared
    }

    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// Whether every environment has finished its episode (single-episode mode only).
    pub fn all_done(&self) -> bool {
        !self.auto_reset && self.done.iter().all(|d| *d)
    }

    /// Per-environment done flags of single-episode mode.
    pub fn done(&self) -> &[bool] {
        &self.done
    }

    /// Steps every environment with its slice of `actions` (E × 4). Environments whose episode ended
    /// are reset (auto-reset mode) and their observations are those of the new episode; the episode's
    /// last privileged observation is in [`VecEnv::final_teacher_obs`].
    pub fn step(&mut self, actions: &[f32]) {
        assert_eq!(actions.len(), self.envs.len() * 4, "actions must be num_envs × 4");
        let shared = &self.shared;
        let auto_reset = self.auto_reset;
        let student_chunk = self.student_chunk();
        (
            self.envs.par_iter_mut(),
            actions.par_chunks(4),
            self.teacher_obs.par_chunks_mut(TEACHER_OBS_DIM),
            self.final_teacher_obs.par_chunks_mut(TEACHER_OBS_DIM),
            self.student_obs.par_chunks_mut(student_chunk),
            self.rewards.par_iter_mut(),
            self.terminated.par_iter_mut(),
            self.truncated.par_iter_mut(),
            self.finished.par_iter_mut(),
            self.done.par_iter_mut(),
        )
            .into_par_iter()
            .with_min_len(MIN_ENVS_PER_TASK)
            .for_each(|(env, a, obs, final_obs, student, reward, term, trunc, finished, done)| {
                if *done {
                    *reward = 0.0;
                    *term = false;
                    *trunc = false;
                    return;
                }
                let action = [a[0], a[1], a[2], a[3]];
                let r = env.step(shared, &action);
                *reward = r.reward as f32;
                *term = r.terminated;
                *trunc = r.truncated;
                if r.terminated || r.truncated {
                    env.write_teacher_obs(final_obs);
                    *finished = Some(*env.stats());
                    if auto_reset {
                        env.reset(shared);
                    } else {
                        *done = true;
                    }
                }
                env.write_teacher_obs(obs);
                if shared.cfg.student_obs {
                    env.write_student_obs(student);
                }
            });
    }

    /// Privileged observations after the last step (E × [`TEACHER_OBS_DIM`]).
    pub fn teacher_obs(&self) -> &[f32] {
        &self.teacher_obs
    }

    /// Privileged observations at the end of the episodes that ended in the last step (rows of other
    /// environments are stale). Used to bootstrap truncated episodes.
    pub fn final_teacher_obs(&self) -> &[f32] {
        &self.final_teacher_obs
    }

    /// Student observations after the last step (E × H × corner_dim, oldest frame first); empty
    /// unless `student_obs` is enabled.
    pub fn student_obs(&self) -> &[f32] {
        if self.shared.cfg.student_obs { &self.student_obs } else { &[] }
    }

    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }

    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }

    /// Episodes finished since the last call, in environment order.
    pub fn drain_episodes(&mut self) -> Vec<EpisodeStats> {
        self.finished.iter_mut().filter_map(Option::take).collect()
    }

    /// Appends finished episodes to `out` without allocating when it has capacity.
    pub fn drain_episodes_into(&mut self, out: &mut Vec<EpisodeStats>) {
        out.extend(self.finished.iter_mut().filter_map(Option::take));
    }

    fn student_chunk(&self) -> usize {
        if self.shared.cfg.student_obs { self.shared.cfg.student_obs_dim() } else { 1 }
    }

    fn write_all_obs(&mut self) {
        let student_chunk = self.student_chunk();
        for ((env, obs), student) in self
            .envs
            .iter()
            .zip(self.teacher_obs.chunks_mut(TEACHER_OBS_DIM))
            .zip(self.student_obs.chunks_mut(student_chunk))
        {
            env.write_teacher_obs(obs);
            env.write_student_obs(student);
        }
    }
}
