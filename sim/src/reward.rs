//! The paper's reward (eq. 1 and the appendix table), term by term:
//!
//! r = r_prog + r_perc + r_act + r_br + r_pass + r_crash with
//! - r_prog  = λ₁ (d_gate(t−1) − d_gate(t)) — progress towards the next gate's centre, less
//!   λ_v · max(0, ‖v‖ − v_max) per step when a speed limit is set (λ_v = [`RewardConfig::speed_penalty`],
//!   v_max = [`RewardConfig::speed_limit`]; off in the paper; a teacher-shaping option for a slower
//!   teacher that keeps the vehicle's full thrust for corrections);
//! - r_perc  = λ₂ exp(−λ_δ δ_cam⁴) — keeping the next gate near the camera's optical axis;
//! - r_act   = −λ₃ ‖a_t − a_{t−1}‖ (L2 norm) — action smoothness;
//! - r_br    = −λ₄ ‖ω_t‖ — body rates;
//! - r_pass  = +c₁ on passing the next gate, less λ_off · e for passing e metres from its centre
//!   (λ_off = [`RewardConfig::gate_offset`], 0 in the paper; a teacher-shaping option: a teacher
//!   that cuts close to the rim leaves its imitators no room for their path errors);
//! - r_crash = −c₂ on a crash (which ends the episode).
//!
//! **Sign of the perception exponent.** The paper prints r_perc = λ₂ exp(λ₃ δ_cam⁴) with a positive
//! constant, which would reward looking *away* from the gate and grow without bound. The term is meant
//! to peak at δ = 0 (Song et al. 2021 use a negative exponent), so bootfly uses exp(−λ_δ δ⁴) with
//! λ_δ = [`RewardConfig::perception_exp`] = 10 > 0.
//!
//! The same reward is used for teacher training and for fine-tuning.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::SimError;

/// Reward weights (DESIGN.md §6). All are magnitudes: penalties are subtracted.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// λ₁, per metre of progress
    pub progress: f64,
    /// v_max, m/s: speeds above it are charged `speed_penalty` (0: no limit, the paper's reward)
    pub speed_limit: f64,
    /// λ_v, per m/s above `speed_limit`, per step
    pub speed_penalty: f64,
    /// λ₂
    pub perception: f64,
    /// λ_δ > 0 in exp(−λ_δ δ⁴), δ in rad (see the module docs for the paper's sign)
    pub perception_exp: f64,
    /// λ₃
    pub action_smoothness: f64,
    /// λ₄, per rad/s
    pub body_rate: f64,
    /// c₁, bonus for passing the next gate
    pub gate_pass: f64,
    /// λ_off, per metre of distance from the gate's centre at a pass (0: the paper's reward)
    pub gate_offset: f64,
    /// c₂, penalty for crashing
    pub crash: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            progress: 0.5,
            speed_limit: 0.0,
            speed_penalty: 0.0,
            perception: 0.025,
            perception_exp: 10.0,
            action_smoothness: 2e-4,
            body_rate: 5e-4,
            gate_pass: 10.0,
            gate_offset: 0.0,
            crash: 4.0,
        }
    }
}

impl RewardConfig {
    pub fn from_toml_str(s: &str) -> Result<Self, SimError> {
        let c: Self = toml::from_str(s).map_err(|e| crate::toml_key::parse_error(s, e, "reward"))?;
        c.validate()?;
        Ok(c)
    }

    /// Every weight finite and ≥ 0 (signs are fixed by the formula, so a negative weight would flip a
    /// penalty into a bonus — almost certainly a config mistake).
    pub fn validate(&self) -> Result<(), SimError> {
        let fields = [
            ("progress", self.progress),
            ("speed_limit", self.speed_limit),
            ("speed_penalty", self.speed_penalty),
            ("perception", self.perception),
            ("perception_exp", self.perception_exp),
            ("action_smoothness", self.action_smoothness),
            ("body_rate", self.body_rate),
            ("gate_pass", self.gate_pass),
            ("gate_offset", self.gate_offset),
            ("crash", self.crash),
        ];
        for (name, v) in fields {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::Invalid {
                    key: format!("reward.{name}"),
                    reason: format!("must be finite and >= 0, got {v}"),
                });
            }
        }
        Ok(())
    }
}

/// The reward of one step, split into its terms (logged separately; [`RewardTerms::total`] is what
/// the agent optimises).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RewardTerms {
    pub progress: f64,
    pub perception: f64,
    pub action: f64,
    pub body_rate: f64,
    pub pass: f64,
    pub crash: f64,
}

