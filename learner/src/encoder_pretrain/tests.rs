use super::*;

fn tiny_render() -> RenderConfig {
    RenderConfig { width: 32, height: 24, ..RenderConfig::default() }
}

fn tiny(frames: usize, steps: usize) -> PretrainConfig {
    PretrainConfig {
        frames,
        heldout: 64,
        steps,
        batch: 32,
        lr: 2e-3,
        head_hidden: 32,
        eval_every: steps,
        channels: vec![16, 16, 16],
        kernels: vec![1, 3, 3],
        strides: vec![1, 2, 2],
        embed: 32,
        views: ViewSampling { num_envs: 16, ..ViewSampling::default() },
        ..PretrainConfig::default()
    }
}

/// A level drone on a gate's axis, 5 m before it and facing it: the target puts the gate 0.5
/// ahead (the pose is in tens of metres) along the body's x axis with its normal there too, up
/// along body z, and the four corners where the camera sees a gate straight ahead: the top pair
/// and the bottom pair mirrored about the image's centre column, left of it the corners on the
/// gate's +y side, the top pair above the bottom one.
#[test]
fn the_target_of_a_view_straight_at_a_gate() {
    let track = Track::builtin("splits").unwrap();
    let camera = sim::Camera::new(&sim::CameraConfig::default()).unwrap();
    let gate = &track.gates[0];
    let position = gate.center - 5.0 * gate.normal();
    let state = sim::QuadState::at_rest(position, gate.yaw, nalgebra::Vector4::zeros());
    let mut t = vec![0.0; 8 + 6 + 3];
    write_targets(&camera, &state, &track.gates, 0, 1, true, &mut t);
    let near = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5);
    assert!(near(&t[8..], &[0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]), "{t:?}");
    let (tl, tr, br, bl) = (&t[0..2], &t[2..4], &t[4..6], &t[6..8]);
    assert!(t[..8].iter().all(|v| (0.0..=1.0).contains(v)), "the whole opening is in view: {t:?}");
    for (left, right) in [(tl, tr), (bl, br)] {
        assert!((left[0] + right[0] - 1.0).abs() < 1e-5 && left[0] < 0.5, "{left:?} {right:?}");
        assert!((left[1] - right[1]).abs() < 1e-5, "{left:?} {right:?}");
    }
    assert!(tl[1] < bl[1], "image v grows downward: {t:?}");
}

/// Targets are in range, and the dataset is the same for any thread count.
#[test]
fn targets_are_in_range_and_frames_are_deterministic() {
    let env = EnvConfig::default();
    let track = Track::builtin("splits").unwrap();
    let views = ViewSampling { num_envs: 4, ..ViewSampling::default() };
    let a = render_frames(&env, &track, &tiny_render(), &views, 10, 3, 1).unwrap();
    let b = render_frames(&env, &track, &tiny_render(), &views, 10, 3, 2).unwrap();
    assert_eq!(a, b, "thread count must not change the data");
    assert_eq!((a.len(), a.target_dim, a.frame_len), (10, 25, 32 * 24 * 3));
    for i in 0..a.len() {
        let t = a.target(i);
        assert!(t[..16].iter().all(|v| *v == -1.0 || (0.0..=1.0).contains(v)), "{t:?}");
        let (n, up) = (&t[19..22], &t[22..25]);
        assert!((n.iter().map(|x| x * x).sum::<f32>() - 1.0).abs() < 1e-4, "unit gate normal");
        assert!((up.iter().map(|x| x * x).sum::<f32>() - 1.0).abs() < 1e-4, "unit up vector");
        // The scripted pilot flies upright: up points mostly along the body's z axis.
        assert!(up[2] > 0.3, "{up:?}");
    }
    let no_up = ViewSampling { up_target: false, ..views.clone() };
    let d = render_frames(&env, &track, &tiny_render(), &no_up, 10, 3, 1).unwrap();
    assert_eq!(d.target_dim, 22);
    assert_eq!(d.frames, a.frames, "the target choice does not change the views");
    for i in 0..a.len() {
        assert_eq!(d.target(i), &a.target(i)[..22]);
    }
    // Without the extra rotation the views are the pilot's own attitudes: other frames, and the
    // up direction strays less from the body's z axis.
    let level = ViewSampling { attitude_jitter: 0.0, ..views.clone() };
    let e = render_frames(&env, &track, &tiny_render(), &level, 10, 3, 1).unwrap();
    assert_ne!(e.frames, a.frames);
    let tilt = |s: &FrameSet| (0..s.len()).map(|i| 1.0 - s.target(i)[24] as f64).sum::<f64>();
    assert!(tilt(&e) < tilt(&a), "{} vs {}", tilt(&e), tilt(&a));
    // At the start the first gate is ahead: some of its corners are visible in most frames.
    assert!((0..4).any(|i| a.target(i)[..8].iter().any(|v| *v >= 0.0)));
    let c = render_frames(&env, &track, &tiny_render(), &views, 10, 4, 1).unwrap();
    assert_ne!(a.frames, c.frames, "another seed gives other views");
}

