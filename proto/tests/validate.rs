//! Wire → domain conversion and validation: valid batches round-trip unchanged, every kind of bad
//! batch is refused with the right reason and a message that names the field.

use proptest::prelude::*;
use proto::fixtures::{labelled_student_batch, student_batch, teacher_batch};
use proto::{BatchData, BatchError, BatchLimits, CriticInput, Message, RejectReason, ValidatedBatch, v1};

fn wire(b: BatchData) -> v1::TransitionBatch {
    v1::TransitionBatch::from(b)
}

fn check(msg: v1::TransitionBatch) -> Result<ValidatedBatch, BatchError> {
    ValidatedBatch::from_wire(msg, &BatchLimits::default())
}

fn reject(msg: v1::TransitionBatch) -> BatchError {
    check(msg).expect_err("batch should be rejected")
}

#[test]
fn valid_batches_round_trip_through_the_encoding() {
    for b in [teacher_batch(64, 8, 1), student_batch(32, 4, 32, 2), labelled_student_batch(16, 3, 8, 3)] {
        let bytes = wire(b.clone()).encode_to_vec();
        let decoded = v1::TransitionBatch::decode(bytes.as_slice()).unwrap();
        let v = check(decoded).unwrap();
        assert_eq!(v.into_data(), b);
    }
}

#[test]
fn the_critic_sees_obs_in_state_mode_without_a_second_copy() {
    let b = teacher_batch(8, 2, 4);
    let m = wire(b.clone());
    assert!(m.privileged_obs.is_empty());
    let v = check(m).unwrap();
    assert_eq!(v.critic_obs(), b.obs.as_slice());
    assert_eq!(v.critic_dim(), 34);
}

#[test]
fn missing_tag_and_unspecified_enums_are_invalid_fields() {
    let mut m = wire(teacher_batch(4, 2, 5));
    m.tag = None;
    let e = reject(m);
    assert_eq!(e.reason(), RejectReason::InvalidField);
    assert!(e.to_string().contains("`tag`"), "{e}");

    let mut m = wire(teacher_batch(4, 2, 5));
    m.tag.as_mut().unwrap().phase = 0;
    assert!(reject(m).to_string().contains("tag.phase"));

    let mut m = wire(teacher_batch(4, 2, 5));
    m.obs_mode = 99;
    let e = reject(m);
    assert_eq!(e.reason(), RejectReason::InvalidField);
    assert!(e.to_string().contains("obs_mode"), "{e}");
}

#[test]
fn wrong_lengths_name_the_field_and_the_rule() {
    let mut m = wire(teacher_batch(4, 2, 6));
    m.obs.pop();
    let e = reject(m);
    assert_eq!(e.reason(), RejectReason::Shape);
    assert_eq!(e.to_string(), "`obs` has 271 values, expected 272 = T·E·obs_dim (4·2·34)");

    let mut m = wire(student_batch(4, 2, 8, 6));
    m.history_context.truncate(10);
    assert!(matches!(reject(m), BatchError::Length { field: "history_context", .. }));

    let mut m = wire(student_batch(4, 2, 8, 6));
    m.last_critic_obs.clear();
    assert!(matches!(reject(m), BatchError::Length { field: "last_critic_obs", .. }));

    let mut m = wire(teacher_batch(4, 2, 6));
    m.tag.as_mut().unwrap().env_seeds.push(7);
    assert!(matches!(reject(m), BatchError::Length { field: "env_seeds", .. }));

    let mut m = wire(labelled_student_batch(4, 2, 8, 6));
    m.teacher_actions.pop();
    assert!(matches!(reject(m), BatchError::Length { field: "teacher_actions", .. }));
}

#[test]
fn dims_and_indices_out_of_range_are_shape_errors() {
    let mut m = wire(teacher_batch(4, 2, 7));
    m.steps = 0;
    assert!(matches!(reject(m), BatchError::Range { field: "steps", .. }));

    let mut m = wire(teacher_batch(4, 2, 7));
    m.obs_dim = u32::MAX;
    assert!(matches!(reject(m), BatchError::Range { field: "obs_dim", .. }));

    let mut m = wire(student_batch(4, 2, 8, 7));
    m.history_len = 0;
    assert!(matches!(reject(m), BatchError::Range { field: "history_len", .. }));

    let mut m = wire(teacher_batch(4, 2, 7));
    m.history_len = 4;
    assert!(matches!(reject(m), BatchError::Range { field: "history_len", .. }));

    // Index 0 is not a truncated step.
    let mut m = wire(teacher_batch(60, 2, 7));
    m.final_index = vec![0];
    assert!(matches!(reject(m), BatchError::Range { field: "final_index", .. }));

    let mut m = wire(teacher_batch(4, 2, 7));
    m.episodes.push(v1::EpisodeSummary { env: 2, ..Default::default() });
    assert!(matches!(reject(m), BatchError::Range { field: "episodes.env", .. }));
}

#[test]
fn a_frame_critic_and_finals_without_a_critic_are_invalid() {
    let mut b = student_batch(4, 2, 8, 8);
    b.critic_input = CriticInput::Obs;
    b.privileged_obs.clear();
    let e = reject(wire(b));
    assert!(matches!(e, BatchError::InvalidField { field: "critic_input", .. }), "{e}");

    let mut m = wire(labelled_student_batch(60, 2, 8, 8));
    let i = m.truncated.iter().position(|&t| t).unwrap() as u32;
    m.final_index = vec![i];
    assert!(matches!(reject(m), BatchError::InvalidField { field: "final_index", .. }));
}

