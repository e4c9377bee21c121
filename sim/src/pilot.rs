//! A scripted reference pilot on the privileged state: a geometric guidance law plus a velocity →
//! attitude → body-rate cascade. It proves the sim → gates → metrics chain and is the sanity baseline.
//!
//! Guidance: in the next gate's frame, a drone inside the approach cone (behind the gate plane and
//! within `cone_radius + cone_slope·distance` of the gate axis) aims at a point on the gate axis
//! `lookahead` ahead of its own projection, which lines it up with the axis and carries it through
//! the opening; outside the cone it first flies to the pre-gate point `pre_distance` before the gate
//! on the axis. That also handles SplitS's stacked gates (through the top one, back through the bottom).

use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::controller::Command;
use crate::env::Env;
use crate::vec_env::VecEnv;
use crate::vehicle::GRAVITY;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScriptedPilot {
    /// cruise speed inside the approach cone, m/s
    pub speed: f64,
    /// speed while repositioning toward the pre-gate point, m/s
    pub turn_speed: f64,
    /// aim distance along the gate axis, m
    pub lookahead: f64,
    pub cone_slope: f64,
    pub cone_radius: f64,
    pub pre_distance: f64,
    /// velocity-error gain, 1/s
    pub k_velocity: f64,
    /// largest commanded acceleration, m/s²
    pub max_accel: f64,
    /// attitude-error gain, 1/s
    pub k_attitude: f64,
    /// heading-error gain, 1/s
    pub k_yaw: f64,
}

impl Default for ScriptedPilot {
    fn default() -> Self {
        Self {
            speed: 6.0,
            turn_speed: 3.0,
            lookahead: 2.0,
            cone_slope: 0.35,
            cone_radius: 0.3,
            pre_distance: 2.0,
            k_velocity: 3.0,
            max_accel: 12.0,
            k_attitude: 8.0,
            k_yaw: 3.0,
        }
    }
}

impl ScriptedPilot {
    /// The action for one environment.
    pub fn act(&self, env: &Env) -> [f32; 4] {
        let s = env.state();
        let gate = &env.track().gates[env.next_gate()];
        let p = s.position;
        let local = gate.to_local(&p);
        let lateral = (local.y * local.y + local.z * local.z).sqrt();
        let in_cone = local.x < 0.0 && lateral < self.cone_radius + self.cone_slope * (-local.x);
        let aim_x = if in_cone { local.x + self.lookahead } else { -self.pre_distance };
        let aim = gate.center + gate.normal() * aim_x;

        let to_aim = aim - p;
        let dir = to_aim / to_aim.norm().max(1e-6);
        let v_des = dir * if in_cone { self.speed } else { self.turn_speed };
        let mut a_des = (v_des - s.velocity) * self.k_velocity;
        let a_norm = a_des.norm();
        if a_norm > self.max_accel {
            a_des *= self.max_accel / a_norm;
        }
        let mut thrust = a_des + Vector3::new(0.0, 0.0, GRAVITY);
        thrust.z = thrust.z.max(0.3 * GRAVITY);

        let r = s.rotation();
        let z_body = r.column(2).into_owned();
        let z_des = thrust.normalize();
        let collective = thrust.dot(&z_body).max(0.0);
        let zd_b = r.transpose() * z_des;

        let horizontal = Vector3::new(dir.x, dir.y, 0.0);
        let heading_dir = if horizontal.norm() > 0.3 { horizontal } else { gate.normal() };
        let yaw_des = heading_dir.y.atan2(heading_dir.x);
        let yaw = r[(1, 0)].atan2(r[(0, 0)]);
        let yaw_err = wrap_angle(yaw_des - yaw);

        let cmd = Command {
            collective,
            body_rates: Vector3::new(
                -self.k_attitude * zd_b.y,
                self.k_attitude * zd_b.x,
                self.k_yaw * yaw_err,
            ),
        };
        cmd.to_action(env.vehicle())
    }

    /// Actions for every environment of `venv` (rayon over environments).
    pub fn act_batch(&self, venv: &VecEnv, actions: &mut [f32]) {
        venv.envs()
            .par_iter()
            .zip(actions.par_chunks_mut(4))
            .for_each(|(env, out)| out.copy_from_slice(&self.act(env)));
    }
}

fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let mut x = a % t;
    if x > std::f64::consts::PI {
        x -= t;
    } else if x < -std::f64::consts::PI {
        x += t;
    }
    x
}
