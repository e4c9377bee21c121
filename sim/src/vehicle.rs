//! Vehicle parameters (from a TOML file) and the quantities derived from them in one place.

use nalgebra::{Matrix4, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use crate::SimError;

pub const GRAVITY: f64 = 9.81;

/// How the per-motor thrust is capped. The paper limits its TWR-5.78 drone to 2.7; the appendix
/// experiment compares 6 N against 11.3 N per motor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ThrustLimit {
    /// Thrust-to-weight ratio of the whole vehicle: per-motor cap = twr·m·g/4.
    Twr(f64),
    /// Per-motor cap in newtons.
    PerMotorNewtons(f64),
}

/// Rigid-body, rotor and controller parameters. Defaults are the Kingfisher numbers of DESIGN.md §3.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    pub name: String,
    /// kg
    pub mass: f64,
    /// diagonal of J, kg m²
    pub inertia: [f64; 3],
    /// rotor (x, y) positions in the body frame, order fr, bl, br, fl, m
    pub rotor_xy: [[f64; 2]; 4],
    /// yaw-torque to thrust ratio κ, m; rotor i produces yaw torque κ·s_i·f_i with s = (−1, −1, 1, 1)
    pub kappa: f64,
    /// thrust map k_T, N/(rad/s)²
    pub thrust_map: f64,
    /// first-order motor time constant k_mot, s
    pub motor_tau: f64,
    /// rad/s
    pub motor_speed_min: f64,
    /// rad/s
    pub motor_speed_max: f64,
    /// linear body-frame drag [k_vx, k_vy, k_vz], kg/s
    pub drag: [f64; 3],
    /// body-rate command limits, rad/s
    pub body_rate_limits: [f64; 3],
    /// body-rate controller gains K (diagonal), 1/s
    pub rate_gains: [f64; 3],
    /// collision radius used for ground, box and gate-rim contact, m
    pub radius: f64,
    pub thrust_limit: ThrustLimit,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            name: "kingfisher".into(),
            mass: 0.75,
            inertia: [0.0025, 0.0021, 0.0043],
            rotor_xy: [[0.0775, -0.1], [-0.0775, 0.1], [-0.0775, -0.1], [0.0775, 0.1]],
            kappa: 0.022,
            thrust_map: 1.5625e-6,
            motor_tau: 0.033,
            motor_speed_min: 150.0,
            motor_speed_max: 2800.0,
            drag: [0.26, 0.28, 0.42],
            body_rate_limits: [10.0, 10.0, 4.0],
            rate_gains: [20.0, 20.0, 40.0],
            radius: 0.15,
            thrust_limit: ThrustLimit::Twr(2.7),
        }
    }
}

/// Yaw-torque sign of each rotor (fr, bl, br, fl).
pub const YAW_SIGN: [f64; 4] = [-1.0, -1.0, 1.0, 1.0];

/// Parameters plus everything derived from them; built once, shared read-only by all environments.
#[derive(Clone, Debug)]
pub struct Vehicle {
    pub params: VehicleParams,
    pub inertia: Vector3<f64>,
    pub inertia_inv: Vector3<f64>,
    pub rotor_pos: [Vector3<f64>; 4],
    /// maps per-motor thrusts to [total thrust, τx, τy, τz]
    pub allocation: Matrix4<f64>,
    pub allocation_inv: Matrix4<f64>,
    /// per-motor thrust limits after the cap, N
    pub thrust_min: f64,
    pub thrust_max: f64,
    /// maximum mass-normalised collective thrust, m/s²
    pub collective_max: f64,
}

impl Vehicle {
    pub fn new(params: VehicleParams) -> Result<Self, SimError> {
        params.validate()?;
        let inertia = Vector3::from(params.inertia);
        let inertia_inv = inertia.map(|j| 1.0 / j);
        let rotor_pos = params.rotor_xy.map(|[x, y]| Vector3::new(x, y, 0.0));
        let mut allocation = Matrix4::zeros();
        for i in 0..4 {
            allocation[(0, i)] = 1.0;
            allocation[(1, i)] = rotor_pos[i].y;
            allocation[(2, i)] = -rotor_pos[i].x;
            allocation[(3, i)] = params.kappa * YAW_SIGN[i];
        }
        let allocation_inv = allocation.try_inverse().ok_or_else(|| SimError::Invalid {
            key: "vehicle.rotor_xy".into(),
            reason: "rotor layout gives a singular allocation matrix".into(),
        })?;
        let motor_limit = params.thrust_map * params.motor_speed_max.powi(2);
        let cap = match params.thrust_limit {
            ThrustLimit::Twr(twr) => twr * params.mass * GRAVITY / 4.0,
            ThrustLimit::PerMotorNewtons(n) => n,
        };
        let thrust_max = cap.min(motor_limit);
        let thrust_min = params.thrust_map * params.motor_speed_min.powi(2);
        Ok(Self {
            collective_max: 4.0 * thrust_max / params.mass,
            params,
            inertia,
            inertia_inv,
            rotor_pos,
            allocation,
            allocation_inv,
            thrust_min,
            thrust_max,
        })
    }

