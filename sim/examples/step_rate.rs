//! Steps a VecEnv (SplitS, corner observations, E = 256 near-hover envs) on a local rayon pool and
//! prints the rate. Without criterion's machinery it is small enough to run under
//! `valgrind --tool=callgrind` or `perf stat`, which count work independently of the machine's load:
//!
//! `cargo run --release -p sim --example step_rate -- [steps] [threads] [state_only]`

use std::time::Instant;

use sim::{EnvConfig, Rng, VecEnv};

fn main() {
    let mut args = std::env::args().skip(1);
    let steps: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(2000);
    let threads: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(1);
    let student = args.next().as_deref() != Some("state_only");
    const ENVS: usize = 256;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("rayon pool");
    let cfg = EnvConfig { student_obs: student, ..EnvConfig::default() };
    let mut venv = VecEnv::new(&cfg, ENVS, 1).expect("default config is valid").frames_only();
    let mut rng = Rng::new(5);
    let actions: Vec<f32> =
        (0..ENVS * 4).map(|i| if i % 4 == 0 { -0.26 } else { 0.0 } + rng.range(-0.05, 0.05) as f32).collect();
    let t = Instant::now();
    pool.install(|| {
        for _ in 0..steps {
            venv.step(&actions);
        }
    });
    let s = t.elapsed().as_secs_f64();
    let n = (steps * ENVS) as f64;
    println!(
        "{steps} x {ENVS} env steps on {threads} thread(s): {:.0} steps/s ({:.1} ns/step)",
        n / s,
        s / n * 1e9
    );
}
