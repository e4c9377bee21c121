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
//! Coefficients were chosen so that at 10 m/s the extra drag is a few tenths of a newton and a 5 m/s
//! climb loses ≈15 % of hover thrust per rotor; they are data, not code, and can be changed in config.

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AeroCoeffs {
    /// cubic body drag, kg/m per axis (body frame)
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
            cubic_drag: [0.002, 0.002, 0.004],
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
