//! The student observation's per-step cost on top of the simulator, by `--obs` mode: 256 envs
//! step under a fixed action and the Observer builds every env's frame and H-frame window.
//!
//! `cargo bench -p learner --bench observe`; env steps/s = Throughput::Elements / time. The
//! `sim_only` line is the same step without an Observer, so the difference is the observation's.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use learner::{ActorInput, ObsMode, Observer, StudentObs};
use sim::{EnvConfig, FilterTuning, ImuNoise, RateSource, VecEnv};

const ENVS: usize = 256;

fn bench_observe(c: &mut Criterion) {
    let env = EnvConfig {
        student_obs: true,
        history: 32,
        imu_noise: ImuNoise { gyro: 0.05, gyro_bias: 0.02, ..Default::default() },
        ..EnvConfig::default()
    };
    // a gentle climb with a turn, the same for every env
    let actions: Vec<f32> = (0..ENVS).flat_map(|_| [0.1f32, 0.05, 0.0, 0.1]).collect();
    let mut g = c.benchmark_group("observe");
    g.sample_size(20);
    g.throughput(Throughput::Elements(ENVS as u64));
    let mut venv = VecEnv::new(&env, ENVS, 3).unwrap();
    g.bench_function("sim_only_e256", |b| b.iter(|| venv.step(&actions)));
    let gyro = FilterTuning::default();
    let no_gyro = FilterTuning { rates: RateSource::Model, ..gyro };
    for (name, mode, filter) in [
        ("corners", ObsMode::Corners, gyro),
        ("corners_delta", ObsMode::CornersDelta, gyro),
        ("corners_ekf", ObsMode::CornersEkf, gyro),
        ("corners_ekf_no_gyro", ObsMode::CornersEkf, no_gyro),
    ] {
        let mut venv = VecEnv::new(&env, ENVS, 3).unwrap();
        let input = ActorInput::Student(StudentObs::new(mode, None).unwrap().with_filter(filter));
        let mut o = Observer::new(&input, &venv).unwrap();
        o.begin(&venv).unwrap();
        g.bench_function(format!("{name}_e256"), |b| {
            b.iter(|| {
                venv.step(&actions);
                o.advance(&venv).unwrap();
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_observe);
criterion_main!(benches);
