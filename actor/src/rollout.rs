//! Rolling out an assignment, per phase:
//!
//! - **teacher**: the learner's `VecEnvSource` on the privileged state (the same rollout code
//!   the in-process loop uses);
//! - **il**: the β-mixture of `imitation::collect` — per env and step the teacher acts with
//!   probability β, the student (mean action on its H-frame window) otherwise, and every step is
//!   labelled with the teacher's mean action on the privileged state. The envs run on from batch
//!   to batch and restart, freshly seeded, whenever a new student version (a new round) arrives,
//!   as the in-process collector starts each round on fresh envs;
//! - **rl**: `VecEnvSource` on the student's windows with the privileged state for the
//!   asymmetric critic.
//!
//! A student's frames are gate corners, or — with an encoder in the assignment — the frozen
//! encoder's embeddings of each env's rendered camera view (`learner::Observer`); either way
//! batches go out as single frames plus the (H−1)-frame context before step 0, never images.

use std::sync::Arc;

use learner::imitation::{Expert, Mixer, RollIn};
use learner::{ActorInput, Observer, RolloutBatch, RolloutSource, StudentObs, VecEnvSource};
use policy::Policy;
use policy::burn::tensor::Device;
use proto::v1::Assignment;
use proto::{BatchData, BatchTag, CriticInput, EpisodeSummary, ObsMode, Phase};
use sim::{EnvConfig, EpisodeStats, Rng, TEACHER_OBS_DIM, Track, VecEnv};

use crate::error::ActorError;

/// A policy snapshot as the actor uses it.
#[derive(Clone)]
pub struct Snapshot {
    pub version: u64,
    pub phase: Phase,
    pub policy: Arc<Policy>,
    /// Phase IL: the labeller and β.
    pub teacher: Option<Arc<Policy>>,
    pub beta: f64,
    /// Phase IL: the teacher's roll-in at the start of episodes.
    pub rollin: RollIn,
}

/// The β-mixture's envs (phase IL).
pub struct MixedEnvs {
    env: EnvConfig,
    obs: StudentObs,
    track: Track,
    n: usize,
    seed: u64,
    venv: VecEnv,
    observer: Observer,
    /// Who acts: one draw per env per step.
    pub rng: Rng,
    /// The β coin and roll-in of the round, made at its first rollout (a round has one β).
    mixer: Option<Mixer>,
    /// The student version the envs were started for.
    version: Option<u64>,
    labels: Vec<f32>,
    student: Vec<f32>,
    actions: Vec<f32>,
    acted: Vec<bool>,
    finished: Vec<EpisodeStats>,
}

impl MixedEnvs {
    pub fn new(
        env: EnvConfig,
        obs: StudentObs,
        track: Track,
        n: usize,
        seed: u64,
    ) -> Result<Self, ActorError> {
        let venv = VecEnv::with_track(&env, track.clone(), n, seed)
            .map_err(|e| ActorError::Assignment { key: "num_envs", reason: e.to_string() })?;
        let mut observer = Observer::new(&ActorInput::Student(obs.clone()), &venv)?;
        observer.begin(&venv)?;
        Ok(Self {
            env,
            obs,
            track,
            n,
            seed,
            venv,
            observer,
            rng: Rng::derive(seed, 0xda99),
            version: None,
            mixer: None,
            labels: vec![0.0; n * 4],
            student: vec![0.0; n * 4],
            actions: vec![0.0; n * 4],
            acted: vec![false; n],
            finished: Vec::new(),
        })
    }

    /// Fresh envs and mixing stream for a new round (seeded from the assignment and the version).
    fn restart(&mut self, version: u64) -> Result<(), ActorError> {
        let seed = Rng::derive(self.seed, version).next_u64();
        let fresh = Self::new(self.env.clone(), self.obs.clone(), self.track.clone(), self.n, seed)?;
        *self = Self { version: Some(version), ..fresh };
        Ok(())
    }

