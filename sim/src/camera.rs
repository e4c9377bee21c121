//! The student's camera: an up-tilted pinhole rigidly mounted at the body origin, and the gate-corner
//! observation built from it (DESIGN.md §5).
//!
//! **Frames.** Body B: x forward, y left, z up. Camera C (the usual computer-vision convention):
//! z_C forward along the optical axis, x_C right, y_C down. With tilt t (positive = pitched *up*):
//! - z_C = ( cos t, 0,  sin t)_B — the optical axis;
//! - x_C = ( 0,    −1,  0    )_B — right, unaffected by the pitch;
//! - y_C = ( sin t, 0, −cos t)_B — down in the image, y_C = z_C × x_C (right-handed).
//!
//! At t = 0 the camera looks along +x_B with x_C = −y_B and y_C = −z_B. Pixels: u = f_x x/z + c_x
//! (to the right), v = f_y y/z + c_y (down), origin at the top-left of the image.
//!
//! **Corner observation**, one frame: every inner corner of every gate that lies in front of the camera
//! and projects inside the image is a detection. With `noisy`, each detection is independently dropped
//! with probability `dropout` (detector failures), and the survivors get pixel noise drawn *uniformly*
//! from [−noise_px, noise_px] independently in u and v (so σ = noise_px/√3 per axis), then are clamped to
//! the image (a detector cannot report a pixel outside it). If more than `slots` remain, the nearest
//! (smallest depth along the optical axis; equal depths ordered by u, then v) are kept. They are
//! normalised to [0, 1] (u/width, v/height), sorted by u (then v), written as (u, v) pairs, and the rest
//! of the slots are (−1, −1). Occlusion (by other
//! gates or by a gate's own frame) is not modelled, and gates seen from behind are detected too.
//!
//! `order = "gate"` (not the paper's; an ablation) keeps each corner's identity instead: the
//! `slots / 4` gates whose centres are nearest the camera (among those in front of it) fill four
//! slots each, nearest gate first, in the gate's own corner order, with a missed or out-of-view
//! corner left at (−1, −1) in its place. Sorting by u reshuffles every later slot whenever a
//! corner drops out or enters the view, which a temporal network cannot difference across frames.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::rng::Rng;
use crate::track::Gate;

/// Most corner slots a camera may have (the stack buffer of [`Camera::corner_observation`]).
pub const MAX_SLOTS: usize = 64;

/// Points closer to the image plane than this (m along the optical axis) are treated as behind.
pub const MIN_DEPTH: f64 = 1e-3;

/// Padding value of an empty corner slot (both coordinates).
pub const MISSING: f32 = -1.0;

/// How detections are assigned to slots (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CornerOrder {
    /// The paper's: the nearest detections, sorted by u then v.
    #[default]
    U,
    /// Four slots per gate, nearest gate first, each corner in its own slot.
    Gate,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// image width, px
    pub width: u32,
    /// image height, px
    pub height: u32,
    /// focal lengths, px (460 px on 1280 px ≈ 108° horizontal field of view)
    pub fx: f64,
    pub fy: f64,
    /// principal point, px; `None` is the image centre
    pub cx: Option<f64>,
    pub cy: Option<f64>,
    /// up-tilt of the optical axis above +x_B, degrees
    pub tilt_deg: f64,
    /// half-width of the uniform pixel noise per axis, px (σ = noise_px/√3)
    pub noise_px: f64,
    /// per-corner, per-frame probability that a visible corner is not detected
    pub dropout: f64,
    /// number of corner slots in one frame (2 floats each)
    pub slots: usize,
    /// slot assignment: `u` (the paper's) or `gate`
    pub order: CornerOrder,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 1280,
            height: 760,
            fx: 460.0,
            fy: 460.0,
            cx: None,
            cy: None,
            tilt_deg: 30.0,
            noise_px: 10.0,
            dropout: 0.1,
            slots: 16,
            order: CornerOrder::U,
        }
    }
}

