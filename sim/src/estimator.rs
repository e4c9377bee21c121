//! An on-board state estimate for a corner-camera drone: an error-state extended Kalman filter
//! that integrates the gyro and the commanded action through the vehicle's nominal model (its
//! low-level controller and motor lag included) and corrects with the detected gate corners
//! against the known track map.
//!
//! Why: the corner students crash for want of a precise attitude and velocity (with the exact
//! values in their frames they fly; with a few degrees of attitude error they do not — see
//! docs/results.md), and a filter like this is where a racing drone gets them. It reads only what
//! the drone has on board: the gyro (with `env.imu_noise`'s bias and white noise), the action it
//! commanded, the nominal vehicle, the track's gate map and the corner detections exactly as the
//! student sees them — u-sorted, noisy, some dropped. Which gate corner a detection is has to be
//! worked out: each is matched to the nearest predicted corner projection within a χ² gate, and
//! left out when two predictions are about as near.
//!
//! State: position p and velocity v in the world frame, attitude R_WB, gyro bias b. The covariance
//! is over the 12-d error [δp, δv, δθ, δb] with R = R̂·Exp(δθ) (an error in the body frame).
//!
//! Without a gyro (`FilterTuning::rates = RateSource::Model`) the fourth block is the body rates
//! themselves: they are predicted by running the nominal vehicle (rate loop, motors, rigid body)
//! under the commanded action, and only the corners correct them. The filter then reads nothing
//! but the camera and the commands the policy itself sent.

use nalgebra::{Matrix2, Matrix3, Rotation3, SMatrix, UnitQuaternion, Vector2, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use crate::aero::AeroModel;
use crate::camera::{MIN_DEPTH, MISSING};
use crate::controller::{self, Command, motor_command};
use crate::dynamics::{QuadState, body_force, rotor_thrusts};
use crate::observation::teacher_layout as at;
use crate::track::Gate;
use crate::vehicle::{GRAVITY, Vehicle};
use crate::{Camera, EnvShared};

/// Error-state dimension: δp, δv, δθ, δb (δω without a gyro).
const N: usize = 12;
type Cov = SMatrix<f64, N, N>;
type Jacobian = SMatrix<f64, 2, N>;

const P: usize = 0;
const V: usize = 3;
const THETA: usize = 6;
/// The gyro bias, or the body rates themselves with [`RateSource::Model`].
const BIAS: usize = 9;

/// RK4 sub-steps of the finite differences that linearise the model's rate prediction
/// ([`RateSource::Model`]; the mean itself uses the simulator's count): the motor lag (33 ms)
/// and the rate loop (≈ 50 ms) are resolved at 5.6 ms.
const JACOBIAN_SUBSTEPS: usize = 3;

/// Step of the finite differences that linearise the model's rate prediction, rad/s.
const RATE_EPS: f64 = 1e-4;

/// Where the filter's body rates come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RateSource {
    /// The gyro, less an estimated bias.
    #[default]
    Gyro,
    /// No IMU: the nominal vehicle flown under the commanded action, corrected by the corners.
    Model,
}

/// Floats [`Estimator::write`] produces: the attitude's first two columns, the velocity and the
/// bias-corrected body rates (the privileged observation's `ROTATION..BODY_RATES` layout).
pub const ESTIMATE_DIM: usize = 12;

/// Most gate corners considered per frame (16 gates, in track order; the builtin tracks have 7).
const MAX_CANDIDATES: usize = 64;

/// The filter's noise model, where its body rates come from (`rates`), and whether it fills the
/// student's corner frame (`fill_missing`).
/// The start matches the env's reset (at rest, level, facing the track's start yaw, somewhere in
/// the start cube); the process noise covers what the nominal model misses (the thrust the motors
/// really deliver, the rate loop, actuation noise, with `position` sudden displacements).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterTuning {
    /// Std of the start attitude per axis, rad.
    pub start_attitude: f64,
    /// Std of the start gyro bias per axis, rad/s.
    pub start_bias: f64,
    /// Unmodelled acceleration, m/s² (white, per control step).
    pub accel: f64,
    /// Unmodelled change of position, m per control step (white): a sudden displacement, such as
    /// the paper's positional disturbance, is then corrected in the position rather than read as
    /// a velocity.
    pub position: f64,
    /// Gyro white noise the filter assumes, rad/s per control step.
    pub gyro: f64,
    /// Random walk of the gyro bias, rad/s per √s.
    pub bias_walk: f64,
    /// Where the body rates come from: the gyro, or the vehicle model alone.
    pub rates: RateSource,
    /// The aerodynamics the filter's model flies (`nominal`: the paper's linear drag; a
    /// `realistic` table: the realistic mode's extra terms, for a filter that has an identified
    /// aerodynamic model of the drone it flies, as a real estimator would).
    pub aero: AeroModel,
    /// With [`RateSource::Model`]: unmodelled change of the body rates, rad/s per control step
    /// (white; covers the real thrusts, actuation noise and aerodynamics the model lacks).
    pub rate_noise: f64,
    /// Squared Mahalanobis distance within which a detection may match a predicted corner (χ²,
    /// 2 dof: 13.8 is the 99.9 % quantile).
    pub gate_chi2: f64,
    /// A detection is left out when its second-nearest prediction is within this much (in squared
    /// Mahalanobis distance) of its nearest: an ambiguous match does more harm than a lost one.
    pub ambiguity: f64,
    /// Not a noise setting but what the filter hands on: fill the student's corner frame with the
    /// predicted pixels of the gate corners it expected in view and no detection accounts for
    /// (dropouts, blacked-out frames; see [`Estimator::fill_missing`]).
    pub fill_missing: bool,
}