    /// `t_len` steps of the mixture of `teacher` (probability `beta`, and during `rollin`) and
    /// `student`, into a labelled frame batch.
    pub fn rollout(
        &mut self,
        teacher: &Expert,
        student: &Policy,
        (beta, rollin): (f64, RollIn),
        t_len: usize,
        tag: BatchTag,
    ) -> Result<BatchData, ActorError> {
        let (n, h, f) = (self.n, self.env.history, self.observer.frame_dim());
        let mut b = empty_batch(tag, t_len, n, frame_mode(&self.obs), f, h, CriticInput::None);
        let w = self.observer.actor_obs(&self.venv);
        for e in 0..n {
            b.history_context.extend_from_slice(&w[e * h * f..(e * h + h - 1) * f]);
        }
        let mut labels = Vec::with_capacity(t_len * n * 4);
        let mixer = self.mixer.get_or_insert_with(|| Mixer::new(n, beta, rollin, self.seed));
        for _ in 0..t_len {
            teacher.label(&self.venv, &mut self.labels);
            b.obs.extend_from_slice(self.observer.frames(&self.venv));
            mixer.choose(&mut self.rng, &mut self.acted);
            if self.acted.iter().any(|t| !t) {
                student.mean_actions(self.observer.actor_obs(&self.venv), n, &mut self.student)?;
            }
            for (e, &t) in self.acted.iter().enumerate() {
                let src = if t { &self.labels } else { &self.student };
                self.actions[e * 4..(e + 1) * 4].copy_from_slice(&src[e * 4..(e + 1) * 4]);
            }
            b.actions.extend_from_slice(&self.actions);
            labels.extend_from_slice(&self.labels);
            self.venv.step(&self.actions);
            self.observer.advance(&self.venv)?;
            b.rewards.extend_from_slice(self.venv.rewards());
            b.terminated.extend_from_slice(self.venv.terminated());
            b.truncated.extend_from_slice(self.venv.truncated());
            mixer.end_step(self.venv.terminated(), self.venv.truncated());
            self.finished.clear();
            self.venv.drain_episodes_into(&mut self.finished);
            b.episodes.extend(self.finished.iter().map(|s| EpisodeSummary {
                env: s.env_index as u32,
                episode_return: s.episode_return,
                length: s.length,
                gates_passed: s.gates_passed,
                laps: s.laps,
                crashed: matches!(s.outcome, sim::Outcome::Crashed(_)),
            }));
        }
        b.log_probs = vec![0.0; t_len * n];
        b.teacher_actions = Some(labels);
        Ok(b)
    }
}

enum Envs {
    /// Teacher or RL: the in-process rollout source.
    Source(Box<VecEnvSource>),
    Mixed(Box<MixedEnvs>),
}

/// One assignment's envs and exploration RNG; replaced on every new assignment.
pub struct Worker {
    envs: Envs,
    batch: RolloutBatch,
    pub actor_id: u64,
    pub assignment_id: u64,
    pub phase: Phase,
    pub env_seeds: Vec<u64>,
    t_len: usize,
    history: usize,
    /// Corner or embedding frames (student phases).
    frames: ObsMode,
    seq: u64,
}