impl CameraConfig {
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |key: &str, reason: String| Err(SimError::Invalid { key: format!("camera.{key}"), reason });
        if self.width == 0 || self.height == 0 {
            let key = if self.width == 0 { "width" } else { "height" };
            return bad(key, "must be > 0".into());
        }
        for (key, f) in [("fx", self.fx), ("fy", self.fy)] {
            if !(f.is_finite() && f > 0.0) {
                return bad(key, format!("must be finite and > 0, got {f}"));
            }
        }
        for (key, c) in [("cx", self.cx), ("cy", self.cy)] {
            if let Some(c) = c
                && !c.is_finite()
            {
                return bad(key, format!("must be finite, got {c}"));
            }
        }
        if !(self.tilt_deg.is_finite() && self.tilt_deg.abs() < 90.0) {
            return bad("tilt_deg", format!("must be within (−90, 90), got {}", self.tilt_deg));
        }
        if !(self.noise_px.is_finite() && self.noise_px >= 0.0) {
            return bad("noise_px", format!("must be finite and >= 0, got {}", self.noise_px));
        }
        if !(0.0..=1.0).contains(&self.dropout) {
            return bad("dropout", format!("must be in [0, 1], got {}", self.dropout));
        }
        if self.slots == 0 || self.slots > MAX_SLOTS {
            return bad("slots", format!("must be in 1..={MAX_SLOTS}, got {}", self.slots));
        }
        if self.order == CornerOrder::Gate && !self.slots.is_multiple_of(4) {
            return bad("slots", format!("order \"gate\" needs a multiple of 4 slots, got {}", self.slots));
        }
        Ok(())
    }
}

/// A validated camera with its derived quantities.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    cfg: CameraConfig,
    cx: f64,
    cy: f64,
    /// R_BC: columns are x_C, y_C, z_C in the body frame
    r_bc: Matrix3<f64>,
}

/// One detection before slot assignment.
#[derive(Clone, Copy, Debug, Default)]
struct Detection {
    u: f64,
    v: f64,
    depth: f64,
}

impl Camera {
    pub fn new(cfg: &CameraConfig) -> Result<Camera, SimError> {
        cfg.validate()?;
        let (s, c) = cfg.tilt_deg.to_radians().sin_cos();
        #[rustfmt::skip]
        let r_bc = Matrix3::new(
            0.0,  s,   c,
           -1.0,  0.0, 0.0,
            0.0, -c,   s,
        );
        Ok(Camera {
            cfg: *cfg,
            cx: cfg.cx.unwrap_or(0.5 * cfg.width as f64),
            cy: cfg.cy.unwrap_or(0.5 * cfg.height as f64),
            r_bc,
        })
    }

    pub fn config(&self) -> &CameraConfig {
        &self.cfg
    }

    /// Principal point (c_x, c_y), px.
    pub fn principal_point(&self) -> (f64, f64) {
        (self.cx, self.cy)
    }

    /// R_BC: camera axes (x right, y down, z optical axis) as columns in the body frame.
    pub fn rotation_body_camera(&self) -> &Matrix3<f64> {
        &self.r_bc
    }

    /// Optical axis in the body frame: +x_B pitched up by the tilt, (cos t, 0, sin t).
    #[inline]
    pub fn axis_body(&self) -> Vector3<f64> {
        self.r_bc.column(2).into_owned()
    }

    /// Optical axis in the world frame for body attitude `r_wb`.
    #[inline]
    pub fn axis_world(&self, r_wb: &Matrix3<f64>) -> Vector3<f64> {
        r_wb * self.axis_body()
    }

    /// A world point in the camera frame, camera at the body origin `p_wb` with attitude `r_wb`.
    #[inline]
    pub fn to_camera(&self, p_wb: &Vector3<f64>, r_wb: &Matrix3<f64>, point: &Vector3<f64>) -> Vector3<f64> {
        self.r_bc.tr_mul(&r_wb.tr_mul(&(point - p_wb)))
    }

    /// Pixel of a camera-frame point, `None` behind the camera or outside the image.
    #[inline]
    fn project_camera(&self, pc: &Vector3<f64>) -> Option<(f64, f64)> {
        if pc.z <= MIN_DEPTH {
            return None;
        }
        let u = self.cfg.fx * pc.x / pc.z + self.cx;
        let v = self.cfg.fy * pc.y / pc.z + self.cy;
        let inside = (0.0..self.cfg.width as f64).contains(&u) && (0.0..self.cfg.height as f64).contains(&v);
        inside.then_some((u, v))
    }

