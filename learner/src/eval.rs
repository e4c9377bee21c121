//! Running a [`Policy`] through the simulator's evaluation protocol (DESIGN §7).

use policy::Policy;
use sim::{BatchPolicy, EnvConfig, EvalConfig, EvalReport, Flight, Track, VecEnv};

use crate::error::LearnerError;
use crate::observe::{ActorInput, Observer};

/// A policy acting deterministically (its mean) on a vec-env. The evaluation env runs single
/// episodes and asks for one action per step, so the first call starts the observer's windows
/// and every later one advances them by the step just taken.
pub struct MeanActor<'a> {
    policy: &'a Policy,
    input: ActorInput,
    observer: Option<Observer>,
}

impl<'a> MeanActor<'a> {
    pub fn new(policy: &'a Policy, input: ActorInput) -> Self {
        Self { policy, input, observer: None }
    }

    fn observe(&mut self, env: &VecEnv) -> Result<&Observer, LearnerError> {
        match &mut self.observer {
            Some(o) => o.advance(env)?,
            None => {
                let mut o = Observer::new(&self.input, env)?;
                o.begin(env)?;
                self.observer = Some(o);
            }
        }
        Ok(self.observer.as_ref().expect("set above"))
    }
}

impl BatchPolicy for MeanActor<'_> {
    fn act(&mut self, env: &VecEnv, actions: &mut [f32]) {
        let policy = self.policy;
        let obs = self.observe(env).expect("the observer matches the evaluation env");
        policy
            .mean_actions(obs.actor_obs(env), env.num_envs(), actions)
            .expect("policy shapes match the evaluation env");
    }
}

/// Evaluates `policy` (mean actions) on `track` with the protocol `eval` (100 starts in the
/// 1 m cube, 10 laps or `max_steps`, DESIGN §7). A student input turns student observations on
/// with the env's history.
pub fn evaluate_policy(
    policy: &Policy,
    input: ActorInput,
    env_cfg: &EnvConfig,
    track: Track,
    eval: &EvalConfig,
) -> Result<EvalReport, LearnerError> {
    evaluate_policy_recorded(policy, input, env_cfg, track, eval, 0).map(|(report, _)| report)
}

/// [`evaluate_policy`], also returning the flown poses of the first `record` trials (for the
/// coordinator's MCAP scene). The trials themselves are the same as without recording.
pub fn evaluate_policy_recorded(
    policy: &Policy,
    input: ActorInput,
    env_cfg: &EnvConfig,
    track: Track,
    eval: &EvalConfig,
    record: usize,
) -> Result<(EvalReport, Vec<Flight>), LearnerError> {
    let mut cfg = env_cfg.clone();
    cfg.student_obs = input.is_student();
    let want = input.obs_dim(&cfg);
    if policy.obs_dim() != want {
        return Err(LearnerError::Config {
            key: "eval.policy",
            reason: format!("policy takes {} obs, env gives {want}", policy.obs_dim()),
        });
    }
    let mut actor = MeanActor::new(policy, input);
    sim::evaluate_recorded(&cfg, track, eval, &mut actor, record).map_err(LearnerError::from)
}
