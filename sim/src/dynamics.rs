//! The 17-state rigid-body quadrotor of the paper's appendix, integrated with RK4.
//!
//! State: p_WB (3), q_WB (4, [w, x, y, z]), v_W (3), ω_B (3), motor speeds Ω (4).
//! ṗ = v; q̇ = ½ q ⊗ [0, ω]; v̇ = (1/m) R(q)(f_prop + f_drag) + g; ω̇ = J⁻¹(τ_prop − ω × Jω);
//! Ω̇ = (Ω_cmd − Ω)/k_mot. The commanded motor speeds are held constant over one sub-step (the
//! low-level controller recomputes them at every sub-step, see [`crate::controller`]).

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3, Vector4};

use crate::aero::AeroModel;
use crate::vehicle::{GRAVITY, Vehicle, YAW_SIGN};

/// Full simulator state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuadState {
    /// position in the world frame, m
    pub position: Vector3<f64>,
    /// attitude q_WB (unit after every integration step)
    pub attitude: Quaternion<f64>,
    /// velocity in the world frame, m/s
    pub velocity: Vector3<f64>,
    /// body rates in the body frame, rad/s
    pub body_rates: Vector3<f64>,
    /// rotor speeds, rad/s
    pub motor_speeds: Vector4<f64>,
}

impl QuadState {
    /// At rest at `position` with heading `yaw` (rad) and motors spinning at `motor_speeds`.
    pub fn at_rest(position: Vector3<f64>, yaw: f64, motor_speeds: Vector4<f64>) -> Self {
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        Self {
            position,
            attitude: *q.quaternion(),
            velocity: Vector3::zeros(),
            body_rates: Vector3::zeros(),
            motor_speeds,
        }
    }

    #[inline]
    pub fn rotation(&self) -> Matrix3<f64> {
        UnitQuaternion::new_unchecked(self.attitude).to_rotation_matrix().into_inner()
    }

    /// Attitude as a unit quaternion (the state is renormalised after each step).
    #[inline]
    pub fn unit_attitude(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::new_unchecked(self.attitude)
    }

    pub fn is_finite(&self) -> bool {
        self.position.iter().all(|x| x.is_finite())
            && self.attitude.coords.iter().all(|x| x.is_finite())
            && self.velocity.iter().all(|x| x.is_finite())
            && self.body_rates.iter().all(|x| x.is_finite())
            && self.motor_speeds.iter().all(|x| x.is_finite())
    }

    #[inline]
    fn axpy(&self, h: f64, d: &QuadState) -> QuadState {
        QuadState {
            position: self.position + d.position * h,
            attitude: self.attitude + d.attitude * h,
            velocity: self.velocity + d.velocity * h,
            body_rates: self.body_rates + d.body_rates * h,
            motor_speeds: self.motor_speeds + d.motor_speeds * h,
        }
    }
}

/// Per-rotor thrusts produced at `motor_speeds` with body-frame axial airspeed `v_bz`.
#[inline]
pub fn rotor_thrusts(
    vehicle: &Vehicle,
    aero: &AeroModel,
    motor_speeds: &Vector4<f64>,
    v_bz: f64,
) -> Vector4<f64> {
    let k_t = vehicle.params.thrust_map;
    match aero {
        AeroModel::Nominal => motor_speeds.map(|w| k_t * w * w),
        AeroModel::Realistic(c) => motor_speeds.map(|w| (k_t * w * w - c.axial_inflow * w * v_bz).max(0.0)),
    }
}