    /// Pixel (u right, v down) of a world point; `None` if it is behind the camera (depth ≤
    /// [`MIN_DEPTH`]) or projects outside the image [0, width) × [0, height).
    #[inline]
    pub fn project(
        &self,
        p_wb: &Vector3<f64>,
        r_wb: &Matrix3<f64>,
        point: &Vector3<f64>,
    ) -> Option<(f64, f64)> {
        self.project_camera(&self.to_camera(p_wb, r_wb, point))
    }

    /// Floats in one corner frame: 2 · slots.
    #[inline]
    pub fn obs_dim(&self) -> usize {
        2 * self.cfg.slots
    }

    /// One frame of the corner observation (see the module docs) written to `out`
    /// (length [`Camera::obs_dim`]). Draws from `rng` only when `noisy`. Does not allocate.
    ///
    /// # Panics
    /// If `out.len() != self.obs_dim()`.
    pub fn corner_observation(
        &self,
        p_wb: &Vector3<f64>,
        r_wb: &Matrix3<f64>,
        gates: &[Gate],
        rng: &mut Rng,
        noisy: bool,
        out: &mut [f32],
    ) {
        assert_eq!(out.len(), self.obs_dim(), "corner observation buffer length");
        if self.cfg.order == CornerOrder::Gate {
            return self.corners_by_gate(p_wb, r_wb, gates, rng, noisy, out);
        }
        let (w, h) = (self.cfg.width as f64, self.cfg.height as f64);
        // Candidates are kept in a fixed buffer; when it is full, a nearer detection replaces the
        // farthest one, so the nearest MAX_SLOTS survive whatever the number of gates.
        let mut buf = [Detection::default(); MAX_SLOTS];
        let mut n = 0;
        // body → camera applied once to the world → body rotation
        let r_wc = r_wb * self.r_bc;
        for gate in gates {
            // Every inner corner lies within inner/√2 of the centre: a gate whose centre is farther
            // than that behind the image plane cannot contribute. Skipping it draws no random
            // numbers, so the stream is unchanged.
            let half_diag = gate.geometry.inner * std::f64::consts::FRAC_1_SQRT_2;
            if r_wc.tr_mul(&(gate.center - p_wb)).z < MIN_DEPTH - half_diag {
                continue;
            }
            for corner in gate.corners() {
                let pc = r_wc.tr_mul(&(corner - p_wb));
                let Some((u, v)) = self.detect(&pc, rng, noisy) else {
                    continue;
                };
                let d = Detection { u, v, depth: pc.z };
                if n < MAX_SLOTS {
                    buf[n] = d;
                    n += 1;
                } else {
                    let (far, _) = buf
                        .iter()
                        .enumerate()
                        .max_by(|a, b| a.1.depth.total_cmp(&b.1.depth))
                        .expect("buffer is full, so not empty");
                    if d.depth < buf[far].depth {
                        buf[far] = d;
                    }
                }
            }
        }
        let slots = self.cfg.slots;
        let kept = &mut buf[..n];
        if n > slots {
            // Only the nearest `slots` survive: a selection, not a full sort (sort_unstable would not
            // allocate either, but this is a hot path). Equal depths are ordered by (u, v), so which
            // detections survive a tie does not depend on the selection algorithm.
            kept.select_nth_unstable_by(slots - 1, |a, b| {
                a.depth.total_cmp(&b.depth).then(a.u.total_cmp(&b.u)).then(a.v.total_cmp(&b.v))
            });
        }
        // Sort the survivors by (u, v). (u, v) is packed into one integer whose order is that of
        // `total_cmp` on u, then on v, so a comparison is one integer compare and the sort moves 16-byte
        // keys instead of detections; the pixels are unpacked from the keys afterwards.
        let m = n.min(slots);
        let mut keys = [0u128; MAX_SLOTS];
        for (k, d) in keys.iter_mut().zip(&buf[..m]) {
            *k = (order_key(d.u) as u128) << 64 | order_key(d.v) as u128;
        }
        insertion_sort(&mut keys[..m]);
        for (i, pair) in out.chunks_exact_mut(2).enumerate() {
            if i < m {
                let k = keys[i];
                pair[0] = (from_order_key((k >> 64) as u64) / w) as f32;
                pair[1] = (from_order_key(k as u64) / h) as f32;
            } else {
                pair.fill(MISSING);
            }
        }
    }

