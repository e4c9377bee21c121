//! One racing environment: episode logic on top of the dynamics (gates in order, laps, crashes,
//! reward, observations, domain randomisation and evaluation disturbances).
//!
//! `EnvShared` holds what every environment of a run shares read-only (config, camera, nominal
//! vehicle and track); `Env` holds one episode's mutable state. Stepping never fails and never
//! allocates.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::action_noise::{self, ActionNoise};
use crate::aero::AeroModel;
use crate::camera::{Camera, CameraConfig};
use crate::controller::{self, Command};
use crate::dynamics::QuadState;
use crate::imu_noise::{self, ImuError, ImuNoise};
use crate::obs_noise::{self, ObsError, ObsNoise};
use crate::observation::{FrameHistory, TEACHER_OBS_DIM, teacher_observation};
use crate::randomization::RandomizationConfig;
use crate::reward::{self, RewardConfig, RewardInputs, RewardTerms};
use crate::rng::Rng;
use crate::track::{SegmentEvent, Track, TrackSpec};
use crate::vehicle::{Vehicle, VehicleParams};

/// Perturbations applied at evaluation time only (paper Table 3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Disturbances {
    /// probability that a student frame is blanked (all corners read as missing)
    pub blackout_prob: f64,
    /// probability per step of a sudden position jump
    pub jump_prob: f64,
    /// size of a jump, m, in a uniformly random direction
    pub jump_size: f64,
}

/// Everything that defines an environment. All numbers are data (DESIGN.md §3–§7).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// the track's name: a builtin (see [`Track::BUILTIN`]) unless `track_spec` carries the track
    pub track: String,
    /// The track itself, for one that is not builtin: a track file read at the edge is carried in the
    /// config so that every process given it (the learner, the coordinator, stateless actors, a
    /// resumed run) flies the same gates without the file. Its name must be `track`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub track_spec: Option<TrackSpec>,
    pub vehicle: VehicleParams,
    pub aero: AeroModel,
    pub camera: CameraConfig,
    pub reward: RewardConfig,
    pub randomization: RandomizationConfig,
    pub disturbances: Disturbances,
    /// Training-time actuation noise added to every executed action (off by default; see
    /// [`ActionNoise`]). Teachers train with it for recovery margin; evaluation never uses it.
    pub action_noise: ActionNoise,
    /// Training-time error of the privileged observation (off by default; see [`ObsNoise`]).
    /// Teachers train with it to keep the margin an imprecise state estimate needs.
    pub obs_noise: ObsNoise,
    /// The on-board IMU's errors in the attitude and body rates a student frame reads (off by
    /// default; see [`ImuNoise`]). A sensor model: evaluation keeps it.
    pub imu_noise: ImuNoise,
    /// policy rate, Hz
    pub control_hz: f64,
    /// longest physics sub-step, s; the number of RK4 sub-steps is ceil(1/(control_hz·max_substep))
    pub max_substep: f64,
    /// episode time limit in control steps (3000 = 50 s)
    pub max_steps: u32,
    /// edge of the cube of start positions around the track's start, m
    pub start_cube: f64,
    /// end the episode successfully after this many laps (0 = never; evaluation uses 10)
    pub max_laps: u32,
    /// crossing the next gate's plane outside the opening but within this half-width counts as a miss, m
    pub miss_radius: f64,
    /// student history length H
    pub history: usize,
    /// compute the corner observations and history (students); teachers do not need them
    pub student_obs: bool,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            track: "splits".into(),
            track_spec: None,
            vehicle: VehicleParams::default(),
            aero: AeroModel::Nominal,
            camera: CameraConfig::default(),
            reward: RewardConfig::default(),
            randomization: RandomizationConfig::default(),
            disturbances: Disturbances::default(),
            action_noise: ActionNoise::default(),
            obs_noise: ObsNoise::default(),
            imu_noise: ImuNoise::default(),
            control_hz: 60.0,
            max_substep: 0.002,
            max_steps: 3000,
            start_cube: 1.0,
            max_laps: 0,
            miss_radius: 3.0,
            history: 32,
            student_obs: false,
        }
    }
}

impl EnvConfig {
    pub fn dt(&self) -> f64 {
        1.0 / self.control_hz
    }

    pub fn substeps(&self) -> usize {
        (self.dt() / self.max_substep - 1e-9).ceil().max(1.0) as usize
    }

