//! Pretraining data: rendered frames along perturbed scripted-pilot flights, each labelled with
//! targets computed from the privileged state at the exact pose it was rendered from.
//!
//! Views vary three ways: every environment starts anywhere in a `start_cube` around the track's
//! start (episodes are kept short so starts recur), the pilot's actions get Gaussian noise (the
//! flights wobble, so attitudes and offsets from the racing line vary), and each recorded frame's
//! viewpoint is displaced by a random offset and turned by a random small rotation before rendering
//! (the targets use the perturbed pose too, so labels stay exact; the rotation widens the range of
//! attitudes beyond the scripted pilot's own, which flies more gently than a racing student).
//!
//! Targets (all noise-free, from `sim`'s camera and gates):
//! - for the next `gates_ahead` gates, the four inner corners projected by the corner camera, in
//!   the gate's own corner order, normalised to [0, 1] — (−1, −1) where a corner is behind the
//!   camera or outside the image (the student's corner convention);
//! - the next gate's centre in the body frame, /10 m, and its normal in the body frame;
//! - with `up_target`, the world's up direction in the body frame: roll and pitch, which a frame
//!   shows through its horizon whether or not a gate is in view (the corner students' runs found
//!   the attitude to be what they miss most, and the gate's normal leaves the roll about it free).

use nalgebra::{UnitQuaternion, Vector3};
use policy::encoder::InputNorm;
use sim::{
    EnvConfig, Gate, QuadState, RenderConfig, RenderScratch, Renderer, Rng, ScriptedPilot, Track, VecEnv,
};

use crate::error::LearnerError;

/// How the flights that frames are taken from are perturbed.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewSampling {
    /// parallel flights
    pub num_envs: usize,
    /// control steps between two recorded frames of one flight (decorrelates neighbours)
    pub every: usize,
    /// side of the random start cube, m
    pub start_cube: f64,
    /// episode length limit, steps (short episodes make fresh starts frequent)
    pub max_steps: u32,
    /// std of the Gaussian noise added to each of the pilot's action components
    pub action_noise: f64,
    /// std of the viewpoint displacement per axis, m
    pub position_jitter: f64,
    /// std of the viewpoint's extra rotation (a rotation vector in the body frame) per axis, rad
    pub attitude_jitter: f64,
    /// gates ahead whose corners are targets
    pub gates_ahead: usize,
    /// also regress the world's up direction in the body frame (3 floats)
    pub up_target: bool,
}

impl Default for ViewSampling {
    fn default() -> Self {
        Self {
            num_envs: 32,
            every: 4,
            start_cube: 4.0,
            max_steps: 400,
            action_noise: 0.15,
            position_jitter: 0.25,
            attitude_jitter: 0.2,
            gates_ahead: 2,
            up_target: true,
        }
    }
}

impl ViewSampling {
    /// Floats per target row.
    pub fn target_dim(&self) -> usize {
        self.target_groups().last().map_or(0, |(_, r)| r.end)
    }

    /// The target row's parts, named, in order.
    pub fn target_groups(&self) -> Vec<(&'static str, std::ops::Range<usize>)> {
        let c = 8 * self.gates_ahead;
        let mut g = vec![("corners", 0..c), ("gate_pose", c..c + 6)];
        if self.up_target {
            g.push(("up", c + 6..c + 9));
        }
        g
    }

    pub fn validate(&self) -> Result<(), LearnerError> {
        let bad = |key, reason: &str| Err(LearnerError::Config { key, reason: reason.into() });
        if self.num_envs == 0 {
            return bad("pretrain.views.num_envs", "must be ≥ 1");
        }
        if self.every == 0 {
            return bad("pretrain.views.every", "must be ≥ 1");
        }
        if self.max_steps == 0 {
            return bad("pretrain.views.max_steps", "must be ≥ 1");
        }
        if self.gates_ahead == 0 {
            return bad("pretrain.views.gates_ahead", "must be ≥ 1");
        }
        for (key, x) in [
            ("pretrain.views.start_cube", self.start_cube),
            ("pretrain.views.action_noise", self.action_noise),
            ("pretrain.views.position_jitter", self.position_jitter),
            ("pretrain.views.attitude_jitter", self.attitude_jitter),
        ] {
            if !(x.is_finite() && x >= 0.0) {
                return bad(key, "must be finite and ≥ 0");
            }
        }
        Ok(())
    }
}

/// Rendered frames (RGB8) and their targets, row i ↔ frame i.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameSet {
    pub frames: Vec<u8>,
    pub targets: Vec<f32>,
    pub frame_len: usize,
    pub target_dim: usize,
}

impl FrameSet {
    pub fn len(&self) -> usize {
        self.targets.len() / self.target_dim.max(1)
    }

    pub fn is_empty(&self) -> bool {
        self.targets.is_empty()
    }

    pub fn frame(&self, i: usize) -> &[u8] {
        &self.frames[i * self.frame_len..(i + 1) * self.frame_len]
    }

    pub fn target(&self, i: usize) -> &[f32] {
        &self.targets[i * self.target_dim..(i + 1) * self.target_dim]
    }

    /// Per-channel statistics of all frames.
    pub fn input_norm(&self) -> InputNorm {
        InputNorm::fit(&self.frames)
    }
}

/// One recorded viewpoint: where the camera was and what it was racing toward.
struct View {
    position: [f64; 3],
    /// extra rotation of the viewpoint, a rotation vector in the body frame, rad
    turn: [f64; 3],
    env: usize,
    next_gate: usize,
}

