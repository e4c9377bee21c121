//! What an actor network is fed, for every observation mode (DESIGN.md §5).
//!
//! The teacher sees the privileged state and a corner student the H-frame corner history, both
//! computed by `sim::VecEnv` itself. A pixel student's frame is an image embedding: every env's
//! camera view is rendered (`sim::render_batch`), the batch goes through the frozen encoder once,
//! and the H-frame window of embeddings (optionally next to the corners: "both") is kept here,
//! outside the pure simulator, because the encoder is a burn network. The diagnostic "state"
//! student's windows of privileged states, and the "corners + action" student's frames (corners
//! next to the previous action), are kept here the same way.
//!
//! [`Observer`] is the one place that knows this: rollouts, imitation collection and evaluation
//! call [`Observer::begin`] on fresh envs and [`Observer::advance`] after every step, then read
//! [`Observer::actor_obs`] (windows, or the state) or [`Observer::frames`] (newest frames only,
//! for datasets that build windows themselves).

use std::fmt;
use std::sync::Arc;

use policy::FrameEncoder;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sim::observation::teacher_layout;
use sim::{
    BatchScratch, CornerOrder, EnvConfig, RenderConfig, Renderer, TEACHER_OBS_DIM, VecEnv, render_batch,
};

use crate::corner_tracker::CornerTracker;
use crate::error::LearnerError;
use sim::estimator::{ESTIMATE_DIM, Estimator, FilterTuning};

/// Floats of the previous action in a `CornersAction` frame.
pub const PREV_ACTION_DIM: usize = teacher_layout::LAST_ACTION.end - teacher_layout::LAST_ACTION.start;

/// Floats of the privileged motion (world velocity, body rates) in a `CornersVelocity` frame.
pub const MOTION_DIM: usize = teacher_layout::BODY_RATES.end - teacher_layout::VELOCITY.start;

/// Floats of the privileged attitude and motion in a `CornersOdometry` frame.
pub const ODOMETRY_DIM: usize = teacher_layout::BODY_RATES.end - teacher_layout::ROTATION.start;

/// Floats of the attitude and body rates in a `CornersImu` frame.
pub const IMU_DIM: usize = (teacher_layout::ROTATION.end - teacher_layout::ROTATION.start)
    + (teacher_layout::BODY_RATES.end - teacher_layout::BODY_RATES.start);

/// What one student frame holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ObsMode {
    /// 16 projected gate corners (32 floats).
    #[default]
    Corners,
    /// The frozen encoder's embedding of the rendered camera frame.
    Pixels,
    /// Corners followed by the embedding (the student gives each its own TCN stream).
    Both,
    /// The privileged state (`sim::TEACHER_OBS_DIM` floats) as the frame: a diagnostic student
    /// with the corner student's TCN, imitation and fine-tuning, which separates what the camera
    /// input carries from what the learning machinery can do. In-process only.
    State,
    /// Corners followed by the previous action (4 floats), one TCN stream: what the drone last
    /// commanded is known on board without any state estimate, and with the camera's history it
    /// says how the drone is moving. Not the paper's input (an ablation). In-process only.
    CornersAction,
    /// Corners followed by the privileged velocity and body rates (6 floats), one TCN stream: a
    /// diagnostic that hands the student what it would otherwise have to infer from how the
    /// corners move, leaving only the pose to infer from them. In-process only.
    CornersVelocity,
    /// Corners followed by the privileged attitude (the rotation's first two columns), velocity
    /// and body rates (12 floats): a diagnostic that leaves only where the drone is relative to
    /// the gates to infer from the corners. In-process only.
    CornersOdometry,
    /// Corners followed by the attitude (the rotation's first two columns) and body rates (9
    /// floats): what a flight controller's IMU gives on board (gyro rates, and the attitude its
    /// filter keeps), so the student infers only its velocity and position from the camera. Not
    /// the paper's vision-only input (a variant). Here the values are the simulator's, without
    /// IMU noise or drift. In-process only.
    CornersImu,
    /// Corners followed by each corner's motion per step (its change in u and v between its two
    /// newest detections, across dropouts of up to [`MOTION_GAP`] steps; 0 without two), one TCN
    /// stream; a corner dropped for up to that many steps is shown where its last detection and
    /// motion put it (a tracker's prediction). A function of the corner history alone: the
    /// paper's input, with the frame-to-frame differences a motion estimate needs handed to the
    /// network instead of left for it to learn. In gate order (`env.camera.order = "gate"`) a
    /// slot is a corner; in the paper's u order, where slots shift whenever a corner drops out or
    /// enters, a [`CornerTracker`] matches each frame's detections to the last ones.
    /// In-process only.
    CornersDelta,
    /// The embedding followed by its change since the last frame (0 at an episode's first
    /// frame), one TCN stream: `CornersDelta`'s motion for the pixel student, a function of the
    /// embedding history alone. Not the paper's input (a variant). In-process only.
    PixelsDelta,
    /// Corners followed by an on-board filter's estimate of the attitude (the rotation's first two
    /// columns), velocity and bias-corrected body rates (12 floats, `CornersOdometry`'s layout),
    /// one TCN stream. The filter (`sim::Estimator`, one per env) fuses the gyro — with
    /// `env.imu_noise`'s bias and white noise, its attitude error unused — and the commanded
    /// thrust with the same noisy, u-sorted corner detections against the track's gate map: what a
    /// racing drone's state estimator would hand the student. Not the paper's vision-only input
    /// (a variant). In-process only.
    CornersEkf,
}

impl ObsMode {
    pub fn uses_pixels(self) -> bool {
        matches!(self, ObsMode::Pixels | ObsMode::Both | ObsMode::PixelsDelta)
    }

    /// Window slots before an episode's first frame. Corners pad with −1 (an empty corner slot,
    /// `sim::FrameHistory`'s convention); embeddings with 0 (the wire's `EMBEDDING_FRAMES` fill).
    /// A mixed frame pads with −1 everywhere: the embedding is a ReLU output (≥ 0), so −1 is as
    /// unambiguous there, and one value keeps the dataset's padding a single number.
    pub fn pad(self) -> f32 {
        match self {
            ObsMode::Pixels | ObsMode::PixelsDelta | ObsMode::State => 0.0,
            ObsMode::Corners
            | ObsMode::Both
            | ObsMode::CornersAction
            | ObsMode::CornersVelocity
            | ObsMode::CornersOdometry
            | ObsMode::CornersImu
            | ObsMode::CornersDelta
            | ObsMode::CornersEkf => -1.0,
        }
    }

