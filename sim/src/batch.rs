//! Batched physics: the low-level controller and the RK4 sub-steps of [`LANES`] environments at once,
//! in structure-of-arrays form, so that each arithmetic operation is one SIMD instruction across
//! environments instead of a scalar operation per environment.
//!
//! **Bit-identical to [`crate::controller::step`].** Every lane performs the same IEEE operations in
//! the same order as the scalar nalgebra code (the association order of nalgebra's matrix-vector
//! products, sums and quaternion product is spelled out below, including the additions of exact
//! zeros that only matter for the sign of a zero). Rust never contracts `a * b + c` into a fused
//! multiply-add, so enabling AVX2 changes the instruction width, not the results. The tests compare
//! both paths bit for bit.
//!
//! Lanes are fixed-size arrays with per-lane loops; LLVM turns them into packed instructions. On x86-64
//! the entry point is compiled twice, for the baseline (SSE2, two f64 per instruction) and for AVX2 (four),
//! and picks one at run time, so the binary still runs on any x86-64.

use std::ops::{Add, Div, Mul, Sub};

use crate::aero::{AeroCoeffs, AeroModel};
use crate::controller::Command;
use crate::dynamics::QuadState;
use crate::vehicle::{GRAVITY, Vehicle, YAW_SIGN};

/// Environments integrated together. Eight f64 are two AVX2 registers per value: enough independent
/// work per instruction to hide latencies, few enough that the RK4 stages stay mostly in registers.
pub const LANES: usize = 4;

/// One f64 per lane.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(64))]
pub struct Lanes(pub [f64; LANES]);

impl Lanes {
    #[inline(always)]
    pub fn splat(x: f64) -> Self {
        Self([x; LANES])
    }

    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        let mut out = self;
        for x in &mut out.0 {
            *x = f(*x);
        }
        out
    }

    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut out = self;
        for (x, y) in out.0.iter_mut().zip(o.0) {
            *x = f(*x, y);
        }
        out
    }

    /// `f64::max` per lane (NaN-ignoring, as the scalar code).
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        self.zip(o, f64::max)
    }

    /// `f64::clamp` per lane, without its `lo <= hi` assertion (the bounds come from a validated vehicle).
    #[inline(always)]
    fn clamp(self, lo: Self, hi: Self) -> Self {
        let mut out = self;
        for ((x, l), h) in out.0.iter_mut().zip(lo.0).zip(hi.0) {
            if *x < l {
                *x = l;
            }
            if *x > h {
                *x = h;
            }
        }
        out
    }

    #[inline(always)]
    fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }
}

