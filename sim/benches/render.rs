//! Renderer throughput: frames/s at the default resolution (96 × 64) for a batch of E = 256
//! environments on SplitS, on 1 and 2 threads. The drones are first flown by the scripted pilot for a
//! few hundred steps so the views are realistic (gates near and far, ground and sky).
//! Run with `cargo bench -p sim --bench render`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sim::{
    BatchScratch, EnvConfig, RenderConfig, RenderScratch, Renderer, ScriptedPilot, VecEnv, render_batch,
};

const ENVS: usize = 256;
const FLIGHT_STEPS: usize = 300;

/// 256 SplitS environments after `FLIGHT_STEPS` steps of the scripted pilot (auto-reset on crashes).
fn flown_envs() -> VecEnv {
    let mut venv = VecEnv::new(&EnvConfig::default(), ENVS, 7).unwrap();
    let pilot = ScriptedPilot::default();
    let mut actions = vec![0.0; ENVS * 4];
    for _ in 0..FLIGHT_STEPS {
        pilot.act_batch(&venv, &mut actions);
        venv.step(&actions);
    }
    venv
}

fn render_frames(c: &mut Criterion) {
    let venv = flown_envs();
    let cfg = RenderConfig::default();
    let renderer = Renderer::new(&cfg, &venv.shared().camera).unwrap();
    let mut out = vec![0u8; ENVS * renderer.frame_len()];
    let mut group = c.benchmark_group("render");
    group.throughput(Throughput::Elements(ENVS as u64));
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let mut scratch = BatchScratch::new();
        group.bench_function(format!("batch_{}x{}_e{ENVS}_t{threads}", cfg.width, cfg.height), |b| {
            b.iter(|| {
                pool.install(|| render_batch(&renderer, black_box(venv.envs()), &mut scratch, &mut out))
            })
        });
    }
    // one frame on the calling thread, without rayon: the per-frame cost itself
    let mut scratch = RenderScratch::new();
    let frame = renderer.frame_len();
    group.bench_function(format!("sequential_{}x{}_e{ENVS}", cfg.width, cfg.height), |b| {
        b.iter(|| {
            for (env, f) in venv.envs().iter().zip(out.chunks_mut(frame)) {
                renderer.render_env(&mut scratch, black_box(env), f);
            }
        })
    });
    // the same frames without gates: the per-pixel sky/ground pass alone
    group.bench_function(format!("sequential_background_only_{}x{}_e{ENVS}", cfg.width, cfg.height), |b| {
        b.iter(|| {
            for (env, f) in venv.envs().iter().zip(out.chunks_mut(frame)) {
                let s = env.state();
                renderer.render(&mut scratch, black_box(&s.position), &s.rotation(), &[], f);
            }
        })
    });
    group.finish();
}

criterion_group!(benches, render_frames);
criterion_main!(benches);