    /// The slices of the privileged state a corner frame carries after its corners, in order:
    /// the `CornersAction` ablation, the `CornersImu` variant and the `CornersVelocity` /
    /// `CornersOdometry` diagnostics. Empty for the other modes.
    pub fn appended_state(self) -> &'static [std::ops::Range<usize>] {
        const MOTION: std::ops::Range<usize> = teacher_layout::VELOCITY.start..teacher_layout::BODY_RATES.end;
        const ODOMETRY: std::ops::Range<usize> =
            teacher_layout::ROTATION.start..teacher_layout::BODY_RATES.end;
        match self {
            ObsMode::CornersAction => &[teacher_layout::LAST_ACTION],
            ObsMode::CornersVelocity => &[MOTION],
            ObsMode::CornersOdometry => &[ODOMETRY],
            ObsMode::CornersImu => &[teacher_layout::ROTATION, teacher_layout::BODY_RATES],
            ObsMode::Corners
            | ObsMode::Pixels
            | ObsMode::Both
            | ObsMode::State
            | ObsMode::CornersDelta
            | ObsMode::PixelsDelta
            | ObsMode::CornersEkf => &[],
        }
    }

    /// Whether a frame carries the attitude or body rates: the values `env.imu_noise` corrupts.
    pub fn reads_imu(self) -> bool {
        if self == ObsMode::CornersEkf {
            return true; // its filter reads the gyro
        }
        let overlaps =
            |a: &std::ops::Range<usize>, b: &std::ops::Range<usize>| a.start < b.end && b.start < a.end;
        self.appended_state()
            .iter()
            .any(|r| overlaps(r, &teacher_layout::ROTATION) || overlaps(r, &teacher_layout::BODY_RATES))
    }

    /// Floats a frame carries after its corners ([`appended_state`](Self::appended_state)).
    pub fn appended_len(self) -> usize {
        if self == ObsMode::CornersEkf {
            return ESTIMATE_DIM;
        }
        self.appended_state().iter().map(|r| r.len()).sum()
    }
}

/// The camera a pixel student looks through: the renderer settings and the frozen encoder whose
/// resolution they match.
#[derive(Clone)]
pub struct PixelCamera {
    render: RenderConfig,
    encoder: Arc<dyn FrameEncoder>,
}

impl fmt::Debug for PixelCamera {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PixelCamera")
            .field("render", &self.render)
            .field("embed_dim", &self.encoder.embed_dim())
            .finish()
    }
}

/// The default scene at a frozen encoder's `(width, height)`: what a pixel student's camera
/// renders.
pub fn scene_at((width, height): (usize, usize)) -> RenderConfig {
    RenderConfig { width: width as u32, height: height as u32, ..RenderConfig::default() }
}

impl PixelCamera {
    /// `render`'s resolution must be the encoder's.
    pub fn new(render: RenderConfig, encoder: Arc<dyn FrameEncoder>) -> Result<Self, LearnerError> {
        render.validate().map_err(|e| LearnerError::Config { key: "render", reason: e.to_string() })?;
        let (w, h) = encoder.resolution();
        if (render.width as usize, render.height as usize) != (w, h) {
            return Err(LearnerError::Config {
                key: "render",
                reason: format!(
                    "renders {}×{} but the encoder takes {w}×{h} frames",
                    render.width, render.height
                ),
            });
        }
        Ok(Self { render, encoder })
    }

    pub fn render(&self) -> &RenderConfig {
        &self.render
    }

    pub fn encoder(&self) -> &Arc<dyn FrameEncoder> {
        &self.encoder
    }

    pub fn embed_dim(&self) -> usize {
        self.encoder.embed_dim()
    }
}

/// A student's observation: the mode and, for pixel modes, the camera.
#[derive(Clone, Debug)]
pub struct StudentObs {
    mode: ObsMode,
    camera: Option<PixelCamera>,
    /// The on-board filter of `CornersEkf` (unused by the other modes).
    filter: FilterTuning,
}

impl StudentObs {
    /// Gate corners only (what `sim` computes by itself).
    pub fn corners() -> Self {
        Self { mode: ObsMode::Corners, camera: None, filter: FilterTuning::default() }
    }

    /// `mode` with its camera; pixel modes need one, corners none.
    pub fn new(mode: ObsMode, camera: Option<PixelCamera>) -> Result<Self, LearnerError> {
        match (mode.uses_pixels(), camera.is_some()) {
            (true, false) => {
                Err(LearnerError::Config { key: "obs", reason: format!("{mode:?} needs an image encoder") })
            }
            (false, true) => Ok(Self { mode, camera: None, filter: FilterTuning::default() }),
            _ => Ok(Self { mode, camera, filter: FilterTuning::default() }),
        }
    }

    /// The same observation with `filter` as the `CornersEkf` filter's tuning.
    pub fn with_filter(self, filter: FilterTuning) -> Self {
        Self { filter, ..self }
    }

    /// The tuning of the `CornersEkf` filter.
    pub fn filter(&self) -> &FilterTuning {
        &self.filter
    }

    /// A pixel student looking through the default scene at the resolution of the frozen encoder
    /// in `artifact` (`policy::FrozenEncoder` bytes) — what a remote actor is handed.
    pub fn pixels_from_artifact(
        artifact: &[u8],
        device: &policy::burn::tensor::Device,
    ) -> Result<Self, LearnerError> {
        Self::from_encoder_artifact(ObsMode::Pixels, artifact, device)
    }

    /// `mode` (a pixel mode: `Pixels`, `Both` or `PixelsDelta`) through the default scene at the
    /// resolution of the frozen encoder in `artifact`.
    pub fn from_encoder_artifact(
        mode: ObsMode,
        artifact: &[u8],
        device: &policy::burn::tensor::Device,
    ) -> Result<Self, LearnerError> {
        let encoder = policy::FrozenEncoder::from_bytes(artifact, device)?;
        let render = scene_at(encoder.resolution());
        Self::new(mode, Some(PixelCamera::new(render, Arc::new(encoder))?))
    }

    pub fn mode(&self) -> ObsMode {
        self.mode
    }

    pub fn camera(&self) -> Option<&PixelCamera> {
        self.camera.as_ref()
    }

    /// Floats in one frame (`Both`: corners first).
    pub fn frame_dim(&self, env: &EnvConfig) -> usize {
        let embed = self.camera.as_ref().map_or(0, PixelCamera::embed_dim);
        match self.mode {
            ObsMode::Corners => env.corner_dim(),
            ObsMode::Pixels => embed,
            ObsMode::PixelsDelta => 2 * embed,
            ObsMode::Both => env.corner_dim() + embed,
            ObsMode::State => TEACHER_OBS_DIM,
            ObsMode::CornersAction
            | ObsMode::CornersVelocity
            | ObsMode::CornersOdometry
            | ObsMode::CornersImu
            | ObsMode::CornersEkf => env.corner_dim() + self.mode.appended_len(),
            ObsMode::CornersDelta => 2 * env.corner_dim(),
        }
    }

    /// The per-frame widths of the student's TCN streams, in frame order.
    pub fn streams(&self, env: &EnvConfig) -> Vec<usize> {
        match self.mode {
            ObsMode::Both => vec![env.corner_dim(), self.frame_dim(env) - env.corner_dim()],
            _ => vec![self.frame_dim(env)],
        }
    }

    /// H frames: the student's input width.
    pub fn window_dim(&self, env: &EnvConfig) -> usize {
        env.history * self.frame_dim(env)
    }
}