impl Worker {
    /// `device` runs a pixel student's encoder.
    pub fn new(actor_id: u64, a: &Assignment, device: &Device) -> Result<Self, ActorError> {
        let bad = |key, reason: String| ActorError::Assignment { key, reason };
        let phase = Phase::from_wire("phase", a.phase).map_err(|e| bad("phase", e.to_string()))?;
        let obs = ObsMode::from_wire("obs_mode", a.obs_mode).map_err(|e| bad("obs_mode", e.to_string()))?;
        if phase == Phase::Eval {
            return Err(bad("phase", "evaluation is the coordinator's".into()));
        }
        let student = match (phase, obs) {
            (Phase::Teacher, ObsMode::State) => None,
            (Phase::Il | Phase::Rl, ObsMode::CornerFrames) => Some(StudentObs::corners()),
            (Phase::Il | Phase::Rl, ObsMode::EmbeddingFrames) => {
                if a.encoder.is_empty() {
                    return Err(bad("encoder", "embedding frames need the encoder artifact".into()));
                }
                Some(
                    StudentObs::pixels_from_artifact(&a.encoder, device)
                        .map_err(|e| bad("encoder", e.to_string()))?,
                )
            }
            _ => return Err(bad("obs_mode", format!("phase {phase:?} does not roll out in {obs:?}"))),
        };
        let mut env: EnvConfig = if a.env_config.is_empty() {
            EnvConfig::default()
        } else {
            toml::from_str(&a.env_config).map_err(|e| bad("env_config", e.to_string()))?
        };
        if !a.track.is_empty() {
            env.track = a.track.clone();
        }
        let history = a.history_len as usize;
        env.student_obs = phase != Phase::Teacher;
        if env.student_obs {
            if history == 0 {
                return Err(bad("history_len", "a student phase needs H ≥ 1".into()));
            }
            env.history = history;
        }
        let track = env.resolve_track().map_err(|e| bad("track", e.to_string()))?;
        let (n, t_len) = (a.num_envs as usize, a.rollout_steps as usize);
        let envs = match (phase, &student) {
            (Phase::Il, Some(s)) => Envs::Mixed(Box::new(MixedEnvs::new(env, s.clone(), track, n, a.seed)?)),
            _ => {
                let venv =
                    VecEnv::with_track(&env, track, n, a.seed).map_err(|e| bad("num_envs", e.to_string()))?;
                let input = student.map_or(ActorInput::Teacher, ActorInput::Student);
                Envs::Source(Box::new(VecEnvSource::new(venv, t_len, input, a.seed ^ 0xac70)?))
            }
        };
        Ok(Self {
            envs,
            batch: RolloutBatch::default(),
            actor_id,
            assignment_id: a.assignment_id,
            phase,
            env_seeds: a.env_seeds.clone(),
            t_len,
            history,
            frames: obs,
            seq: 0,
        })
    }

    /// T steps of every env under the snapshot's policy (tagged with its version), as a
    /// wire-ready batch.
    pub fn rollout(&mut self, snap: &Snapshot) -> Result<BatchData, ActorError> {
        self.seq += 1;
        let tag = BatchTag {
            actor_id: self.actor_id,
            policy_version: snap.version,
            seq: self.seq,
            assignment_id: self.assignment_id,
            phase: self.phase,
            env_seeds: self.env_seeds.clone(),
        };
        match &mut self.envs {
            Envs::Mixed(m) => {
                let teacher = snap.teacher.as_ref().ok_or_else(|| ActorError::Assignment {
                    key: "phase",
                    reason: "an imitation snapshot without teacher weights".into(),
                })?;
                if m.version != Some(snap.version) {
                    m.restart(snap.version)?;
                }
                let expert = Expert::Learned(Box::new((**teacher).clone()));
                m.rollout(&expert, &snap.policy, (snap.beta, snap.rollin), self.t_len, tag)
            }
            Envs::Source(src) => {
                src.set_policy(&snap.policy, snap.version)?;
                src.next_rollout(&mut self.batch)?;
                Ok(if self.phase == Phase::Teacher {
                    to_batch_data(&self.batch, tag)
                } else {
                    to_frame_batch(&self.batch, tag, self.history, self.frames)
                })
            }
        }
    }
}

/// The wire's name for a student's frames.
fn frame_mode(obs: &StudentObs) -> ObsMode {
    if obs.mode().uses_pixels() { ObsMode::EmbeddingFrames } else { ObsMode::CornerFrames }
}