    /// The detector's reading of a camera-frame point, in pixels: `None` when it does not project
    /// into the image or (with `noisy`) is dropped; otherwise with pixel noise, clamped to the
    /// image. Draws from `rng` only for points that project, and only when `noisy`.
    fn detect(&self, pc: &Vector3<f64>, rng: &mut Rng, noisy: bool) -> Option<(f64, f64)> {
        let (mut u, mut v) = self.project_camera(pc)?;
        if noisy {
            if rng.bernoulli(self.cfg.dropout) {
                return None;
            }
            let e = self.cfg.noise_px;
            u = (u + rng.range(-e, e)).clamp(0.0, self.cfg.width as f64);
            v = (v + rng.range(-e, e)).clamp(0.0, self.cfg.height as f64);
        }
        Some((u, v))
    }

    /// [`CornerOrder::Gate`]: four slots per gate, nearest gate centre first. Does not allocate.
    fn corners_by_gate(
        &self,
        p_wb: &Vector3<f64>,
        r_wb: &Matrix3<f64>,
        gates: &[Gate],
        rng: &mut Rng,
        noisy: bool,
        out: &mut [f32],
    ) {
        let (w, h) = (self.cfg.width as f64, self.cfg.height as f64);
        let r_wc = r_wb * self.r_bc;
        let wanted = self.cfg.slots / 4;
        // (distance, gate index) of the nearest `wanted` gates in front, kept sorted.
        let mut near = [(f64::INFINITY, usize::MAX); MAX_SLOTS / 4];
        for (g, gate) in gates.iter().enumerate() {
            let rel = gate.center - p_wb;
            if r_wc.tr_mul(&rel).z < MIN_DEPTH {
                continue;
            }
            let d = rel.norm();
            if d < near[wanted - 1].0 {
                let mut i = wanted - 1;
                while i > 0 && near[i - 1].0 > d {
                    near[i] = near[i - 1];
                    i -= 1;
                }
                near[i] = (d, g);
            }
        }
        out.fill(MISSING);
        for (slot_gate, &(_, g)) in near[..wanted].iter().enumerate() {
            if g == usize::MAX {
                break;
            }
            for (k, corner) in gates[g].corners().iter().enumerate() {
                let Some((u, v)) = self.detect(&r_wc.tr_mul(&(corner - p_wb)), rng, noisy) else {
                    continue;
                };
                let at = 2 * (4 * slot_gate + k);
                out[at] = (u / w) as f32;
                out[at + 1] = (v / h) as f32;
            }
        }
    }
}

/// An unsigned integer whose order is `f64::total_cmp`'s: negative numbers have all bits but the sign
/// flipped (as in `total_cmp`), then the sign bit is flipped so that negatives sort first.
#[inline]
fn order_key(x: f64) -> u64 {
    let b = x.to_bits();
    let flip = ((b as i64 >> 63) as u64) >> 1;
    (b ^ flip) ^ (1 << 63)
}

/// Inverse of [`order_key`].
#[inline]
fn from_order_key(k: u64) -> f64 {
    let b = k ^ (1 << 63);
    let flip = ((b as i64 >> 63) as u64) >> 1;
    f64::from_bits(b ^ flip)
}