/// What an actor network is fed.
// The student variant carries its filter's tuning (with an aerodynamic model, ≈ 200 bytes); an
// actor holds one of these, never a collection, so boxing it would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, Default)]
pub enum ActorInput {
    /// The privileged state (teacher).
    #[default]
    Teacher,
    /// The H-frame student history; the env must have `student_obs = true`.
    Student(StudentObs),
}

impl ActorInput {
    /// The corner student.
    pub fn corners() -> Self {
        ActorInput::Student(StudentObs::corners())
    }

    /// Width of the actor observation for an env config.
    pub fn obs_dim(&self, env: &EnvConfig) -> usize {
        match self {
            ActorInput::Teacher => TEACHER_OBS_DIM,
            ActorInput::Student(s) => s.window_dim(env),
        }
    }

    pub fn is_student(&self) -> bool {
        matches!(self, ActorInput::Student(_))
    }
}

/// The renderer and encoder of a pixel student, with their per-step buffers.
struct PixelState {
    renderer: Renderer,
    encoder: Arc<dyn FrameEncoder>,
    with_corners: bool,
    scratch: BatchScratch,
    rgb: Vec<u8>,
    embed: Vec<f32>,
}

/// Newest frames and H-frame windows (one row per env) for the modes whose windows `sim` does not
/// build itself (all but corners).
struct OwnWindows {
    frames: Vec<f32>,
    windows: Vec<f32>,
    /// `CornersDelta` in gate order: each env's last H corner frames as detected (the frames'
    /// corner part fills dropped detections, so motion is measured on these); empty otherwise.
    detected: Vec<f32>,
    /// `CornersDelta` in u order: each env's corner tracker; empty otherwise.
    trackers: Vec<CornerTracker>,
    /// `CornersEkf`: each env's state estimator; empty otherwise.
    estimators: Vec<Estimator>,
}

/// Produces an actor's observations from a vec-env (see the module docs).
pub struct Observer {
    input: ActorInput,
    history: usize,
    frame_dim: usize,
    pad: f32,
    pixels: Option<Box<PixelState>>,
    own: Option<OwnWindows>,
}

impl Observer {
    /// For `venv`'s envs; a student needs `student_obs = true` on the env.
    pub fn new(input: &ActorInput, venv: &VecEnv) -> Result<Self, LearnerError> {
        let cfg = venv.config();
        let n = venv.num_envs();
        let (mut frame_dim, mut pad, mut pixels, mut own) = (0, 0.0, None, None);
        if let ActorInput::Student(s) = input {
            if !cfg.student_obs {
                return Err(LearnerError::Config {
                    key: "env.student_obs",
                    reason: "a student actor needs student observations enabled".into(),
                });
            }
            frame_dim = s.frame_dim(cfg);
            pad = s.mode().pad();
            if let Some(cam) = s.camera() {
                let renderer = Renderer::new(cam.render(), &venv.shared().camera)?;
                let frame_len = renderer.frame_len();
                pixels = Some(Box::new(PixelState {
                    renderer,
                    encoder: cam.encoder().clone(),
                    with_corners: s.mode() == ObsMode::Both,
                    scratch: BatchScratch::new(),
                    rgb: vec![0; n * frame_len],
                    embed: vec![0.0; n * cam.embed_dim()],
                }));
            }
            if s.mode() != ObsMode::Corners {
                let (mut detected, mut trackers) = (Vec::new(), Vec::new());
                if s.mode() == ObsMode::CornersDelta {
                    match cfg.camera.order {
                        CornerOrder::Gate => detected = vec![pad; n * cfg.history * cfg.corner_dim()],
                        // one `new` each: a cloned Vec would drop the reserved capacity
                        CornerOrder::U => {
                            trackers = (0..n).map(|_| CornerTracker::new(cfg.camera.slots)).collect()
                        }
                    }
                }
                let estimators = if s.mode() == ObsMode::CornersEkf {
                    let shared = venv.shared();
                    (0..n).map(|_| Estimator::new(shared, *s.filter())).collect()
                } else {
                    Vec::new()
                };
                own = Some(OwnWindows {
                    frames: vec![pad; n * frame_dim],
                    windows: vec![pad; n * cfg.history * frame_dim],
                    detected,
                    trackers,
                    estimators,
                });
            }
        }
        Ok(Self { input: input.clone(), history: cfg.history, frame_dim, pad, pixels, own })
    }

    pub fn input(&self) -> &ActorInput {
        &self.input
    }

    /// Floats per student frame (0 for the teacher).
    pub fn frame_dim(&self) -> usize {
        self.frame_dim
    }

    /// Window padding of this student's frames.
    pub fn pad(&self) -> f32 {
        self.pad
    }

    /// Every env just started an episode (a new vec-env, or after a reset of all of them).
    pub fn begin(&mut self, venv: &VecEnv) -> Result<(), LearnerError> {
        self.refresh(venv, true)
    }

    /// After `venv.step`: envs that ended an episode (and were reset) restart their window.
    pub fn advance(&mut self, venv: &VecEnv) -> Result<(), LearnerError> {
        self.refresh(venv, false)
    }