/// Flies `views.num_envs` perturbed scripted pilots and records `n` frames with targets.
/// Deterministic in (`env`, `track`, `render`, `views`, `seed`) whatever `threads`.
pub fn render_frames(
    env: &EnvConfig,
    track: &Track,
    render: &RenderConfig,
    views: &ViewSampling,
    n: usize,
    seed: u64,
    threads: usize,
) -> Result<FrameSet, LearnerError> {
    views.validate()?;
    let cfg = EnvConfig {
        start_cube: views.start_cube,
        max_steps: views.max_steps,
        max_laps: 0,
        student_obs: false,
        ..env.clone()
    };
    let mut venv = VecEnv::with_track(&cfg, track.clone(), views.num_envs, seed)?;
    let renderer = Renderer::new(render, &venv.shared().camera)?;
    let pilot = ScriptedPilot::default();
    let mut rng = Rng::derive(seed, 0xe2c0_0001);
    let e = views.num_envs;
    let mut actions = vec![0.0f32; e * 4];
    let (frame_len, target_dim) = (renderer.frame_len(), views.target_dim());
    let mut set = FrameSet {
        frames: vec![0; n * frame_len],
        targets: vec![0.0; n * target_dim],
        frame_len,
        target_dim,
    };
    let mut done = 0;
    let mut step = 0usize;
    // Collect a chunk of viewpoints at a time (one per env per recorded step), render it in
    // parallel, then go on flying; the gates are taken from the live envs, which is why the
    // chunk is rendered before the envs move again (a reset may re-randomise them).
    let mut chunk: Vec<View> = Vec::with_capacity(e);
    while done < n {
        if step.is_multiple_of(views.every) {
            chunk.clear();
            for (i, env) in venv.envs().iter().enumerate().take(n - done) {
                let p = env.state().position;
                let j = views.position_jitter;
                let position = [p.x + j * rng.normal(), p.y + j * rng.normal(), p.z + j * rng.normal()];
                // No draws without a rotation, so `attitude_jitter = 0` reproduces older datasets.
                let a = views.attitude_jitter;
                let turn =
                    if a > 0.0 { [a * rng.normal(), a * rng.normal(), a * rng.normal()] } else { [0.0; 3] };
                chunk.push(View { position, turn, env: i, next_gate: env.next_gate() });
            }
            let rows = chunk.len();
            render_chunk(
                &renderer,
                &venv,
                &chunk,
                views,
                &mut set.frames[done * frame_len..(done + rows) * frame_len],
                &mut set.targets[done * target_dim..(done + rows) * target_dim],
                threads,
            );
            done += rows;
        }
        pilot.act_batch(&venv, &mut actions);
        for a in actions.iter_mut() {
            *a = (*a as f64 + views.action_noise * rng.normal()).clamp(-1.0, 1.0) as f32;
        }
        venv.step(&actions);
        venv.drain_episodes();
        step += 1;
    }
    Ok(set)
}

fn render_chunk(
    renderer: &Renderer,
    venv: &VecEnv,
    views: &[View],
    sampling: &ViewSampling,
    frames: &mut [u8],
    targets: &mut [f32],
    threads: usize,
) {
    let (f, t) = (renderer.frame_len(), targets.len() / views.len().max(1));
    let (gates_ahead, up) = (sampling.gates_ahead, sampling.up_target);
    let per = views.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|s| {
        for ((vs, fr), tg) in
            views.chunks(per).zip(frames.chunks_mut(per * f)).zip(targets.chunks_mut(per * t))
        {
            s.spawn(move || {
                let mut scratch = RenderScratch::new();
                for ((v, fr), tg) in vs.iter().zip(fr.chunks_exact_mut(f)).zip(tg.chunks_exact_mut(t)) {
                    let env = &venv.envs()[v.env];
                    let mut state = *env.state();
                    let p = &mut state.position;
                    (p.x, p.y, p.z) = (v.position[0], v.position[1], v.position[2]);
                    if v.turn != [0.0; 3] {
                        let turn = UnitQuaternion::from_scaled_axis(Vector3::from(v.turn));
                        state.attitude = (state.unit_attitude() * turn).into_inner();
                    }
                    let gates = &env.track().gates;
                    renderer.render(&mut scratch, &state.position, &state.rotation(), gates, fr);
                    write_targets(&venv.shared().camera, &state, gates, v.next_gate, gates_ahead, up, tg);
                }
            });
        }
    });
}

/// The target row of a pose (only its position and attitude are used; see the module docs).
pub fn write_targets(
    camera: &sim::Camera,
    state: &QuadState,
    gates: &[Gate],
    next_gate: usize,
    gates_ahead: usize,
    up_target: bool,
    out: &mut [f32],
) {
    debug_assert_eq!(out.len(), 8 * gates_ahead + 6 + 3 * up_target as usize);
    let (p, r) = (&state.position, &state.rotation());
    let (w, h) = (camera.config().width as f64, camera.config().height as f64);
    for k in 0..gates_ahead {
        let gate = &gates[(next_gate + k) % gates.len()];
        for (c, corner) in gate.corners().iter().enumerate() {
            let slot = &mut out[8 * k + 2 * c..8 * k + 2 * c + 2];
            match camera.project(p, r, corner) {
                Some((u, v)) => {
                    slot[0] = (u / w) as f32;
                    slot[1] = (v / h) as f32;
                }
                None => slot.fill(-1.0),
            }
        }
    }
    let gate = &gates[next_gate];
    let d = r.tr_mul(&(gate.center - p)) / 10.0;
    let nrm = r.tr_mul(&gate.normal());
    let pose = &mut out[8 * gates_ahead..];
    let up = r.tr_mul(&Vector3::z());
    for i in 0..3 {
        pose[i] = d[i] as f32;
        pose[3 + i] = nrm[i] as f32;
        if up_target {
            pose[6 + i] = up[i] as f32;
        }
    }
}