    /// floats in one corner frame
    pub fn corner_dim(&self) -> usize {
        2 * self.camera.slots
    }

    /// floats in one student observation (H frames)
    pub fn student_obs_dim(&self) -> usize {
        self.history * self.corner_dim()
    }

    /// The track this config flies: the one it carries, else the builtin it names.
    pub fn resolve_track(&self) -> Result<Track, SimError> {
        match &self.track_spec {
            Some(spec) if spec.name != self.track => Err(SimError::Invalid {
                key: "env.track".into(),
                reason: format!(
                    "names `{}`, but the track the config carries is `{}`",
                    self.track, spec.name
                ),
            }),
            Some(spec) => Track::from_spec(spec),
            None => Track::builtin(&self.track),
        }
    }

    pub fn validate(&self) -> Result<(), SimError> {
        let check = |ok: bool, key: &str, reason: &str| {
            if ok { Ok(()) } else { Err(SimError::Invalid { key: key.into(), reason: reason.into() }) }
        };
        if self.track_spec.is_some() {
            self.resolve_track()?;
        }
        self.vehicle.validate()?;
        // the reward names its keys from its own table; here they sit under `env`
        self.reward.validate().map_err(|e| match e {
            SimError::Invalid { key, reason } => SimError::Invalid { key: format!("env.{key}"), reason },
            other => other,
        })?;
        check(self.control_hz.is_finite() && self.control_hz > 0.0, "env.control_hz", "must be > 0")?;
        check(self.max_substep.is_finite() && self.max_substep > 0.0, "env.max_substep", "must be > 0")?;
        check(self.max_steps > 0, "env.max_steps", "must be > 0")?;
        check(self.start_cube.is_finite() && self.start_cube >= 0.0, "env.start_cube", "must be >= 0")?;
        check(self.miss_radius.is_finite() && self.miss_radius > 0.0, "env.miss_radius", "must be > 0")?;
        check(self.history >= 1, "env.history", "must be >= 1")?;
        let d = &self.disturbances;
        for (k, p) in [("blackout_prob", d.blackout_prob), ("jump_prob", d.jump_prob)] {
            check((0.0..=1.0).contains(&p), &format!("env.disturbances.{k}"), "must be in [0, 1]")?;
        }
        check(d.jump_size.is_finite() && d.jump_size >= 0.0, "env.disturbances.jump_size", "must be >= 0")?;
        self.randomization.validate()?;
        self.action_noise.validate()?;
        self.obs_noise.validate()?;
        self.imu_noise.validate()?;
        Camera::new(&self.camera)?;
        Ok(())
    }
}

/// Why an episode ended early.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CrashCause {
    GateRim,
    Ground,
    OutOfBounds,
    MissedGate,
    /// the state became non-finite (never seen with sane configs; guarded anyway)
    NonFinite,
}

impl CrashCause {
    pub const ALL: [CrashCause; 5] = [
        CrashCause::GateRim,
        CrashCause::Ground,
        CrashCause::OutOfBounds,
        CrashCause::MissedGate,
        CrashCause::NonFinite,
    ];

    pub fn name(self) -> &'static str {
        match self {
            CrashCause::GateRim => "gate_rim",
            CrashCause::Ground => "ground",
            CrashCause::OutOfBounds => "out_of_bounds",
            CrashCause::MissedGate => "missed_gate",
            CrashCause::NonFinite => "non_finite",
        }
    }
}

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    TimeLimit,
    LapsCompleted,
    Crashed(CrashCause),
}

/// Summary of one finished episode. Plain data (no heap) so finishing an episode does not allocate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    pub env_index: usize,
    pub episode_return: f64,
    pub length: u32,
    pub gates_passed: u32,
    pub laps: u32,
    pub outcome: Outcome,
    /// time of the first lap (includes the start), s
    pub first_lap_time: Option<f64>,
    /// sum and count of the laps after the first, s
    pub later_lap_time_sum: f64,
    pub later_laps: u32,
    /// sum and count of gate-passing errors (distance to the gate centre), m
    pub gate_error_sum: f64,
    pub gate_errors: u32,
    /// the return split by reward component ([`RewardTerms::NAMES`] order)
    pub reward_terms: [f64; 6],
}

/// Read-only data shared by all environments of a run.
#[derive(Clone, Debug)]
pub struct EnvShared {
    pub cfg: EnvConfig,
    pub camera: Camera,
    pub vehicle: Vehicle,
    pub track: Track,
    pub dt: f64,
    pub substeps: usize,
}