    /// `all_fresh`: every env starts a window; otherwise those `venv` reports as just ended.
    fn refresh(&mut self, venv: &VecEnv, all_fresh: bool) -> Result<(), LearnerError> {
        let mode = match &self.input {
            ActorInput::Student(s) => Some(s.mode()),
            ActorInput::Teacher => None,
        };
        let extra = mode.map_or(&[][..], ObsMode::appended_state);
        let Some(own) = self.own.as_mut() else { return Ok(()) };
        let (f, h, pad) = (self.frame_dim, self.history, self.pad);
        match self.pixels.as_deref_mut() {
            Some(px) => {
                render_batch(&px.renderer, venv.envs(), &mut px.scratch, &mut px.rgb);
                encode_parallel(px.encoder.as_ref(), &px.rgb, &mut px.embed)?;
                let e = px.encoder.embed_dim();
                if mode == Some(ObsMode::PixelsDelta) {
                    for (i, (frame, window)) in
                        own.frames.chunks_exact_mut(f).zip(own.windows.chunks_exact(h * f)).enumerate()
                    {
                        let fresh = all_fresh || venv.terminated()[i] || venv.truncated()[i];
                        let (now, change) = frame.split_at_mut(e);
                        now.copy_from_slice(&px.embed[i * e..(i + 1) * e]);
                        // the window's newest frame is still the last step's
                        let last = &window[(h - 1) * f..(h - 1) * f + e];
                        for ((d, n), l) in change.iter_mut().zip(now.iter()).zip(last) {
                            *d = if fresh { 0.0 } else { n - l };
                        }
                    }
                } else {
                    let c = f - e;
                    let corners = venv.corner_frames();
                    for (i, frame) in own.frames.chunks_exact_mut(f).enumerate() {
                        if px.with_corners {
                            frame[..c].copy_from_slice(&corners[i * c..(i + 1) * c]);
                        }
                        frame[c..].copy_from_slice(&px.embed[i * e..(i + 1) * e]);
                    }
                }
            }
            None if mode == Some(ObsMode::CornersDelta) => {
                let corners = venv.corner_frames();
                let c = f / 2;
                let OwnWindows { frames, detected, trackers, .. } = own;
                let fresh = |i: usize| all_fresh || venv.terminated()[i] || venv.truncated()[i];
                // each env's corners are matched apart from the others': over the rayon pool
                if trackers.is_empty() {
                    // gate order: each slot is one corner, differenced against its own history
                    frames
                        .par_chunks_exact_mut(f)
                        .zip(detected.par_chunks_exact_mut(h * c))
                        .enumerate()
                        .for_each(|(i, (frame, past))| {
                            let now = &corners[i * c..(i + 1) * c];
                            let (shown, motion) = frame.split_at_mut(c);
                            // At an episode's first frame the window still holds the last episode's.
                            if fresh(i) {
                                past.fill(pad);
                            }
                            track_corners(now, past, shown, motion);
                            past.copy_within(c.., 0);
                            past[(h - 1) * c..].copy_from_slice(now);
                        });
                } else {
                    frames.par_chunks_exact_mut(f).zip(trackers.par_iter_mut()).enumerate().for_each(
                        |(i, (frame, tracker))| {
                            let (shown, motion) = frame.split_at_mut(c);
                            if fresh(i) {
                                tracker.reset();
                            }
                            tracker.update(&corners[i * c..(i + 1) * c], shown, motion);
                        },
                    );
                }
            }
            None if mode == Some(ObsMode::CornersEkf) => {
                let (corners, state) = (venv.corner_frames(), venv.teacher_obs());
                let shared = venv.shared();
                let c = f - ESTIMATE_DIM;
                let OwnWindows { frames, estimators, .. } = own;
                // each env's filter is independent of the others': over the rayon pool
                frames.par_chunks_exact_mut(f).zip(estimators.par_iter_mut()).enumerate().for_each(
                    |(i, (frame, filter))| {
                        let now = &corners[i * c..(i + 1) * c];
                        frame[..c].copy_from_slice(now);
                        let mut sensed = [0.0f32; TEACHER_OBS_DIM];
                        sensed.copy_from_slice(&state[i * TEACHER_OBS_DIM..(i + 1) * TEACHER_OBS_DIM]);
                        // the filter reads the gyro (with the IMU's noise) and the command it sent
                        venv.envs()[i].sense_imu(&mut sensed);
                        let fresh = all_fresh || venv.terminated()[i] || venv.truncated()[i];
                        filter.advance(shared, fresh, &sensed, now);
                        if filter.tuning().fill_missing {
                            filter.fill_missing(&shared.camera, &mut frame[..c]);
                        }
                        filter.write(&mut frame[c..]);
                    },
                );
            }
            None if !extra.is_empty() => {
                let (corners, state) = (venv.corner_frames(), venv.teacher_obs());
                let c = f - mode.map_or(0, ObsMode::appended_len);
                let imu_noise = venv.shared().cfg.imu_noise.is_on();
                let mut sensed = [0.0f32; TEACHER_OBS_DIM];
                for (i, frame) in own.frames.chunks_exact_mut(f).enumerate() {
                    frame[..c].copy_from_slice(&corners[i * c..(i + 1) * c]);
                    let mut s = &state[i * TEACHER_OBS_DIM..(i + 1) * TEACHER_OBS_DIM];
                    if imu_noise {
                        // the student reads its IMU; the teacher's and critic's state stays exact
                        sensed.copy_from_slice(s);
                        venv.envs()[i].sense_imu(&mut sensed);
                        s = &sensed;
                    }
                    let mut at = c;
                    for r in extra {
                        frame[at..at + r.len()].copy_from_slice(&s[r.clone()]);
                        at += r.len();
                    }
                }
            }
            None => own.frames.copy_from_slice(venv.teacher_obs()),
        }
        for (i, (window, frame)) in
            own.windows.chunks_exact_mut(h * f).zip(own.frames.chunks_exact(f)).enumerate()
        {
            if all_fresh || venv.terminated()[i] || venv.truncated()[i] {
                window.fill(pad);
            } else {
                window.copy_within(f.., 0);
            }
            window[(h - 1) * f..].copy_from_slice(frame);
        }
        Ok(())
    }

    /// The actor network's input: the state, or each env's H-frame window (oldest first).
    pub fn actor_obs<'a>(&'a self, venv: &'a VecEnv) -> &'a [f32] {
        match (&self.input, &self.own) {
            (ActorInput::Teacher, _) => venv.teacher_obs(),
            (ActorInput::Student(_), Some(own)) => &own.windows,
            (ActorInput::Student(_), None) => venv.student_obs(),
        }
    }

    /// Each env's newest student frame (empty for the teacher).
    pub fn frames<'a>(&'a self, venv: &'a VecEnv) -> &'a [f32] {
        match (&self.input, &self.own) {
            (ActorInput::Teacher, _) => &[],
            (ActorInput::Student(_), Some(own)) => &own.frames,
            (ActorInput::Student(_), None) => venv.corner_frames(),
        }
    }
}

/// The most control steps (50 ms) between a corner's two detections that a `CornersDelta` frame
/// differences, and between the newer one and now: a corner the detector dropped for a frame or
/// two keeps its measured motion and is shown where that motion puts it (with 10 % dropout and
/// no pixel noise, a 1M student shown (−1, −1) there returned 64 where clean corners gave 119,
/// and 94 with the gap filled; docs/results.md, "Corner motion as an input").
pub const MOTION_GAP: usize = 3;

/// One corner frame of a `CornersDelta` student, from the corners detected `now` and the env's
/// `past` detected corner frames (oldest first, window padding included; empty or all padding at
/// an episode's first frame). Per corner: `motion` gets its motion per control step between its two
/// newest detections, each at most [`MOTION_GAP`] steps after the other and the newer at most that
/// far back (0 if there are no such two); `shown` gets its detection, or, when it was dropped now
/// but detected within [`MOTION_GAP`] steps, where that detection and the motion put it (clamped to
/// the image). Missing corners are (−1, −1).
fn track_corners(now: &[f32], past: &[f32], shown: &mut [f32], motion: &mut [f32]) {
    let c = now.len();
    let back = past.len() / c.max(1);
    // corner k's detection `j` steps back (0: now)
    let at = |j: usize, k: usize| -> Option<[f32; 2]> {
        let p = if j == 0 {
            &now[2 * k..2 * k + 2]
        } else if j <= back {
            let f0 = (back - j) * c;
            &past[f0 + 2 * k..f0 + 2 * k + 2]
        } else {
            return None;
        };
        (p[0] >= 0.0 && p[1] >= 0.0).then(|| [p[0], p[1]])
    };
    for (k, (o, m)) in shown.chunks_exact_mut(2).zip(motion.chunks_exact_mut(2)).enumerate() {
        let newer = (0..=MOTION_GAP).find_map(|j| at(j, k).map(|p| (j, p)));
        let older = newer.and_then(|(a, _)| (a + 1..=a + MOTION_GAP).find_map(|j| at(j, k).map(|p| (j, p))));
        match (newer, older) {
            (Some((a, pa)), Some((b, pb))) => {
                let steps = (b - a) as f32;
                m[0] = (pa[0] - pb[0]) / steps;
                m[1] = (pa[1] - pb[1]) / steps;
            }
            _ => m.fill(0.0),
        }
        match newer {
            Some((a, p)) => {
                let age = a as f32;
                o[0] = (p[0] + m[0] * age).clamp(0.0, 1.0);
                o[1] = (p[1] + m[1] * age).clamp(0.0, 1.0);
            }
            None => o.copy_from_slice(&now[2 * k..2 * k + 2]),
        }
    }
}

