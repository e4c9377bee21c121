//! Same config and seed → bit-identical trajectories, whatever the thread count.

use sim::{EnvConfig, Rng, VecEnv};

fn trajectory(seed: u64, threads: usize) -> Vec<u64> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let cfg = EnvConfig { student_obs: true, history: 4, ..EnvConfig::default() };
        let mut venv = VecEnv::new(&cfg, 37, seed).unwrap();
        let mut rng = Rng::new(99);
        let mut digest = Vec::new();
        let mut actions = vec![0.0f32; 37 * 4];
        for _ in 0..400 {
            for (i, a) in actions.iter_mut().enumerate() {
                *a = if i % 4 == 0 { -0.2 } else { 0.0 } + rng.range(-0.3, 0.3) as f32;
            }
            venv.step(&actions);
            let h = venv
                .teacher_obs()
                .iter()
                .chain(venv.student_obs())
                .chain(venv.rewards())
                .fold(0u64, |h, x| h.rotate_left(5) ^ x.to_bits() as u64);
            digest.push(h);
        }
        digest
    })
}

#[test]
fn same_seed_same_trajectory_across_thread_counts() {
    let a = trajectory(3, 1);
    let b = trajectory(3, 2);
    let c = trajectory(4, 2);
    assert_eq!(a, b);
    assert_ne!(a, c);
}