impl EnvShared {
    pub fn new(cfg: &EnvConfig, track: Track) -> Result<Self, SimError> {
        cfg.validate()?;
        Ok(Self {
            camera: Camera::new(&cfg.camera)?,
            vehicle: Vehicle::new(cfg.vehicle.clone())?,
            dt: cfg.dt(),
            substeps: cfg.substeps(),
            cfg: cfg.clone(),
            track,
        })
    }
}

/// What one step produced for the learner.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepResult {
    pub reward: f64,
    pub terms: RewardTerms,
    /// ended by a crash or miss (no bootstrapping)
    pub terminated: bool,
    /// ended by the time limit or the lap count (bootstrap from the final observation)
    pub truncated: bool,
}

/// One environment's mutable state.
#[derive(Clone, Debug)]
pub struct Env {
    pub index: usize,
    rng: Rng,
    vehicle: Vehicle,
    track: Track,
    state: QuadState,
    next_gate: usize,
    gates_passed: u32,
    laps: u32,
    step_count: u32,
    lap_start_step: u32,
    last_action: [f32; 4],
    prev_gate_distance: f64,
    stats: EpisodeStats,
    history: Option<FrameHistory>,
    frame: Vec<f32>,
    /// Its own stream, so switching the noise on leaves every other draw (starts, corner noise)
    /// as it was.
    noise_rng: Rng,
    /// The actuation noise of the next step (zero while `action_noise` is off).
    noise: [f32; 4],
    /// Its own stream too, for the same reason.
    obs_noise_rng: Rng,
    /// The error of the privileged observation (zero while `obs_noise` is off).
    obs_error: ObsError,
    /// Its own stream too.
    imu_noise_rng: Rng,
    /// The IMU's error (zero while `imu_noise` is off).
    imu_error: ImuError,
}

/// Decorrelates the actuation-noise stream from the env's main one.
const NOISE_STREAM: u64 = 0xA11C_E5EE_D000_0001;
/// Decorrelates the observation-error stream from the others.
const OBS_NOISE_STREAM: u64 = 0x0B5E_E5EE_D000_0002;
/// Decorrelates the IMU-error stream from the others.
const IMU_NOISE_STREAM: u64 = 0x1B0E_E5EE_D000_0003;

impl Env {
    pub fn new(shared: &EnvShared, index: usize, seed: u64) -> Self {
        let cfg = &shared.cfg;
        let history = cfg.student_obs.then(|| FrameHistory::new(cfg.history, cfg.corner_dim(), -1.0));
        let mut env = Self {
            index,
            rng: Rng::derive(seed, index as u64),
            vehicle: shared.vehicle.clone(),
            track: shared.track.clone(),
            state: QuadState::at_rest(shared.track.start_position, 0.0, shared.vehicle.hover_motor_speeds()),
            next_gate: 0,
            gates_passed: 0,
            laps: 0,
            step_count: 0,
            lap_start_step: 0,
            last_action: [0.0; 4],
            prev_gate_distance: 0.0,
            stats: empty_stats(index),
            history,
            frame: vec![-1.0; cfg.corner_dim()],
            noise_rng: Rng::derive(seed ^ NOISE_STREAM, index as u64),
            noise: [0.0; 4],
            obs_noise_rng: Rng::derive(seed ^ OBS_NOISE_STREAM, index as u64),
            obs_error: [0.0; 9],
            imu_noise_rng: Rng::derive(seed ^ IMU_NOISE_STREAM, index as u64),
            imu_error: [0.0; 9],
        };
        env.reset(shared);
        env
    }

