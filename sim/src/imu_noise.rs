//! The on-board IMU's errors, as a student that reads its attitude and body rates sees them: the
//! attitude filter's drift (a small rotation, a first-order Gauss–Markov process per env), a gyro
//! bias (constant over an episode, drawn at its start) and white gyro noise (drawn every step).
//!
//! Why: the `corners_imu` student input hands the network the simulator's exact attitude and body
//! rates, which no flight controller has. This model makes that variant honest about its sensors.
//! Unlike [`crate::ObsNoise`] it is part of the sensor, not a training device, so evaluation keeps
//! it, and it never touches the privileged observation the teacher and the critic read: only the
//! copy a student frame takes ([`crate::Env::sense_imu`]).

use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::obs_noise::turn_rotation_columns;
use crate::observation::teacher_layout as at;
use crate::rng::Rng;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuNoise {
    /// Stationary std of the attitude estimate's error per axis (a small rotation), degrees.
    pub attitude_deg: f64,
    /// Correlation time of the attitude error, s.
    pub attitude_tau: f64,
    /// Std of the gyro bias per axis, rad/s (one draw per episode).
    pub gyro_bias: f64,
    /// Std of the white gyro noise per axis and control step, rad/s.
    pub gyro: f64,
}

impl Default for ImuNoise {
    fn default() -> Self {
        Self { attitude_deg: 0.0, attitude_tau: 1.0, gyro_bias: 0.0, gyro: 0.0 }
    }
}

/// One env's IMU error: the attitude error's rotation vector (3, rad), the gyro bias (3, rad/s) and
/// this step's white gyro noise (3, rad/s).
pub type ImuError = [f64; 9];

impl ImuNoise {
    pub fn is_on(&self) -> bool {
        self.attitude_deg > 0.0 || self.gyro_bias > 0.0 || self.gyro > 0.0
    }

    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |key: &str, reason: &str| SimError::Invalid { key: key.into(), reason: reason.into() };
        for (key, v) in [
            ("env.imu_noise.attitude_deg", self.attitude_deg),
            ("env.imu_noise.gyro_bias", self.gyro_bias),
            ("env.imu_noise.gyro", self.gyro),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(key, "must be ≥ 0"));
            }
        }
        if !(self.attitude_tau.is_finite() && self.attitude_tau > 0.0) {
            return Err(bad("env.imu_noise.attitude_tau", "must be > 0"));
        }
        Ok(())
    }

    /// An episode's first error: the attitude error from its stationary distribution, a fresh bias.
    pub fn initial(&self, rng: &mut Rng) -> ImuError {
        let s = [self.attitude_deg.to_radians(), self.gyro_bias, self.gyro];
        std::array::from_fn(|k| s[k / 3] * rng.normal())
    }

    /// The error after one control step of `dt` s: the attitude error moves on, the bias stays, the
    /// white noise is drawn anew.
    pub fn advance(&self, err: &mut ImuError, dt: f64, rng: &mut Rng) {
        let rho = (-dt / self.attitude_tau).exp();
        let kick = (1.0 - rho * rho).sqrt() * self.attitude_deg.to_radians();
        for e in &mut err[..3] {
            *e = rho * *e + kick * rng.normal();
        }
        for e in &mut err[6..] {
            *e = self.gyro * rng.normal();
        }
    }
}

/// Applies `err` to a privileged observation in place: both rotation columns turn by the attitude
/// error, the body rates gain the bias and the white noise. Everything else stays.
pub fn perturb(obs: &mut [f32], err: &ImuError) {
    turn_rotation_columns(obs, [err[0], err[1], err[2]]);
    for k in 0..3 {
        obs[at::BODY_RATES.start + k] += (err[3 + k] + err[6 + k]) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TEACHER_OBS_DIM;

    #[test]
    fn the_attitude_error_keeps_its_std_the_bias_its_value_and_the_white_noise_its_std() {
        let cfg = ImuNoise { attitude_deg: 2.0, attitude_tau: 0.5, gyro_bias: 0.05, gyro: 0.02 };
        let mut rng = Rng::new(5);
        let mut e = cfg.initial(&mut rng);
        let bias = [e[3], e[4], e[5]];
        let (mut att, mut white, steps) = (0.0f64, 0.0f64, 100_000);
        for _ in 0..steps {
            cfg.advance(&mut e, 1.0 / 60.0, &mut rng);
            att += e[..3].iter().map(|x| x * x).sum::<f64>();
            white += e[6..].iter().map(|x| x * x).sum::<f64>();
            assert_eq!([e[3], e[4], e[5]], bias);
        }
        let att = (att / (3 * steps) as f64).sqrt();
        let white = (white / (3 * steps) as f64).sqrt();
        assert!((att / 2.0f64.to_radians() - 1.0).abs() < 0.1, "attitude std {att}");
        assert!((white / 0.02 - 1.0).abs() < 0.05, "gyro std {white}");
    }

    #[test]
    fn the_error_turns_the_attitude_and_shifts_the_rates_only() {
        let mut obs: Vec<f32> = (0..TEACHER_OBS_DIM).map(|i| i as f32 * 0.1).collect();
        obs[at::ROTATION].copy_from_slice(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        let clean = obs.clone();
        let mut err = [0.0; 9];
        err[2] = 0.01; // a 0.01 rad yaw error
        err[3] = 0.1; // roll-rate bias
        err[6] = -0.02; // this step's roll-rate noise
        perturb(&mut obs, &err);
        assert!((obs[at::ROTATION.start + 1] - 0.01).abs() < 1e-6);
        assert!((obs[at::ROTATION.start + 3] + 0.01).abs() < 1e-6);
        assert!((obs[at::BODY_RATES.start] - clean[at::BODY_RATES.start] - 0.08).abs() < 1e-6);
        for (i, (a, b)) in obs.iter().zip(&clean).enumerate() {
            if !at::ROTATION.contains(&i) && !at::BODY_RATES.contains(&i) {
                assert_eq!(a, b, "index {i} changed");
            }
        }
    }

    #[test]
    fn bad_configs_name_their_key() {
        let e = ImuNoise { gyro: -1.0, ..ImuNoise::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("env.imu_noise.gyro"), "{e}");
        let e = ImuNoise { attitude_tau: 0.0, ..ImuNoise::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("env.imu_noise.attitude_tau"), "{e}");
        assert!(!ImuNoise::default().is_on());
    }
}