#[test]
fn non_finite_floats_are_found_in_every_array_with_their_step_and_env() {
    let mut m = wire(teacher_batch(4, 3, 9));
    // step 2, env 1, component 5
    m.obs[(2 * 3 + 1) * 34 + 5] = f32::NAN;
    let e = reject(m);
    assert_eq!(e.reason(), RejectReason::NonFinite);
    assert!(e.to_string().contains("`obs`[243] is NaN (step 2, env 1)"), "{e}");

    let mut m = wire(student_batch(4, 3, 8, 9));
    m.privileged_obs[40] = f32::INFINITY;
    assert!(matches!(reject(m), BatchError::NonFinite { field: "privileged_obs", index: 40, .. }));

    let mut m = wire(student_batch(4, 3, 8, 9));
    m.history_context[3] = f32::NEG_INFINITY;
    assert!(matches!(reject(m), BatchError::NonFinite { field: "history_context", .. }));

    for field in ["actions", "log_probs", "rewards", "last_critic_obs"] {
        let mut m = wire(teacher_batch(4, 3, 9));
        let v = match field {
            "actions" => &mut m.actions,
            "log_probs" => &mut m.log_probs,
            "rewards" => &mut m.rewards,
            _ => &mut m.last_critic_obs,
        };
        let last = v.len() - 1;
        v[last] = f32::NAN;
        assert!(matches!(reject(m), BatchError::NonFinite { field: f, .. } if f == field), "{field}");
    }

    let mut m = wire(teacher_batch(4, 3, 9));
    m.episodes.push(v1::EpisodeSummary { env: 0, episode_return: f64::NAN, ..Default::default() });
    assert_eq!(reject(m).reason(), RejectReason::NonFinite);
}

#[test]
fn size_limits_are_enforced_before_the_arrays_are_touched() {
    let limits = BatchLimits { max_samples: 100, ..BatchLimits::default() };
    let e = ValidatedBatch::from_wire(wire(teacher_batch(20, 6, 10)), &limits).unwrap_err();
    assert_eq!(e.reason(), RejectReason::TooLarge);
    assert_eq!(e.to_string(), "batch has 120 samples (T 20 × E 6); the limit is 100");

    let limits = BatchLimits { max_bytes: 10_000, ..BatchLimits::default() };
    let e = ValidatedBatch::from_wire(wire(teacher_batch(20, 6, 10)), &limits).unwrap_err();
    assert!(matches!(e, BatchError::TooManyBytes { limit: 10_000, .. }), "{e}");

    // A header claiming an absurd T × E cannot overflow anything.
    let mut m = wire(teacher_batch(1, 1, 10));
    m.steps = u32::MAX;
    m.envs = u32::MAX;
    assert_eq!(reject(m).reason(), RejectReason::TooLarge);
}

#[test]
fn errors_become_invalid_argument() {
    let mut m = wire(teacher_batch(4, 2, 11));
    m.rewards[0] = f32::NAN;
    let status = tonic::Status::from(reject(m));
    assert_eq!(status.code(), tonic::Code::InvalidArgument);
    assert!(status.message().contains("`rewards`[0] is NaN"), "{}", status.message());
}

#[test]
fn reasons_map_one_to_one_onto_the_wire_enum() {
    let mut seen = std::collections::HashSet::new();
    for r in RejectReason::ALL {
        let w = v1::RejectReason::from(r);
        assert_ne!(w, v1::RejectReason::Unspecified);
        assert!(seen.insert(w), "{r} maps to a wire reason twice");
        assert!(w.as_str_name().to_ascii_lowercase().ends_with(r.as_str()), "{r} vs {}", w.as_str_name());
    }
}

/// Which float array of a student batch to corrupt.
fn float_field(m: &mut v1::TransitionBatch, which: usize) -> (&'static str, &mut Vec<f32>) {
    match which % 7 {
        0 => ("obs", &mut m.obs),
        1 => ("history_context", &mut m.history_context),
        2 => ("privileged_obs", &mut m.privileged_obs),
        3 => ("actions", &mut m.actions),
        4 => ("log_probs", &mut m.log_probs),
        5 => ("rewards", &mut m.rewards),
        _ => ("last_critic_obs", &mut m.last_critic_obs),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn any_single_non_finite_float_is_caught(
        t in 1usize..12, e in 1usize..6, h in 2usize..10, which in 0usize..7, at in any::<prop::sample::Index>(),
        bad in prop::sample::select(vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY]),
    ) {
        let mut m = wire(student_batch(t, e, h, 12));
        let (name, v) = float_field(&mut m, which);
        let i = at.index(v.len());
        v[i] = bad;
        let err = reject(m);
        prop_assert!(matches!(err, BatchError::NonFinite { field, index, .. } if field == name && index == i), "{}", err);
    }

    #[test]
    fn any_array_one_short_or_long_is_a_shape_error(
        t in 1usize..12, e in 1usize..6, which in 0usize..7, longer in any::<bool>(),
    ) {
        let mut m = wire(student_batch(t, e, 4, 13));
        let (name, v) = float_field(&mut m, which);
        if longer { v.push(0.0) } else { v.pop(); }
        let err = reject(m);
        prop_assert!(matches!(err, BatchError::Length { field, .. } if field == name), "{}", err);
    }
}
