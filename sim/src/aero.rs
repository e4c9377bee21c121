//! Aerodynamic models. `Nominal` is the paper's training model (linear body drag only). `Realistic`
//! adds cheap BEM-inspired terms so that evaluation sees effects a policy was not trained on.
//!
//! Realistic mode **approximates, and is not, NeuroBEM**. With body-frame velocity v_B, rotor speeds Ω_i:
//! - body drag (Flightmare-style): f = −(k_v ⊙ v_B + c3 ⊙ v_B³) + [0, 0, c_h (v_Bx² + v_By²)]
//!   (cubic drag at speed, and the lift the fuselage/rotor disk gains from horizontal airspeed);
//! - rotor drag (H-force), proportional to rotor speed and in-plane airspeed:
//!   f_H = −k_h (Σ Ω_i) [v_Bx, v_By, 0];
//! - thrust loss with axial inflow, the linear blade-element result: f_i = k_T Ω_i² − k_ax Ω_i v_Bz
//!   (climbing loses thrust, descending gains it), floored at zero.
//!
//! Coefficients were chosen so that at 10 m/s each extra drag term is a few tenths of a newton (cubic
//! body drag 0.2 N, rotor drag ≈ 0.35 N at hover rotor speeds, against the linear drag's 2.6 N) and
//! a 5 m/s climb loses ≈15 % of hover thrust per rotor; they are data, not code, and can be changed
//! in config (`[aero.realistic]` of an env config). Until 2026-12-24 the cubic term was ten times
//! larger (2 N at 10 m/s, 6.75 N at 15 m/s), against this comment.

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AeroCoeffs {
    /// cubic body drag, N·s³/m³ per axis (body frame)
    pub cubic_drag: [f64; 3],
    /// lift from horizontal airspeed, kg/m
    pub horizontal_lift: f64,
    /// rotor drag (H-force) coefficient, N·s²/(m·rad)
    pub rotor_drag: f64,
    /// axial-inflow thrust loss, N·s²/(m·rad)
    pub axial_inflow: f64,
}

impl Default for AeroCoeffs {
    fn default() -> Self {
        Self {
            cubic_drag: [0.0002, 0.0002, 0.0004],
            horizontal_lift: 0.005,
            rotor_drag: 8.0e-6,
            axial_inflow: 5.0e-5,
        }
    }
}

/// Which aerodynamic model the dynamics use.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum AeroModel {
    #[default]
    Nominal,
    Realistic(AeroCoeffs),
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::dynamics::{QuadState, derivative};
    use crate::vehicle::{Vehicle, VehicleParams};

    /// The body-frame force (N) beyond the nominal model's on a level drone at hover rotor speeds
    /// flying at `velocity` (m/s, world = body frame), with only `coeffs`' terms switched on.
    fn extra_force(coeffs: AeroCoeffs, velocity: Vector3<f64>) -> Vector3<f64> {
        let vehicle = Vehicle::new(VehicleParams::default()).unwrap();
        let hover = vehicle.hover_motor_speeds();
        let mut s = QuadState::at_rest(Vector3::zeros(), 0.0, hover);
        s.velocity = velocity;
        let accel = |aero: &AeroModel| derivative(&vehicle, aero, &s, &hover).velocity;
        (accel(&AeroModel::Realistic(coeffs)) - accel(&AeroModel::Nominal)) * vehicle.params.mass
    }

    #[test]
    fn each_extra_term_is_a_few_tenths_of_a_newton_at_10_m_s_as_documented() {
        let c = AeroCoeffs::default();
        let none =
            AeroCoeffs { cubic_drag: [0.0; 3], horizontal_lift: 0.0, rotor_drag: 0.0, axial_inflow: 0.0 };
        let forward = Vector3::new(10.0, 0.0, 0.0);
        let cubic = extra_force(AeroCoeffs { cubic_drag: c.cubic_drag, ..none }, forward);
        let rotor = extra_force(AeroCoeffs { rotor_drag: c.rotor_drag, ..none }, forward);
        let lift = extra_force(AeroCoeffs { horizontal_lift: c.horizontal_lift, ..none }, forward);
        assert!((cubic.x + 0.2).abs() < 1e-9, "cubic drag {cubic}");
        assert!((-0.5..-0.2).contains(&rotor.x), "rotor drag {rotor}");
        assert!((0.2..0.6).contains(&lift.z), "horizontal lift {lift}");
        // the linear drag these add to: 2.6 N at the same speed
        assert!(cubic.x.abs() + rotor.x.abs() < 0.3 * 2.6);
    }

    #[test]
    fn a_5_m_s_climb_loses_about_15_percent_of_the_hover_thrust() {
        let c =
            AeroCoeffs { cubic_drag: [0.0; 3], horizontal_lift: 0.0, rotor_drag: 0.0, ..Default::default() };
        let hover_thrust = VehicleParams::default().mass * crate::vehicle::GRAVITY;
        let loss = -extra_force(c, Vector3::new(0.0, 0.0, 5.0)).z / hover_thrust;
        assert!((0.13..0.17).contains(&loss), "loss {loss}");
    }
}