fn empty_batch(
    tag: BatchTag,
    steps: usize,
    envs: usize,
    obs_mode: ObsMode,
    obs_dim: usize,
    history_len: usize,
    critic_input: CriticInput,
) -> BatchData {
    BatchData {
        tag,
        steps,
        envs,
        obs_mode,
        obs_dim,
        obs: Vec::new(),
        history_len,
        history_context: Vec::new(),
        critic_input,
        privileged_obs: Vec::new(),
        action_dim: 4,
        actions: Vec::new(),
        log_probs: Vec::new(),
        rewards: Vec::new(),
        terminated: Vec::new(),
        truncated: Vec::new(),
        teacher_actions: None,
        final_index: Vec::new(),
        final_critic_obs: Vec::new(),
        last_critic_obs: Vec::new(),
        episodes: Vec::new(),
    }
}

fn summaries(b: &RolloutBatch) -> Vec<EpisodeSummary> {
    // The in-process batch does not record which env an episode ran in: env 0.
    b.episodes
        .iter()
        .map(|e| EpisodeSummary {
            env: 0,
            episode_return: e.ret,
            length: e.length,
            gates_passed: e.gates_passed,
            laps: e.laps,
            crashed: e.crashed,
        })
        .collect()
}

/// A state-mode rollout (critic = obs) as the wire's batch.
pub fn to_batch_data(b: &RolloutBatch, tag: BatchTag) -> BatchData {
    BatchData {
        obs: b.actor_obs.clone(),
        actions: b.actions.clone(),
        log_probs: b.logp.clone(),
        rewards: b.rewards.clone(),
        terminated: b.terminated.clone(),
        truncated: b.truncated.clone(),
        final_index: b.final_index.clone(),
        final_critic_obs: b.final_critic_obs.clone(),
        last_critic_obs: b.last_critic_obs.clone(),
        episodes: summaries(b),
        ..empty_batch(tag, b.t_len, b.n_envs, ObsMode::State, b.actor_obs_dim, 0, CriticInput::Obs)
    }
}

