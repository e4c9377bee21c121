//! PPO update throughput (teacher MLP and TCN student with asymmetric critic) and policy
//! inference latency, on synthetic batches of the real shapes.
//!
//! `cargo bench -p learner --bench ppo`; samples/s = Throughput::Elements / time.
//! Set `RAYON_NUM_THREADS=1` to match how training runs (burn gained nothing from 2 threads).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use learner::{PpoConfig, PpoLearner, RolloutBatch};
use policy::burn::tensor::Device;
use policy::{Activation, ActorConfig, CriticConfig, NetConfig, Policy, TcnConfig};
use sim::Rng;

const PRIV: usize = 34;

/// The default corner student with another TCN layout.
fn student_with(tcn: TcnConfig) -> ActorConfig {
    let mut cfg = ActorConfig::student_corners(tcn.history);
    if let NetConfig::Tcn { tcn: t, .. } = &mut cfg.net {
        *t = tcn;
    }
    cfg
}

fn synthetic_batch(t_len: usize, n_envs: usize, obs_dim: usize, seed: u64) -> RolloutBatch {
    let mut rng = Rng::new(seed);
    let mut u = |lo: f64, hi: f64| rng.range(lo, hi) as f32;
    let n = t_len * n_envs;
    let mut b = RolloutBatch::with_capacity(t_len, n_envs, obs_dim, PRIV, 4);
    b.t_len = t_len;
    b.n_envs = n_envs;
    b.actor_obs = (0..n * obs_dim).map(|_| u(-1.0, 1.0)).collect();
    b.critic_obs = (0..n * PRIV).map(|_| u(-3.0, 3.0)).collect();
    b.actions = (0..n * 4).map(|_| u(-1.0, 1.0)).collect();
    b.logp = (0..n).map(|_| u(-5.0, -3.0)).collect();
    b.rewards = (0..n).map(|_| u(-0.1, 0.3)).collect();
    b.terminated = (0..n).map(|_| u(0.0, 1.0) < 0.002).collect();
    b.truncated = vec![false; n];
    b.last_critic_obs = (0..n_envs * PRIV).map(|_| u(-3.0, 3.0)).collect();
    b
}

fn bench_update(c: &mut Criterion) {
    let device = Device::flex();
    let mut g = c.benchmark_group("ppo_update");
    g.sample_size(10);

    // Teacher: 16384 samples, one epoch, as 4 minibatches of 4096 or 16 of 1024 (the default).
    let batch = synthetic_batch(128, 128, PRIV, 1);
    for (minibatches, threads, act) in [
        (4usize, 1usize, Activation::Tanh),
        (4, 1, Activation::Relu),
        (4, 2, Activation::Relu),
        (16, 1, Activation::Relu),
        (16, 2, Activation::Relu),
    ] {
        let cfg = PpoConfig { epochs: 1, minibatches, threads, ..PpoConfig::default() };
        let mut actor = ActorConfig::teacher(PRIV);
        let mut critic = CriticConfig::privileged(PRIV);
        for net in [&mut actor.net, &mut critic.net] {
            if let NetConfig::Mlp { activation, .. } = net {
                *activation = act;
            }
        }
        let mut ppo = PpoLearner::new(cfg, actor, critic, 128, 1, &device).unwrap();
        g.throughput(Throughput::Elements(batch.len() as u64));
        let mb = batch.len() / minibatches;
        let name = format!("teacher_mlp_{act:?}_16384x1_mb{mb}_t{threads}");
        g.bench_function(name, |bch| bch.iter(|| ppo.update(&batch).unwrap()));
    }

    // Student: TCN over 32 corner frames, asymmetric MLP critic; 2048 samples, 4 × 512. The
    // default (a per-frame layer, then two strided ones) against the paper's all-kernel-3
    // strided stack and the stride-1 dilated stack [1, 2, 4].
    let perframe = ActorConfig::student_corners(32);
    let strided = student_with(TcnConfig::paper_strided(32));
    let dilated = student_with(TcnConfig {
        dilations: vec![1, 2, 4],
        strides: vec![1, 1, 1],
        ..TcnConfig::paper_strided(32)
    });
    let batch = synthetic_batch(32, 64, perframe.obs_dim(), 2);
    for (kind, actor) in [("perframe", &perframe), ("strided", &strided), ("dilated", &dilated)] {
        for threads in [1usize, 2] {
            let cfg = PpoConfig { epochs: 1, minibatches: 4, threads, ..PpoConfig::default() };
            let critic = CriticConfig::privileged(PRIV);
            let mut ppo = PpoLearner::new(cfg, actor.clone(), critic, 64, 2, &device).unwrap();
            g.throughput(Throughput::Elements(batch.len() as u64));
            let name = format!("student_tcn_{kind}_h32_2048x1_mb512_t{threads}");
            g.bench_function(name, |bch| bch.iter(|| ppo.update(&batch).unwrap()));
        }
    }
    g.finish();
}

fn bench_inference(c: &mut Criterion) {
    let device = Device::flex();
    let mut g = c.benchmark_group("inference");
    for (name, cfg, n) in [
        ("teacher_b128", ActorConfig::teacher(PRIV), 128usize),
        ("teacher_b256", ActorConfig::teacher(PRIV), 256),
        ("student_tcn_perframe_h32_b256", ActorConfig::student_corners(32), 256),
        ("student_tcn_strided_h32_b256", student_with(TcnConfig::paper_strided(32)), 256),
    ] {
        let policy = Policy::new(&cfg, 1, &device).unwrap();
        let mut rng = Rng::new(3);
        let obs: Vec<f32> = (0..n * cfg.obs_dim()).map(|_| rng.range(-1.0, 1.0) as f32).collect();
        let mut acts = vec![0.0; n * 4];
        let mut logp = vec![0.0; n];
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(name, |b| {
            b.iter(|| policy.act(&obs, n, Some(&mut rng), &mut acts, &mut logp).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bench_update, bench_inference);
criterion_main!(benches);