    /// Starts a new episode: randomised vehicle/gates (if enabled), start uniform in the start cube.
    pub fn reset(&mut self, shared: &EnvShared) {
        let cfg = &shared.cfg;
        let dr = &cfg.randomization;
        if dr.enabled {
            self.vehicle = dr.sample_vehicle(&shared.vehicle, &mut self.rng);
            self.track = shared.track.with_gate_scale(dr.sample_gate_scale(&mut self.rng));
        }
        let half = 0.5 * cfg.start_cube;
        let offset = Vector3::new(
            self.rng.range(-half, half),
            self.rng.range(-half, half),
            self.rng.range(-half, half),
        );
        let mut start = self.track.start_position + offset;
        // SplitS starts 0.61 m up, so the lower part of a 1 m cube would begin in ground contact:
        // keep every start at least two radii above the ground.
        start.z = start.z.max(2.0 * self.vehicle.params.radius);
        self.state = QuadState::at_rest(start, self.track.start_yaw, self.vehicle.hover_motor_speeds());
        self.next_gate = 0;
        self.gates_passed = 0;
        self.laps = 0;
        self.step_count = 0;
        self.lap_start_step = 0;
        self.last_action = [0.0; 4];
        self.prev_gate_distance = (self.track.gates[0].center - start).norm();
        self.stats = empty_stats(self.index);
        if cfg.action_noise.is_on() {
            self.noise = cfg.action_noise.initial(&mut self.noise_rng);
        }
        if cfg.obs_noise.is_on() {
            self.obs_error = cfg.obs_noise.initial(&mut self.obs_noise_rng);
        }
        if cfg.imu_noise.is_on() {
            self.imu_error = cfg.imu_noise.initial(&mut self.imu_noise_rng);
        }
        if let Some(h) = &mut self.history {
            h.reset();
        }
        self.observe_frame(shared);
    }

    pub fn state(&self) -> &QuadState {
        &self.state
    }

    pub fn track(&self) -> &Track {
        &self.track
    }

    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    pub fn next_gate(&self) -> usize {
        self.next_gate
    }

    pub fn step_count(&self) -> u32 {
        self.step_count
    }

    /// Statistics of the episode so far (final once the episode is done).
    pub fn stats(&self) -> &EpisodeStats {
        &self.stats
    }

    /// Advances one control step with `action` ∈ [−1, 1]⁴.
    pub fn step(&mut self, shared: &EnvShared, action: &[f32; 4]) -> StepResult {
        let cmd = self.command(action);
        let next =
            controller::step(&self.vehicle, &shared.cfg.aero, &self.state, &cmd, shared.dt, shared.substeps);
        self.finish_step(shared, action, next)
    }

    /// The low-level command for `action` (the first half of [`Env::step`]).
    #[inline]
    pub(crate) fn command(&self, action: &[f32; 4]) -> Command {
        if self.noise == [0.0; 4] {
            return Command::from_action(&self.vehicle, action);
        }
        Command::from_action(&self.vehicle, &action_noise::perturb(action, &self.noise))
    }

