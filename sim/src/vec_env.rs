//! E environments stepped in parallel with rayon into flat, preallocated buffers.
//!
//! Each environment owns its random stream (derived from the run seed and its index), so results do
//! not depend on how rayon schedules the work. Stepping allocates nothing.

use rayon::prelude::*;

use crate::SimError;
use crate::batch::{self, LANES, LaneCommand, LaneState, LaneVehicle};
use crate::env::{Env, EnvConfig, EnvShared, EpisodeStats};
use crate::observation::TEACHER_OBS_DIM;
use crate::track::Track;

/// Environments per rayon task: one env step is a microsecond or two, so tiny tasks would be mostly
/// scheduling overhead. A multiple of [`LANES`], so only the last task can have a short block.
const ENVS_PER_TASK: usize = 4 * LANES;

/// Scratch for one block of [`LANES`] environments' batched physics (on the stack of a rayon task).
#[derive(Default)]
struct Lanes {
    state: LaneState,
    vehicle: LaneVehicle,
    command: LaneCommand,
}

impl Lanes {
    /// Runs the control step of up to [`LANES`] envs with their `actions` (4 per env, from the
    /// block's first env on); a short block repeats its first env in the unused lanes.
    #[inline]
    fn integrate(&mut self, shared: &EnvShared, block: &[Env], actions: &[f32]) {
        for l in 0..LANES {
            let (env, a) = if l < block.len() {
                (&block[l], &actions[4 * l..4 * l + 4])
            } else {
                (&block[0], &actions[..4])
            };
            self.state.set(l, env.state());
            self.vehicle.set(l, env.vehicle());
            self.command.set(l, &env.command(&[a[0], a[1], a[2], a[3]]));
        }
        batch::step(
            &self.vehicle,
            &shared.cfg.aero,
            &mut self.state,
            &self.command,
            shared.dt,
            shared.substeps,
        );
    }
}

pub struct VecEnv {
    shared: EnvShared,
    envs: Vec<Env>,
    auto_reset: bool,
    done: Vec<bool>,
    teacher_obs: Vec<f32>,
    final_teacher_obs: Vec<f32>,
    student_obs: Vec<f32>,
    corner_frames: Vec<f32>,
    history_output: bool,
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
            corner_frames: vec![0.0; num_envs * if cfg.student_obs { cfg.corner_dim() } else { 1 }],
            history_output: true,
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

