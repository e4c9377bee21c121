//! Network-level tests: shapes, causality, determinism, byte round-trips, the Gaussian head and
//! an overfit run that proves the autodiff + optimiser wiring.

use policy::burn::module::Module;
use policy::burn::optim::{AdamConfig, GradientsParams};
use policy::burn::tensor::{Device, Tensor, TensorData};
use policy::{
    Activation, Actor, ActorConfig, Critic, CriticConfig, DeterministicAction, NetConfig, Policy,
    RunningNorm, TcnConfig, TcnEncoder, gaussian,
};
use sim::Rng;

fn dev() -> Device {
    Device::flex()
}

fn data(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    (0..n).map(|_| rng.range(-1.0, 1.0) as f32).collect()
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

#[test]
fn teacher_and_critic_shapes() {
    let d = dev();
    let mut rng = Rng::new(1);
    let actor = Actor::new(&ActorConfig::teacher(34), &mut rng, &d).unwrap();
    let critic = Critic::new(&CriticConfig::privileged(34), &mut rng, &d).unwrap();
    let x = Tensor::<2>::from_data(TensorData::new(data(5 * 34, 2), [5, 34]), &d);
    let m = actor.mean(x.clone());
    assert_eq!(m.dims(), [5, 4]);
    assert!(to_vec(m).iter().all(|v| v.abs() < 1.0));
    assert_eq!(critic.value(x).dims(), [5]);
    // 34·256 + 256 + 256·256 + 256 + 256·4 + 4 + 4 (log-std).
    assert_eq!(actor.num_params(), 34 * 256 + 256 + 256 * 256 + 256 + 256 * 4 + 4 + 4);
}

#[test]
fn tcn_shapes_for_every_history_length() {
    let d = dev();
    for h in [2usize, 4, 8, 16, 32, 64] {
        let cfg = ActorConfig::student_corners(h);
        let actor = Actor::new(&cfg, &mut Rng::new(3), &d).unwrap();
        let x = Tensor::<2>::from_data(TensorData::new(data(3 * h * 32, 4), [3, h * 32]), &d);
        assert_eq!(actor.mean(x).dims(), [3, 4], "H={h}");
    }
}

/// Changing frame t must not change any conv feature whose newest input frame is before t, and
/// must change the first one that sees t — for the per-frame-first default, the paper's strided
/// stack and a stride-1 dilated one.
#[test]
fn tcn_is_causal_in_time() {
    let d = dev();
    let (h, f) = (16, 32);
    for cfg in [
        TcnConfig::corners(h),
        TcnConfig::paper_strided(h),
        TcnConfig { dilations: vec![1, 2, 4], strides: vec![1, 1, 1], ..TcnConfig::paper_strided(h) },
    ] {
        let enc = TcnEncoder::new(&cfg, &mut Rng::new(5), &d).unwrap();
        let times = enc.output_times();
        let l = times.len();
        assert_eq!(l, *cfg.lengths().last().unwrap());
        assert_eq!(*times.last().unwrap(), h - 1, "the last feature must see the newest frame");
        let base = data(h * f, 6);
        let feats = |x: &[f32]| {
            let t = Tensor::<2>::from_data(TensorData::new(x.to_vec(), [1, h * f]), &d);
            to_vec(enc.conv_features(0, t)) // [1, C, L] row-major
        };
        let f0 = feats(&base);
        let c = cfg.channels;
        for t_changed in [0usize, 7, 15] {
            let mut x = base.clone();
            for v in &mut x[t_changed * f..(t_changed + 1) * f] {
                *v += 0.5;
            }
            let f1 = feats(&x);
            for (j, &tj) in times.iter().enumerate() {
                let differs = (0..c).any(|ch| f0[ch * l + j] != f1[ch * l + j]);
                if tj < t_changed {
                    assert!(!differs, "step {j} (time {tj}) saw the future change at {t_changed}");
                }
            }
            let first = times.iter().position(|&tj| tj >= t_changed).unwrap();
            assert!((0..c).any(|ch| f0[ch * l + first] != f1[ch * l + first]), "frame {t_changed} unseen");
        }
    }
}

#[test]
fn two_stream_tcn_concatenates_embeddings() {
    let d = dev();
    let tcn = TcnConfig { streams: vec![32, 128], ..TcnConfig::corners(8) };
    let enc = TcnEncoder::new(&tcn, &mut Rng::new(1), &d).unwrap();
    let x = Tensor::<2>::from_data(TensorData::new(data(2 * 8 * 160, 1), [2, 8 * 160]), &d);
    assert_eq!(enc.forward(x).dims(), [2, 256]);
}

/// Same seed → same weights, and the same bytes (parameter ids are seeded too).
#[test]
fn same_seed_same_network() {
    let d = dev();
    let cfg = ActorConfig::student_corners(4);
    let obs = data(3 * cfg.obs_dim(), 5);
    let out = |seed| {
        let p = Policy::new(&cfg, seed, &d).unwrap();
        let mut a = vec![0.0; 12];
        p.mean_actions(&obs, 3, &mut a).unwrap();
        a
    };
    assert!(out(9) == out(9), "same seed must give the same network");
    assert!(out(9) != out(10), "different seeds must differ");
    let bytes = |seed| Policy::new(&cfg, seed, &d).unwrap().to_bytes().unwrap();
    assert!(bytes(9) == bytes(9), "same seed must give the same bytes");
}

/// An ensemble's first member is the network a single actor of the same seed gets (so adding
/// members changes no existing run), the others differ, the action mean is the members' mean,
/// and a single actor's file does not mention ensembles at all.
#[test]
fn an_ensemble_averages_its_members() {
    let d = dev();
    let single = ActorConfig::student_corners(4);
    let cfg = ActorConfig { ensemble: 3, ..single.clone() };
    let (one, three) = (Policy::new(&single, 9, &d).unwrap(), Policy::new(&cfg, 9, &d).unwrap());
    assert_eq!((one.actor().ensemble_size(), three.actor().ensemble_size()), (1, 3));
    let obs = data(5 * cfg.obs_dim(), 3);
    let members: Vec<Vec<f32>> = three
        .actor()
        .member_means_and_embeddings(three.input_tensor(&obs, 5).unwrap())
        .into_iter()
        .map(|(m, _)| to_vec(m))
        .collect();
    let mut alone = vec![0.0; 20];
    one.gaussian_means(&obs, 5, &mut alone).unwrap();
    assert_eq!(members[0], alone);
    assert!(members[1] != members[0] && members[2] != members[1]);
    let mut mean = vec![0.0; 20];
    three.gaussian_means(&obs, 5, &mut mean).unwrap();
    for (i, m) in mean.iter().enumerate() {
        let want = (members[0][i] + members[1][i] + members[2][i]) / 3.0;
        assert!((m - want).abs() < 1e-6, "{m} vs {want}");
    }
    let header = |p: &Policy| {
        let b = p.to_bytes().unwrap();
        let n = 12 + u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize;
        String::from_utf8_lossy(&b[12..n]).into_owned()
    };
    assert!(!header(&one).contains("ensemble") && header(&three).contains("\"ensemble\":3"));
    assert!(Policy::new(&ActorConfig { ensemble: 0, ..single }, 9, &d).is_err());
}

#[test]
fn policy_bytes_round_trip() {
    let d = dev();
    let ensemble = ActorConfig { ensemble: 3, ..ActorConfig::student_corners(8) };
    for cfg in [ActorConfig::teacher(34), ActorConfig::student_corners(8), ensemble] {
        let n_obs = cfg.obs_dim();
        let mut norm = RunningNorm::new(n_obs);
        norm.update(&data(10 * n_obs, 7), 10).unwrap();
        let mut rng = Rng::new(2);
        let actor = Actor::new(&cfg, &mut rng, &d).unwrap().with_log_std(&[-0.5, -1.0, 0.0, 0.3]).unwrap();
        let p = Policy::from_parts(cfg.clone(), actor, norm).unwrap();
        let bytes = p.to_bytes().unwrap();
        let q = Policy::from_bytes(&bytes, &d).unwrap();
        assert_eq!(q.config(), &cfg);
        assert_eq!(q.obs_norm(), p.obs_norm());
        assert_eq!(q.log_std(), &[-0.5, -1.0, 0.0, 0.3]);
        let obs = data(6 * n_obs, 8);
        let (mut a1, mut a2) = (vec![0.0; 24], vec![0.0; 24]);
        p.mean_actions(&obs, 6, &mut a1).unwrap();
        q.mean_actions(&obs, 6, &mut a2).unwrap();
        assert_eq!(a1, a2);
        assert!(q.to_bytes().unwrap() == bytes, "re-serialisation is stable");
    }
}

#[test]
fn malformed_bytes_are_errors_not_panics() {
    let d = dev();
    let p = Policy::new(&ActorConfig::teacher(34), 1, &d).unwrap();
    let bytes = p.to_bytes().unwrap();
    assert!(Policy::from_bytes(&bytes[..bytes.len() / 2], &d).is_err());
    assert!(Policy::from_bytes(b"not a policy at all", &d).is_err());
    let mut wrong_magic = bytes.clone();
    wrong_magic[0] ^= 0xff;
    assert!(Policy::from_bytes(&wrong_magic, &d).is_err());
    let mut extra = bytes.clone();
    extra.push(0);
    assert!(Policy::from_bytes(&extra, &d).is_err());
    // A student's weights do not load into a teacher's architecture.
    let s = Policy::new(&ActorConfig::student_corners(4), 1, &d).unwrap();
    let sb = s.to_bytes().unwrap();
    let header_len = 12 + u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
    let s_header_len = 12 + u32::from_le_bytes(sb[8..12].try_into().unwrap()) as usize;
    let mut franken = bytes[..header_len].to_vec();
    franken.extend_from_slice(&sb[s_header_len..]);
    assert!(Policy::from_bytes(&franken, &d).is_err());
}

#[test]
fn gaussian_log_prob_matches_cpu_and_sampling_matches_std() {
    let d = dev();
    let cfg = ActorConfig { init_log_std: -0.7, normalize_obs: false, ..ActorConfig::teacher(6) };
    let p = Policy::new(&cfg, 4, &d).unwrap();
    let n = 4000;
    let obs = vec![0.25f32; n * 6];
    let mut acts = vec![0.0; n * 4];
    let mut logp = vec![0.0; n];
    let mut rng = Rng::new(11);
    p.act(&obs, n, Some(&mut rng), &mut acts, &mut logp).unwrap();
    let mut mean = vec![0.0; 4];
    p.gaussian_means(&obs[..6], 1, &mut mean).unwrap();
    // Empirical std of the exploration noise ≈ exp(-0.7).
    for a in 0..4 {
        let var: f64 = (0..n).map(|i| ((acts[i * 4 + a] - mean[a]) as f64).powi(2)).sum::<f64>() / n as f64;
        assert!((var.sqrt() - (-0.7f64).exp()).abs() < 0.03, "dim {a}: {}", var.sqrt());
    }
    // The tensor log-density agrees with what the sampler reported.
    let t_mean = Tensor::<2>::from_data(TensorData::new(mean.repeat(n), [n, 4]), &d);
    let t_act = Tensor::<2>::from_data(TensorData::new(acts.clone(), [n, 4]), &d);
    let lp = to_vec(gaussian::log_prob(t_mean, p.actor().log_std(), t_act));
    for i in (0..n).step_by(97) {
        assert!((lp[i] - logp[i]).abs() < 1e-4, "{} vs {}", lp[i], logp[i]);
        let cpu = gaussian::log_prob_cpu(&acts[i * 4..i * 4 + 4], &mean, p.log_std());
        assert!((cpu - logp[i]).abs() < 1e-4);
    }
    let ent = to_vec(gaussian::entropy(p.actor().log_std()))[0];
    let want = 4.0 * (0.5 + gaussian::HALF_LN_2PI - 0.7);
    assert!((ent - want).abs() < 1e-5);
    // Deterministic mode returns the deterministic action, with its density.
    let mut det = vec![0.0; 4];
    p.act(&obs[..6], 1, None, &mut det, &mut logp[..1]).unwrap();
    let mut want = vec![0.0; 4];
    p.mean_actions(&obs[..6], 1, &mut want).unwrap();
    assert_eq!(det, want);
    assert!((logp[0] - gaussian::log_prob_cpu(&det, &mean, p.log_std())).abs() < 1e-6);
}

/// A teacher acts at the mean of its clamped Gaussian, a student at the Gaussian's centre; the
/// choice travels with the policy bytes, and files written before it existed read as the centre.
#[test]
fn the_deterministic_action_is_the_configs() {
    let d = dev();
    let obs = data(5 * 34, 12);
    let teacher = Policy::new(&ActorConfig::teacher(34), 2, &d).unwrap();
    assert_eq!(teacher.config().deterministic, DeterministicAction::ExecutedMean);
    assert_eq!(ActorConfig::student_corners(4).deterministic, DeterministicAction::Mean);
    let (mut centre, mut det) = (vec![0.0; 20], vec![0.0; 20]);
    teacher.gaussian_means(&obs, 5, &mut centre).unwrap();
    teacher.mean_actions(&obs, 5, &mut det).unwrap();
    let sigma = teacher.log_std()[0].exp(); // init_log_std 0: σ = 1 on every dim
    for (c, x) in centre.iter().zip(&det) {
        assert_eq!(*x, policy::deterministic::executed_mean(*c, sigma));
    }
    assert!(centre != det, "σ = 1 pulls every action towards 0");
    let loaded = Policy::from_bytes(&teacher.to_bytes().unwrap(), &d).unwrap();
    let mut again = vec![0.0; 20];
    loaded.mean_actions(&obs, 5, &mut again).unwrap();
    assert_eq!(again, det);
    let as_mean = loaded.with_deterministic(DeterministicAction::Mean);
    as_mean.mean_actions(&obs, 5, &mut again).unwrap();
    assert_eq!(again, centre);
    let mut old = serde_json::to_value(ActorConfig::teacher(34)).unwrap();
    old.as_object_mut().unwrap().remove("deterministic");
    let old: ActorConfig = serde_json::from_value(old).unwrap();
    assert_eq!(old.deterministic, DeterministicAction::Mean);
}

/// Blind inputs never reach the network: changing them changes no action, changing a seen input
/// does; the list travels with the policy bytes, files without it read as "none", and an index
/// outside the input is refused.
#[test]
fn blind_inputs_do_not_reach_the_network() {
    let d = dev();
    let cfg = ActorConfig { blind_inputs: vec![30, 31, 32, 33], ..ActorConfig::teacher(34) };
    let p = Policy::from_bytes(&Policy::new(&cfg, 3, &d).unwrap().to_bytes().unwrap(), &d).unwrap();
    assert_eq!(p.config().blind_inputs, vec![30, 31, 32, 33]);
    let obs = data(3 * 34, 5);
    let mut other = obs.clone();
    for row in other.chunks_exact_mut(34) {
        row[30..34].copy_from_slice(&[0.9, -0.7, 0.4, -0.2]);
    }
    let (mut a, mut b) = (vec![0.0; 12], vec![0.0; 12]);
    p.mean_actions(&obs, 3, &mut a).unwrap();
    p.mean_actions(&other, 3, &mut b).unwrap();
    assert_eq!(a, b);
    other[0] += 1.0;
    p.mean_actions(&other, 3, &mut b).unwrap();
    assert_ne!(a[..4], b[..4], "a seen input moves the action");
    let mut old = serde_json::to_value(ActorConfig::teacher(34)).unwrap();
    assert!(old.get("blind_inputs").is_none(), "an empty list is not written");
    old.as_object_mut().unwrap().remove("blind_inputs");
    assert!(serde_json::from_value::<ActorConfig>(old).unwrap().blind_inputs.is_empty());
    let bad = ActorConfig { blind_inputs: vec![34], ..ActorConfig::teacher(34) };
    assert!(bad.validate().unwrap_err().to_string().contains("actor.blind_inputs"));
}

/// A 2×64 MLP must fit a smooth 3-D → 2-D function closely within a few hundred Adam steps:
/// fails if gradients, parameter registration or the optimiser step are not wired.
#[test]
fn mlp_overfits_a_small_regression() {
    let d = dev().autodiff();
    let net_cfg = NetConfig::Mlp { input_dim: 3, hidden: vec![64, 64], activation: Activation::Tanh };
    let mut net = policy::Net::new(&net_cfg, 2, 1.0, &mut Rng::new(1), &d).unwrap();
    let n = 128;
    let xs = data(n * 3, 2);
    let ys: Vec<f32> =
        xs.chunks(3).flat_map(|x| [(x[0] * 2.0).sin() + x[1] * x[2], x[0] - 0.5 * x[2] * x[2]]).collect();
    let x = Tensor::<2>::from_data(TensorData::new(xs, [n, 3]), &d);
    let y = Tensor::<2>::from_data(TensorData::new(ys, [n, 2]), &d);
    let mut opt = AdamConfig::new().init();
    let mse = |net: &policy::Net| to_vec((net.forward(x.clone()) - y.clone()).square().mean())[0];
    let first = mse(&net);
    for _ in 0..400 {
        let loss = (net.forward(x.clone()) - y.clone()).square().mean();
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = opt.step(3e-3, net, grads);
    }
    let last = mse(&net);
    assert!(first > 0.1, "initial loss {first}");
    assert!(last < 2e-3, "loss only went {first} → {last}");
}