/// Frames per encoder call when the batch is split across threads.
const ENCODE_CHUNK: usize = 32;

/// Encodes `rgb` into `out` on the rayon pool, in chunks: the encoder's kernels run on one
/// thread per call, so splitting the batch is what uses both cores. The result does not depend
/// on the split (each embedding is a function of its frame).
fn encode_parallel(enc: &dyn FrameEncoder, rgb: &[u8], out: &mut [f32]) -> Result<(), LearnerError> {
    let (fl, e) = (enc.frame_len(), enc.embed_dim());
    out.par_chunks_mut(ENCODE_CHUNK * e)
        .zip(rgb.par_chunks(ENCODE_CHUNK * fl))
        .try_for_each(|(o, f)| enc.encode(f, f.len() / fl, o).map_err(LearnerError::from))
}

#[cfg(test)]
mod tests {
    use super::*;
    use policy::burn::tensor::Device;
    use policy::{EncoderConfig, FrozenEncoder};

    fn camera() -> PixelCamera {
        let render = RenderConfig { width: 32, height: 24, ..RenderConfig::default() };
        let mut enc = EncoderConfig::compact(32, 24);
        enc.embed = 16;
        let encoder = FrozenEncoder::random(&enc, 3, &Device::flex()).unwrap();
        PixelCamera::new(render, Arc::new(encoder)).unwrap()
    }

    /// A pixel window is the encoder's output for the frames the env's camera saw, newest last,
    /// padded at episode starts; "both" puts the env's corner frame before the embedding, and
    /// "pixels-delta" the embedding's change since the last step (0 at a start) after it.
    #[test]
    fn pixel_windows_hold_the_encoded_camera_frames_and_restart_with_episodes() {
        let h = 3;
        let env = EnvConfig { student_obs: true, history: h, max_steps: 4, ..EnvConfig::default() };
        let cam = camera();
        for mode in [ObsMode::Pixels, ObsMode::Both, ObsMode::PixelsDelta] {
            let obs = StudentObs::new(mode, Some(cam.clone())).unwrap();
            let f = obs.frame_dim(&env);
            let extra = match mode {
                ObsMode::Both => 32,
                ObsMode::PixelsDelta => 16,
                _ => 0,
            };
            assert_eq!(f, 16 + extra);
            let mut venv = VecEnv::new(&env, 3, 7).unwrap();
            let mut o = Observer::new(&ActorInput::Student(obs.clone()), &venv).unwrap();
            o.begin(&venv).unwrap();
            let renderer = Renderer::new(cam.render(), &venv.shared().camera).unwrap();
            let mut rgb = vec![0u8; renderer.frame_len()];
            let mut expect = vec![0.0f32; 16];
            let mut history: Vec<Vec<Vec<f32>>> = vec![Vec::new(); 3];
            let mut last_embed = vec![vec![0.0f32; 16]; 3];
            let mut moved = false;
            for step in 0..6 {
                for (i, env_i) in venv.envs().iter().enumerate() {
                    renderer.render_env(&mut sim::RenderScratch::new(), env_i, &mut rgb);
                    cam.encoder().encode(&rgb, 1, &mut expect).unwrap();
                    let restarted = step == 0 || venv.terminated()[i] || venv.truncated()[i];
                    let mut frame = Vec::new();
                    if mode == ObsMode::Both {
                        frame.extend_from_slice(&venv.corner_frames()[i * 32..(i + 1) * 32]);
                    }
                    frame.extend_from_slice(&expect);
                    if mode == ObsMode::PixelsDelta {
                        for (n, l) in expect.iter().zip(&last_embed[i]) {
                            frame.push(if restarted { 0.0 } else { n - l });
                        }
                        moved |= frame[16..].iter().any(|d| *d != 0.0);
                        last_embed[i].copy_from_slice(&expect);
                    }
                    let got = &o.frames(&venv)[i * f..(i + 1) * f];
                    for (g, w) in got.iter().zip(&frame) {
                        assert!((g - w).abs() < 1e-5, "step {step} env {i}: frame {g} vs {w}");
                    }
                    if restarted {
                        history[i].clear();
                    }
                    history[i].push(frame);
                    let mut want = vec![mode.pad(); h * f];
                    for (k, fr) in history[i].iter().rev().take(h).enumerate() {
                        want[(h - 1 - k) * f..(h - k) * f].copy_from_slice(fr);
                    }
                    let got = &o.actor_obs(&venv)[i * h * f..(i + 1) * h * f];
                    for (g, w) in got.iter().zip(&want) {
                        assert!((g - w).abs() < 1e-5, "step {step} env {i}: {g} vs {w}");
                    }
                }
                venv.step(&[0.0; 12]);
                o.advance(&venv).unwrap();
            }
            // max_steps 4: every env restarted within the 6 steps.
            assert!(history.iter().all(|h| h.len() < 6));
            assert_eq!(moved, mode == ObsMode::PixelsDelta, "{mode:?}: the camera's frames changed");
        }
    }

    /// A state student's window is the privileged state of its last H steps, newest last.
    #[test]
    fn state_windows_hold_the_privileged_state() {
        let h = 2;
        let env = EnvConfig { student_obs: true, history: h, ..EnvConfig::default() };
        let obs = StudentObs::new(ObsMode::State, None).unwrap();
        assert_eq!(obs.streams(&env), [TEACHER_OBS_DIM]);
        let mut venv = VecEnv::new(&env, 2, 3).unwrap();
        let mut o = Observer::new(&ActorInput::Student(obs), &venv).unwrap();
        o.begin(&venv).unwrap();
        let first = venv.teacher_obs().to_vec();
        let d = TEACHER_OBS_DIM;
        assert_eq!(&o.actor_obs(&venv)[..d], vec![0.0; d].as_slice(), "padding before the first frame");
        assert_eq!(&o.actor_obs(&venv)[d..2 * d], &first[..d]);
        venv.step(&[0.0; 8]);
        o.advance(&venv).unwrap();
        assert_eq!(&o.actor_obs(&venv)[..d], &first[..d], "the older frame moved back");
        assert_eq!(&o.actor_obs(&venv)[2 * d + d..4 * d], &venv.teacher_obs()[d..2 * d]);
        assert_eq!(o.frames(&venv), venv.teacher_obs());
    }

