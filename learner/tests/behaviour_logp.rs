//! PPO's importance ratio must start at 1: the log-probabilities a rollout records (the actors'
//! inference path, `Policy::act`) are the ones the update recomputes with burn's autodiff
//! networks for the same parameters. A mismatch in the input path (normalisation, the order of a
//! student's history window) or in the Gaussian would make every update clip from its first
//! minibatch; at the fine-tuning σ of 0.01 a difference of 1e-3 in the mean is already a log-ratio
//! of ≈ 0.1, twice Algorithm 1's starting clip range.

use learner::{
    ActorInput, PpoConfig, PpoLearner, RolloutBatch, RolloutSource, StudentObs, UpdateStats, VecEnvSource,
};
use policy::burn::tensor::Device;
use policy::{ActorConfig, CriticConfig};
use sim::{EnvConfig, TEACHER_OBS_DIM, VecEnv};

const ENVS: usize = 8;
const STEPS: usize = 48;
/// Phase III's starting action std (σ ≈ 0.01), where the ratio is most sensitive to the mean.
const LOG_STD: f32 = -4.6;
const CLIP: f32 = 0.05;

/// One real rollout of a freshly initialised actor (after a normaliser warm-up rollout, so the
/// inputs are normalised with non-trivial statistics), then one update at learning rate `lr`.
fn update_after_rollout(actor: ActorConfig, input: ActorInput, env: EnvConfig, lr: f64) -> UpdateStats {
    let device = Device::flex();
    let venv = VecEnv::new(&env, ENVS, 11).unwrap();
    let mut src = VecEnvSource::new(venv, STEPS, input, 11).unwrap();
    let spec = src.spec();
    let mut batch =
        RolloutBatch::with_capacity(spec.t_len, spec.n_envs, spec.actor_obs_dim, spec.critic_obs_dim, 4);
    let ppo = PpoConfig { epochs: 2, minibatches: 2, threads: 1, ..PpoConfig::default() };
    let critic = CriticConfig::privileged(TEACHER_OBS_DIM);
    let mut learner = PpoLearner::new(ppo, actor, critic, ENVS, 11, &device).unwrap();
    learner.set_log_std(&[LOG_STD; 4]).unwrap();
    src.set_policy(&learner.policy().unwrap(), 0).unwrap();
    src.next_rollout(&mut batch).unwrap();
    learner.update_normalizers(&batch).unwrap();
    src.set_policy(&learner.policy().unwrap(), 0).unwrap();
    src.next_rollout(&mut batch).unwrap();
    learner.hyper.lr_actor = lr;
    learner.hyper.lr_critic = lr;
    learner.hyper.clip = CLIP;
    learner.hyper.train_actor = true;
    learner.update(&batch).unwrap()
}

fn student_env(history: usize) -> EnvConfig {
    EnvConfig { student_obs: true, history, ..EnvConfig::default() }
}

fn assert_ratio_is_one(name: &str, u: &UpdateStats) {
    assert!(u.approx_kl.abs() < 1e-6, "{name}: approx KL {} at unchanged parameters", u.approx_kl);
    assert_eq!(u.clip_frac, 0.0, "{name}: {} of the ratios clipped at unchanged parameters", u.clip_frac);
}

#[test]
fn teacher_rollout_log_probs_are_the_updates() {
    let u = update_after_rollout(
        ActorConfig::teacher(TEACHER_OBS_DIM),
        ActorInput::Teacher,
        EnvConfig::default(),
        0.0,
    );
    assert_ratio_is_one("teacher", &u);
}

#[test]
fn corner_student_rollout_log_probs_are_the_updates() {
    let h = 8;
    let actor = ActorConfig::student_corners(h);
    let u = update_after_rollout(actor, ActorInput::Student(StudentObs::corners()), student_env(h), 0.0);
    assert_ratio_is_one("corner student", &u);
}

/// The control: the same measurement does see a policy that moved. With a learning rate the
/// second epoch's ratios leave the clip range, so the zeros above are not the statistics being
/// blind.
#[test]
fn a_moved_student_shows_in_the_same_statistics() {
    let h = 8;
    let actor = ActorConfig::student_corners(h);
    let u = update_after_rollout(actor, ActorInput::Student(StudentObs::corners()), student_env(h), 1e-3);
    assert!(u.clip_frac > 0.0, "clip fraction {} after real steps", u.clip_frac);
    assert!(u.approx_kl > 1e-6, "approx KL {} after real steps", u.approx_kl);
}
