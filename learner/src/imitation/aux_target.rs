//! The auxiliary odometry target of imitation: while the student learns the teacher's actions,
//! a linear head on its TCN embedding regresses the privileged attitude, velocity and body rates
//! of the newest frame, which the collector knows and the student never sees.
//!
//! Why: the diagnostics in `docs/results.md` ("What the corner student lacks") showed that a
//! corner student handed the attitude as an input nearly flies like the state student, while one
//! that must infer it from u-sorted corners does not. The corners do determine the attitude (four
//! projected corners of a known gate fix the camera pose), but the action loss alone is a weak
//! signal for learning that inversion. The auxiliary loss asks for it directly; the head is
//! dropped after imitation, so the deployed student's input is still corners (or pixels) only.
//!
//! Label layout: a sample's label is the teacher's action (4) followed by [`AUX_DIM`] scaled
//! targets; with the auxiliary loss off the label is the action alone.

use std::ops::Range;

use sim::TEACHER_OBS_DIM;
use sim::observation::teacher_layout;

use crate::error::LearnerError;

/// The slice of the privileged state regressed: the rotation's two columns, v and ω.
pub const AUX_STATE: Range<usize> = teacher_layout::ROTATION.start..teacher_layout::BODY_RATES.end;

/// Width of the auxiliary target.
pub const AUX_DIM: usize = AUX_STATE.end - AUX_STATE.start;

/// Fixed scales that bring each part near unit size (rotation columns are unit vectors already;
/// racing speeds reach ≈ 15 m/s, body rates the 10 rad/s command limit). Fixed rather than fitted,
/// so a round's targets never depend on what else is in the dataset.
const VELOCITY_SCALE: f32 = 0.1;
const RATE_SCALE: f32 = 0.2;

/// The one rule for combining the auxiliary loss with an ensemble student: the head reads one
/// TCN embedding, and which member's would be arbitrary, so `aux_weight > 0` needs one network.
pub fn check_ensemble(ensemble: usize, aux_weight: f32) -> Result<(), LearnerError> {
    if ensemble > 1 && aux_weight > 0.0 {
        return Err(LearnerError::Config {
            key: "il.aux_weight",
            reason: "the auxiliary odometry loss reads one TCN embedding; it needs student.ensemble = 1"
                .into(),
        });
    }
    Ok(())
}

/// Floats per stored label: the action (4), then the targets when the auxiliary loss is on.
pub fn label_dim(aux: bool) -> usize {
    4 + if aux { AUX_DIM } else { 0 }
}

fn scale_of(state_index: usize) -> f32 {
    if teacher_layout::VELOCITY.contains(&state_index) {
        VELOCITY_SCALE
    } else if teacher_layout::BODY_RATES.contains(&state_index) {
        RATE_SCALE
    } else {
        1.0
    }
}

/// Interleaves `actions` (E × 4) with the scaled auxiliary targets of `teacher_obs`
/// (E × [`TEACHER_OBS_DIM`]) into `out` (E × (4 + [`AUX_DIM`])).
///
/// # Panics
/// If the slices' lengths disagree.
pub fn write_labels(actions: &[f32], teacher_obs: &[f32], out: &mut [f32]) {
    let n = actions.len() / 4;
    assert_eq!(teacher_obs.len(), n * TEACHER_OBS_DIM, "privileged state rows");
    assert_eq!(out.len(), n * label_dim(true), "label buffer length");
    for ((dst, a), s) in out
        .chunks_exact_mut(label_dim(true))
        .zip(actions.chunks_exact(4))
        .zip(teacher_obs.chunks_exact(TEACHER_OBS_DIM))
    {
        dst[..4].copy_from_slice(a);
        for (k, i) in AUX_STATE.enumerate() {
            dst[4 + k] = s[i] * scale_of(i);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_are_the_action_then_the_scaled_odometry() {
        let actions = [0.1, 0.2, 0.3, 0.4, -0.1, -0.2, -0.3, -0.4];
        let state: Vec<f32> = (0..2 * TEACHER_OBS_DIM).map(|i| i as f32).collect();
        let mut out = vec![0.0; 2 * (4 + AUX_DIM)];
        write_labels(&actions, &state, &mut out);
        assert_eq!(AUX_DIM, 12);
        let second = &out[4 + AUX_DIM..];
        assert_eq!(&second[..4], &actions[4..]);
        let s = &state[TEACHER_OBS_DIM..];
        assert_eq!(second[4], s[teacher_layout::ROTATION.start], "rotation unscaled");
        assert_eq!(second[4 + 6], s[teacher_layout::VELOCITY.start] * 0.1);
        assert_eq!(second[4 + 11], s[teacher_layout::BODY_RATES.end - 1] * 0.2);
    }
}