    /// The second half of [`Env::step`]: everything after the physics, given the state `next` that
    /// [`controller::step`] produced for [`Env::command`]'s command (computed here or, bit-identically,
    /// by [`crate::batch::step`] together with other environments).
    pub(crate) fn finish_step(
        &mut self,
        shared: &EnvShared,
        action: &[f32; 4],
        mut next: QuadState,
    ) -> StepResult {
        let cfg = &shared.cfg;
        if cfg.action_noise.is_on() {
            cfg.action_noise.advance(&mut self.noise, shared.dt, &mut self.noise_rng);
        }
        if cfg.obs_noise.is_on() {
            cfg.obs_noise.advance(&mut self.obs_error, shared.dt, &mut self.obs_noise_rng);
        }
        if cfg.imu_noise.is_on() {
            cfg.imu_noise.advance(&mut self.imu_error, shared.dt, &mut self.imu_noise_rng);
        }
        let p0 = self.state.position;
        let d = &cfg.disturbances;
        if d.jump_prob > 0.0 && self.rng.bernoulli(d.jump_prob) {
            next.position += random_unit(&mut self.rng) * d.jump_size;
        }
        self.state = next;
        self.step_count += 1;
        let p1 = self.state.position;
        let radius = self.vehicle.params.radius;

        // Events along the segment p0 → p1: the target gate decides pass/miss; every gate's rim,
        // the ground and the world box decide crashes.
        let target = self.next_gate;
        let mut crash = None;
        let mut passed = false;
        let mut pass_error = 0.0;
        if !self.state.is_finite() {
            crash = Some(CrashCause::NonFinite);
        } else {
            match self.track.gates[target].check_segment(&p0, &p1, radius, cfg.miss_radius) {
                SegmentEvent::Passed { error } => {
                    passed = true;
                    pass_error = error;
                    self.stats.gate_error_sum += error;
                    self.stats.gate_errors += 1;
                }
                SegmentEvent::Missed => crash = Some(CrashCause::MissedGate),
                SegmentEvent::Collided => crash = Some(CrashCause::GateRim),
                SegmentEvent::None => {}
            }
            if crash.is_none() && self.track.collides(&p0, &p1, radius) {
                crash = Some(CrashCause::GateRim);
            }
            if crash.is_none() && self.track.outside_world(&p1, radius) {
                crash = Some(if p1.z < radius { CrashCause::Ground } else { CrashCause::OutOfBounds });
            }
        }
        if crash.is_some() {
            passed = false;
        }

        let mut laps_done = false;
        if passed {
            self.gates_passed += 1;
            if target + 1 == self.track.gates.len() {
                self.complete_lap(shared.dt);
                laps_done = cfg.max_laps > 0 && self.laps >= cfg.max_laps;
            }
            self.next_gate = (target + 1) % self.track.gates.len();
        }

        // Reward: progress toward the gate that was the target at the start of the step, perception
        // toward the (possibly new) next gate.
        let r = self.state.rotation();
        let gate_distance = (self.track.gates[target].center - p1).norm();
        let next_center = self.track.gates[self.next_gate].center;
        let camera_angle = if self.state.is_finite() {
            reward::camera_angle(&shared.camera.axis_world(&r), &p1, &next_center)
        } else {
            std::f64::consts::PI
        };
        let omega = self.state.body_rates;
        let terms = reward::compute(
            &cfg.reward,
            &RewardInputs {
                prev_gate_distance: self.prev_gate_distance,
                gate_distance: if gate_distance.is_finite() {
                    gate_distance
                } else {
                    self.prev_gate_distance
                },
                camera_angle,
                action,
                prev_action: &self.last_action,
                body_rates: &if omega.iter().all(|x| x.is_finite()) { omega } else { Vector3::zeros() },
                speed: if self.state.is_finite() { self.state.velocity.norm() } else { 0.0 },
                passed,
                pass_error,
                crashed: crash.is_some(),
            },
        );
        self.prev_gate_distance = (next_center - p1).norm();
        self.last_action = action.map(|x| if x.is_nan() { 0.0 } else { x.clamp(-1.0, 1.0) });
        let total = terms.total();
        self.stats.episode_return += total;
        for (acc, t) in self.stats.reward_terms.iter_mut().zip(terms.as_array()) {
            *acc += t;
        }
        self.stats.length = self.step_count;
        self.stats.gates_passed = self.gates_passed;
        self.stats.laps = self.laps;

        let terminated = crash.is_some();
        let truncated = !terminated && (laps_done || self.step_count >= cfg.max_steps);
        if let Some(c) = crash {
            self.stats.outcome = Outcome::Crashed(c);
        } else if laps_done {
            self.stats.outcome = Outcome::LapsCompleted;
        } else if truncated {
            self.stats.outcome = Outcome::TimeLimit;
        }
        if !terminated {
            self.observe_frame(shared);
        }
        StepResult { reward: total, terms, terminated, truncated }
    }

    fn complete_lap(&mut self, dt: f64) {
        let lap_time = (self.step_count - self.lap_start_step) as f64 * dt;
        if self.laps == 0 {
            self.stats.first_lap_time = Some(lap_time);
        } else {
            self.stats.later_lap_time_sum += lap_time;
            self.stats.later_laps += 1;
        }
        self.laps += 1;
        self.lap_start_step = self.step_count;
    }

    /// Pushes the current corner frame (noisy, with dropout and blackouts) into the history.
    fn observe_frame(&mut self, shared: &EnvShared) {
        let Some(history) = &mut self.history else { return };
        let blackout = shared.cfg.disturbances.blackout_prob;
        if blackout > 0.0 && self.rng.bernoulli(blackout) {
            self.frame.fill(-1.0);
        } else {
            let r = self.state.rotation();
            shared.camera.corner_observation(
                &self.state.position,
                &r,
                &self.track.gates,
                &mut self.rng,
                true,
                &mut self.frame,
            );
        }
        history.push(&self.frame);
    }

    /// Writes the privileged (teacher/critic) observation, with the configured error if
    /// `obs_noise` is on.
    pub fn write_teacher_obs(&self, out: &mut [f32]) {
        debug_assert_eq!(out.len(), TEACHER_OBS_DIM);
        let r: Matrix3<f64> = self.state.rotation();
        teacher_observation(
            &self.state.position,
            &r,
            &self.state.velocity,
            &self.state.body_rates,
            &self.track.gates[self.next_gate],
            &self.last_action,
            out,
        );
        if self.obs_error != [0.0; 9] {
            obs_noise::perturb(out, &self.obs_error);
        }
    }

