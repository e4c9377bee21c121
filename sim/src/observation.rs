//! The teacher's privileged state vector and the fixed-size frame history the student sees.
//!
//! Normalisation (running mean/std saved with the checkpoint) belongs to the policy crate; the vectors
//! here are raw SI values.

use std::ops::Range;

use nalgebra::{Matrix3, Vector3};

use crate::track::Gate;

/// Length of [`teacher_observation`]'s output.
pub const TEACHER_OBS_DIM: usize = 34;

/// Where each quantity sits in the teacher observation. All vectors are in the world frame except ω,
/// which is in the body frame.
pub mod teacher_layout {
    use super::Range;
    /// p_WB, m
    pub const POSITION: Range<usize> = 0..3;
    /// first column of R_WB (body x axis in the world), then the second (body y axis)
    pub const ROTATION: Range<usize> = 3..9;
    /// v_W, m/s
    pub const VELOCITY: Range<usize> = 9..12;
    /// ω_B, rad/s
    pub const BODY_RATES: Range<usize> = 12..15;
    /// next gate centre − p, m
    pub const GATE_CENTER: Range<usize> = 15..18;
    /// the next gate's 4 inner corners − p, m, in [`crate::track::Gate::corners`] order
    pub const GATE_CORNERS: Range<usize> = 18..30;
    /// the previous action a_{t−1} ∈ [−1, 1]⁴
    pub const LAST_ACTION: Range<usize> = 30..34;
}

/// Writes the privileged state: p (3), the first two columns of R_WB (6), v (3), ω (3), the next gate's
/// centre relative to the drone (3), its four corners relative to the drone (12) and the last action
/// (4); layout in [`teacher_layout`]. Two rotation columns are a continuous attitude encoding (the
/// third is their cross product), unlike a quaternion's double cover or Euler angles' wrap-around.
///
/// # Panics
/// If `out.len() != TEACHER_OBS_DIM`.
pub fn teacher_observation(
    p: &Vector3<f64>,
    r_wb: &Matrix3<f64>,
    v: &Vector3<f64>,
    omega: &Vector3<f64>,
    next_gate: &Gate,
    last_action: &[f32; 4],
    out: &mut [f32],
) {
    assert_eq!(out.len(), TEACHER_OBS_DIM, "teacher observation buffer length");
    let put = |out: &mut [f32], at: usize, x: &Vector3<f64>| {
        for k in 0..3 {
            out[at + k] = x[k] as f32;
        }
    };
    use teacher_layout as l;
    put(out, l::POSITION.start, p);
    put(out, l::ROTATION.start, &r_wb.column(0).into_owned());
    put(out, l::ROTATION.start + 3, &r_wb.column(1).into_owned());
    put(out, l::VELOCITY.start, v);
    put(out, l::BODY_RATES.start, omega);
    put(out, l::GATE_CENTER.start, &(next_gate.center - p));
    for (i, c) in next_gate.corners().iter().enumerate() {
        put(out, l::GATE_CORNERS.start + 3 * i, &(c - p));
    }
    out[l::LAST_ACTION].copy_from_slice(last_action);
}

/// The last `h` frames of a `dim`-float observation, as a ring buffer that never allocates after
/// [`FrameHistory::new`]. It always holds `h` frames: at episode start the missing ones are `fill`
/// (−1 for corner frames, matching an empty corner slot; 0 for embeddings).
#[derive(Clone, Debug, PartialEq)]
pub struct FrameHistory {
    data: Vec<f32>,
    h: usize,
    dim: usize,
    fill: f32,
    /// slot the next frame goes to, which is also the oldest frame held
    next: usize,
}

impl FrameHistory {
    /// # Panics
    /// If `h == 0`.
    pub fn new(h: usize, dim: usize, fill: f32) -> Self {
        assert!(h > 0, "a frame history needs at least one frame");
        Self { data: vec![fill; h * dim], h, dim, fill, next: 0 }
    }

    /// Forgets every frame (all become `fill`), e.g. at episode start.
    pub fn reset(&mut self) {
        self.data.fill(self.fill);
        self.next = 0;
    }

    /// Appends the newest frame, dropping the oldest.
    ///
    /// # Panics
    /// If `frame.len() != dim`.
    pub fn push(&mut self, frame: &[f32]) {
        assert_eq!(frame.len(), self.dim, "frame length");
        let at = self.next * self.dim;
        self.data[at..at + self.dim].copy_from_slice(frame);
        self.next = (self.next + 1) % self.h;
    }