impl FilterTuning {
    /// The first field that is negative or not finite, if any (every field is a std, a variance
    /// or a χ² bound).
    pub fn invalid_field(&self) -> Option<&'static str> {
        let t = self;
        [
            ("start_attitude", t.start_attitude),
            ("start_bias", t.start_bias),
            ("accel", t.accel),
            ("position", t.position),
            ("gyro", t.gyro),
            ("bias_walk", t.bias_walk),
            ("rate_noise", t.rate_noise),
            ("gate_chi2", t.gate_chi2),
            ("ambiguity", t.ambiguity),
        ]
        .into_iter()
        .find(|(_, v)| !(v.is_finite() && *v >= 0.0))
        .map(|(k, _)| k)
    }
}

impl Default for FilterTuning {
    fn default() -> Self {
        Self {
            start_attitude: 0.01,
            start_bias: 0.03,
            accel: 1.0,
            position: 0.0,
            gyro: 0.06,
            bias_walk: 0.002,
            rates: RateSource::Gyro,
            aero: AeroModel::Nominal,
            rate_noise: 0.01,
            gate_chi2: 13.8,
            ambiguity: 4.0,
            fill_missing: false,
        }
    }
}

/// One drone's filter (see the module docs). Allocation-free after construction.
#[derive(Clone, Debug)]
pub struct Estimator {
    tuning: FilterTuning,
    p: Vector3<f64>,
    v: Vector3<f64>,
    r: Matrix3<f64>,
    /// The gyro bias, or with [`RateSource::Model`] the body rates.
    bias: Vector3<f64>,
    cov: Cov,
    /// Rotor speeds the filter's copy of the low-level controller and motor lag predicts, rad/s:
    /// what makes the delivered thrust differ from the command (the lag, and the per-motor
    /// saturation when rates are commanded at full collective).
    motors: Vector4<f64>,
    /// The last gyro reading (the rates are integrated with the mean of two readings).
    gyro: Option<Vector3<f64>>,
    /// Pixel noise variance of a detection, px² (uniform ±noise_px: noise_px²/3).
    pixel_var: f64,
    /// The last update's predicted corners that no detection claimed (for [`Self::fill_missing`]).
    unclaimed: [Candidate; MAX_CANDIDATES],
    n_unclaimed: usize,
}

/// A predicted corner: the world point and its pixel.
#[derive(Clone, Copy, Debug, Default)]
struct Candidate {
    point: Vector3<f64>,
    pixel: Vector2<f64>,
    s_inv: Matrix2<f64>,
}

impl Estimator {
    /// A filter for `shared`'s camera, vehicle and track, at the start of an episode.
    pub fn new(shared: &EnvShared, tuning: FilterTuning) -> Self {
        let noise = shared.cfg.camera.noise_px;
        let mut e = Self {
            tuning,
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            r: Matrix3::identity(),
            bias: Vector3::zeros(),
            cov: Cov::zeros(),
            motors: Vector4::zeros(),
            gyro: None,
            // ≥ 1 px: quantisation and the clamp at the image border, even without noise
            pixel_var: (noise * noise / 3.0).max(1.0),
            unclaimed: [Candidate::default(); MAX_CANDIDATES],
            n_unclaimed: 0,
        };
        e.reset(shared);
        e
    }

    /// A new episode: at rest, level, facing the start yaw, at the start cube's centre.
    pub fn reset(&mut self, shared: &EnvShared) {
        let (track, t) = (&shared.track, &self.tuning);
        self.p = track.start_position;
        self.v = Vector3::zeros();
        self.r = *Rotation3::from_axis_angle(&Vector3::z_axis(), track.start_yaw).matrix();
        self.bias = Vector3::zeros();
        // uniform in a cube of side s: σ = s/√12 per axis
        let pos_std = shared.cfg.start_cube / 12f64.sqrt();
        let mut diag = [0.0; N];
        for k in 0..3 {
            diag[P + k] = pos_std * pos_std;
            diag[V + k] = 1e-4;
            diag[THETA + k] = t.start_attitude * t.start_attitude;
            diag[BIAS + k] = t.start_bias * t.start_bias;
        }
        self.cov = Cov::from_diagonal(&SMatrix::<f64, N, 1>::from_row_slice(&diag));
        self.motors = shared.vehicle.hover_motor_speeds();
        self.gyro = None;
        self.n_unclaimed = 0;
    }

    /// The tuning it was made with.
    pub fn tuning(&self) -> &FilterTuning {
        &self.tuning
    }

    /// Position estimate, world frame, m.
    pub fn position(&self) -> &Vector3<f64> {
        &self.p
    }

    /// Velocity estimate, world frame, m/s.
    pub fn velocity(&self) -> &Vector3<f64> {
        &self.v
    }

