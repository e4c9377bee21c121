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

#[test]
fn targets_match_the_camera_and_frames_are_deterministic() {
    let env = EnvConfig::default();
    let track = Track::builtin("splits").unwrap();
    let views = ViewSampling { num_envs: 4, ..ViewSampling::default() };
    let a = render_frames(&env, &track, &tiny_render(), &views, 10, 3, 1).unwrap();
    let b = render_frames(&env, &track, &tiny_render(), &views, 10, 3, 2).unwrap();
    assert_eq!(a, b, "thread count must not change the data");
    assert_eq!((a.len(), a.target_dim, a.frame_len), (10, 22, 32 * 24 * 3));
    for i in 0..a.len() {
        let t = a.target(i);
        assert!(t[..16].iter().all(|v| *v == -1.0 || (0.0..=1.0).contains(v)), "{t:?}");
        let n = &t[19..22];
        assert!((n.iter().map(|x| x * x).sum::<f32>() - 1.0).abs() < 1e-4, "unit gate normal");
    }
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
    assert_eq!(key(PretrainConfig { kernels: vec![1, 4, 3], ..tiny(8, 1) }), "encoder.kernels");
    assert_eq!(key(PretrainConfig { patch: 5, ..tiny(8, 1) }), "encoder.patch");
}
