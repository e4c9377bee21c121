//! Imitation gradient-step throughput: one Adam step of the corner student (H 32) on a
//! minibatch of 512 windows, the step that dominates Phase II's wall time.
//!
//! `cargo bench -p learner --bench imitation`; samples/s = Throughput::Elements / time.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use learner::imitation::StudentTrainer;
use policy::burn::tensor::Device;
use policy::{ActorConfig, NetConfig, TcnConfig};
use sim::Rng;

const ROWS: usize = 512;

/// The default corner student with the given TCN layout.
fn student_with(tcn: TcnConfig) -> ActorConfig {
    let mut cfg = ActorConfig::student_corners(tcn.history);
    if let NetConfig::Tcn { tcn: t, .. } = &mut cfg.net {
        *t = tcn;
    }
    cfg
}

fn bench_step(c: &mut Criterion) {
    let device = Device::flex();
    let mut g = c.benchmark_group("imitation_step");
    g.sample_size(20);
    g.throughput(Throughput::Elements(ROWS as u64));
    for (kind, tcn) in [("perframe", TcnConfig::corners(32)), ("strided", TcnConfig::paper_strided(32))] {
        let cfg = student_with(tcn);
        let mut rng = Rng::new(7);
        let windows: Vec<f32> = (0..ROWS * cfg.obs_dim()).map(|_| rng.range(-1.0, 1.0) as f32).collect();
        let labels: Vec<f32> = (0..ROWS * cfg.action_dim).map(|_| rng.range(-1.0, 1.0) as f32).collect();
        for threads in [1usize, 2] {
            let mut trainer = StudentTrainer::new(&cfg, 1, &device, threads, 1.0, 0.0).expect("trainer");
            let name = format!("student_tcn_{kind}_h32_mb{ROWS}_t{threads}");
            g.bench_function(name, |b| b.iter(|| trainer.step(&windows, &labels, ROWS, 1e-4).unwrap()));
        }
    }
    g.finish();
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