    /// Attitude estimate R_WB.
    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.r
    }

    /// One control step of an env as its student sees it: `sensed` is the privileged observation
    /// as the IMU reads it ([`crate::Env::sense_imu`]: its body rates are the gyro, its last action
    /// the command sent over the step), `frame` the newest corner frame. `fresh`: the env has just
    /// started an episode, so the filter restarts instead of predicting. Returns the detections used.
    pub fn advance(&mut self, shared: &EnvShared, fresh: bool, sensed: &[f32], frame: &[f32]) -> usize {
        let rates = &sensed[at::BODY_RATES];
        let gyro = Vector3::new(rates[0] as f64, rates[1] as f64, rates[2] as f64);
        let model = self.tuning.rates == RateSource::Model;
        if fresh {
            self.reset(shared);
            if !model {
                self.observe_gyro(&gyro);
            }
        } else {
            let mut action = [0.0f32; 4];
            action.copy_from_slice(&sensed[at::LAST_ACTION]);
            if model {
                self.predict_model(&shared.vehicle, &action, shared.dt, shared.substeps);
            } else {
                self.predict(&shared.vehicle, &action, &gyro, shared.dt);
            }
        }
        self.update(&shared.camera, &shared.track.gates, frame)
    }

    /// The body-rate estimate, rad/s (body frame): the last gyro reading less the bias estimate,
    /// or the model's rates.
    pub fn rates(&self) -> Vector3<f64> {
        match self.tuning.rates {
            RateSource::Gyro => self.gyro.unwrap_or_default() - self.bias,
            RateSource::Model => self.bias,
        }
    }

    /// Takes a gyro reading without a step (at an episode's first frame).
    pub fn observe_gyro(&mut self, gyro: &Vector3<f64>) {
        self.gyro = Some(*gyro);
    }

    /// One control step of `dt` s under `action` (the one commanded over it) with the gyro reading
    /// `gyro` (rad/s, body frame) at its end.
    pub fn predict(&mut self, vehicle: &Vehicle, action: &[f32; 4], gyro: &Vector3<f64>, dt: f64) {
        let params = &vehicle.params;
        let rate = 0.5 * (self.gyro.unwrap_or(*gyro) + gyro) - self.bias;
        self.gyro = Some(*gyro);
        // the low-level controller's motor command at the measured rates (it reads only those),
        // then the motors' first-order lag toward it: the mean speed over the step, and its end
        let mut at_rates = QuadState::at_rest(self.p, 0.0, self.motors);
        at_rates.body_rates = rate;
        let target = motor_command(vehicle, &at_rates, &Command::from_action(vehicle, action));
        let decay = (-dt / params.motor_tau).exp();
        let mean = target + (self.motors - target) * (params.motor_tau / dt * (1.0 - decay));
        self.motors = target + (self.motors - target) * decay;
        let mean_thrust = params.thrust_map * mean.norm_squared() / params.mass;

        let half = self.r * Rotation3::new(rate * (0.5 * dt)).matrix();
        let drag = Matrix3::from_diagonal(&Vector3::from(params.drag)) / params.mass;
        let v_body = half.tr_mul(&self.v);
        let force = Vector3::new(0.0, 0.0, mean_thrust) - drag * v_body
            + aero_extra(vehicle, &self.tuning.aero, &mean, &v_body);
        let accel = half * force - Vector3::new(0.0, 0.0, GRAVITY);
        self.p += self.v * dt + accel * (0.5 * dt * dt);
        self.v += accel * dt;
        self.r *= Rotation3::new(rate * dt).matrix();
        orthonormalize(&mut self.r);

        let mut f = motion_jacobian(&rate, &half, &drag, &force, dt);
        f.fixed_view_mut::<3, 3>(THETA, BIAS).copy_from(&(-Matrix3::identity() * dt));
        self.cov = f * self.cov * f.transpose();
        let t = &self.tuning;
        let (qv, qt, qb) = ((t.accel * dt).powi(2), (t.gyro * dt).powi(2), t.bias_walk.powi(2) * dt);
        let qp = t.position * t.position;
        for k in 0..3 {
            self.cov[(P + k, P + k)] += qp;
            self.cov[(V + k, V + k)] += qv;
            self.cov[(THETA + k, THETA + k)] += qt;
            self.cov[(BIAS + k, BIAS + k)] += qb;
        }
    }

    /// One control step of `dt` s under `action` without a gyro ([`RateSource::Model`]): the
    /// nominal vehicle, from the estimate, flown through its rate loop and motors in `substeps`
    /// RK4 steps; the rates' sensitivity to their own error by finite differences.
    pub fn predict_model(&mut self, vehicle: &Vehicle, action: &[f32; 4], dt: f64, substeps: usize) {
        let params = &vehicle.params;
        let cmd = Command::from_action(vehicle, action);
        let start = QuadState {
            position: self.p,
            attitude: *UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(self.r))
                .quaternion(),
            velocity: self.v,
            body_rates: self.bias,
            motor_speeds: self.motors,
        };
        let aero = self.tuning.aero;
        let fly = |s: &QuadState, n| controller::step(vehicle, &aero, s, &cmd, dt, n);
        let end = fly(&start, substeps);
        let coarse = fly(&start, JACOBIAN_SUBSTEPS);
        let mut rate_jac = Matrix3::zeros();
        for k in 0..3 {
            let mut nudged = start;
            nudged.body_rates[k] += RATE_EPS;
            rate_jac.set_column(
                k,
                &((fly(&nudged, JACOBIAN_SUBSTEPS).body_rates - coarse.body_rates) / RATE_EPS),
            );
        }

        let rate = 0.5 * (start.body_rates + end.body_rates);
        let mean_thrust =
            params.thrust_map * 0.5 * (start.motor_speeds.norm_squared() + end.motor_speeds.norm_squared())
                / params.mass;
        let half = self.r * Rotation3::new(rate * (0.5 * dt)).matrix();
        let drag = Matrix3::from_diagonal(&Vector3::from(params.drag)) / params.mass;
        let force = Vector3::new(0.0, 0.0, mean_thrust) - drag * half.tr_mul(&self.v);

        self.p = end.position;
        self.v = end.velocity;
        self.r = end.rotation();
        self.bias = end.body_rates;
        self.motors = end.motor_speeds;

        let mut f = motion_jacobian(&rate, &half, &drag, &force, dt);
        // the attitude turns at the mean of the step's start and end rates
        f.fixed_view_mut::<3, 3>(THETA, BIAS).copy_from(&((Matrix3::identity() + rate_jac) * (0.5 * dt)));
        f.fixed_view_mut::<3, 3>(BIAS, BIAS).copy_from(&rate_jac);
        self.cov = f * self.cov * f.transpose();
        let t = &self.tuning;
        let (qp, qv, qw) = (t.position * t.position, (t.accel * dt).powi(2), t.rate_noise * t.rate_noise);
        for k in 0..3 {
            self.cov[(P + k, P + k)] += qp;
            self.cov[(V + k, V + k)] += qv;
            self.cov[(BIAS + k, BIAS + k)] += qw;
        }
    }

    /// Corrects with one corner frame (`camera`'s normalised (u, v) pairs, missing slots at −1) of
    /// the gates in `gates`. Returns the number of detections used.
    pub fn update(&mut self, camera: &Camera, gates: &[Gate], frame: &[f32]) -> usize {
        let cfg = camera.config();
        let (w, h) = (cfg.width as f64, cfg.height as f64);
        let mut candidates = [Candidate::default(); MAX_CANDIDATES];
        let mut n = 0;
        'gates: for gate in gates {
            for point in gate.corners() {
                if n == MAX_CANDIDATES {
                    break 'gates;
                }
                let Some((pixel, jac)) = self.project(camera, &point) else { continue };
                let s = jac * self.cov * jac.transpose() + Matrix2::identity() * self.pixel_var;
                let Some(s_inv) = s.try_inverse() else { continue };
                candidates[n] = Candidate { point, pixel, s_inv };
                n += 1;
            }
        }
        let candidates = &candidates[..n];
        // each detection's nearest unambiguous candidate; a candidate claimed twice goes to the nearer
        let mut claim = [(f64::INFINITY, usize::MAX); MAX_CANDIDATES];
        for (d, pair) in frame.chunks_exact(2).enumerate() {
            if pair[0] == MISSING {
                continue;
            }
            let z = Vector2::new(pair[0] as f64 * w, pair[1] as f64 * h);
            let (mut best, mut second) = ((f64::INFINITY, usize::MAX), f64::INFINITY);
            for (c, cand) in candidates.iter().enumerate() {
                let e = z - cand.pixel;
                let d2 = (e.transpose() * cand.s_inv * e)[0];
                if d2 < best.0 {
                    second = best.0;
                    best = (d2, c);
                } else if d2 < second {
                    second = d2;
                }
            }
            if best.0 < self.tuning.gate_chi2
                && second - best.0 > self.tuning.ambiguity
                && best.0 < claim[best.1].0
            {
                claim[best.1] = (best.0, d);
            }
        }
        let mut used = 0;
        self.n_unclaimed = 0;
        for (cand, &(_, d)) in candidates.iter().zip(&claim) {
            if d == usize::MAX {
                self.unclaimed[self.n_unclaimed] = *cand;
                self.n_unclaimed += 1;
                continue;
            }
            // relinearise at the estimate the earlier detections of this frame have moved
            let Some((pixel, jac)) = self.project(camera, &cand.point) else { continue };
            let z = Vector2::new(frame[2 * d] as f64 * w, frame[2 * d + 1] as f64 * h);
            let s = jac * self.cov * jac.transpose() + Matrix2::identity() * self.pixel_var;
            let Some(s_inv) = s.try_inverse() else { continue };
            let gain = self.cov * jac.transpose() * s_inv;
            let dx = gain * (z - pixel);
            self.cov -= gain * jac * self.cov;
            self.cov = 0.5 * (self.cov + self.cov.transpose());
            self.inject(&dx);
            used += 1;
        }
        used
    }

    /// Completes `frame` (the corner frame the last [`Self::update`] read, in the camera's u-sorted
    /// layout) with the corners the filter expected in view that no detection accounts for: each
    /// unclaimed prediction with no detection inside its χ² gate is added at its pixel projected
    /// from the corrected estimate, nearest first while slots are free, and the frame is sorted by
    /// u (then v) again. A blacked-out frame becomes the filter's prediction of it. Returns the
    /// number of corners added.
    pub fn fill_missing(&self, camera: &Camera, frame: &mut [f32]) -> usize {
        let cfg = camera.config();
        let (w, h) = (cfg.width as f64, cfg.height as f64);
        let slots = frame.len() / 2;
        let mut pairs = [(0.0f32, 0.0f32, 0.0f64); crate::camera::MAX_SLOTS + MAX_CANDIDATES];
        let mut n = 0;
        for pair in frame.chunks_exact(2).filter(|p| p[0] != MISSING) {
            pairs[n] = (pair[0], pair[1], 0.0);
            n += 1;
        }
        let detected = n;
        for cand in &self.unclaimed[..self.n_unclaimed] {
            let near_a_detection = pairs[..detected].iter().any(|&(u, v, _)| {
                let e = Vector2::new(u as f64 * w, v as f64 * h) - cand.pixel;
                (e.transpose() * cand.s_inv * e)[0] < self.tuning.gate_chi2
            });
            if near_a_detection {
                continue;
            }
            let Some((pixel, _)) = self.project(camera, &cand.point) else { continue };
            let depth = (cand.point - self.p).norm();
            pairs[n] = ((pixel.x / w) as f32, (pixel.y / h) as f32, depth);
            n += 1;
        }
        pairs[detected..n].sort_unstable_by(|a, b| a.2.total_cmp(&b.2));
        let total = n.min(slots);
        let shown = &mut pairs[..total];
        shown.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        for (i, pair) in frame.chunks_exact_mut(2).enumerate() {
            if i < total {
                (pair[0], pair[1]) = (shown[i].0, shown[i].1);
            } else {
                pair.fill(MISSING);
            }
        }
        total - detected
    }

    /// The estimate in the privileged observation's layout (see [`ESTIMATE_DIM`]), with the rates
    /// of [`Self::rates`].
    pub fn write(&self, out: &mut [f32]) {
        assert_eq!(out.len(), ESTIMATE_DIM, "estimate buffer length");
        let cols = [self.r.column(0).into_owned(), self.r.column(1).into_owned(), self.v, self.rates()];
        for (chunk, x) in out.chunks_exact_mut(3).zip(cols) {
            for k in 0..3 {
                chunk[k] = x[k] as f32;
            }
        }
    }

    /// The pixel of a world point at the estimate and its Jacobian in the error state; `None`
    /// behind the camera or outside the image.
    fn project(&self, camera: &Camera, point: &Vector3<f64>) -> Option<(Vector2<f64>, Jacobian)> {
        let cfg = camera.config();
        let r_bc = camera.rotation_body_camera();
        let body = self.r.tr_mul(&(point - self.p));
        let pc = r_bc.tr_mul(&body);
        if pc.z <= MIN_DEPTH {
            return None;
        }
        let (cx, cy) = camera.principal_point();
        let pixel = Vector2::new(cfg.fx * pc.x / pc.z + cx, cfg.fy * pc.y / pc.z + cy);
        if !(0.0..cfg.width as f64).contains(&pixel.x) || !(0.0..cfg.height as f64).contains(&pixel.y) {
            return None;
        }
        let iz = 1.0 / pc.z;
        #[rustfmt::skip]
        let dpix = SMatrix::<f64, 2, 3>::new(
            cfg.fx * iz, 0.0, -cfg.fx * pc.x * iz * iz,
            0.0, cfg.fy * iz, -cfg.fy * pc.y * iz * iz,
        );
        // body point b = Rᵀ(X − p): ∂b/∂p = −Rᵀ; with R = R̂·Exp(δθ), ∂b/∂δθ = [b]×
        let mut jac = Jacobian::zeros();
        jac.fixed_view_mut::<2, 3>(0, P).copy_from(&(dpix * r_bc.transpose() * -self.r.transpose()));
        jac.fixed_view_mut::<2, 3>(0, THETA).copy_from(&(dpix * r_bc.transpose() * body.cross_matrix()));
        Some((pixel, jac))
    }

    fn inject(&mut self, dx: &SMatrix<f64, N, 1>) {
        self.p += dx.fixed_rows::<3>(P);
        self.v += dx.fixed_rows::<3>(V);
        self.r *= Rotation3::new(dx.fixed_rows::<3>(THETA).into_owned()).matrix();
        orthonormalize(&mut self.r);
        self.bias += dx.fixed_rows::<3>(BIAS);
    }
}