impl RewardTerms {
    /// Names in [`RewardTerms::as_array`] order, for metric keys.
    pub const NAMES: [&'static str; 6] = ["progress", "perception", "action", "body_rate", "pass", "crash"];

    #[inline]
    pub fn total(&self) -> f64 {
        self.as_array().iter().sum()
    }

    #[inline]
    pub fn as_array(&self) -> [f64; 6] {
        [self.progress, self.perception, self.action, self.body_rate, self.pass, self.crash]
    }
}

impl std::ops::AddAssign for RewardTerms {
    /// Term-wise accumulation (episode sums of each term).
    fn add_assign(&mut self, o: Self) {
        self.progress += o.progress;
        self.perception += o.perception;
        self.action += o.action;
        self.body_rate += o.body_rate;
        self.pass += o.pass;
        self.crash += o.crash;
    }
}

/// What one step's reward depends on.
#[derive(Clone, Copy, Debug)]
pub struct RewardInputs<'a> {
    /// distance to the target gate's centre before the step, m
    pub prev_gate_distance: f64,
    /// distance to the *same* gate's centre after the step, m (when the step passes the gate, measure
    /// both against the gate just passed, or progress jumps by the inter-gate distance)
    pub gate_distance: f64,
    /// δ_cam, rad: see [`camera_angle`]
    pub camera_angle: f64,
    pub action: &'a [f32; 4],
    pub prev_action: &'a [f32; 4],
    /// ω_B after the step, rad/s
    pub body_rates: &'a Vector3<f64>,
    /// ‖v‖ after the step, m/s
    pub speed: f64,
    pub passed: bool,
    /// distance from the passed gate's centre where the path crossed its plane, m (read only when
    /// `passed`)
    pub pass_error: f64,
    pub crashed: bool,
}

/// The reward terms of one step.
#[inline]
pub fn compute(cfg: &RewardConfig, inp: &RewardInputs) -> RewardTerms {
    let action_change = inp
        .action
        .iter()
        .zip(inp.prev_action)
        .map(|(a, b)| {
            let d = *a as f64 - *b as f64;
            d * d
        })
        .sum::<f64>()
        .sqrt();
    let over_speed =
        if cfg.speed_limit > 0.0 { cfg.speed_penalty * (inp.speed - cfg.speed_limit).max(0.0) } else { 0.0 };
    RewardTerms {
        progress: cfg.progress * (inp.prev_gate_distance - inp.gate_distance) - over_speed,
        perception: cfg.perception * (-cfg.perception_exp * inp.camera_angle.powi(4)).exp(),
        action: -cfg.action_smoothness * action_change,
        body_rate: -cfg.body_rate * inp.body_rates.norm(),
        pass: if inp.passed { cfg.gate_pass - cfg.gate_offset * inp.pass_error } else { 0.0 },
        crash: if inp.crashed { -cfg.crash } else { 0.0 },
    }
}

