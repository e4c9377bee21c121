//! Training-time state-estimate error: correlated errors added to the privileged observation — a
//! position error (which shifts the drone relative to the gates too), a small attitude error and a
//! velocity error, each a first-order Gauss–Markov process per env.
//!
//! Why: a vision student imitates the teacher from its implicit state estimate, which is never
//! exact (its auxiliary odometry probe: ≈ 4° of tilt, ≈ 0.7 m/s). A teacher that only ever saw the
//! true state may fly too close to the gates' rims for any imprecise estimate to follow
//! (`learner/examples/teacher_obs_margin.rs` measures this); one trained on an erroneous state
//! has to keep the margin its estimate needs. Off by default; evaluation
//! (`crate::eval_env_config`) always switches it off, and only the observation changes — the
//! dynamics, rewards and episode logic see the true state.

use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::observation::teacher_layout as at;
use crate::rng::Rng;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObsNoise {
    /// Stationary std of the position error per axis, m.
    pub position: f64,
    /// Stationary std of the attitude error per axis (a small rotation), degrees.
    pub attitude_deg: f64,
    /// Stationary std of the velocity error per axis, m/s.
    pub velocity: f64,
    /// Correlation time, s.
    pub tau: f64,
}

impl Default for ObsNoise {
    fn default() -> Self {
        Self { position: 0.0, attitude_deg: 0.0, velocity: 0.0, tau: 0.1 }
    }
}

/// One env's error state: position (3, m), rotation vector (3, rad), velocity (3, m/s).
pub type ObsError = [f64; 9];

impl ObsNoise {
    pub fn is_on(&self) -> bool {
        self.position > 0.0 || self.attitude_deg > 0.0 || self.velocity > 0.0
    }

    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |key: &str, reason: &str| SimError::Invalid { key: key.into(), reason: reason.into() };
        for (key, v) in [
            ("env.obs_noise.position", self.position),
            ("env.obs_noise.attitude_deg", self.attitude_deg),
            ("env.obs_noise.velocity", self.velocity),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(key, "must be ≥ 0"));
            }
        }
        if !(self.tau.is_finite() && self.tau > 0.0) {
            return Err(bad("env.obs_noise.tau", "must be > 0"));
        }
        Ok(())
    }

    fn stds(&self) -> [f64; 3] {
        [self.position, self.attitude_deg.to_radians(), self.velocity]
    }

    /// A draw from the stationary distribution (an episode's first error).
    pub fn initial(&self, rng: &mut Rng) -> ObsError {
        let s = self.stds();
        std::array::from_fn(|k| s[k / 3] * rng.normal())
    }

    /// The error after one control step of `dt` s; the stationary stds stay as configured.
    pub fn advance(&self, err: &mut ObsError, dt: f64, rng: &mut Rng) {
        let rho = (-dt / self.tau).exp();
        let kick = (1.0 - rho * rho).sqrt();
        let s = self.stds();
        for (k, e) in err.iter_mut().enumerate() {
            *e = rho * *e + s[k / 3] * kick * rng.normal();
        }
    }
}

/// Applies `err` to a privileged observation in place: the position moves by δp (so the relative
/// gate centre and corners move by −δp), both rotation columns turn by the small rotation θ
/// (c ← c + θ × c, first order), the velocity moves by δv. Body rates and the last action stay.
pub fn perturb(obs: &mut [f32], err: &ObsError) {
    for k in 0..3 {
        obs[at::POSITION.start + k] += err[k] as f32;
        obs[at::GATE_CENTER.start + k] -= err[k] as f32;
        obs[at::VELOCITY.start + k] += err[6 + k] as f32;
    }
    for corner in 0..4 {
        for k in 0..3 {
            obs[at::GATE_CORNERS.start + 3 * corner + k] -= err[k] as f32;
        }
    }
    turn_rotation_columns(obs, [err[3], err[4], err[5]]);
}

/// Turns both rotation columns of a privileged observation by the small rotation `t` (rad):
/// c ← c + t × c, first order.
pub(crate) fn turn_rotation_columns(obs: &mut [f32], t: [f64; 3]) {
    for col in 0..2 {
        let c0 = at::ROTATION.start + 3 * col;
        let c = [obs[c0] as f64, obs[c0 + 1] as f64, obs[c0 + 2] as f64];
        let turn = [t[1] * c[2] - t[2] * c[1], t[2] * c[0] - t[0] * c[2], t[0] * c[1] - t[1] * c[0]];
        for k in 0..3 {
            obs[c0 + k] = (c[k] + turn[k]) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TEACHER_OBS_DIM;

    #[test]
    fn the_error_keeps_its_std_per_block() {
        let cfg = ObsNoise { position: 0.1, attitude_deg: 2.0, velocity: 0.3, tau: 0.1 };
        let mut rng = Rng::new(11);
        let mut e = cfg.initial(&mut rng);
        let (mut sq, steps) = ([0.0f64; 9], 100_000);
        for _ in 0..steps {
            cfg.advance(&mut e, 1.0 / 60.0, &mut rng);
            for (s, x) in sq.iter_mut().zip(e) {
                *s += x * x;
            }
        }
        let want = [0.1, 2.0f64.to_radians(), 0.3];
        for (k, s) in sq.iter().enumerate() {
            let got = (s / steps as f64).sqrt();
            assert!((got / want[k / 3] - 1.0).abs() < 0.1, "component {k}: std {got} vs {}", want[k / 3]);
        }
    }

    #[test]
    fn a_position_error_shifts_the_gate_the_other_way_and_a_rotation_keeps_unit_columns() {
        let mut obs: Vec<f32> = (0..TEACHER_OBS_DIM).map(|i| i as f32 * 0.1).collect();
        obs[at::ROTATION].copy_from_slice(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        let clean = obs.clone();
        let mut err = [0.0; 9];
        err[0] = 0.5; // δp_x
        err[5] = 0.01; // a 0.01 rad yaw
        err[7] = -0.2; // δv_y
        perturb(&mut obs, &err);
        assert!((obs[at::POSITION.start] - clean[at::POSITION.start] - 0.5).abs() < 1e-6);
        assert!((obs[at::GATE_CENTER.start] - clean[at::GATE_CENTER.start] + 0.5).abs() < 1e-6);
        assert!((obs[at::GATE_CORNERS.start + 9] - clean[at::GATE_CORNERS.start + 9] + 0.5).abs() < 1e-6);
        assert!((obs[at::VELOCITY.start + 1] - clean[at::VELOCITY.start + 1] + 0.2).abs() < 1e-6);
        // Yaw by θ: x_B = (1, 0, 0) → (1, θ, 0); y_B = (0, 1, 0) → (−θ, 1, 0).
        assert!((obs[at::ROTATION.start + 1] - 0.01).abs() < 1e-6);
        assert!((obs[at::ROTATION.start + 3] + 0.01).abs() < 1e-6);
        assert_eq!(obs[at::BODY_RATES], clean[at::BODY_RATES]);
        assert_eq!(obs[at::LAST_ACTION], clean[at::LAST_ACTION]);
    }

    #[test]
    fn bad_configs_name_their_key() {
        let e = ObsNoise { velocity: -1.0, ..ObsNoise::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("env.obs_noise.velocity"), "{e}");
        let e = ObsNoise { tau: 0.0, ..ObsNoise::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("env.obs_noise.tau"), "{e}");
        assert!(!ObsNoise::default().is_on());
    }
}