    /// Only the newest corner frame per environment is written ([`VecEnv::corner_frames`]); the
    /// H-frame history copy ([`VecEnv::student_obs`]) is skipped. For consumers that store frames and
    /// build windows themselves (an H-frame copy per step is H times the memory traffic).
    pub fn frames_only(mut self) -> Self {
        self.history_output = false;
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
        let frame_chunk = self.frame_chunk();
        let history_output = self.history_output;
        (
            self.envs.par_chunks_mut(ENVS_PER_TASK),
            actions.par_chunks(4 * ENVS_PER_TASK),
            self.teacher_obs.par_chunks_mut(TEACHER_OBS_DIM * ENVS_PER_TASK),
            self.final_teacher_obs.par_chunks_mut(TEACHER_OBS_DIM * ENVS_PER_TASK),
            self.student_obs.par_chunks_mut(student_chunk * ENVS_PER_TASK),
            self.corner_frames.par_chunks_mut(frame_chunk * ENVS_PER_TASK),
            self.rewards.par_chunks_mut(ENVS_PER_TASK),
            self.terminated.par_chunks_mut(ENVS_PER_TASK),
            self.truncated.par_chunks_mut(ENVS_PER_TASK),
            self.finished.par_chunks_mut(ENVS_PER_TASK),
            self.done.par_chunks_mut(ENVS_PER_TASK),
        )
            .into_par_iter()
            .for_each(
                |(envs, actions, obs, final_obs, student, frame, reward, term, trunc, finished, done)| {
                    let mut lanes = Lanes::default();
                    for (b, block) in envs.chunks_mut(LANES).enumerate() {
                        let first = b * LANES;
                        // The physics of the block at once; lanes of finished envs (single-episode mode) and
                        // the padding of a short last block are integrated too and thrown away.
                        lanes.integrate(shared, block, &actions[4 * first..]);
                        for (l, env) in block.iter_mut().enumerate() {
                            let i = first + l;
                            if done[i] {
                                reward[i] = 0.0;
                                term[i] = false;
                                trunc[i] = false;
                                continue;
                            }
                            let a = &actions[4 * i..4 * i + 4];
                            let action = [a[0], a[1], a[2], a[3]];
                            let r = env.finish_step(shared, &action, lanes.state.get(l));
                            reward[i] = r.reward as f32;
                            term[i] = r.terminated;
                            trunc[i] = r.truncated;
                            let obs_row = TEACHER_OBS_DIM * i..TEACHER_OBS_DIM * (i + 1);
                            if r.terminated || r.truncated {
                                env.write_teacher_obs(&mut final_obs[obs_row.clone()]);
                                finished[i] = Some(*env.stats());
                                if auto_reset {
                                    env.reset(shared);
                                } else {
                                    done[i] = true;
                                }
                            }
                            env.write_teacher_obs(&mut obs[obs_row]);
                            if shared.cfg.student_obs {
                                env.write_corner_frame(&mut frame[frame_chunk * i..frame_chunk * (i + 1)]);
                                if history_output {
                                    env.write_student_obs(
                                        &mut student[student_chunk * i..student_chunk * (i + 1)],
                                    );
                                }
                            }
                        }
                    }
                },
            );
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

    /// The newest corner frame of every environment (E × corner_dim) after the last step; empty
    /// unless `student_obs` is enabled. Rows of environments that were just reset hold the new
    /// episode's first frame.
    pub fn corner_frames(&self) -> &[f32] {
        if self.shared.cfg.student_obs { &self.corner_frames } else { &[] }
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

    fn frame_chunk(&self) -> usize {
        if self.shared.cfg.student_obs { self.shared.cfg.corner_dim() } else { 1 }
    }

    fn write_all_obs(&mut self) {
        let student_chunk = self.student_chunk();
        let frame_chunk = self.frame_chunk();
        for (((env, obs), student), frame) in self
            .envs
            .iter()
            .zip(self.teacher_obs.chunks_mut(TEACHER_OBS_DIM))
            .zip(self.student_obs.chunks_mut(student_chunk))
            .zip(self.corner_frames.chunks_mut(frame_chunk))
        {
            env.write_teacher_obs(obs);
            env.write_student_obs(student);
            env.write_corner_frame(frame);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_the_newest_history_entry_and_resets_are_reported() {
        let cfg = EnvConfig { student_obs: true, history: 4, max_steps: 5, ..EnvConfig::default() };
        let mut v = VecEnv::new(&cfg, 3, 7).unwrap();
        let d = cfg.corner_dim();
        let hover = [-0.26f32, 0.0, 0.0, 0.0].repeat(3);
        for step in 1..=5 {
            v.step(&hover);
            for e in 0..3 {
                let hist = &v.student_obs()[e * 4 * d..(e + 1) * 4 * d];
                assert_eq!(&hist[3 * d..], &v.corner_frames()[e * d..(e + 1) * d]);
            }
            assert_eq!(v.truncated().iter().all(|t| *t), step == 5);
        }
        let eps = v.drain_episodes();
        assert_eq!(eps.len(), 3);
        assert!(v.drain_episodes().is_empty());
        // after the auto-reset the history is padding except the newest frame
        assert!(v.student_obs()[..3 * d].iter().all(|x| *x == -1.0));
    }

    #[test]
    fn single_episode_mode_freezes_finished_envs() {
        let cfg = EnvConfig { max_steps: 3, ..EnvConfig::default() };
        let mut v = VecEnv::new(&cfg, 2, 1).unwrap().single_episode();
        let hover = [-0.26f32, 0.0, 0.0, 0.0].repeat(2);
        for _ in 0..3 {
            v.step(&hover);
        }
        assert!(v.all_done());
        assert_eq!(v.drain_episodes().len(), 2);
        v.step(&hover);
        assert!(v.drain_episodes().is_empty());
        assert!(v.rewards().iter().all(|r| *r == 0.0));
    }
}