/// δ_cam: the angle in [0, π] rad between the camera's optical axis (world frame, any length) and the
/// direction from the camera at `from` to `target` (e.g. the next gate's centre). Computed as
/// atan2(‖a × d‖, a · d), which stays accurate near 0 and π where acos does not. Degenerate inputs
/// (target at the camera, zero axis) give 0.
#[inline]
pub fn camera_angle(camera_axis_world: &Vector3<f64>, from: &Vector3<f64>, target: &Vector3<f64>) -> f64 {
    let d = target - from;
    camera_axis_world.cross(&d).norm().atan2(camera_axis_world.dot(&d))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    fn inputs<'a>(a: &'a [f32; 4], pa: &'a [f32; 4], w: &'a Vector3<f64>, delta: f64) -> RewardInputs<'a> {
        RewardInputs {
            prev_gate_distance: 5.0,
            gate_distance: 4.8,
            camera_angle: delta,
            action: a,
            prev_action: pa,
            body_rates: w,
            speed: 12.0,
            passed: false,
            pass_error: 0.3,
            crashed: false,
        }
    }

    #[test]
    fn terms_match_hand_calculation() {
        let cfg = RewardConfig::default();
        let a = [0.5f32, 0.0, -0.25, 1.0];
        let pa = [0.5f32, 0.3, 0.15, 1.0]; // difference (0, −0.3, −0.4, 0): norm 0.5
        let w = Vector3::new(3.0, 0.0, 4.0); // norm 5
        let r = compute(&cfg, &inputs(&a, &pa, &w, 0.5));
        assert!((r.progress - 0.5 * 0.2).abs() < 1e-12);
        // 0.025 · exp(−10 · 0.0625) = 0.025 · exp(−0.625)
        assert!((r.perception - 0.025 * (-0.625f64).exp()).abs() < 1e-12);
        assert!((r.perception - 0.013381).abs() < 1e-6);
        assert!((r.action - (-2e-4 * 0.5)).abs() < 1e-9);
        assert!((r.body_rate - (-5e-4 * 5.0)).abs() < 1e-12);
        assert_eq!((r.pass, r.crash), (0.0, 0.0));
        let total = 0.1 + 0.025 * (-0.625f64).exp() - 1e-4 - 2.5e-3;
        assert!((r.total() - total).abs() < 1e-9);
        assert_eq!(r.as_array().len(), RewardTerms::NAMES.len());
        assert_eq!(r.as_array()[3], r.body_rate);
    }

    #[test]
    fn pass_crash_and_perception_shape() {
        let cfg = RewardConfig::default();
        let a = [0.0f32; 4];
        let w = Vector3::zeros();
        let mut inp = inputs(&a, &a, &w, 0.0);
        inp.passed = true;
        let r = compute(&cfg, &inp);
        assert_eq!(r.pass, 10.0, "the paper's reward ignores where in the opening the pass was");
        let off_centre = compute(&RewardConfig { gate_offset: 5.0, ..cfg }, &inp);
        assert!((off_centre.pass - (10.0 - 5.0 * 0.3)).abs() < 1e-12);
        // 12 m/s against a 9 m/s limit: 3 m/s over, charged on the progress term
        let limited = RewardConfig { speed_limit: 9.0, speed_penalty: 0.1, ..cfg };
        assert!((compute(&limited, &inp).progress - (r.progress - 0.3)).abs() < 1e-12);
        let under = RewardConfig { speed_limit: 15.0, ..limited };
        assert_eq!(compute(&under, &inp).progress, r.progress);
        assert_eq!(r.action, 0.0);
        assert!((r.perception - 0.025).abs() < 1e-15, "peak at δ = 0");
        inp.passed = false;
        inp.crashed = true;
        inp.camera_angle = FRAC_PI_2;
        let r = compute(&cfg, &inp);
        assert_eq!(r.crash, -4.0);
        assert!(r.perception < 0.025 * 1e-9, "looking away earns ~nothing");
        // moving away from the gate is negative progress
        inp.gate_distance = 5.4;
        assert!((compute(&cfg, &inp).progress + 0.2).abs() < 1e-12);
    }

    #[test]
    fn accumulate_terms() {
        let mut acc = RewardTerms::default();
        let t = RewardTerms { progress: 1.0, pass: 10.0, ..Default::default() };
        acc += t;
        acc += t;
        assert_eq!(acc.progress, 2.0);
        assert_eq!(acc.total(), 22.0);
    }

    #[test]
    fn camera_angle_cases() {
        let axis = Vector3::new(2.0, 0.0, 0.0);
        let o = Vector3::new(1.0, 1.0, 1.0);
        assert!(camera_angle(&axis, &o, &(o + Vector3::new(3.0, 0.0, 0.0))).abs() < 1e-15);
        let d = camera_angle(&axis, &o, &(o + Vector3::new(1.0, 1.0, 0.0)));
        assert!((d - FRAC_PI_4).abs() < 1e-12);
        let d = camera_angle(&axis, &o, &(o + Vector3::new(0.0, 0.0, -1.0)));
        assert!((d - FRAC_PI_2).abs() < 1e-12);
        let d = camera_angle(&axis, &o, &(o + Vector3::new(-1.0, 1e-9, 0.0)));
        assert!((d - PI).abs() < 1e-8);
        assert_eq!(camera_angle(&axis, &o, &o), 0.0);
    }

    #[test]
    fn config_parse_and_validate() {
        let c = RewardConfig::from_toml_str("crash = 8.0").unwrap();
        assert_eq!(c.crash, 8.0);
        assert_eq!(c.progress, 0.5);
        let e = RewardConfig::from_toml_str("body_rate = -1.0").unwrap_err();
        assert_eq!(e.key(), Some("reward.body_rate"));
        let e = RewardConfig::from_toml_str("lambda1 = 1.0").unwrap_err();
        assert_eq!(e.key(), Some("reward.lambda1"));
    }
}