    /// A corners + action frame is the env's corner frame followed by the action it executed
    /// last; the window pads with −1 before the first frame.
    #[test]
    fn corners_action_frames_append_the_previous_action() {
        let h = 2;
        let env = EnvConfig { student_obs: true, history: h, ..EnvConfig::default() };
        let obs = StudentObs::new(ObsMode::CornersAction, None).unwrap();
        let f = env.corner_dim() + 4;
        assert_eq!(obs.streams(&env), [f]);
        let mut venv = VecEnv::new(&env, 2, 3).unwrap();
        let mut o = Observer::new(&ActorInput::Student(obs), &venv).unwrap();
        o.begin(&venv).unwrap();
        assert_eq!(&o.actor_obs(&venv)[..f], vec![-1.0; f].as_slice(), "padding before the first frame");
        assert_eq!(&o.actor_obs(&venv)[f + 32..2 * f], &[0.0; 4], "no action before the first step");
        let action = [0.5, -0.25, 0.125, -1.0, 0.2, 0.1, -0.3, 0.4];
        venv.step(&action);
        o.advance(&venv).unwrap();
        for i in 0..2 {
            let frame = &o.frames(&venv)[i * f..(i + 1) * f];
            assert_eq!(&frame[..32], &venv.corner_frames()[i * 32..(i + 1) * 32], "env {i}");
            assert_eq!(&frame[32..], &action[i * 4..(i + 1) * 4], "env {i}");
            assert_eq!(&o.actor_obs(&venv)[i * h * f + f..(i + 1) * h * f], frame, "newest last");
        }
    }

    /// A corners + motion frame is the env's corner frame followed by the privileged velocity
    /// and body rates of the same state; a corners + odometry frame puts the attitude before them.
    #[test]
    fn corners_velocity_and_odometry_frames_append_the_privileged_motion() {
        let env = EnvConfig { student_obs: true, history: 2, ..EnvConfig::default() };
        let obs = StudentObs::new(ObsMode::CornersVelocity, None).unwrap();
        let f = env.corner_dim() + MOTION_DIM;
        assert_eq!((MOTION_DIM, obs.streams(&env)), (6, vec![f]));
        let mut venv = VecEnv::new(&env, 2, 3).unwrap();
        let mut o = Observer::new(&ActorInput::Student(obs), &venv).unwrap();
        o.begin(&venv).unwrap();
        for _ in 0..3 {
            venv.step(&[0.5, -0.25, 0.125, -1.0, 0.2, 0.1, -0.3, 0.4]);
            o.advance(&venv).unwrap();
        }
        for i in 0..2 {
            let frame = &o.frames(&venv)[i * f..(i + 1) * f];
            let state = &venv.teacher_obs()[i * TEACHER_OBS_DIM..(i + 1) * TEACHER_OBS_DIM];
            assert_eq!(&frame[..32], &venv.corner_frames()[i * 32..(i + 1) * 32], "env {i}");
            assert_eq!(&frame[32..35], &state[teacher_layout::VELOCITY], "env {i}");
            assert_eq!(&frame[35..], &state[teacher_layout::BODY_RATES], "env {i}");
            assert!(frame[32..].iter().any(|&x| x != 0.0), "the drone moves after three steps");
        }
        let obs = StudentObs::new(ObsMode::CornersOdometry, None).unwrap();
        let f = env.corner_dim() + ODOMETRY_DIM;
        assert_eq!((ODOMETRY_DIM, obs.streams(&env)), (12, vec![f]));
        let mut o = Observer::new(&ActorInput::Student(obs), &venv).unwrap();
        o.begin(&venv).unwrap();
        let state = &venv.teacher_obs()[..TEACHER_OBS_DIM];
        assert_eq!(&o.frames(&venv)[32..38], &state[teacher_layout::ROTATION], "attitude first");
        assert_eq!(
            &o.frames(&venv)[38..f],
            &state[teacher_layout::VELOCITY.start..teacher_layout::BODY_RATES.end]
        );
        // the IMU frame skips the velocity between the attitude and the rates
        let obs = StudentObs::new(ObsMode::CornersImu, None).unwrap();
        let f = env.corner_dim() + IMU_DIM;
        assert_eq!((IMU_DIM, obs.streams(&env)), (9, vec![f]));
        let mut o = Observer::new(&ActorInput::Student(obs), &venv).unwrap();
        o.begin(&venv).unwrap();
        assert_eq!(o.frames(&venv).len(), 2 * f);
        let state = &venv.teacher_obs()[TEACHER_OBS_DIM..2 * TEACHER_OBS_DIM];
        let frame = &o.frames(&venv)[f..];
        assert_eq!(&frame[..32], &venv.corner_frames()[32..64]);
        assert_eq!(&frame[32..38], &state[teacher_layout::ROTATION]);
        assert_eq!(&frame[38..], &state[teacher_layout::BODY_RATES]);
        assert!(frame[38..].iter().any(|&x| x != 0.0), "the drone turns after three steps");
    }

    /// A corners-delta frame is the corner frame, a dropped corner shown where its newest
    /// detection (within `MOTION_GAP` steps) and motion put it, and, per corner, its motion per
    /// step between its two newest detections of this episode, each within `MOTION_GAP` steps of
    /// the next (and the newer within that of now); 0 without two such detections.
    #[test]
    fn corners_delta_frames_carry_each_corners_motion_between_its_last_detections() {
        let mut env = EnvConfig { student_obs: true, history: 8, max_steps: 12, ..EnvConfig::default() };
        env.camera.dropout = 0.3; // gaps of every length up to and beyond the limit
        env.camera.order = CornerOrder::Gate;
        let obs = StudentObs::new(ObsMode::CornersDelta, None).unwrap();
        let (c, h) = (env.corner_dim(), env.history);
        let f = 2 * c;
        assert_eq!(obs.streams(&env), vec![f]);
        let n = 4;
        let mut venv = VecEnv::new(&env, n, 5).unwrap();
        let mut o = Observer::new(&ActorInput::Student(obs), &venv).unwrap();
        o.begin(&venv).unwrap();
        // each env's corner frames since its episode began, newest last
        let mut seen: Vec<Vec<Vec<f32>>> =
            (0..n).map(|i| vec![venv.corner_frames()[i * c..(i + 1) * c].to_vec()]).collect();
        assert!(o.frames(&venv).chunks_exact(f).all(|fr| fr[c..].iter().all(|&d| d == 0.0)), "no motion yet");
        let (mut moved, mut bridged, mut restarted, mut filled) = (false, false, false, 0);
        for step in 0..20 {
            venv.step(&[0.6, 0.3, -0.2, 0.1].repeat(n));
            o.advance(&venv).unwrap();
            for (i, hist) in seen.iter_mut().enumerate() {
                let frame = &o.frames(&venv)[i * f..(i + 1) * f];
                let now = &venv.corner_frames()[i * c..(i + 1) * c];
                if venv.terminated()[i] || venv.truncated()[i] {
                    hist.clear();
                    restarted = true;
                }
                hist.push(now.to_vec());
                let hist = &*hist;
                for k in 0..c / 2 {
                    let det = |j: usize| {
                        let fr = hist.get(hist.len().checked_sub(j + 1)?)?;
                        let p = [fr[2 * k], fr[2 * k + 1]];
                        (p[0] >= 0.0 && p[1] >= 0.0).then_some(p)
                    };
                    let newer = (0..=MOTION_GAP).find_map(|j| det(j).map(|p| (j, p)));
                    let older = newer
                        .and_then(|(a, _)| (a + 1..=a + MOTION_GAP).find_map(|j| det(j).map(|p| (j, p))));
                    let want = match (newer, older) {
                        (Some((a, pa)), Some((b, pb))) => {
                            bridged |= b - a > 1 || a > 0;
                            let steps = (b - a) as f32;
                            [(pa[0] - pb[0]) / steps, (pa[1] - pb[1]) / steps]
                        }
                        _ => [0.0, 0.0],
                    };
                    assert_eq!(&frame[c + 2 * k..c + 2 * k + 2], &want, "step {step} env {i} corner {k}");
                    moved |= want != [0.0, 0.0];
                    // a dropped corner shows where its last detection and motion put it
                    let shown = match (det(0), (1..=MOTION_GAP).find_map(|j| det(j).map(|p| (j, p)))) {
                        (Some(p), _) => p,
                        (None, Some((j, p))) => {
                            filled += 1;
                            let at = |x: f32, m: f32| (x + m * j as f32).clamp(0.0, 1.0);
                            [at(p[0], want[0]), at(p[1], want[1])]
                        }
                        (None, None) => [-1.0, -1.0],
                    };
                    assert_eq!(&frame[2 * k..2 * k + 2], &shown, "step {step} env {i} corner {k}");
                }
                // the window's newest frame is this one
                let window = &o.actor_obs(&venv)[i * h * f..(i + 1) * h * f];
                assert_eq!(&window[(h - 1) * f..], frame);
            }
        }
        assert!(moved, "some visible corner moved");
        assert!(bridged, "some motion was measured across a dropped detection");
        assert!(filled > 0, "some dropped corner was filled in");
        assert!(restarted, "episodes of 12 steps restart within 20");
    }