/// The error-state transition of one step of `dt` s for the position, velocity and attitude
/// blocks (the fourth block, bias or rates, is the caller's): turning at `rate`, with `half` the
/// attitude at mid-step, `drag` the linear drag over the mass and `force` the mass-normalised
/// body-frame force.
fn motion_jacobian(
    rate: &Vector3<f64>,
    half: &Matrix3<f64>,
    drag: &Matrix3<f64>,
    force: &Vector3<f64>,
    dt: f64,
) -> Cov {
    let mut f = Cov::identity();
    f.fixed_view_mut::<3, 3>(P, V).copy_from(&(Matrix3::identity() * dt));
    f.fixed_view_mut::<3, 3>(V, V).copy_from(&(Matrix3::identity() - half * drag * half.transpose() * dt));
    f.fixed_view_mut::<3, 3>(V, THETA).copy_from(&(-half * force.cross_matrix() * dt));
    f.fixed_view_mut::<3, 3>(THETA, THETA).copy_from(&(Matrix3::identity() - rate.cross_matrix() * dt));
    f
}

/// What `aero` adds to the nominal model's thrust and linear drag at rotor speeds `motors` and
/// body-frame airspeed `v_body`, as a specific force (m/s², body frame).
fn aero_extra(
    vehicle: &Vehicle,
    aero: &AeroModel,
    motors: &Vector4<f64>,
    v_body: &Vector3<f64>,
) -> Vector3<f64> {
    if *aero == AeroModel::Nominal {
        return Vector3::zeros();
    }
    let force = |aero: &AeroModel| {
        body_force(vehicle, aero, &rotor_thrusts(vehicle, aero, motors, v_body.z), motors, v_body)
    };
    (force(aero) - force(&AeroModel::Nominal)) / vehicle.params.mass
}