    /// Writes all `h` frames oldest first into `out` (length `h · dim`, see [`FrameHistory::len`]).
    ///
    /// # Panics
    /// If `out.len() != h · dim`.
    pub fn write_chronological(&self, out: &mut [f32]) {
        assert_eq!(out.len(), self.data.len(), "history buffer length");
        let split = self.next * self.dim;
        let (newer, older) = self.data.split_at(split);
        out[..older.len()].copy_from_slice(older);
        out[older.len()..].copy_from_slice(newer);
    }

    /// The most recently pushed frame (or a `fill` frame right after a reset).
    pub fn latest(&self) -> &[f32] {
        let i = (self.next + self.h - 1) % self.h;
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// Floats written by [`FrameHistory::write_chronological`]: `h · dim`.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True only when `dim == 0`.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Number of frames H.
    pub fn frames(&self) -> usize {
        self.h
    }

    /// Floats per frame.
    pub fn dim(&self) -> usize {
        self.dim
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::GateGeometry;
    use nalgebra::Rotation3;
    use proptest::prelude::*;

    #[test]
    fn teacher_layout_values() {
        let p = Vector3::new(1.0, 2.0, 3.0);
        let r = Rotation3::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2).into_inner();
        let v = Vector3::new(4.0, 5.0, 6.0);
        let w = Vector3::new(0.1, 0.2, 0.3);
        let gate = Gate::new(Vector3::new(5.0, 2.0, 3.0), 0.0, GateGeometry::default());
        let a = [0.5f32, -0.5, 0.25, -1.0];
        let mut out = [f32::NAN; TEACHER_OBS_DIM];
        teacher_observation(&p, &r, &v, &w, &gate, &a, &mut out);
        let close = |range: Range<usize>, want: &[f32]| {
            for (o, e) in out[range].iter().zip(want) {
                assert!((o - e).abs() < 1e-6, "{out:?}");
            }
        };
        close(teacher_layout::POSITION, &[1.0, 2.0, 3.0]);
        // yaw 90°: body x = world y, body y = world −x
        close(teacher_layout::ROTATION, &[0.0, 1.0, 0.0, -1.0, 0.0, 0.0]);
        close(teacher_layout::VELOCITY, &[4.0, 5.0, 6.0]);
        close(teacher_layout::BODY_RATES, &[0.1, 0.2, 0.3]);
        close(teacher_layout::GATE_CENTER, &[4.0, 0.0, 0.0]);
        // top-left corner of a +x-facing gate: left = +y, up = +z
        close(18..21, &[4.0, 0.75, 0.75]);
        close(27..30, &[4.0, 0.75, -0.75]);
        close(teacher_layout::LAST_ACTION, &a);
        assert!(out.iter().all(|x| x.is_finite()));
        assert_eq!(teacher_layout::LAST_ACTION.end, TEACHER_OBS_DIM);
    }

    #[test]
    fn history_chronology_and_reset() {
        let mut h = FrameHistory::new(3, 2, -1.0);
        assert_eq!((h.len(), h.frames(), h.dim()), (6, 3, 2));
        let mut out = [0.0f32; 6];
        h.write_chronological(&mut out);
        assert_eq!(out, [-1.0; 6]);
        h.push(&[1.0, 1.5]);
        h.write_chronological(&mut out);
        assert_eq!(out, [-1.0, -1.0, -1.0, -1.0, 1.0, 1.5]);
        h.push(&[2.0, 2.5]);
        h.push(&[3.0, 3.5]);
        h.push(&[4.0, 4.5]);
        h.write_chronological(&mut out);
        assert_eq!(out, [2.0, 2.5, 3.0, 3.5, 4.0, 4.5]);
        assert_eq!(h.latest(), &[4.0, 4.5]);
        h.reset();
        h.write_chronological(&mut out);
        assert_eq!(out, [-1.0; 6]);
        h.push(&[7.0, 7.5]);
        h.write_chronological(&mut out);
        assert_eq!(out, [-1.0, -1.0, -1.0, -1.0, 7.0, 7.5]);
    }

    proptest! {
        #[test]
        fn history_matches_a_naive_window(h in 1usize..8, n in 0usize..30) {
            let mut hist = FrameHistory::new(h, 1, 0.0);
            let mut naive = vec![0.0f32; h];
            for i in 0..n {
                let x = i as f32 + 1.0;
                hist.push(&[x]);
                naive.remove(0);
                naive.push(x);
            }
            let mut out = vec![f32::NAN; h];
            hist.write_chronological(&mut out);
            prop_assert_eq!(out, naive);
        }
    }
}