/// The body-frame force (N) of rotor thrusts `thrusts` (from [`rotor_thrusts`]) at rotor speeds
/// `motor_speeds` and body-frame airspeed `v_b`: the thrust, the linear drag and, in the realistic
/// mode, its extra terms (see [`crate::aero`]).
#[inline]
pub fn body_force(
    vehicle: &Vehicle,
    aero: &AeroModel,
    thrusts: &Vector4<f64>,
    motor_speeds: &Vector4<f64>,
    v_b: &Vector3<f64>,
) -> Vector3<f64> {
    let p = &vehicle.params;
    let mut force_b = Vector3::new(0.0, 0.0, thrusts.sum())
        - Vector3::new(p.drag[0] * v_b.x, p.drag[1] * v_b.y, p.drag[2] * v_b.z);
    if let AeroModel::Realistic(c) = aero {
        let v3 = v_b.map(|x| x * x * x);
        force_b -= Vector3::new(c.cubic_drag[0] * v3.x, c.cubic_drag[1] * v3.y, c.cubic_drag[2] * v3.z);
        force_b.z += c.horizontal_lift * (v_b.x * v_b.x + v_b.y * v_b.y);
        let h = c.rotor_drag * motor_speeds.sum();
        force_b.x -= h * v_b.x;
        force_b.y -= h * v_b.y;
    }
    force_b
}

/// Time derivative of the state under commanded motor speeds `motor_cmd`.
#[inline]
pub fn derivative(vehicle: &Vehicle, aero: &AeroModel, s: &QuadState, motor_cmd: &Vector4<f64>) -> QuadState {
    let p = &vehicle.params;
    let r = s.rotation();
    let v_b = r.transpose() * s.velocity;
    let f = rotor_thrusts(vehicle, aero, &s.motor_speeds, v_b.z);
    let force_b = body_force(vehicle, aero, &f, &s.motor_speeds, &v_b);

    // τ_prop = Σ τ_i + r_i × f_i with f_i along +z_B: r × f = (y f, −x f, 0).
    let mut torque = Vector3::zeros();
    for i in 0..4 {
        let rp = &vehicle.rotor_pos[i];
        torque.x += rp.y * f[i];
        torque.y -= rp.x * f[i];
        torque.z += p.kappa * YAW_SIGN[i] * f[i];
    }
    let w = &s.body_rates;
    let jw = vehicle.inertia.component_mul(w);
    let w_dot = (torque - w.cross(&jw)).component_mul(&vehicle.inertia_inv);

    let q_dot = s.attitude * Quaternion::new(0.0, w.x, w.y, w.z) * 0.5;
    let v_dot = r * force_b / p.mass + Vector3::new(0.0, 0.0, -GRAVITY);
    let motor_dot = (motor_cmd - s.motor_speeds) / p.motor_tau;

    QuadState {
        position: s.velocity,
        attitude: q_dot,
        velocity: v_dot,
        body_rates: w_dot,
        motor_speeds: motor_dot,
    }
}

/// One RK4 step of length `h` with `motor_cmd` held, then quaternion renormalisation.
#[inline]
pub fn rk4_step(
    vehicle: &Vehicle,
    aero: &AeroModel,
    s: &QuadState,
    motor_cmd: &Vector4<f64>,
    h: f64,
) -> QuadState {
    let k1 = derivative(vehicle, aero, s, motor_cmd);
    let k2 = derivative(vehicle, aero, &s.axpy(0.5 * h, &k1), motor_cmd);
    let k3 = derivative(vehicle, aero, &s.axpy(0.5 * h, &k2), motor_cmd);
    let k4 = derivative(vehicle, aero, &s.axpy(h, &k3), motor_cmd);
    let mut out = QuadState {
        position: s.position + (k1.position + (k2.position + k3.position) * 2.0 + k4.position) * (h / 6.0),
        attitude: s.attitude + (k1.attitude + (k2.attitude + k3.attitude) * 2.0 + k4.attitude) * (h / 6.0),
        velocity: s.velocity + (k1.velocity + (k2.velocity + k3.velocity) * 2.0 + k4.velocity) * (h / 6.0),
        body_rates: s.body_rates
            + (k1.body_rates + (k2.body_rates + k3.body_rates) * 2.0 + k4.body_rates) * (h / 6.0),
        motor_speeds: s.motor_speeds
            + (k1.motor_speeds + (k2.motor_speeds + k3.motor_speeds) * 2.0 + k4.motor_speeds) * (h / 6.0),
    };
    let n = out.attitude.norm();
    out.attitude /= n;
    out
}