/// A student rollout (H-frame windows) as single frames plus each env's (H−1)-frame context
/// before step 0, with the privileged state for the critic. The learner's
/// `BatchData::windows` rebuilds exactly the windows the policy saw.
pub fn to_frame_batch(b: &RolloutBatch, tag: BatchTag, history: usize, frames: ObsMode) -> BatchData {
    let h = history.max(1);
    let f = b.actor_obs_dim / h;
    let n = b.n_envs;
    let mut obs = Vec::with_capacity(b.len() * f);
    for w in b.actor_obs.chunks_exact(h * f) {
        obs.extend_from_slice(&w[(h - 1) * f..]);
    }
    let mut context = Vec::with_capacity(n * (h - 1) * f);
    for w in b.actor_obs.chunks_exact(h * f).take(n) {
        context.extend_from_slice(&w[..(h - 1) * f]);
    }
    BatchData {
        obs,
        history_context: context,
        privileged_obs: b.critic_obs.clone(),
        actions: b.actions.clone(),
        log_probs: b.logp.clone(),
        rewards: b.rewards.clone(),
        terminated: b.terminated.clone(),
        truncated: b.truncated.clone(),
        final_index: b.final_index.clone(),
        final_critic_obs: b.final_critic_obs.clone(),
        last_critic_obs: b.last_critic_obs.clone(),
        episodes: summaries(b),
        ..empty_batch(tag, b.t_len, n, frames, f, h, CriticInput::Privileged { dim: TEACHER_OBS_DIM })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use learner::StudentObs;
    use learner::imitation::{CollectSpec, collect};
    use policy::burn::tensor::Device;
    use policy::{ActorConfig, NetConfig};

    fn tag() -> BatchTag {
        BatchTag {
            actor_id: 1,
            policy_version: 3,
            seq: 1,
            assignment_id: 1,
            phase: Phase::Il,
            env_seeds: vec![0; 3],
        }
    }

    fn small_student(h: usize) -> Policy {
        let mut cfg = ActorConfig::student_corners(h);
        if let NetConfig::Tcn { tcn, hidden, .. } = &mut cfg.net {
            tcn.channels = 8;
            tcn.embed = 16;
            *hidden = vec![16];
        }
        Policy::new(&cfg, 2, &Device::flex()).unwrap()
    }

    /// The actor's mixture is the in-process collector's: same env seed and mixing stream give
    /// the same frames, labels and executed actions (and windows rebuilt from the wire frames
    /// are the student's windows).
    #[test]
    fn the_il_rollout_matches_the_in_process_collector() {
        let h = 4;
        let env = EnvConfig { student_obs: true, history: h, max_steps: 40, ..EnvConfig::default() };
        let track = Track::builtin(&env.track).unwrap();
        let (n, t) = (3, 50);
        let student = small_student(h);
        let teacher = Expert::Scripted(sim::ScriptedPilot::default());
        let mut m = MixedEnvs::new(env.clone(), StudentObs::corners(), track.clone(), n, 9).unwrap();
        m.rng = Rng::new(4);
        // With a roll-in too: the actor draws it as the in-process collector does.
        let rollin = RollIn { prob: 0.5, max_steps: 20 };
        let b = m.rollout(&teacher, &student, (0.5, rollin), t, tag()).unwrap();
        let spec = CollectSpec {
            env: &env,
            obs: &StudentObs::corners(),
            track: &track,
            num_envs: n,
            steps_per_env: t,
            env_seed: 9,
            beta: 0.5,
            rollin,
            record_executed: true,
            aux_labels: false,
        };
        let out = collect(&spec, &teacher, Some(&student), &mut Rng::new(4)).unwrap();
        assert_eq!(b.actions, out.executed);
        let labels = b.teacher_actions.as_ref().unwrap();
        for i in 0..n * t {
            assert_eq!(&labels[i * 4..(i + 1) * 4], out.data.label(i), "label {i}");
            assert_eq!(&b.obs[i * 32..(i + 1) * 32], out.data.frame(i), "frame {i}");
        }
        let v = b.clone().validate(&proto::BatchLimits::default()).unwrap();
        assert!(v.terminated.iter().chain(&v.truncated).any(|d| *d), "episodes of 40 steps end in 50");
        let mut w = vec![0.0; h * 32];
        let mut want = Vec::new();
        for i in 0..n * t {
            v.write_window(i / n, i % n, &mut w);
            out.data.gather_windows(&[i], h, &mut want);
            assert_eq!(w, want, "window {i}");
        }
    }

    /// A student's PPO rollouts on the wire: the windows the learner rebuilds from single frames
    /// and each batch's context are the windows the policy acted on, across episode ends and in
    /// batches after the first (whose context comes from the batch before).
    #[test]
    fn student_rollouts_rebuild_to_the_windows_the_policy_saw() {
        let h = 4;
        let env = EnvConfig { student_obs: true, history: h, max_steps: 30, ..EnvConfig::default() };
        let venv = VecEnv::new(&env, 3, 5).unwrap();
        let input = ActorInput::Student(StudentObs::corners());
        let mut src = VecEnvSource::new(venv, 20, input, 1).unwrap();
        src.set_policy(&small_student(h), 3).unwrap();
        let mut b = RolloutBatch::default();
        let mut ends = 0;
        for k in 0..3 {
            src.next_rollout(&mut b).unwrap();
            let wire = to_frame_batch(&b, BatchTag { phase: Phase::Rl, ..tag() }, h, ObsMode::CornerFrames);
            let v = wire.validate(&proto::BatchLimits::default()).unwrap();
            assert_eq!(v.windows(), b.actor_obs, "batch {k}");
            ends += b.terminated.iter().chain(&b.truncated).filter(|d| **d).count();
        }
        assert!(ends >= 3, "every env's 30-step episode ends within the 60 steps");
    }
}