/// On a few hundred frames the held-out loss falls well below both its starting point and the
/// predict-the-mean baseline: the encoder learns where the gates are.
#[test]
fn pretraining_loss_falls_on_a_small_dataset() {
    let env = EnvConfig::default();
    let track = Track::builtin("splits").unwrap();
    let cfg = tiny(384, 150);
    let out = pretrain(&cfg, &env, &track, &tiny_render(), 5, &Device::flex(), |_| {}).unwrap();
    let c = &out.report.curve;
    let (first, last) = (c[0], c[c.len() - 1]);
    assert_eq!((first.step, last.step), (0, 150));
    assert!(last.train < 0.6 * first.train, "{c:?}");
    assert!(last.heldout < 0.8 * first.heldout, "{c:?}");
    assert!(last.heldout < out.report.heldout_baseline, "{c:?} vs {}", out.report.heldout_baseline);
    let groups: Vec<&str> = out.report.heldout_groups.iter().map(|g| g.name.as_str()).collect();
    assert_eq!(groups, ["corners", "gate_pose", "up"]);
    // The parts, weighted by their widths (16, 6, 3 floats), add up to the total.
    let total: f64 = out.report.heldout_groups.iter().zip([16.0, 6.0, 3.0]).map(|(g, w)| g.heldout * w).sum();
    assert!((total / 25.0 - last.heldout).abs() < 1e-6 * last.heldout.max(1.0), "{total} vs {last:?}");
    // The frozen encoder is what the artifact holds, at the render resolution.
    let bytes = out.encoder.to_bytes().unwrap();
    let back = FrozenEncoder::from_bytes_for(&bytes, &Device::flex(), 32, 24).unwrap();
    assert_eq!(back.config(), out.encoder.config());
}

#[test]
fn bad_configs_name_their_key() {
    let r = tiny_render();
    let key = |c: PretrainConfig| match c.validate(&r) {
        Err(LearnerError::Config { key, .. }) => key,
        other => panic!("{other:?}"),
    };
    assert_eq!(key(PretrainConfig { batch: 0, ..tiny(8, 1) }), "pretrain.batch");
    let mut c = tiny(8, 1);
    c.views.gates_ahead = 0;
    assert_eq!(key(c), "pretrain.views.gates_ahead");
    let mut c = tiny(8, 1);
    c.views.attitude_jitter = f64::NAN;
    assert_eq!(key(c), "pretrain.views.attitude_jitter");
    assert_eq!(key(PretrainConfig { kernels: vec![1, 4, 3], ..tiny(8, 1) }), "encoder.kernels");
    assert_eq!(key(PretrainConfig { patch: 5, ..tiny(8, 1) }), "encoder.patch");
}