macro_rules! lane_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for Lanes {
            type Output = Lanes;
            #[inline(always)]
            fn $f(self, o: Lanes) -> Lanes {
                self.zip(o, |a, b| a $op b)
            }
        }
        impl $tr<f64> for Lanes {
            type Output = Lanes;
            #[inline(always)]
            fn $f(self, o: f64) -> Lanes {
                self.map(|a| a $op o)
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

/// `std::array::from_fn` for lane vectors; `from_fn` goes through a closure adaptor that LLVM does
/// not always inline, which costs a call per element in the hot loop.
#[inline(always)]
fn build<const N: usize>(f: impl Fn(usize) -> Lanes) -> [Lanes; N] {
    let mut out = [Lanes::splat(0.0); N];
    for (k, x) in out.iter_mut().enumerate() {
        *x = f(k);
    }
    out
}

type V3 = [Lanes; 3];
type V4 = [Lanes; 4];

/// [`QuadState`] of [`LANES`] environments. The quaternion is in nalgebra's coordinate order
/// [x, y, z, w].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LaneState {
    pub position: V3,
    pub attitude: V4,
    pub velocity: V3,
    pub body_rates: V3,
    pub motor_speeds: V4,
}

/// The vehicle constants the controller and the dynamics read, per lane (domain randomisation gives
/// every environment its own vehicle).
#[derive(Clone, Copy, Debug, Default)]
pub struct LaneVehicle {
    mass: Lanes,
    inertia: V3,
    inertia_inv: V3,
    rate_gains: V3,
    /// allocation_inv, row-major
    allocation_inv: [V4; 4],
    thrust_min: Lanes,
    thrust_max: Lanes,
    thrust_map: Lanes,
    motor_speed_min: Lanes,
    motor_speed_max: Lanes,
    motor_tau: Lanes,
    drag: V3,
    rotor_x: V4,
    rotor_y: V4,
    /// κ·s_i, exact (s_i = ±1), as the scalar code evaluates `κ * s_i * f_i` left to right
    yaw_coeff: V4,
}

/// Commands of [`LANES`] environments.
#[derive(Clone, Copy, Debug, Default)]
pub struct LaneCommand {
    collective: Lanes,
    body_rates: V3,
}

impl LaneState {
    /// Writes `s` into lane `l`.
    #[inline]
    pub fn set(&mut self, l: usize, s: &QuadState) {
        for k in 0..3 {
            self.position[k].0[l] = s.position[k];
            self.velocity[k].0[l] = s.velocity[k];
            self.body_rates[k].0[l] = s.body_rates[k];
        }
        for k in 0..4 {
            self.attitude[k].0[l] = s.attitude.coords[k];
            self.motor_speeds[k].0[l] = s.motor_speeds[k];
        }
    }

    /// Lane `l` as a [`QuadState`].
    #[inline]
    pub fn get(&self, l: usize) -> QuadState {
        let v3 = |v: &V3| nalgebra::Vector3::new(v[0].0[l], v[1].0[l], v[2].0[l]);
        let v4 = |v: &V4| nalgebra::Vector4::new(v[0].0[l], v[1].0[l], v[2].0[l], v[3].0[l]);
        QuadState {
            position: v3(&self.position),
            attitude: nalgebra::Quaternion::from(v4(&self.attitude)),
            velocity: v3(&self.velocity),
            body_rates: v3(&self.body_rates),
            motor_speeds: v4(&self.motor_speeds),
        }
    }
}

impl LaneVehicle {
    /// Writes `v`'s constants into lane `l`.
    #[inline]
    pub fn set(&mut self, l: usize, v: &Vehicle) {
        let p = &v.params;
        self.mass.0[l] = p.mass;
        for k in 0..3 {
            self.inertia[k].0[l] = v.inertia[k];
            self.inertia_inv[k].0[l] = v.inertia_inv[k];
            self.rate_gains[k].0[l] = p.rate_gains[k];
            self.drag[k].0[l] = p.drag[k];
        }
        #[allow(clippy::needless_range_loop)] // i indexes six per-rotor arrays at once
        for i in 0..4 {
            for j in 0..4 {
                self.allocation_inv[i][j].0[l] = v.allocation_inv[(i, j)];
            }
            self.rotor_x[i].0[l] = v.rotor_pos[i].x;
            self.rotor_y[i].0[l] = v.rotor_pos[i].y;
            self.yaw_coeff[i].0[l] = p.kappa * YAW_SIGN[i];
        }
        self.thrust_min.0[l] = v.thrust_min;
        self.thrust_max.0[l] = v.thrust_max;
        self.thrust_map.0[l] = p.thrust_map;
        self.motor_speed_min.0[l] = p.motor_speed_min;
        self.motor_speed_max.0[l] = p.motor_speed_max;
        self.motor_tau.0[l] = p.motor_tau;
    }
}

impl LaneCommand {
    /// Writes `c` into lane `l`.
    #[inline]
    pub fn set(&mut self, l: usize, c: &Command) {
        self.collective.0[l] = c.collective;
        for k in 0..3 {
            self.body_rates[k].0[l] = c.body_rates[k];
        }
    }
}

/// ω × Jω etc.: nalgebra's `cross` order.
#[inline(always)]
fn cross(a: &V3, b: &V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// nalgebra's `fold(0, +)` sum.
#[inline(always)]
fn sum4(x: &V4) -> Lanes {
    Lanes::splat(0.0) + x[0] + x[1] + x[2] + x[3]
}

/// [`crate::controller::motor_command`] per lane.
#[inline(always)]
fn motor_command(v: &LaneVehicle, s: &LaneState, cmd: &LaneCommand) -> V4 {
    let w = &s.body_rates;
    let jw: V3 = build(|k| v.inertia[k] * w[k]);
    let c = cross(w, &jw);
    let tau: V3 = build(|k| v.inertia[k] * (v.rate_gains[k] * (cmd.body_rates[k] - w[k])) + c[k]);
    let wrench = [v.mass * cmd.collective, tau[0], tau[1], tau[2]];
    build(|i| {
        // gemv: column by column, y = ((a0 w0 + a1 w1) + a2 w2) + a3 w3
        let a = &v.allocation_inv[i];
        let f = a[0] * wrench[0] + a[1] * wrench[1] + a[2] * wrench[2] + a[3] * wrench[3];
        // Vehicle::motor_speed_for of the clamped thrust
        (f.clamp(v.thrust_min, v.thrust_max).max(Lanes::splat(0.0)) / v.thrust_map)
            .sqrt()
            .clamp(v.motor_speed_min, v.motor_speed_max)
    })
}

/// [`crate::dynamics::derivative`] per lane; `c` is read only when `REALISTIC`.
#[inline(always)]
fn derivative<const REALISTIC: bool>(
    v: &LaneVehicle,
    c: &AeroCoeffs,
    s: &LaneState,
    motor_cmd: &V4,
) -> LaneState {
    let [qi, qj, qk, qw] = s.attitude;
    // UnitQuaternion::to_rotation_matrix
    let two = 2.0;
    let (ww, ii, jj, kk) = (qw * qw, qi * qi, qj * qj, qk * qk);
    let ij = qi * qj * two;
    let wk = qw * qk * two;
    let wj = qw * qj * two;
    let ik = qi * qk * two;
    let jk = qj * qk * two;
    let wi = qw * qi * two;
    let r = [
        [ww + ii - jj - kk, ij - wk, wj + ik],
        [wk + ij, ww - ii + jj - kk, jk - wi],
        [ik - wj, wi + jk, ww - ii - jj + kk],
    ];
    let vel = &s.velocity;
    // Rᵀ v, column by column of Rᵀ
    let v_b: V3 = build(|k| r[0][k] * vel[0] + r[1][k] * vel[1] + r[2][k] * vel[2]);
    let m = &s.motor_speeds;
    let f: V4 = if REALISTIC {
        build(|i| {
            (v.thrust_map * m[i] * m[i] - Lanes::splat(c.axial_inflow) * m[i] * v_b[2]).max(Lanes::splat(0.0))
        })
    } else {
        build(|i| v.thrust_map * m[i] * m[i])
    };

    let zero = Lanes::splat(0.0);
    let mut force = [zero - v.drag[0] * v_b[0], zero - v.drag[1] * v_b[1], sum4(&f) - v.drag[2] * v_b[2]];
    if REALISTIC {
        for k in 0..3 {
            force[k] = force[k] - Lanes::splat(c.cubic_drag[k]) * (v_b[k] * v_b[k] * v_b[k]);
        }
        force[2] = force[2] + Lanes::splat(c.horizontal_lift) * (v_b[0] * v_b[0] + v_b[1] * v_b[1]);
        let h = Lanes::splat(c.rotor_drag) * sum4(m);
        force[0] = force[0] - h * v_b[0];
        force[1] = force[1] - h * v_b[1];
    }

    let mut torque = [zero; 3];
    #[allow(clippy::needless_range_loop)] // i indexes four per-rotor arrays at once
    for i in 0..4 {
        torque[0] = torque[0] + v.rotor_y[i] * f[i];
        torque[1] = torque[1] - v.rotor_x[i] * f[i];
        torque[2] = torque[2] + v.yaw_coeff[i] * f[i];
    }
    let w = &s.body_rates;
    let jw: V3 = build(|k| v.inertia[k] * w[k]);
    let wxjw = cross(w, &jw);
    let w_dot: V3 = build(|k| (torque[k] - wxjw[k]) * v.inertia_inv[k]);

    // q ⊗ (0, ω) with nalgebra's product formula (ω's scalar part is an exact 0), then × ½
    let [wx, wy, wz] = *w;
    let q_dot = [
        (qw * wx + qi * zero + qj * wz - qk * wy) * 0.5,
        (qw * wy - qi * wz + qj * zero + qk * wx) * 0.5,
        (qw * wz + qi * wy - qj * wx + qk * zero) * 0.5,
        (qw * zero - qi * wx - qj * wy - qk * wz) * 0.5,
    ];
    // R f / m + g, column by column of R
    let g = [0.0, 0.0, -GRAVITY];
    let v_dot: V3 = build(|k| (r[k][0] * force[0] + r[k][1] * force[1] + r[k][2] * force[2]) / v.mass + g[k]);
    let motor_dot: V4 = build(|i| (motor_cmd[i] - m[i]) / v.motor_tau);

    LaneState {
        position: s.velocity,
        attitude: q_dot,
        velocity: v_dot,
        body_rates: w_dot,
        motor_speeds: motor_dot,
    }
}

#[inline(always)]
fn axpy<const N: usize>(x: &[Lanes; N], h: f64, d: &[Lanes; N]) -> [Lanes; N] {
    build(|k| x[k] + d[k] * h)
}

impl LaneState {
    #[inline(always)]
    fn axpy(&self, h: f64, d: &LaneState) -> LaneState {
        LaneState {
            position: axpy(&self.position, h, &d.position),
            attitude: axpy(&self.attitude, h, &d.attitude),
            velocity: axpy(&self.velocity, h, &d.velocity),
            body_rates: axpy(&self.body_rates, h, &d.body_rates),
            motor_speeds: axpy(&self.motor_speeds, h, &d.motor_speeds),
        }
    }
}

/// s + (k1 + 2 (k2 + k3) + k4) h/6, as [`crate::dynamics::rk4_step`] groups it.
#[inline(always)]
fn rk4_combine<const N: usize>(
    s: &[Lanes; N],
    k1: &[Lanes; N],
    k2: &[Lanes; N],
    k3: &[Lanes; N],
    k4: &[Lanes; N],
    h6: f64,
) -> [Lanes; N] {
    build(|k| s[k] + (k1[k] + (k2[k] + k3[k]) * 2.0 + k4[k]) * h6)
}

/// [`crate::dynamics::rk4_step`] per lane.
#[inline(always)]
fn rk4_step<const REALISTIC: bool>(
    v: &LaneVehicle,
    c: &AeroCoeffs,
    s: &LaneState,
    motor_cmd: &V4,
    h: f64,
) -> LaneState {
    let k1 = derivative::<REALISTIC>(v, c, s, motor_cmd);
    let k2 = derivative::<REALISTIC>(v, c, &s.axpy(0.5 * h, &k1), motor_cmd);
    let k3 = derivative::<REALISTIC>(v, c, &s.axpy(0.5 * h, &k2), motor_cmd);
    let k4 = derivative::<REALISTIC>(v, c, &s.axpy(h, &k3), motor_cmd);
    let h6 = h / 6.0;
    let mut attitude = rk4_combine(&s.attitude, &k1.attitude, &k2.attitude, &k3.attitude, &k4.attitude, h6);
    // Quaternion::norm: 0 + ((x² + z²) + (y² + w²)), nalgebra's 4-vector dot product
    let [x, y, z, w] = attitude;
    let n = (Lanes::splat(0.0) + ((x * x + z * z) + (y * y + w * w))).sqrt();
    for a in &mut attitude {
        *a = *a / n;
    }
    LaneState {
        position: rk4_combine(&s.position, &k1.position, &k2.position, &k3.position, &k4.position, h6),
        attitude,
        velocity: rk4_combine(&s.velocity, &k1.velocity, &k2.velocity, &k3.velocity, &k4.velocity, h6),
        body_rates: rk4_combine(
            &s.body_rates,
            &k1.body_rates,
            &k2.body_rates,
            &k3.body_rates,
            &k4.body_rates,
            h6,
        ),
        motor_speeds: rk4_combine(
            &s.motor_speeds,
            &k1.motor_speeds,
            &k2.motor_speeds,
            &k3.motor_speeds,
            &k4.motor_speeds,
            h6,
        ),
    }
}

#[inline(always)]
fn step_impl<const REALISTIC: bool>(
    v: &LaneVehicle,
    c: &AeroCoeffs,
    s: &mut LaneState,
    cmd: &LaneCommand,
    dt: f64,
    substeps: usize,
) {
    let h = dt / substeps as f64;
    for _ in 0..substeps {
        let motor_cmd = motor_command(v, s, cmd);
        *s = rk4_step::<REALISTIC>(v, c, s, &motor_cmd, h);
    }
}

#[inline(always)]
fn step_any(
    v: &LaneVehicle,
    aero: &AeroModel,
    s: &mut LaneState,
    cmd: &LaneCommand,
    dt: f64,
    substeps: usize,
) {
    match aero {
        AeroModel::Nominal => step_impl::<false>(v, &AeroCoeffs::default(), s, cmd, dt, substeps),
        AeroModel::Realistic(c) => step_impl::<true>(v, c, s, cmd, dt, substeps),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn step_avx2(
    v: &LaneVehicle,
    aero: &AeroModel,
    s: &mut LaneState,
    cmd: &LaneCommand,
    dt: f64,
    substeps: usize,
) {
    step_any(v, aero, s, cmd, dt, substeps)
}

/// [`crate::controller::step`] for every lane: one control period `dt` in `substeps` RK4 sub-steps,
/// the controller run at each. Bit-identical per lane to the scalar function.
pub fn step(
    v: &LaneVehicle,
    aero: &AeroModel,
    s: &mut LaneState,
    cmd: &LaneCommand,
    dt: f64,
    substeps: usize,
) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        unsafe { step_avx2(v, aero, s, cmd, dt, substeps) };
        return;
    }
    step_any(v, aero, s, cmd, dt, substeps)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller;
    use crate::randomization::RandomizationConfig;
    use crate::rng::Rng;
    use crate::vehicle::VehicleParams;
    use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector4};

    fn random_state(rng: &mut Rng) -> QuadState {
        let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        let q = UnitQuaternion::from_scaled_axis(axis * rng.range(0.0, 1.0));
        QuadState {
            position: Vector3::new(rng.range(-5.0, 5.0), rng.range(-5.0, 5.0), rng.range(0.0, 5.0)),
            attitude: *q.quaternion(),
            velocity: Vector3::new(rng.range(-15.0, 15.0), rng.range(-15.0, 15.0), rng.range(-8.0, 8.0)),
            body_rates: Vector3::new(rng.range(-10.0, 10.0), rng.range(-10.0, 10.0), rng.range(-4.0, 4.0)),
            motor_speeds: Vector4::from_fn(|_, _| rng.range(150.0, 2800.0)),
        }
    }

    fn bits(s: &QuadState) -> Vec<u64> {
        s.position
            .iter()
            .chain(s.attitude.coords.iter())
            .chain(s.velocity.iter())
            .chain(s.body_rates.iter())
            .chain(s.motor_speeds.iter())
            .map(|x| x.to_bits())
            .collect()
    }

    #[test]
    fn lanes_match_the_scalar_controller_and_rk4_bit_for_bit() {
        let nominal = Vehicle::new(VehicleParams::default()).unwrap();
        let dr = RandomizationConfig { enabled: true, ..Default::default() };
        let mut rng = Rng::new(11);
        for aero in [AeroModel::Nominal, AeroModel::Realistic(Default::default())] {
            for _ in 0..50 {
                let mut states = [QuadState::at_rest(Vector3::zeros(), 0.0, Vector4::zeros()); LANES];
                let mut vehicles = Vec::new();
                let mut cmds = Vec::new();
                let (mut ls, mut lv, mut lc) =
                    (LaneState::default(), LaneVehicle::default(), LaneCommand::default());
                for l in 0..LANES {
                    states[l] = random_state(&mut rng);
                    // ±0.0 body rates and a stopped state exercise the signed-zero paths
                    if l == 1 {
                        states[l].body_rates = Vector3::new(0.0, -0.0, 0.0);
                        states[l].velocity = Vector3::zeros();
                        states[l].attitude = Quaternion::identity();
                    }
                    vehicles.push(dr.sample_vehicle(&nominal, &mut rng));
                    let a = [0; 4].map(|_| rng.range(-1.2, 1.2) as f32);
                    cmds.push(Command::from_action(&vehicles[l], &a));
                    ls.set(l, &states[l]);
                    lv.set(l, &vehicles[l]);
                    lc.set(l, &cmds[l]);
                }
                for _ in 0..5 {
                    step(&lv, &aero, &mut ls, &lc, 1.0 / 60.0, 9);
                    for l in 0..LANES {
                        states[l] =
                            controller::step(&vehicles[l], &aero, &states[l], &cmds[l], 1.0 / 60.0, 9);
                        assert_eq!(bits(&ls.get(l)), bits(&states[l]), "lane {l}, {aero:?}");
                    }
                }
                // both dispatch targets agree, whichever one `step` picked
                let mut generic = ls;
                step_any(&lv, &aero, &mut generic, &lc, 1.0 / 60.0, 9);
                step(&lv, &aero, &mut ls, &lc, 1.0 / 60.0, 9);
                assert_eq!(generic, ls);
            }
        }
    }
}