/// Keeps a rotation matrix a rotation after many products (Gram–Schmidt on its columns).
fn orthonormalize(r: &mut Matrix3<f64>) {
    let x = r.column(0).normalize();
    let y = (r.column(1) - x * x.dot(&r.column(1))).normalize();
    let z = x.cross(&y);
    *r = Matrix3::from_columns(&[x, y, z]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::{GateGeometry, Track};
    use crate::{Env, EnvConfig, ScriptedPilot};

    fn splits(noisy: bool) -> EnvShared {
        let mut cfg = EnvConfig { student_obs: true, history: 1, ..EnvConfig::default() };
        if !noisy {
            (cfg.camera.noise_px, cfg.camera.dropout) = (0.0, 0.0);
        }
        EnvShared::new(&cfg, Track::builtin("splits").unwrap()).unwrap()
    }

    fn filter(shared: &EnvShared) -> Estimator {
        Estimator::new(shared, FilterTuning::default())
    }

    fn attitude_error_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        ((a.tr_mul(b).trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// The scripted pilot flies `steps` steps of SplitS with the filter beside it; returns the
    /// attitude (°), velocity (m/s), position (m) and body-rate (rad/s) errors after the first
    /// half second.
    fn fly(shared: &EnvShared, filter: &mut Estimator, steps: usize) -> [Vec<f64>; 4] {
        fly_kicked(shared, filter, steps, None)
    }

    /// [`fly`], with the filter's position estimate displaced by `kick.1` before step `kick.0`:
    /// to the filter, the same surprise as the drone's position jumping by −`kick.1`.
    fn fly_kicked(
        shared: &EnvShared,
        filter: &mut Estimator,
        steps: usize,
        kick: Option<(usize, Vector3<f64>)>,
    ) -> [Vec<f64>; 4] {
        let mut env = Env::new(shared, 0, 4);
        let pilot = ScriptedPilot::default();
        let mut frame = vec![0.0f32; shared.cfg.corner_dim()];
        env.write_corner_frame(&mut frame);
        filter.observe_gyro(&env.state().body_rates);
        filter.update(&shared.camera, &shared.track.gates, &frame);
        let mut errors = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
        for step in 0..steps {
            if let Some((_, by)) = kick.filter(|k| k.0 == step) {
                filter.p += by;
            }
            let action = pilot.act(&env);
            let r = env.step(shared, &action);
            assert!(!r.terminated, "the pilot crashed at step {step}");
            env.write_corner_frame(&mut frame);
            match filter.tuning.rates {
                RateSource::Gyro => {
                    filter.predict(&shared.vehicle, &action, &env.state().body_rates, shared.dt)
                }
                RateSource::Model => {
                    filter.predict_model(&shared.vehicle, &action, shared.dt, shared.substeps)
                }
            }
            filter.update(&shared.camera, &shared.track.gates, &frame);
            if step >= 30 {
                let s = env.state();
                errors[0].push(attitude_error_deg(filter.rotation(), &s.rotation()));
                errors[1].push((filter.velocity() - s.velocity).norm());
                errors[2].push((filter.position() - s.position).norm());
                errors[3].push((filter.rates() - s.body_rates).norm());
            }
        }
        errors
    }

    fn median(v: &[f64]) -> f64 {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    fn max(v: &[f64]) -> f64 {
        v.iter().copied().fold(0.0, f64::max)
    }

    /// A lap of the scripted pilot on noisy corners stays within 0.5° median / 3° max attitude,
    /// 0.15 / 0.6 m/s velocity and 0.1 / 0.5 m position error; returns the body-rate errors.
    fn assert_tracks_a_lap(shared: &EnvShared, f: &mut Estimator) -> Vec<f64> {
        let [att, vel, pos, rates] = fly(shared, f, 900);
        assert!(
            median(&att) < 0.5 && max(&att) < 3.0,
            "attitude ° median {} max {}",
            median(&att),
            max(&att)
        );
        assert!(median(&vel) < 0.15 && max(&vel) < 0.6, "velocity median {} max {}", median(&vel), max(&vel));
        assert!(median(&pos) < 0.1 && max(&pos) < 0.5, "position median {} max {}", median(&pos), max(&pos));
        rates
    }

    #[test]
    fn the_projection_jacobian_matches_finite_differences() {
        let shared = splits(false);
        let mut f = filter(&shared);
        f.p = Vector3::new(1.0, -0.5, 2.0);
        f.r = *Rotation3::from_euler_angles(0.1, -0.2, 0.7).matrix();
        let point = f.p + f.r * Vector3::new(6.0, 0.8, 1.5);
        let (pixel, jac) = f.project(&shared.camera, &point).expect("the point is in view");
        let h = 1e-6;
        for k in 0..3 {
            let mut moved = f.clone();
            moved.p[k] += h;
            let numeric = (moved.project(&shared.camera, &point).unwrap().0 - pixel) / h;
            assert!(
                (numeric - jac.column(P + k)).norm() < 1e-3,
                "∂/∂p{k}: {numeric} vs {}",
                jac.column(P + k)
            );
            let mut turned = f.clone();
            let mut d = Vector3::zeros();
            d[k] = h;
            turned.r = f.r * Rotation3::new(d).matrix();
            let numeric = (turned.project(&shared.camera, &point).unwrap().0 - pixel) / h;
            let want = jac.column(THETA + k);
            assert!((numeric - want).norm() < 1e-3 * want.norm().max(1.0), "∂/∂θ{k}: {numeric} vs {want}");
        }
    }

    /// With the paper's corner noise and dropout, the filter keeps the attitude to a fraction of
    /// a degree and the velocity to about a decimetre per second along a whole lap.
    #[test]
    fn it_tracks_the_scripted_pilot_through_a_lap_of_noisy_corners() {
        let shared = splits(true);
        assert_tracks_a_lap(&shared, &mut filter(&shared));
    }

    /// Without a gyro the nominal model predicts the rates and the corners correct them: on the
    /// nominal vehicle the estimate stays as close as the gyro's along a lap, and its rates
    /// follow the true ones.
    #[test]
    fn without_a_gyro_the_vehicle_model_tracks_the_scripted_pilot_through_a_lap() {
        let shared = splits(true);
        let no_gyro = FilterTuning { rates: RateSource::Model, ..FilterTuning::default() };
        let rates = assert_tracks_a_lap(&shared, &mut Estimator::new(&shared, no_gyro));
        assert!(max(&rates) < 0.2, "body-rate error up to {} rad/s", max(&rates));
    }

    /// In the realistic mode the nominal model misses the thrust lost to inflow and the extra
    /// drag; a filter that models them tracks the velocity better through the same lap.
    #[test]
    fn a_filter_with_the_realistic_aerodynamics_tracks_the_realistic_mode_closer() {
        let mut cfg = splits(true).cfg.clone();
        cfg.aero = AeroModel::Realistic(Default::default());
        let realistic = EnvShared::new(&cfg, Track::builtin("splits").unwrap()).unwrap();
        let velocity_error = |aero: AeroModel| {
            let mut f = Estimator::new(&realistic, FilterTuning { aero, ..FilterTuning::default() });
            let [_, vel, _, _] = fly(&realistic, &mut f, 900);
            (median(&vel), max(&vel))
        };
        let (matched, matched_max) = velocity_error(cfg.aero);
        let (nominal, _) = velocity_error(AeroModel::Nominal);
        assert!(matched < 0.1 && matched_max < 0.6, "realistic model: {matched} / {matched_max}");
        assert!(nominal > 2.0 * matched, "nominal model {nominal} against {matched}");
    }

    /// Started 0.4 m off the truth (the start cube's reach), the corners pull the estimate in.
    #[test]
    fn a_start_off_the_truth_converges() {
        let shared = splits(true);
        let mut f = filter(&shared);
        f.p += Vector3::new(0.25, -0.25, 0.2);
        let [_, _, pos, _] = fly(&shared, &mut f, 120);
        assert!(max(&pos[pos.len() - 30..]) < 0.1, "position error at the end {:?}", &pos[pos.len() - 5..]);
    }

    /// A sudden 0.1 m displacement (the paper's positional disturbance): with the position
    /// process noise on, the filter takes more of it out of the position and reads less of it as
    /// a velocity. Averaged over kicks along the lap (one transient is noisy).
    #[test]
    fn a_position_jump_is_read_less_as_a_velocity_with_the_position_noise() {
        let shared = splits(true);
        let peak_velocity_error = |position: f64| {
            let kicks: Vec<usize> = (100..800).step_by(50).collect();
            let total: f64 = kicks
                .iter()
                .map(|&at| {
                    let mut f = Estimator::new(&shared, FilterTuning { position, ..FilterTuning::default() });
                    let [_, vel, ..] =
                        fly_kicked(&shared, &mut f, at + 31, Some((at, Vector3::new(0.08, -0.05, 0.03))));
                    // errors are recorded from step 30 on
                    max(&vel[at - 30..])
                })
                .sum();
            total / kicks.len() as f64
        };
        let (off, on) = (peak_velocity_error(0.0), peak_velocity_error(0.03));
        assert!(on < 0.8 * off, "mean peak velocity error after a jump: {on:.3} with, {off:.3} m/s without");
    }

    /// After half a lap of noisy corners, a blacked-out frame is filled with the corners in
    /// view where the noise-free camera puts them (to a few pixels), and a frame with every
    /// corner detected gets nothing added.
    #[test]
    fn a_blank_frame_is_filled_with_the_predicted_corners_and_a_full_one_is_left_alone() {
        let shared = splits(true);
        let tuning = FilterTuning { fill_missing: true, ..FilterTuning::default() };
        let mut f = Estimator::new(&shared, tuning);
        let mut env = Env::new(&shared, 0, 4);
        let pilot = ScriptedPilot::default();
        let mut frame = vec![0.0f32; shared.cfg.corner_dim()];
        env.write_corner_frame(&mut frame);
        f.observe_gyro(&env.state().body_rates);
        f.update(&shared.camera, &shared.track.gates, &frame);
        let (mut checked, mut rng) = (0, crate::Rng::new(1));
        for step in 0..450 {
            let action = pilot.act(&env);
            assert!(!env.step(&shared, &action).terminated, "the pilot crashed at step {step}");
            let s = env.state();
            let mut clean = vec![0.0f32; frame.len()];
            let (p, r) = (s.position, s.rotation());
            shared.camera.corner_observation(&p, &r, &shared.track.gates, &mut rng, false, &mut clean);
            f.predict(&shared.vehicle, &action, &s.body_rates, shared.dt);
            if step < 300 || step % 10 != 0 {
                env.write_corner_frame(&mut frame);
                f.update(&shared.camera, &shared.track.gates, &frame);
                continue;
            }
            // every tenth frame of the last 150 steps: blank, then (after that update) every
            // corner of the clean camera
            let mut blank = vec![MISSING; frame.len()];
            assert_eq!(f.update(&shared.camera, &shared.track.gates, &blank), 0);
            let added = f.fill_missing(&shared.camera, &mut blank);
            let visible = clean.chunks_exact(2).filter(|p| p[0] != MISSING).count();
            assert_eq!(added, visible, "step {step}: filled {blank:?}, the camera sees {clean:?}");
            let (w, h) = (shared.camera.config().width as f32, shared.camera.config().height as f32);
            for (a, b) in blank.chunks_exact(2).zip(clean.chunks_exact(2)).take(visible) {
                let err = ((a[0] - b[0]) * w).hypot((a[1] - b[1]) * h);
                assert!(err < 15.0, "step {step}: a filled corner {err} px off");
            }
            let mut full = clean.clone();
            f.update(&shared.camera, &shared.track.gates, &full);
            assert_eq!(f.fill_missing(&shared.camera, &mut full), 0, "step {step}: nothing is missing");
            assert_eq!(full, clean);
            checked += 1;
        }
        assert!(checked >= 10);
    }

    #[test]
    fn detections_far_from_every_prediction_or_ambiguous_are_left_out() {
        let shared = splits(false);
        let mut f = filter(&shared);
        let before = (f.p, f.r);
        let mut frame = vec![MISSING; shared.cfg.corner_dim()];
        // the top-left pixel: no gate corner of SplitS is predicted there from the start
        frame[..2].copy_from_slice(&[0.001, 0.001]);
        assert_eq!(f.update(&shared.camera, &shared.track.gates, &frame), 0);
        assert_eq!((f.p, f.r), before, "nothing used, nothing moved");

        // two copies of one gate: every detection is as near one prediction as the other
        let gate = Gate::new(Vector3::new(6.0, 0.0, 1.5), 0.0, GateGeometry::default());
        let env = Env::new(&shared, 0, 1);
        let mut frame = vec![0.0f32; shared.cfg.corner_dim()];
        shared.camera.corner_observation(
            &env.state().position,
            &env.state().rotation(),
            &[gate],
            &mut crate::Rng::new(1),
            false,
            &mut frame,
        );
        assert!(frame[0] != MISSING, "the gate is in view");
        assert_eq!(f.update(&shared.camera, &[gate, gate], &frame), 0, "ambiguous");
        assert!(f.update(&shared.camera, &[gate], &frame) >= 3, "unambiguous alone");
    }

    #[test]
    fn without_a_gyro_the_written_rates_are_the_models() {
        let shared = splits(false);
        let mut f =
            Estimator::new(&shared, FilterTuning { rates: RateSource::Model, ..FilterTuning::default() });
        f.observe_gyro(&Vector3::new(9.0, 9.0, 9.0));
        f.bias = Vector3::new(0.1, 0.2, 0.3);
        let mut out = [0.0f32; ESTIMATE_DIM];
        f.write(&mut out);
        assert_eq!(&out[9..], &[0.1, 0.2, 0.3], "the gyro reading is ignored");
    }

    #[test]
    fn the_estimate_is_written_in_the_privileged_layout() {
        let shared = splits(false);
        let mut f = filter(&shared);
        f.observe_gyro(&Vector3::new(0.1, 0.2, 0.3));
        f.bias = Vector3::new(0.01, 0.0, 0.0);
        f.v = Vector3::new(4.0, 5.0, 6.0);
        let mut out = [0.0f32; ESTIMATE_DIM];
        f.write(&mut out);
        let (sin, cos) = shared.track.start_yaw.sin_cos();
        let (sin, cos) = (sin as f32, cos as f32);
        let want = [cos, sin, 0.0, -sin, cos, 0.0, 4.0, 5.0, 6.0, 0.09, 0.2, 0.3];
        for (a, b) in out.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{out:?} vs {want:?}");
        }
    }
}