/// Ascending insertion sort: for the at most `slots` (16 by default) keys of a frame it beats the
/// general-purpose sort, whose dispatch dominates at this size.
#[inline]
fn insertion_sort(keys: &mut [u128]) {
    for i in 1..keys.len() {
        let k = keys[i];
        let mut j = i;
        while j > 0 && keys[j - 1] > k {
            keys[j] = keys[j - 1];
            j -= 1;
        }
        keys[j] = k;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::GateGeometry;
    use nalgebra::{Rotation3, Vector3};

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    fn level_camera() -> Camera {
        Camera::new(&CameraConfig { tilt_deg: 0.0, ..Default::default() }).unwrap()
    }

    #[test]
    fn axis_point_lands_on_the_principal_point() {
        for tilt in [0.0, 30.0, -15.0] {
            let cam = Camera::new(&CameraConfig { tilt_deg: tilt, ..Default::default() }).unwrap();
            let r_wb = Rotation3::from_euler_angles(0.1, -0.2, 0.7).into_inner();
            let p = v(1.0, -2.0, 3.0);
            let axis = cam.axis_world(&r_wb);
            assert!((axis.norm() - 1.0).abs() < 1e-12);
            let (u, vv) = cam.project(&p, &r_wb, &(p + axis * 4.0)).unwrap();
            assert!((u - 640.0).abs() < 1e-9 && (vv - 380.0).abs() < 1e-9, "{u} {vv}");
        }
        let cam = Camera::new(&CameraConfig::default()).unwrap();
        let t = 30f64.to_radians();
        assert!((cam.axis_body() - v(t.cos(), 0.0, t.sin())).norm() < 1e-12);
    }

    #[test]
    fn up_right_lands_up_right_and_behind_is_none() {
        let cam = level_camera();
        let (p, r) = (Vector3::zeros(), Matrix3::identity());
        // body: forward 2, right 0.5 (y = −0.5), up 0.3
        let (u, vv) = cam.project(&p, &r, &v(2.0, -0.5, 0.3)).unwrap();
        assert!((u - (640.0 + 460.0 * 0.25)).abs() < 1e-9);
        assert!((vv - (380.0 - 460.0 * 0.15)).abs() < 1e-9);
        assert!(u > 640.0 && vv < 380.0);
        assert_eq!(cam.project(&p, &r, &v(-2.0, 0.0, 0.0)), None);
        assert_eq!(cam.project(&p, &r, &v(0.0, 1.0, 0.0)), None);
        // in front but outside the ~108° horizontal field of view
        assert_eq!(cam.project(&p, &r, &v(1.0, 1.5, 0.0)), None);
        assert!(cam.project(&p, &r, &v(1.0, 1.3, 0.0)).is_some());
    }

    #[test]
    fn up_tilt_puts_the_horizon_below_centre() {
        let cam = Camera::new(&CameraConfig::default()).unwrap();
        let (p, r) = (v(0.0, 0.0, 1.0), Matrix3::identity());
        let (u, vv) = cam.project(&p, &r, &v(5.0, 0.0, 1.0)).unwrap();
        assert!((u - 640.0).abs() < 1e-9);
        // straight ahead is 30° below the optical axis: v = c_y + f_y tan 30°
        assert!((vv - (380.0 + 460.0 * 30f64.to_radians().tan())).abs() < 1e-9);
        // yawing the body yaws the camera: a point to the body's left lands left of centre
        let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.5).into_inner();
        let ahead = p + yaw * v(5.0, 0.0, 0.0);
        let (u, _) = cam.project(&p, &yaw, &(ahead + yaw * v(0.0, 1.0, 0.0))).unwrap();
        assert!(u < 640.0);
    }

    fn gate_ahead() -> Vec<Gate> {
        vec![Gate::new(v(4.0, 0.0, 0.0), 0.0, GateGeometry::default())]
    }

    /// Gate order: the nearer gate fills slots 0–3 and the farther 4–7, each corner in the slot
    /// of its index; a corner that is lost leaves its own slot empty and moves nothing else.
    #[test]
    fn gate_order_keeps_every_corner_in_its_own_slot() {
        let cfg = CameraConfig { tilt_deg: 0.0, order: CornerOrder::Gate, slots: 8, ..Default::default() };
        let cam = Camera::new(&cfg).unwrap();
        let near = Gate::new(v(4.0, 0.0, 0.0), 0.0, GateGeometry::default());
        let far = Gate::new(v(9.0, 1.0, 0.0), 0.0, GateGeometry::default());
        let behind = Gate::new(v(-3.0, 0.0, 0.0), 0.0, GateGeometry::default());
        let gates = [far, behind, near];
        let mut out = vec![0.0f32; cam.obs_dim()];
        let (p, r) = (Vector3::zeros(), Matrix3::identity());
        cam.corner_observation(&p, &r, &gates, &mut Rng::new(1), false, &mut out);
        for (g, gate) in [&near, &far].into_iter().enumerate() {
            for (k, c) in gate.corners().iter().enumerate() {
                let (u, v) = cam.project(&p, &r, c).unwrap();
                let at = 2 * (4 * g + k);
                assert!(
                    (out[at] as f64 - u / 1280.0).abs() < 1e-6
                        && (out[at + 1] as f64 - v / 760.0).abs() < 1e-6
                );
            }
        }
        // Turn so the near gate's right-hand corners leave the image: they read missing, the
        // rest stay where they were.
        let r = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), 0.9).into_inner();
        cam.corner_observation(&p, &r, &[near], &mut Rng::new(1), false, &mut out);
        let slots: Vec<bool> = out.chunks(2).take(4).map(|c| c[0] != MISSING).collect();
        for (k, c) in near.corners().iter().enumerate() {
            assert_eq!(slots[k], cam.project(&p, &r, c).is_some(), "corner {k}");
        }
        assert!(slots.iter().any(|s| *s) && slots.iter().any(|s| !*s), "{slots:?}");
        assert!(out[8..].iter().all(|&x| x == MISSING));
        let bad = CameraConfig { order: CornerOrder::Gate, slots: 6, ..Default::default() };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn clean_corners_sorted_by_u_and_padded() {
        let cam = level_camera();
        let mut rng = Rng::new(1);
        let mut out = vec![0.0f32; cam.obs_dim()];
        assert_eq!(out.len(), 32);
        cam.corner_observation(
            &Vector3::zeros(),
            &Matrix3::identity(),
            &gate_ahead(),
            &mut rng,
            false,
            &mut out,
        );
        // corners at (4, ±0.75, ±0.75): u = 640 ± 86.25, v = 380 ± 86.25
        let lo_u = (640.0 - 460.0 * 0.75 / 4.0) / 1280.0;
        let hi_u = (640.0 + 460.0 * 0.75 / 4.0) / 1280.0;
        let lo_v = (380.0 - 86.25) / 760.0;
        let hi_v = (380.0 + 86.25) / 760.0;
        let expect = [lo_u, lo_v, lo_u, hi_v, hi_u, lo_v, hi_u, hi_v];
        for (o, e) in out.iter().zip(expect) {
            assert!((*o as f64 - e).abs() < 1e-6, "{out:?}");
        }
        assert!(out[8..].iter().all(|&x| x == MISSING));
        // the clean observation does not touch the rng
        assert_eq!(rng, Rng::new(1));
    }

    #[test]
    fn nearest_corners_win_the_slots() {
        let cam = Camera::new(&CameraConfig { tilt_deg: 0.0, slots: 4, ..Default::default() }).unwrap();
        // a far gate slightly left (fully visible) and a near one slightly right
        let gates = [
            Gate::new(v(20.0, 1.0, 0.0), 0.0, GateGeometry::default()),
            Gate::new(v(5.0, -0.5, 0.0), 0.0, GateGeometry::default()),
        ];
        let mut out = [0.0f32; 8];
        let mut rng = Rng::new(0);
        cam.corner_observation(&Vector3::zeros(), &Matrix3::identity(), &gates, &mut rng, false, &mut out);
        let near: Vec<f32> = (0..4)
            .map(|i| {
                let (u, _) =
                    cam.project(&Vector3::zeros(), &Matrix3::identity(), &gates[1].corners()[i]).unwrap();
                (u / 1280.0) as f32
            })
            .collect();
        for pair in out.chunks(2) {
            assert!(near.iter().any(|u| (u - pair[0]).abs() < 1e-6), "{out:?}");
        }
        assert!(out.chunks(2).map(|p| p[0]).is_sorted());
    }

    #[test]
    fn many_gates_keep_the_nearest_beyond_the_buffer() {
        // 30 gates = 120 corners > MAX_SLOTS, all visible; the nearest gate must still be reported
        let cam = Camera::new(&CameraConfig { tilt_deg: 0.0, slots: 4, ..Default::default() }).unwrap();
        let mut gates: Vec<Gate> =
            (0..30).map(|i| Gate::new(v(40.0 - i as f64, 0.0, 0.0), 0.0, GateGeometry::default())).collect();
        gates.push(Gate::new(v(3.0, 0.0, 0.0), 0.0, GateGeometry::default()));
        let mut out = [0.0f32; 8];
        cam.corner_observation(
            &Vector3::zeros(),
            &Matrix3::identity(),
            &gates,
            &mut Rng::new(0),
            false,
            &mut out,
        );
        let off = 460.0 * 0.75 / 3.0 / 1280.0;
        assert!((out[0] as f64 - (0.5 - off)).abs() < 1e-6, "{out:?}");
        assert!((out[6] as f64 - (0.5 + off)).abs() < 1e-6, "{out:?}");
    }

    #[test]
    fn dropout_rate_and_noise_moments() {
        let cam = level_camera();
        let gates = gate_ahead();
        let (p, r) = (Vector3::zeros(), Matrix3::identity());
        let mut clean = [0.0f32; 32];
        cam.corner_observation(&p, &r, &gates, &mut Rng::new(0), false, &mut clean);
        let mut rng = Rng::new(42);
        let mut out = [0.0f32; 32];
        let frames = 20_000;
        let (mut seen, mut n_err, mut sum, mut sum2) = (0usize, 0usize, 0.0f64, 0.0f64);
        for _ in 0..frames {
            cam.corner_observation(&p, &r, &gates, &mut rng, true, &mut out);
            for pair in out.chunks(2) {
                if pair[0] == MISSING {
                    continue;
                }
                seen += 1;
                // match the detection to its clean corner (corners are 172 px apart, noise ≤ 10 px)
                let c = clean
                    .chunks(2)
                    .take(4)
                    .min_by(|a, b| {
                        let da = (a[0] - pair[0]).abs() + (a[1] - pair[1]).abs();
                        let db = (b[0] - pair[0]).abs() + (b[1] - pair[1]).abs();
                        da.total_cmp(&db)
                    })
                    .unwrap();
                for (k, scale) in [(0, 1280.0), (1, 760.0)] {
                    let e = (pair[k] - c[k]) as f64 * scale;
                    assert!(e.abs() <= 10.0 + 1e-3, "noise {e} px beyond the bound");
                    sum += e;
                    sum2 += e * e;
                    n_err += 1;
                }
            }
        }
        let drop_rate = 1.0 - seen as f64 / (4 * frames) as f64;
        // binomial σ for 80k trials at p = 0.1 is ≈ 0.001
        assert!((drop_rate - 0.1).abs() < 0.005, "dropout {drop_rate}");
        let mean = sum / n_err as f64;
        let std = (sum2 / n_err as f64 - mean * mean).sqrt();
        assert!(mean.abs() < 0.1, "mean {mean}");
        assert!((std - 10.0 / 3f64.sqrt()).abs() < 0.1, "std {std}");
    }

    #[test]
    fn noisy_output_is_sorted_padded_and_in_range() {
        let cam = Camera::new(&CameraConfig::default()).unwrap();
        let track = crate::track::Track::builtin("splits").unwrap();
        let mut rng = Rng::new(9);
        let mut out = vec![0.0f32; cam.obs_dim()];
        let mut any_visible = false;
        for i in 0..500 {
            let p = v(rng.range(-8.0, 12.0), rng.range(-6.0, 7.0), rng.range(0.5, 4.0));
            let r = Rotation3::from_euler_angles(rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), i as f64 * 0.1)
                .into_inner();
            cam.corner_observation(&p, &r, &track.gates, &mut rng, true, &mut out);
            let k = out.chunks(2).take_while(|c| c[0] != MISSING).count();
            any_visible |= k > 0;
            assert!(out[2 * k..].iter().all(|&x| x == MISSING), "{out:?}");
            assert!(out[..2 * k].iter().all(|x| (0.0..=1.0).contains(x)), "{out:?}");
            assert!(out[..2 * k].chunks(2).map(|c| c[0]).is_sorted(), "{out:?}");
        }
        assert!(any_visible);
    }

    #[test]
    fn bad_config_names_the_key() {
        let e = Camera::new(&CameraConfig { dropout: 1.5, ..Default::default() }).unwrap_err();
        assert_eq!(e.key(), Some("camera.dropout"));
        let e = Camera::new(&CameraConfig { slots: 65, ..Default::default() }).unwrap_err();
        assert_eq!(e.key(), Some("camera.slots"));
        let e = Camera::new(&CameraConfig { fy: 0.0, ..Default::default() }).unwrap_err();
        assert_eq!(e.key(), Some("camera.fy"));
        // a custom principal point shifts the axis pixel
        let cam =
            Camera::new(&CameraConfig { cx: Some(600.0), tilt_deg: 0.0, ..Default::default() }).unwrap();
        let (u, _) = cam.project(&Vector3::zeros(), &Matrix3::identity(), &v(3.0, 0.0, 0.0)).unwrap();
        assert_eq!(u, 600.0);
    }
}
