//! Domain randomisation: per-episode multiplicative perturbations of mass, thrust map, drag and gate
//! size, each uniform in [1 − x, 1 + x]. Off by default (the paper's nominal training).

use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::rng::Rng;
use crate::vehicle::Vehicle;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomizationConfig {
    pub enabled: bool,
    /// relative half-range of the mass
    pub mass: f64,
    /// relative half-range of the thrust map k_T
    pub thrust_map: f64,
    /// relative half-range of the linear drag coefficients
    pub drag: f64,
    /// relative half-range of the gate size (inner opening and rim)
    pub gate_scale: f64,
}

impl Default for RandomizationConfig {
    fn default() -> Self {
        Self { enabled: false, mass: 0.1, thrust_map: 0.1, drag: 0.3, gate_scale: 0.1 }
    }
}

impl RandomizationConfig {
    pub fn validate(&self) -> Result<(), SimError> {
        for (k, v) in [
            ("mass", self.mass),
            ("thrust_map", self.thrust_map),
            ("drag", self.drag),
            ("gate_scale", self.gate_scale),
        ] {
            if !(v.is_finite() && (0.0..0.9).contains(&v)) {
                return Err(SimError::Invalid {
                    key: format!("env.randomization.{k}"),
                    reason: format!("relative range must be in [0, 0.9), got {v}"),
                });
            }
        }
        Ok(())
    }

    fn factor(rng: &mut Rng, half_range: f64) -> f64 {
        rng.range(1.0 - half_range, 1.0 + half_range)
    }

    /// A perturbed copy of `nominal`. The thrust cap stays what the config says (a TWR cap scales with
    /// the sampled mass, as the real limiter would).
    pub fn sample_vehicle(&self, nominal: &Vehicle, rng: &mut Rng) -> Vehicle {
        let mut p = nominal.params.clone();
        p.mass *= Self::factor(rng, self.mass);
        p.thrust_map *= Self::factor(rng, self.thrust_map);
        let k = Self::factor(rng, self.drag);
        p.drag = p.drag.map(|d| d * k);
        // Every factor stays within (0.1, 1.9) of a validated vehicle, so this cannot fail.
        Vehicle::new(p).unwrap_or_else(|_| nominal.clone())
    }

    pub fn sample_gate_scale(&self, rng: &mut Rng) -> f64 {
        Self::factor(rng, self.gate_scale)
    }
}