    /// In the paper's u order, corners-delta frames come from a tracker: on noise-free corners
    /// each tracked corner's motion is the motion of that corner, as gate order (which knows the
    /// corners' identities) measures it on the same flight.
    #[test]
    fn u_sorted_corners_delta_motion_is_each_corners_own() {
        let mut u_env = EnvConfig { student_obs: true, history: 4, max_steps: 1000, ..EnvConfig::default() };
        (u_env.camera.noise_px, u_env.camera.dropout) = (0.0, 0.0);
        let mut gate_env = u_env.clone();
        gate_env.camera.order = CornerOrder::Gate;
        let (n, c) = (4, u_env.corner_dim());
        let (mut u_venv, mut gate_venv) =
            (VecEnv::new(&u_env, n, 9).unwrap(), VecEnv::new(&gate_env, n, 9).unwrap());
        let obs = StudentObs::new(ObsMode::CornersDelta, None).unwrap();
        let mut o = Observer::new(&ActorInput::Student(obs), &u_venv).unwrap();
        o.begin(&u_venv).unwrap();
        let mut before = gate_venv.corner_frames().to_vec();
        let mut u_before = u_venv.corner_frames().to_vec();
        let (mut compared, mut moving) = (0, 0);
        for step in 0..40 {
            // near hover, turning gently (a tumbling drone's corners jump by a tenth of the image
            // a step, beyond any tracker's prediction)
            let a = [-0.2, 0.15 * (step as f32 * 0.3).sin(), 0.05, 0.15 * (step as f32 * 0.2).cos()];
            u_venv.step(&a.repeat(n));
            gate_venv.step(&a.repeat(n));
            o.advance(&u_venv).unwrap();
            assert_eq!(u_venv.teacher_obs(), gate_venv.teacher_obs(), "the same flight");
            let gate_now = gate_venv.corner_frames();
            for i in 0..n {
                let frame = &o.frames(&u_venv)[i * 2 * c..(i + 1) * 2 * c];
                let (now, prev) = (&gate_now[i * c..(i + 1) * c], &before[i * c..(i + 1) * c]);
                for k in 0..c / 2 {
                    let (p, m) = (&frame[2 * k..2 * k + 2], &frame[c + 2 * k..c + 2 * k + 2]);
                    if p[0] < 0.0 {
                        continue;
                    }
                    // the same corner in gate order, seen in both frames
                    let Some(j) = (0..c / 2).find(|&j| now[2 * j..2 * j + 2] == *p) else { continue };
                    // ... and the previous time also among the u-sorted frame's corners
                    let u_prev = &u_before[i * c..(i + 1) * c];
                    if prev[2 * j] < 0.0 || !u_prev.chunks_exact(2).any(|q| q == &prev[2 * j..2 * j + 2]) {
                        continue;
                    }
                    let want = [now[2 * j] - prev[2 * j], now[2 * j + 1] - prev[2 * j + 1]];
                    assert_eq!(m, &want[..], "step {step} env {i} slot {k} at {p:?}");
                    compared += 1;
                    moving += usize::from(want[0].abs() > 1e-3);
                }
            }
            before.copy_from_slice(gate_now);
            u_before.copy_from_slice(u_venv.corner_frames());
        }
        assert!(compared > 1000 && moving > 1000, "{compared} corners compared, {moving} moving");
    }

    #[test]
    fn imu_noise_reaches_the_student_frame_and_not_the_privileged_state() {
        let clean = EnvConfig { student_obs: true, history: 2, ..EnvConfig::default() };
        let imu_noise =
            sim::ImuNoise { attitude_deg: 2.0, gyro_bias: 0.05, gyro: 0.02, ..Default::default() };
        let noisy = EnvConfig { imu_noise, ..clean.clone() };
        let f = clean.corner_dim() + IMU_DIM;
        let run = |env: &EnvConfig| {
            let obs = StudentObs::new(ObsMode::CornersImu, None).unwrap();
            let mut venv = VecEnv::new(env, 2, 3).unwrap();
            let mut o = Observer::new(&ActorInput::Student(obs), &venv).unwrap();
            o.begin(&venv).unwrap();
            for _ in 0..3 {
                venv.step(&[0.5, -0.25, 0.125, -1.0, 0.2, 0.1, -0.3, 0.4]);
                o.advance(&venv).unwrap();
            }
            (o.frames(&venv).to_vec(), venv.teacher_obs().to_vec())
        };
        let ((clean_frames, clean_state), (noisy_frames, noisy_state)) = (run(&clean), run(&noisy));
        assert_eq!(clean_state, noisy_state, "the teacher and the critic read the true state");
        for i in 0..2 {
            let (c, n) = (&clean_frames[i * f..(i + 1) * f], &noisy_frames[i * f..(i + 1) * f]);
            assert_eq!(c[..32], n[..32], "env {i}: the camera is not the IMU");
            let rates = |x: &[f32]| x[38..].to_vec();
            let moved = rates(c).iter().zip(rates(n)).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
            assert!(moved > 1e-4 && moved < 0.5, "env {i}: body rates moved by {moved}");
            assert!(c[32..38].iter().zip(&n[32..38]).any(|(a, b)| a != b), "env {i}: attitude");
        }
        assert_eq!(run(&noisy).0, noisy_frames, "the IMU error is seeded");
    }

