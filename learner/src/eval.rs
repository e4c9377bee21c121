//! Running a [`Policy`] through the simulator's evaluation protocol (DESIGN §7).

use policy::Policy;
use sim::{BatchPolicy, EnvConfig, EvalConfig, EvalReport, Flight, Track, VecEnv};

use crate::error::LearnerError;
use crate::vec_source::ActorInput;

/// A policy acting deterministically (its mean) on a vec-env.
pub struct MeanActor<'a> {
    pub policy: &'a Policy,
    pub input: ActorInput,
}

impl BatchPolicy for MeanActor<'_> {
    fn act(&mut self, env: &VecEnv, actions: &mut [f32]) {
        let obs = self.input.observe(env);
        // Shapes were checked by `evaluate_policy`; a failure here is a programming error.
        self.policy
            .mean_actions(obs, env.num_envs(), actions)
            .expect("policy shapes match the evaluation env");
    }
}

/// Evaluate `policy` with its mean action on `track` under `eval`'s protocol.
pub fn evaluate_policy(
    policy: &Policy,
    input: ActorInput,
    env_cfg: &EnvConfig,
    track: Track,
    eval: &EvalConfig,
) -> Result<EvalReport, LearnerError> {
    evaluate_policy_recorded(policy, input, env_cfg, track, eval, 0).map(|(report, _)| report)
}

/// [`evaluate_policy`], also recording the flights of the first `record` trials.
pub fn evaluate_policy_recorded(
    policy: &Policy,
    input: ActorInput,
    env_cfg: &EnvConfig,
    track: Track,
    eval: &EvalConfig,
    record: usize,
) -> Result<(EvalReport, Vec<Flight>), LearnerError> {
    let mut cfg = env_cfg.clone();
    cfg.student_obs = input == ActorInput::StudentCorners;
    let want = input.obs_dim(&cfg);
    if policy.obs_dim() != want {
        return Err(LearnerError::Config {
            key: "eval.policy",
            reason: format!("policy takes {} obs, env gives {want}", policy.obs_dim()),
        });
    }
    let mut actor = MeanActor { policy, input };
    sim::evaluate_recorded(&cfg, track, eval, &mut actor, record)
        .map_err(|e| LearnerError::Sim(e.to_string()))
}
