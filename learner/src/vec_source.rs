//! The in-process rollout source: a `sim::VecEnv` stepped by the current policy (CleanRL's
//! synchronous collection, Sample Factory's "serial mode").

use policy::Policy;
use sim::{EpisodeStats, Outcome, Rng, TEACHER_OBS_DIM, VecEnv};

use crate::error::LearnerError;
pub use crate::observe::ActorInput;
use crate::observe::Observer;
use crate::rollout::{BatchMeta, EpisodeInfo, RolloutBatch, RolloutSource, SourceSpec};

impl From<&EpisodeStats> for EpisodeInfo {
    fn from(s: &EpisodeStats) -> Self {
        EpisodeInfo {
            ret: s.episode_return,
            length: s.length,
            gates_passed: s.gates_passed,
            laps: s.laps,
            crashed: matches!(s.outcome, Outcome::Crashed(_)),
        }
    }
}

/// Steps a vec-env for `t_len` steps per rollout; the envs carry over between rollouts.
pub struct VecEnvSource {
    env: VecEnv,
    t_len: usize,
    observer: Observer,
    policy: Option<(Policy, u64)>,
    rng: Rng,
    actions: Vec<f32>,
    logp: Vec<f32>,
    finished: Vec<EpisodeStats>,
    /// Full stats of the episodes of the last rollout (the batch keeps the portable summary).
    last_episodes: Vec<EpisodeStats>,
    seq: u64,
}

impl VecEnvSource {
    /// `seed` drives the exploration noise; the env has its own seed.
    pub fn new(env: VecEnv, t_len: usize, input: ActorInput, seed: u64) -> Result<Self, LearnerError> {
        if t_len == 0 {
            return Err(LearnerError::Config { key: "rollout_steps", reason: "must be ≥ 1".into() });
        }
        let mut observer = Observer::new(&input, &env)?;
        observer.begin(&env)?;
        let n = env.num_envs();
        Ok(Self {
            env,
            t_len,
            observer,
            policy: None,
            rng: Rng::derive(seed, 0x50c3),
            actions: vec![0.0; n * 4],
            logp: vec![0.0; n],
            finished: Vec::with_capacity(n),
            last_episodes: Vec::new(),
            seq: 0,
        })
    }

    pub fn env(&self) -> &VecEnv {
        &self.env
    }

    /// Episodes (full simulator stats) that finished during the last rollout.
    pub fn last_episodes(&self) -> &[EpisodeStats] {
        &self.last_episodes
    }

    pub fn rng_state(&self) -> [u64; 4] {
        self.rng.state()
    }

    pub fn set_rng_state(&mut self, s: [u64; 4]) {
        self.rng = Rng::from_state(s);
    }
}

impl RolloutSource for VecEnvSource {
    fn spec(&self) -> SourceSpec {
        SourceSpec {
            n_envs: self.env.num_envs(),
            t_len: self.t_len,
            actor_obs_dim: self.observer.input().obs_dim(self.env.config()),
            critic_obs_dim: TEACHER_OBS_DIM,
            action_dim: 4,
        }
    }

    fn set_policy(&mut self, policy: &Policy, version: u64) -> Result<(), LearnerError> {
        let spec = self.spec();
        if policy.obs_dim() != spec.actor_obs_dim || policy.action_dim() != spec.action_dim {
            return Err(LearnerError::Source(format!(
                "policy takes {} obs / {} actions, env gives {} / {}",
                policy.obs_dim(),
                policy.action_dim(),
                spec.actor_obs_dim,
                spec.action_dim
            )));
        }
        self.policy = Some((policy.clone(), version));
        Ok(())
    }

    fn next_rollout(&mut self, b: &mut RolloutBatch) -> Result<(), LearnerError> {
        let (policy, version) =
            self.policy.as_ref().ok_or_else(|| LearnerError::Source("no policy set".into()))?;
        let spec = self.spec();
        let n = spec.n_envs;
        b.clear();
        b.t_len = self.t_len;
        b.n_envs = n;
        b.actor_obs_dim = spec.actor_obs_dim;
        b.critic_obs_dim = spec.critic_obs_dim;
        b.action_dim = spec.action_dim;
        b.meta = BatchMeta { policy_version: *version, actor_id: 0, seq: self.seq };
        self.seq += 1;
        self.last_episodes.clear();
        for t in 0..self.t_len {
            let obs = self.observer.actor_obs(&self.env);
            b.actor_obs.extend_from_slice(obs);
            b.critic_obs.extend_from_slice(self.env.teacher_obs());
            policy.act(obs, n, Some(&mut self.rng), &mut self.actions, &mut self.logp)?;
            b.actions.extend_from_slice(&self.actions);
            b.logp.extend_from_slice(&self.logp);
            self.env.step(&self.actions);
            self.observer.advance(&self.env)?;
            b.rewards.extend_from_slice(self.env.rewards());
            b.terminated.extend_from_slice(self.env.terminated());
            b.truncated.extend_from_slice(self.env.truncated());
            let finals = self.env.final_teacher_obs();
            for (e, &tr) in self.env.truncated().iter().enumerate() {
                if tr {
                    b.final_index.push((t * n + e) as u32);
                    b.final_critic_obs
                        .extend_from_slice(&finals[e * TEACHER_OBS_DIM..(e + 1) * TEACHER_OBS_DIM]);
                }
            }
            self.finished.clear();
            self.env.drain_episodes_into(&mut self.finished);
            b.episodes.extend(self.finished.iter().map(EpisodeInfo::from));
            self.last_episodes.extend_from_slice(&self.finished);
        }
        b.last_critic_obs.extend_from_slice(self.env.teacher_obs());
        Ok(())
    }
}
