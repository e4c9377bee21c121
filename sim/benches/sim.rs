//! Simulator throughput: vectorised env steps/s with corner observations (E = 256, 1 and 2 threads),
//! RK4 sub-steps/s on one core, and the on-board state estimator's steps/s. Run with
//! `cargo bench -p sim`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector3;
use sim::batch::{LANES, LaneCommand, LaneState, LaneVehicle};
use sim::controller::motor_command;
use sim::dynamics::rk4_step;
use sim::{
    AeroModel, Command, Env, EnvConfig, EnvShared, Estimator, FilterTuning, QuadState, RateSource, Rng,
    Track, VecEnv, Vehicle, VehicleParams,
};

const ENVS: usize = 256;

/// Actions near hover with some noise, so episodes last a while and resets are exercised too.
fn action_table(n: usize) -> Vec<f32> {
    let mut rng = Rng::new(5);
    (0..n * 4).map(|i| if i % 4 == 0 { -0.26 } else { 0.0 } + rng.range(-0.05, 0.05) as f32).collect()
}

fn vec_env_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("vec_env");
    group.throughput(Throughput::Elements(ENVS as u64));
    for (label, student, history_copy) in
        [("corners", true, false), ("corners_h32_history_copy", true, true), ("state_only", false, false)]
    {
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let cfg = EnvConfig { student_obs: student, ..EnvConfig::default() };
            let mut venv = VecEnv::new(&cfg, ENVS, 1).unwrap();
            if !history_copy {
                venv = venv.frames_only();
            }
            let actions = action_table(ENVS);
            group.bench_function(format!("step_{label}_e{ENVS}_t{threads}"), |b| {
                b.iter(|| pool.install(|| venv.step(black_box(&actions))))
            });
        }
    }
    group.finish();
}

fn rk4_substeps(c: &mut Criterion) {
    let v = Vehicle::new(VehicleParams::default()).unwrap();
    let mut group = c.benchmark_group("dynamics");
    group.throughput(Throughput::Elements(1));
    for (label, aero) in
        [("nominal", AeroModel::Nominal), ("realistic", AeroModel::Realistic(Default::default()))]
    {
        let mut s = QuadState::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.0, v.hover_motor_speeds());
        let cmd = Command { collective: 9.81, body_rates: Vector3::new(0.1, -0.1, 0.05) };
        group.bench_function(format!("controller_plus_rk4_substep_{label}"), |b| {
            b.iter(|| {
                let m = motor_command(&v, &s, &cmd);
                s = rk4_step(&v, &aero, black_box(&s), &m, 1.0 / 540.0);
                if s.position.z < 0.0 {
                    s.position.z = 2.0;
                }
            })
        });
    }
    group.finish();
}

/// One 60 Hz control step (9 controller + RK4 sub-steps) per environment: the scalar path against
/// the batched one ([`sim::batch::LANES`] environments at once).
fn control_steps(c: &mut Criterion) {
    let v = Vehicle::new(VehicleParams::default()).unwrap();
    let aero = AeroModel::Nominal;
    let cmd = Command { collective: 9.81, body_rates: Vector3::new(0.1, -0.1, 0.05) };
    let s0 = QuadState::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.0, v.hover_motor_speeds());
    let mut group = c.benchmark_group("control_step");
    group.throughput(Throughput::Elements(1));
    group.bench_function("scalar", |b| {
        let mut s = s0;
        b.iter(|| {
            s = sim::controller::step(&v, &aero, black_box(&s), &cmd, 1.0 / 60.0, 9);
            if s.position.z < 0.0 {
                s = s0;
            }
        })
    });
    let (mut ls, mut lv, mut lc) = (LaneState::default(), LaneVehicle::default(), LaneCommand::default());
    for l in 0..LANES {
        ls.set(l, &s0);
        lv.set(l, &v);
        lc.set(l, &cmd);
    }
    group.throughput(Throughput::Elements(LANES as u64));
    group.bench_function(format!("batch_{LANES}_lanes"), |b| {
        b.iter(|| {
            sim::batch::step(&lv, &aero, black_box(&mut ls), &lc, 1.0 / 60.0, 9);
            if ls.position[2].0[0] < 0.0 {
                for l in 0..LANES {
                    ls.set(l, &s0);
                }
            }
        })
    });
    group.finish();
}

/// One step of the on-board filter behind `--obs corners-ekf` (predict, then correct with the
/// noisy corner frame at SplitS's start: about a gate's worth of detections).
fn estimator_steps(c: &mut Criterion) {
    let cfg = EnvConfig { student_obs: true, history: 1, ..EnvConfig::default() };
    let shared = EnvShared::new(&cfg, Track::builtin("splits").unwrap()).unwrap();
    let env = Env::new(&shared, 0, 3);
    let mut frame = vec![0.0f32; cfg.corner_dim()];
    env.write_corner_frame(&mut frame);
    let mut filter = Estimator::new(&shared, FilterTuning::default());
    let hover = [-0.26f32, 0.0, 0.0, 0.0];
    let mut group = c.benchmark_group("estimator");
    group.throughput(Throughput::Elements(1));
    group.bench_function("predict_and_update", |b| {
        b.iter(|| {
            filter.reset(&shared);
            filter.predict(&shared.vehicle, &hover, &Vector3::zeros(), shared.dt);
            black_box(filter.update(&shared.camera, &shared.track.gates, black_box(&frame)))
        })
    });
    // without a gyro: the nominal vehicle predicts the rates (and, by finite differences, their
    // sensitivity), so the prediction is four control steps of the model
    let no_gyro = FilterTuning { rates: RateSource::Model, ..FilterTuning::default() };
    let mut filter = Estimator::new(&shared, no_gyro);
    group.bench_function("predict_model_and_update", |b| {
        b.iter(|| {
            filter.reset(&shared);
            filter.predict_model(&shared.vehicle, &hover, shared.dt, shared.substeps);
            black_box(filter.update(&shared.camera, &shared.track.gates, black_box(&frame)))
        })
    });
    group.finish();
}

criterion_group!(benches, vec_env_steps, rk4_substeps, control_steps, estimator_steps);
criterion_main!(benches);