    /// Turns a privileged observation of this env's current state into what its IMU reports: the
    /// attitude and body rates gain the configured IMU error, the rest stays. Identity while
    /// `imu_noise` is off.
    pub fn sense_imu(&self, obs: &mut [f32]) {
        if self.imu_error != [0.0; 9] {
            imu_noise::perturb(obs, &self.imu_error);
        }
    }

    /// Writes the newest corner frame. No-op unless `student_obs`.
    pub fn write_corner_frame(&self, out: &mut [f32]) {
        if let Some(h) = &self.history {
            out.copy_from_slice(h.latest());
        }
    }

    /// Writes the student observation (H corner frames, oldest first). No-op unless `student_obs`.
    pub fn write_student_obs(&self, out: &mut [f32]) {
        if let Some(h) = &self.history {
            h.write_chronological(out);
        }
    }
}

/// An episode's statistics before its first step.
pub(crate) fn empty_stats(env_index: usize) -> EpisodeStats {
    EpisodeStats {
        env_index,
        episode_return: 0.0,
        length: 0,
        gates_passed: 0,
        laps: 0,
        outcome: Outcome::TimeLimit,
        first_lap_time: None,
        later_lap_time_sum: 0.0,
        later_laps: 0,
        gate_error_sum: 0.0,
        gate_errors: 0,
        reward_terms: [0.0; 6],
    }
}