    /// Thrust-to-weight ratio actually available after the cap.
    pub fn thrust_to_weight(&self) -> f64 {
        4.0 * self.thrust_max / (self.params.mass * GRAVITY)
    }

    /// Motor speed that produces `thrust` newtons (clamped to the motor's range).
    #[inline]
    pub fn motor_speed_for(&self, thrust: f64) -> f64 {
        (thrust.max(0.0) / self.params.thrust_map)
            .sqrt()
            .clamp(self.params.motor_speed_min, self.params.motor_speed_max)
    }

    /// Per-motor hover speeds (all equal).
    pub fn hover_motor_speeds(&self) -> Vector4<f64> {
        Vector4::repeat(self.motor_speed_for(self.params.mass * GRAVITY / 4.0))
    }
}

impl VehicleParams {
    pub fn from_toml_str(s: &str) -> Result<Self, SimError> {
        let p: Self = toml::from_str(s).map_err(|e| crate::toml_key::parse_error(s, e, "vehicle"))?;
        p.validate()?;
        Ok(p)
    }

    pub fn validate(&self) -> Result<(), SimError> {
        let positive = |key: &str, v: f64| -> Result<(), SimError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(SimError::Invalid {
                    key: format!("vehicle.{key}"),
                    reason: format!("must be finite and > 0, got {v}"),
                })
            }
        };
        positive("mass", self.mass)?;
        for (i, j) in self.inertia.iter().enumerate() {
            positive(&format!("inertia[{i}]"), *j)?;
        }
        positive("kappa", self.kappa)?;
        positive("thrust_map", self.thrust_map)?;
        positive("motor_tau", self.motor_tau)?;
        positive("motor_speed_max", self.motor_speed_max)?;
        positive("radius", self.radius)?;
        for (i, v) in self.body_rate_limits.iter().enumerate() {
            positive(&format!("body_rate_limits[{i}]"), *v)?;
        }
        for (i, v) in self.rate_gains.iter().enumerate() {
            positive(&format!("rate_gains[{i}]"), *v)?;
        }
        if !(self.motor_speed_min >= 0.0 && self.motor_speed_min < self.motor_speed_max) {
            return Err(SimError::Invalid {
                key: "vehicle.motor_speed_min".into(),
                reason: "must be >= 0 and below motor_speed_max".into(),
            });
        }
        let cap = match self.thrust_limit {
            ThrustLimit::Twr(v) | ThrustLimit::PerMotorNewtons(v) => v,
        };
        positive("thrust_limit", cap)?;
        if let ThrustLimit::Twr(t) = self.thrust_limit
            && t <= 1.0
        {
            return Err(SimError::Invalid {
                key: "vehicle.thrust_limit.twr".into(),
                reason: format!("a thrust-to-weight ratio of {t} cannot hover"),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kingfisher_derived_numbers() {
        let v = Vehicle::new(VehicleParams::default()).unwrap();
        assert!((v.thrust_to_weight() - 2.7).abs() < 1e-9);
        assert!((v.thrust_max - 2.7 * 0.75 * 9.81 / 4.0).abs() < 1e-9);
        // allocation round-trip
        let f = Vector4::new(1.0, 2.0, 3.0, 4.0);
        let back = v.allocation_inv * (v.allocation * f);
        assert!((back - f).norm() < 1e-9);
    }

    #[test]
    fn full_thrust_is_capped_by_the_motor() {
        let p = VehicleParams { thrust_limit: ThrustLimit::Twr(5.78), ..Default::default() };
        let v = Vehicle::new(p).unwrap();
        assert!((v.thrust_to_weight() - 5.78).abs() < 1e-9);
        let p = VehicleParams { thrust_limit: ThrustLimit::PerMotorNewtons(100.0), ..Default::default() };
        let v = Vehicle::new(p).unwrap();
        assert!((v.thrust_max - 1.5625e-6 * 2800.0f64.powi(2)).abs() < 1e-9);
    }

    #[test]
    fn bad_params_name_the_key() {
        let p = VehicleParams { mass: -1.0, ..Default::default() };
        let e = Vehicle::new(p).unwrap_err().to_string();
        assert!(e.contains("vehicle.mass"), "{e}");
    }
}
