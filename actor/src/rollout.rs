//! Rolling out an assignment: the learner's `VecEnvSource` (so actors and the in-process loop
//! share one rollout implementation) and the conversion of its batches to the wire's form.

use learner::{ActorInput, RolloutBatch, RolloutSource, VecEnvSource};
use policy::Policy;
use proto::v1::Assignment;
use proto::{BatchData, BatchTag, CriticInput, EpisodeSummary, ObsMode, Phase};
use sim::{EnvConfig, Track, VecEnv};

use crate::error::ActorError;

/// One assignment's envs and exploration RNG; replaced on every new assignment.
pub struct Worker {
    source: VecEnvSource,
    batch: RolloutBatch,
    pub actor_id: u64,
    pub assignment_id: u64,
    pub phase: Phase,
    pub env_seeds: Vec<u64>,
    seq: u64,
}

impl Worker {
    pub fn new(actor_id: u64, a: &Assignment) -> Result<Self, ActorError> {
        let bad = |key, reason: String| ActorError::Assignment { key, reason };
        let phase = Phase::from_wire("phase", a.phase).map_err(|e| bad("phase", e.to_string()))?;
        if phase != Phase::Teacher {
            return Err(bad("phase", format!("{phase:?} rollouts are not implemented yet (teacher only)")));
        }
        if ObsMode::from_wire("obs_mode", a.obs_mode).ok() != Some(ObsMode::State) {
            return Err(bad("obs_mode", "the teacher phase rolls out in state mode".into()));
        }
        let mut env: EnvConfig = if a.env_config.is_empty() {
            EnvConfig::default()
        } else {
            toml::from_str(&a.env_config).map_err(|e| bad("env_config", e.to_string()))?
        };
        if !a.track.is_empty() {
            env.track = a.track.clone();
        }
        env.student_obs = false;
        let track = Track::builtin(&env.track).map_err(|e| bad("track", e.to_string()))?;
        let venv = VecEnv::with_track(&env, track, a.num_envs as usize, a.seed)
            .map_err(|e| bad("num_envs", e.to_string()))?;
        let source = VecEnvSource::new(venv, a.rollout_steps as usize, ActorInput::Teacher, a.seed ^ 0xac70)?;
        Ok(Self {
            source,
            batch: RolloutBatch::default(),
            actor_id,
            assignment_id: a.assignment_id,
            phase,
            env_seeds: a.env_seeds.clone(),
            seq: 0,
        })
    }

    /// T steps of every env under `policy` (tagged `version`), as a wire-ready batch.
    pub fn rollout(&mut self, policy: &Policy, version: u64) -> Result<BatchData, ActorError> {
        self.source.set_policy(policy, version)?;
        self.source.next_rollout(&mut self.batch)?;
        self.seq += 1;
        let tag = BatchTag {
            actor_id: self.actor_id,
            policy_version: version,
            seq: self.seq,
            assignment_id: self.assignment_id,
            phase: self.phase,
            env_seeds: self.env_seeds.clone(),
        };
        Ok(to_batch_data(&self.batch, tag))
    }
}

/// A state-mode rollout (critic = obs) as the wire's batch. Episode summaries carry env 0: the
/// in-process batch does not record which env an episode ran in.
pub fn to_batch_data(b: &RolloutBatch, tag: BatchTag) -> BatchData {
    BatchData {
        tag,
        steps: b.t_len,
        envs: b.n_envs,
        obs_mode: ObsMode::State,
        obs_dim: b.actor_obs_dim,
        obs: b.actor_obs.clone(),
        history_len: 0,
        history_context: Vec::new(),
        critic_input: CriticInput::Obs,
        privileged_obs: Vec::new(),
        action_dim: b.action_dim,
        actions: b.actions.clone(),
        log_probs: b.logp.clone(),
        rewards: b.rewards.clone(),
        terminated: b.terminated.clone(),
        truncated: b.truncated.clone(),
        teacher_actions: None,
        final_index: b.final_index.clone(),
        final_critic_obs: b.final_critic_obs.clone(),
        last_critic_obs: b.last_critic_obs.clone(),
        episodes: b
            .episodes
            .iter()
            .map(|e| EpisodeSummary {
                env: 0,
                episode_return: e.ret,
                length: e.length,
                gates_passed: e.gates_passed,
                laps: e.laps,
                crashed: e.crashed,
            })
            .collect(),
    }
}
