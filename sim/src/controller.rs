//! Collective-thrust + body-rate low-level controller, run at every physics sub-step.
//!
//! τ_des = J K (ω_cmd − ω) + ω × Jω; per-motor thrusts f = A⁻¹ [m c, τ_des] clamped to the thrust
//! limits; Ω_cmd = sqrt(f / k_T).

use nalgebra::{Vector3, Vector4};

use crate::aero::AeroModel;
use crate::dynamics::{QuadState, rk4_step};
use crate::vehicle::Vehicle;

/// A high-level command: mass-normalised collective thrust (m/s²) and body rates (rad/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    pub collective: f64,
    pub body_rates: Vector3<f64>,
}

impl Command {
    /// Maps a policy action a ∈ [−1, 1]⁴ (values outside are clamped; NaN reads as 0) to a command:
    /// c = (a₀ + 1)/2 · c_max, ω_cmd = a₁..₃ ⊙ limits.
    #[inline]
    pub fn from_action(vehicle: &Vehicle, action: &[f32; 4]) -> Self {
        let a = action.map(|x| if x.is_nan() { 0.0 } else { (x as f64).clamp(-1.0, 1.0) });
        let l = &vehicle.params.body_rate_limits;
        Self {
            collective: 0.5 * (a[0] + 1.0) * vehicle.collective_max,
            body_rates: Vector3::new(a[1] * l[0], a[2] * l[1], a[3] * l[2]),
        }
    }

    /// Inverse of [`Command::from_action`] (clamped to the action box); used by scripted pilots.
    pub fn to_action(&self, vehicle: &Vehicle) -> [f32; 4] {
        let l = &vehicle.params.body_rate_limits;
        [
            (2.0 * self.collective / vehicle.collective_max - 1.0).clamp(-1.0, 1.0) as f32,
            (self.body_rates.x / l[0]).clamp(-1.0, 1.0) as f32,
            (self.body_rates.y / l[1]).clamp(-1.0, 1.0) as f32,
            (self.body_rates.z / l[2]).clamp(-1.0, 1.0) as f32,
        ]
    }
}

/// Commanded motor speeds for `cmd` in `state`.
#[inline]
pub fn motor_command(vehicle: &Vehicle, state: &QuadState, cmd: &Command) -> Vector4<f64> {
    let p = &vehicle.params;
    let w = &state.body_rates;
    let jw = vehicle.inertia.component_mul(w);
    let err = cmd.body_rates - w;
    let k = Vector3::from(p.rate_gains);
    let tau = vehicle.inertia.component_mul(&k.component_mul(&err)) + w.cross(&jw);
    let wrench = Vector4::new(p.mass * cmd.collective, tau.x, tau.y, tau.z);
    let thrusts = vehicle.allocation_inv * wrench;
    thrusts.map(|f| vehicle.motor_speed_for(f.clamp(vehicle.thrust_min, vehicle.thrust_max)))
}