fn random_unit(rng: &mut Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        let n = v.norm();
        if n > 1e-9 {
            return v / n;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::GRAVITY;

    fn shared(max_steps: u32) -> EnvShared {
        let cfg = EnvConfig { max_steps, student_obs: true, history: 3, ..EnvConfig::default() };
        EnvShared::new(&cfg, Track::builtin("splits").unwrap()).unwrap()
    }

    fn hover_action(env: &Env) -> [f32; 4] {
        Command { collective: GRAVITY, body_rates: Vector3::zeros() }.to_action(env.vehicle())
    }

    #[test]
    fn a_negative_reward_weight_is_refused_with_its_key() {
        let mut cfg = EnvConfig::default();
        cfg.reward.gate_offset = -1.0;
        match cfg.validate() {
            Err(SimError::Invalid { key, .. }) => assert_eq!(key, "env.reward.gate_offset"),
            other => panic!("expected a config error, got {other:?}"),
        }
    }

    /// A config carrying a track that is not builtin keeps it through TOML (how a run directory and
    /// the actors' assignment hold it) and flies it; a name that is not the carried track's is refused.
    #[test]
    fn a_carried_track_survives_toml_and_must_match_the_name() {
        let mut spec = Track::builtin("figure8").unwrap().to_spec();
        spec.name = "my-eight".into();
        spec.gates[0].position[2] += 0.5;
        let cfg =
            EnvConfig { track: "my-eight".into(), track_spec: Some(spec.clone()), ..EnvConfig::default() };
        cfg.validate().unwrap();
        let back: EnvConfig = toml::from_str(&toml::to_string(&cfg).unwrap()).unwrap();
        assert_eq!(back, cfg);
        let track = back.resolve_track().unwrap();
        assert_eq!((track.name.as_str(), track.gates.len()), ("my-eight", 6));
        assert_eq!(track.gates[0].center.z, Track::builtin("figure8").unwrap().gates[0].center.z + 0.5);
        let renamed = EnvConfig { track: "figure8".into(), ..cfg };
        match renamed.validate() {
            Err(SimError::Invalid { key, .. }) => assert_eq!(key, "env.track"),
            other => panic!("expected a config error, got {other:?}"),
        }
        assert!(EnvConfig::default().resolve_track().is_ok_and(|t| t.name == "splits"));
    }

    #[test]
    fn hovering_runs_into_the_time_limit() {
        let sh = shared(120);
        let mut env = Env::new(&sh, 0, 1);
        let a = hover_action(&env);
        for i in 1..=120 {
            let r = env.step(&sh, &a);
            assert!(!r.terminated, "step {i}");
            assert_eq!(r.truncated, i == 120);
        }
        assert_eq!(env.stats().outcome, Outcome::TimeLimit);
        assert_eq!(env.stats().length, 120);
    }

    /// Actuation noise moves the drone off the commanded path, reproducibly per seed, while the
    /// start (drawn from the env's main stream) is the same as without it.
    #[test]
    fn action_noise_perturbs_the_flight_reproducibly_and_leaves_the_start_alone() {
        let clean = shared(600);
        let noisy_cfg = EnvConfig { action_noise: ActionNoise { std: 0.2, tau: 0.1 }, ..clean.cfg.clone() };
        let noisy = EnvShared::new(&noisy_cfg, Track::builtin("splits").unwrap()).unwrap();
        let fly = |sh: &EnvShared, seed: u64| {
            let mut env = Env::new(sh, 0, seed);
            let start = env.state().position;
            let a = hover_action(&env);
            for _ in 0..60 {
                env.step(sh, &a);
            }
            (start, env.state().position)
        };
        let (s0, p0) = fly(&clean, 7);
        let (s1, p1) = fly(&noisy, 7);
        assert_eq!(s0, s1, "the noise has its own random stream");
        assert!((p1 - p0).norm() > 0.05, "one second of σ 0.2 noise moves the drone: {}", (p1 - p0).norm());
        assert_eq!(fly(&noisy, 7), (s1, p1), "same seed, same noise");
        assert_ne!(fly(&noisy, 8).1, p1);
    }

    /// Observation error changes what the agent sees, not what happens: under the same actions
    /// the flight and rewards are the clean env's, the privileged observation differs, and the
    /// evaluation config switches the error off.
    #[test]
    fn obs_noise_perturbs_only_the_privileged_observation() {
        let clean = shared(600);
        let noise = ObsNoise { position: 0.2, attitude_deg: 3.0, velocity: 0.4, tau: 0.1 };
        let noisy_cfg = EnvConfig { obs_noise: noise, ..clean.cfg.clone() };
        let noisy = EnvShared::new(&noisy_cfg, Track::builtin("splits").unwrap()).unwrap();
        let fly = |sh: &EnvShared| {
            let mut env = Env::new(sh, 0, 7);
            let a = hover_action(&env);
            let mut ret = 0.0;
            for _ in 0..60 {
                ret += env.step(sh, &a).reward;
            }
            let mut obs = [0.0f32; TEACHER_OBS_DIM];
            env.write_teacher_obs(&mut obs);
            (env.state().position, ret, obs)
        };
        let (p0, r0, o0) = fly(&clean);
        let (p1, r1, o1) = fly(&noisy);
        assert_eq!((p0, r0), (p1, r1), "the dynamics and rewards use the true state");
        let moved = o0.iter().zip(&o1).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(moved > 0.01, "the observation carries the error: {moved}");
        let eval = crate::eval_env_config(&noisy_cfg, &crate::EvalConfig::default());
        assert!(!eval.obs_noise.is_on());
    }

    #[test]
    fn cutting_the_motors_crashes_into_the_ground_with_the_penalty() {
        let sh = shared(3000);
        let mut env = Env::new(&sh, 0, 2);
        let mut last = StepResult::default();
        for _ in 0..300 {
            last = env.step(&sh, &[-1.0, 0.0, 0.0, 0.0]);
            if last.terminated {
                break;
            }
        }
        assert!(last.terminated && !last.truncated);
        assert_eq!(env.stats().outcome, Outcome::Crashed(CrashCause::Ground));
        assert_eq!(last.terms.crash, -sh.cfg.reward.crash);
        let sum: f64 = env.stats().reward_terms.iter().sum();
        assert!((sum - env.stats().episode_return).abs() < 1e-9);
    }

    #[test]
    fn starts_stay_in_the_cube_and_above_the_ground() {
        let sh = shared(10);
        for i in 0..200 {
            let env = Env::new(&sh, i, 3);
            let d = env.state().position - sh.track.start_position;
            assert!(d.x.abs() <= 0.5 && d.y.abs() <= 0.5 && d.z <= 0.5);
            assert!(env.state().position.z >= 2.0 * sh.vehicle.params.radius);
        }
    }

    #[test]
    fn student_history_is_filled_from_the_camera() {
        let sh = shared(10);
        let env = Env::new(&sh, 0, 4);
        let mut out = vec![0.0; sh.cfg.student_obs_dim()];
        env.write_student_obs(&mut out);
        let dim = sh.cfg.corner_dim();
        // the two older frames are padding, the newest one sees gate 1 from the start
        assert!(out[..2 * dim].iter().all(|x| *x == -1.0));
        assert!(out[2 * dim..].iter().any(|x| *x >= 0.0));
    }
}
