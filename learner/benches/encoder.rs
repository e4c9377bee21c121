//! Frozen image encoder throughput: embeddings/s of the default 96×64 CNN at rollout-sized
//! batches, and the pixel observation's whole per-step cost (render every env + encode).
//!
//! `cargo bench -p learner --bench encoder`; embeddings/s = Throughput::Elements / time.
//! Weights are random: the cost of a forward pass does not depend on their values.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use policy::burn::tensor::Device;
use policy::{EncoderConfig, FrameEncoder, FrozenEncoder};
use sim::{BatchScratch, EnvConfig, RenderConfig, Renderer, Rng, VecEnv, render_batch};

fn bench_encode(c: &mut Criterion) {
    let device = Device::flex();
    let render = RenderConfig::default();
    let enc = FrozenEncoder::random(&EncoderConfig::compact(96, 64), 1, &device).unwrap();
    let mut g = c.benchmark_group("encoder");
    g.sample_size(10);
    let mut rng = Rng::new(2);
    for batch in [64usize, 256] {
        let frames: Vec<u8> = (0..batch * enc.frame_len()).map(|_| (rng.next_u64() & 0xff) as u8).collect();
        let mut out = vec![0.0f32; batch * enc.embed_dim()];
        g.throughput(Throughput::Elements(batch as u64));
        g.bench_function(format!("encode_96x64_b{batch}"), |b| {
            b.iter(|| enc.encode(&frames, batch, &mut out).unwrap())
        });
    }

    // What a pixel rollout pays per step on top of the simulator: render all envs, encode.
    let n = 256;
    let venv = VecEnv::new(&EnvConfig::default(), n, 3).unwrap();
    let renderer = Renderer::new(&render, &venv.shared().camera).unwrap();
    let mut scratch = BatchScratch::new();
    let mut rgb = vec![0u8; n * renderer.frame_len()];
    let mut out = vec![0.0f32; n * enc.embed_dim()];
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("render_only_96x64_e256", |b| {
        b.iter(|| render_batch(&renderer, venv.envs(), &mut scratch, &mut rgb))
    });
    g.bench_function("render_and_encode_96x64_e256", |b| {
        b.iter(|| {
            render_batch(&renderer, venv.envs(), &mut scratch, &mut rgb);
            enc.encode(&rgb, n, &mut out).unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, bench_encode);
criterion_main!(benches);