/// Advances `state` by one control period `dt` split into `substeps` RK4 sub-steps, running the
/// low-level controller at each.
#[inline]
pub fn step(
    vehicle: &Vehicle,
    aero: &AeroModel,
    state: &QuadState,
    cmd: &Command,
    dt: f64,
    substeps: usize,
) -> QuadState {
    let h = dt / substeps as f64;
    let mut s = *state;
    for _ in 0..substeps {
        let motor_cmd = motor_command(vehicle, &s, cmd);
        s = rk4_step(vehicle, aero, &s, &motor_cmd, h);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::rk4_step;
    use crate::vehicle::{GRAVITY, VehicleParams};
    use proptest::prelude::*;

    fn kingfisher() -> Vehicle {
        Vehicle::new(VehicleParams::default()).unwrap()
    }

    const DT: f64 = 1.0 / 60.0;
    const SUB: usize = 9;

    #[test]
    fn hover_holds_altitude_within_1cm_over_5s() {
        let v = kingfisher();
        let mut s = QuadState::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.3, v.hover_motor_speeds());
        let cmd = Command { collective: GRAVITY, body_rates: Vector3::zeros() };
        for _ in 0..(5 * 60) {
            s = step(&v, &AeroModel::Nominal, &s, &cmd, DT, SUB);
        }
        assert!((s.position.z - 2.0).abs() < 0.01, "z = {}", s.position.z);
        assert!(s.position.xy().norm() < 0.01);
    }

    #[test]
    fn free_fall_matches_half_g_t_squared() {
        // Stopped motors from rest: only gravity (and the linear drag) acts. Without drag the fall is
        // ½gt²; with drag it is the exact linear-drag solution.
        let h = DT / SUB as f64;
        let n = (1.0 / h).round() as usize;
        let t = n as f64 * h;
        for drag in [[0.0; 3], VehicleParams::default().drag] {
            let v = Vehicle::new(VehicleParams { drag, ..Default::default() }).unwrap();
            let mut s = QuadState::at_rest(Vector3::new(0.0, 0.0, 100.0), 0.0, Vector4::zeros());
            for _ in 0..n {
                s = rk4_step(&v, &AeroModel::Nominal, &s, &Vector4::zeros(), h);
            }
            let k = drag[2] / v.params.mass;
            let expected = if k == 0.0 {
                100.0 - 0.5 * GRAVITY * t * t
            } else {
                100.0 - GRAVITY / k * (t - (1.0 - (-k * t).exp()) / k)
            };
            assert!((s.position.z - expected).abs() < 1e-6, "{} vs {expected}", s.position.z);
            assert!(s.position.xy().norm() < 1e-12);
        }
    }

    #[test]
    fn motor_step_has_time_constant_k_mot() {
        let v = kingfisher();
        let s0 = QuadState::at_rest(Vector3::new(0.0, 0.0, 100.0), 0.0, Vector4::repeat(1000.0));
        let target = Vector4::repeat(2000.0);
        let h = 0.001;
        let mut s = s0;
        let n = (v.params.motor_tau / h).round() as usize;
        for _ in 0..n {
            s = rk4_step(&v, &AeroModel::Nominal, &s, &target, h);
        }
        // after one time constant the response has covered 1 − 1/e of the step
        let frac = (s.motor_speeds[0] - 1000.0) / 1000.0;
        assert!((frac - (1.0 - (-1.0f64).exp())).abs() < 1e-3, "frac = {frac}");
    }

    #[test]
    fn body_rate_step_settles() {
        let v = kingfisher();
        let mut s = QuadState::at_rest(Vector3::new(0.0, 0.0, 50.0), 0.0, v.hover_motor_speeds());
        let cmd = Command { collective: GRAVITY, body_rates: Vector3::new(2.0, -1.5, 1.0) };
        for _ in 0..30 {
            s = step(&v, &AeroModel::Nominal, &s, &cmd, DT, SUB);
        }
        // 0.5 s after the step, each axis is within 5 % of its command
        let err = s.body_rates - cmd.body_rates;
        assert!(err.x.abs() < 0.1 && err.y.abs() < 0.075 && err.z.abs() < 0.05, "err = {err:?}");
    }

    #[test]
    fn action_mapping_round_trips() {
        let v = kingfisher();
        let a = [0.2f32, -0.5, 0.9, -1.0];
        let back = Command::from_action(&v, &a).to_action(&v);
        for i in 0..4 {
            assert!((a[i] - back[i]).abs() < 1e-6);
        }
        let nan = Command::from_action(&v, &[f32::NAN, 5.0, -5.0, 0.0]);
        assert!(nan.collective.is_finite() && nan.body_rates.x == 10.0 && nan.body_rates.y == -10.0);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn quaternion_norm_stays_one(actions in proptest::collection::vec(prop::array::uniform4(-1.0f32..1.0), 1..120)) {
            let v = kingfisher();
            let mut s = QuadState::at_rest(Vector3::new(0.0, 0.0, 50.0), 0.0, v.hover_motor_speeds());
            for a in &actions {
                let cmd = Command::from_action(&v, a);
                s = step(&v, &AeroModel::Nominal, &s, &cmd, DT, SUB);
                prop_assert!((s.attitude.norm() - 1.0).abs() < 1e-12);
                prop_assert!(s.is_finite());
            }
        }
    }
}