    /// Two envs of `env` climb with a turn for 20 steps (the filter must follow the attitude and
    /// the speed) under a `corners-ekf` Observer with `tuning`; returns its frames, the envs'
    /// privileged observations and their corner frames.
    fn climb_with_filter(env: &EnvConfig, tuning: FilterTuning) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let obs = StudentObs::new(ObsMode::CornersEkf, None).unwrap().with_filter(tuning);
        let mut venv = VecEnv::new(env, 2, 3).unwrap();
        let mut o = Observer::new(&ActorInput::Student(obs), &venv).unwrap();
        o.begin(&venv).unwrap();
        for _ in 0..20 {
            venv.step(&[0.1, 0.05, 0.0, 0.1, 0.1, 0.0, 0.05, -0.1]);
            o.advance(&venv).unwrap();
        }
        (o.frames(&venv).to_vec(), venv.teacher_obs().to_vec(), venv.corner_frames().to_vec())
    }

    /// A corners + filter frame is the env's corner frame followed by its filter's estimate, which
    /// stays near the true attitude and velocity and reads the gyro through the IMU's noise.
    #[test]
    fn corners_ekf_frames_carry_the_filter_estimate() {
        let clean = EnvConfig { student_obs: true, history: 2, ..EnvConfig::default() };
        let noisy =
            EnvConfig { imu_noise: sim::ImuNoise { gyro: 0.05, ..Default::default() }, ..clean.clone() };
        let f = clean.corner_dim() + ESTIMATE_DIM;
        assert_eq!(StudentObs::new(ObsMode::CornersEkf, None).unwrap().streams(&clean), [f]);
        let run = |env: &EnvConfig| climb_with_filter(env, FilterTuning::default());
        let ((frames, state, corners), (noisy_frames, ..)) = (run(&clean), run(&noisy));
        for i in 0..2 {
            let (frame, s) =
                (&frames[i * f..(i + 1) * f], &state[i * TEACHER_OBS_DIM..(i + 1) * TEACHER_OBS_DIM]);
            assert_eq!(&frame[..32], &corners[i * 32..(i + 1) * 32], "env {i}");
            let truth = &s[teacher_layout::ROTATION.start..teacher_layout::BODY_RATES.end];
            for (k, (e, t)) in frame[32..].iter().zip(truth).enumerate() {
                assert!((e - t).abs() < 0.05, "env {i} float {k}: estimate {e} vs truth {t}");
            }
            assert!(frame[32..] != noisy_frames[i * f + 32..(i + 1) * f], "env {i}: the gyro's noise");
            assert_eq!(frame[..32], noisy_frames[i * f..i * f + 32], "env {i}: the camera is not the IMU");
        }
        assert!(ObsMode::CornersEkf.reads_imu(), "a config may give it gyro noise");
    }

    /// Without a gyro (`rates = "model"`) the filter's estimate stays near the truth and the gyro's
    /// noise does not reach the frame at all.
    #[test]
    fn a_gyro_free_filter_never_reads_the_gyro() {
        let clean = EnvConfig { student_obs: true, history: 2, ..EnvConfig::default() };
        let noisy = EnvConfig {
            imu_noise: sim::ImuNoise { gyro: 0.5, gyro_bias: 0.2, ..Default::default() },
            ..clean.clone()
        };
        let f = clean.corner_dim() + ESTIMATE_DIM;
        let no_gyro = FilterTuning { rates: sim::RateSource::Model, ..FilterTuning::default() };
        let ((frames, state, _), (noisy_frames, ..)) =
            (climb_with_filter(&clean, no_gyro), climb_with_filter(&noisy, no_gyro));
        assert_eq!(frames, noisy_frames, "the gyro's noise reached the frame");
        for i in 0..2 {
            let (frame, s) =
                (&frames[i * f..(i + 1) * f], &state[i * TEACHER_OBS_DIM..(i + 1) * TEACHER_OBS_DIM]);
            let truth = &s[teacher_layout::ROTATION.start..teacher_layout::BODY_RATES.end];
            for (k, (e, t)) in frame[32..].iter().zip(truth).enumerate() {
                assert!((e - t).abs() < 0.05, "env {i} float {k}: estimate {e} vs truth {t}");
            }
        }
    }

    /// With `fill_missing`, a corners + filter frame of a blacked-out camera carries the corners
    /// the filter predicts; without it, the blank frame the env produced.
    #[test]
    fn a_filling_filter_completes_blacked_out_corner_frames() {
        let mut env = EnvConfig { student_obs: true, history: 2, ..EnvConfig::default() };
        env.disturbances.blackout_prob = 1.0;
        let c = env.corner_dim();
        let f = c + ESTIMATE_DIM;
        let run = |fill_missing: bool| {
            let tuning = FilterTuning { fill_missing, ..FilterTuning::default() };
            let obs = StudentObs::new(ObsMode::CornersEkf, None).unwrap().with_filter(tuning);
            let mut venv = VecEnv::new(&env, 2, 3).unwrap();
            let mut o = Observer::new(&ActorInput::Student(obs), &venv).unwrap();
            o.begin(&venv).unwrap();
            for _ in 0..5 {
                venv.step(&[0.0; 8]);
                o.advance(&venv).unwrap();
            }
            assert!(
                venv.corner_frames().iter().all(|&x| x == sim::camera::MISSING),
                "the camera is blacked out"
            );
            o.frames(&venv).to_vec()
        };
        let (blank, filled) = (run(false), run(true));
        for i in 0..2 {
            assert!(blank[i * f..i * f + c].iter().all(|&x| x == sim::camera::MISSING), "env {i}");
            let shown =
                filled[i * f..i * f + c].chunks_exact(2).filter(|p| p[0] != sim::camera::MISSING).count();
            // from the start several gates are in view: at least the first one's four corners
            assert!(shown >= 4, "env {i}: {:?}", &filled[i * f..i * f + c]);
            let us: Vec<f32> = filled[i * f..i * f + 2 * shown].iter().step_by(2).copied().collect();
            assert!(us.windows(2).all(|w| w[0] <= w[1]), "u-sorted: {us:?}");
        }
    }

    #[test]
    fn modes_need_a_matching_camera() {
        assert!(StudentObs::new(ObsMode::Pixels, None).is_err());
        let render = RenderConfig { width: 40, height: 24, ..RenderConfig::default() };
        assert!(PixelCamera::new(render, camera().encoder().clone()).is_err());
        let env = EnvConfig { student_obs: true, history: 4, ..EnvConfig::default() };
        let both = StudentObs::new(ObsMode::Both, Some(camera())).unwrap();
        assert_eq!(both.streams(&env), [32, 16]);
        assert_eq!(both.window_dim(&env), 4 * 48);
        assert_eq!(ActorInput::corners().obs_dim(&env), env.student_obs_dim());
        let no_student = VecEnv::new(&EnvConfig::default(), 1, 1).unwrap();
        assert!(Observer::new(&ActorInput::Student(both), &no_student).is_err());
    }
}
