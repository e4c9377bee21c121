//! Phase I: train the state-based teacher with PPO on one track.
//!
//! The loop is the generic on-policy one — publish policy → pull a rollout from the source →
//! update — with the in-process [`VecEnvSource`]. It writes, under `out_dir` when given:
//! `config.toml` (the resolved config), `metrics.jsonl` (one line per iteration, CleanRL metric
//! names), `checkpoint/` (see [`crate::checkpoint`]; replaced every `checkpoint_every`
//! iterations and at the end), `policy.bin` (the final teacher) and, when periodic evaluation is
//! on, `best_policy.bin` + `best.json` (the best-evaluated teacher so far, see [`BestSoFar`]).

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use policy::burn::tensor::Device;
use policy::{ActorConfig, Critic, CriticConfig, Policy};
use serde::{Deserialize, Serialize};
use sim::{ActionNoise, EnvConfig, EvalConfig, EvalReport, ObsNoise, Rng, TEACHER_OBS_DIM, VecEnv};

use crate::best::BestSoFar;
use crate::checkpoint::write_dir_atomic;
use crate::error::LearnerError;
use crate::eval::evaluate_policy;
use crate::ppo::{PpoConfig, PpoLearner, UpdateStats};
use crate::rollout::{RolloutBatch, RolloutSource};
use crate::vec_source::{ActorInput, VecEnvSource};

/// Everything a teacher run needs. `TeacherConfig::default()` is SplitS, nominal vehicle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeacherConfig {
    pub env: EnvConfig,
    pub num_envs: usize,
    /// Steps per env per rollout; a batch is `num_envs × rollout_steps` samples.
    pub rollout_steps: usize,
    /// Budget in env steps (the run stops at the first iteration boundary past it).
    pub total_steps: u64,
    pub seed: u64,
    /// Linear decay of both learning rates to 0 over the budget (CleanRL `anneal_lr`).
    pub anneal_lr: bool,
    /// A partial `[ppo]` table overlays the teacher's PPO settings (see [`crate::overlay`]).
    #[serde(deserialize_with = "teacher_ppo")]
    pub ppo: PpoConfig,
    pub actor: ActorConfig,
    pub critic: CriticConfig,
    /// Iterations between checkpoints (0: only at the end).
    pub checkpoint_every: usize,
    /// Iterations between evaluations with the protocol below (0: only at the end when
    /// `eval.trials > 0`).
    pub eval_every: usize,
    pub eval: EvalConfig,
    /// Actuation noise of the *training* envs (evaluation flies clean): the recovery margin a
    /// student's imitation errors need (see `sim::ActionNoise`). Replaces `env.action_noise`.
    pub action_noise: ActionNoise,
    /// Error of the *training* envs' privileged observation (evaluation sees the true state): the
    /// margin a student's imprecise state estimate needs (see `sim::ObsNoise`). Replaces
    /// `env.obs_noise`.
    pub obs_noise: ObsNoise,
    /// Whether the teacher's network sees the last action in its state (DESIGN §5). `false`
    /// blinds it to those four inputs, as in the paper's teacher state: its labels are then a
    /// function of the physical state alone (and, measured once, jerkier: docs/results.md).
    pub sees_last_action: bool,
    /// Start from this teacher policy's actor, log-std and observation normaliser instead of a
    /// fresh actor (the critic is new): fine-tuning a racing teacher under another reward or
    /// noise. `actor` and `sees_last_action` are then the policy's. A resumed run ignores it
    /// (its checkpoint holds the actor).
    pub init_policy: Option<PathBuf>,
    /// Iterations at the start of a run that train only the critic (the actor frozen), so that a
    /// fresh critic learns an `init_policy`'s values before its advantages move the actor.
    pub critic_warmup: u64,
}

impl Default for TeacherConfig {
    fn default() -> Self {
        // 16 minibatches of 1024: more optimiser steps per sample than 4 × 4096, and burn runs
        // 1024-row matmuls faster per row (cache-resident activations); measured both.
        let ppo = PpoConfig { epochs: 5, minibatches: 16, ..PpoConfig::default() };
        Self {
            env: EnvConfig::default(),
            num_envs: 128,
            rollout_steps: 128,
            total_steps: 20_000_000,
            seed: 1,
            anneal_lr: true,
            ppo,
            actor: ActorConfig::teacher(TEACHER_OBS_DIM),
            critic: CriticConfig::privileged(TEACHER_OBS_DIM),
            checkpoint_every: 50,
            eval_every: 0,
            eval: EvalConfig::default(),
            action_noise: ActionNoise::default(),
            obs_noise: ObsNoise::default(),
            sees_last_action: true,
            init_policy: None,
            critic_warmup: 0,
        }
    }
}

fn teacher_ppo<'de, D: serde::Deserializer<'de>>(d: D) -> Result<PpoConfig, D::Error> {
    crate::overlay::overlay(d, TeacherConfig::default().ppo)
}

impl TeacherConfig {
    pub fn validate(&self) -> Result<(), LearnerError> {
        self.env.validate()?;
        self.action_noise
            .validate()
            .map_err(|e| LearnerError::Config { key: "teacher.action_noise", reason: e.to_string() })?;
        self.obs_noise
            .validate()
            .map_err(|e| LearnerError::Config { key: "teacher.obs_noise", reason: e.to_string() })?;
        self.ppo.validate()?;
        self.actor.validate()?;
        if self.actor.obs_dim() != TEACHER_OBS_DIM || self.critic.obs_dim() != TEACHER_OBS_DIM {
            return Err(LearnerError::Config {
                key: "actor/critic",
                reason: format!("teacher networks take the {TEACHER_OBS_DIM}-d privileged state"),
            });
        }
        if self.num_envs == 0 || self.rollout_steps == 0 {
            return Err(LearnerError::Config {
                key: "num_envs",
                reason: "num_envs and rollout_steps must be ≥ 1".into(),
            });
        }
        Ok(())
    }

    pub fn batch_size(&self) -> usize {
        self.num_envs * self.rollout_steps
    }

    /// The actor a new run trains: `actor`, blind to the last action unless `sees_last_action`.
    pub fn actor_config(&self) -> ActorConfig {
        let mut actor = self.actor.clone();
        if !self.sees_last_action {
            actor.blind_inputs.extend(sim::observation::teacher_layout::LAST_ACTION);
        }
        actor
    }
}

/// Episode statistics over one iteration's finished episodes (`charts/…`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    pub episodes: usize,
    pub mean_return: f64,
    pub mean_length: f64,
    pub mean_gates: f64,
    pub mean_laps: f64,
    pub crash_rate: f64,
}

impl EpisodeSummary {
    pub fn from_batch(b: &RolloutBatch) -> Self {
        let n = b.episodes.len();
        if n == 0 {
            return Self::default();
        }
        let f = n as f64;
        let sum = |g: &dyn Fn(&crate::EpisodeInfo) -> f64| b.episodes.iter().map(g).sum::<f64>() / f;
        Self {
            episodes: n,
            mean_return: sum(&|e| e.ret),
            mean_length: sum(&|e| e.length as f64),
            mean_gates: sum(&|e| e.gates_passed as f64),
            mean_laps: sum(&|e| e.laps as f64),
            crash_rate: sum(&|e| e.crashed as u8 as f64),
        }
    }
}

/// One line of `metrics.jsonl`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct IterationReport {
    pub iteration: u64,
    /// `global_step`: env steps consumed so far.
    pub env_steps: u64,
    pub wall_s: f64,
    /// `charts/SPS` over the run.
    pub sps: f64,
    pub collect_s: f64,
    pub update_s: f64,
    pub lr_actor: f64,
    pub lr_critic: f64,
    pub episodes: EpisodeSummary,
    pub update: UpdateStats,
    pub eval: Option<EvalReport>,
}

/// What a finished run hands back.
pub struct TeacherOutcome {
    pub learner: PpoLearner,
    pub policy: Policy,
    pub env_steps: u64,
    pub iterations: u64,
    pub wall_s: f64,
    pub final_eval: Option<EvalReport>,
    /// The best periodic evaluation (its policy is `best_policy.bin`); `None` without any.
    pub best: Option<BestSoFar>,
}

/// Counters a resumed run continues from (saved as `train.json` inside the checkpoint).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
struct TrainState {
    iteration: u64,
    env_steps: u64,
    wall_s: f64,
    source_rng: [u64; 4],
    /// Absent in checkpoints written before the best-so-far policy existed.
    #[serde(default)]
    best: Option<BestSoFar>,
}

/// Options that are not part of the experiment's definition.
pub struct TrainOptions<'a> {
    pub out_dir: Option<&'a Path>,
    /// Continue from a checkpoint directory written by an earlier run.
    pub resume: Option<&'a Path>,
    /// Plain device (the learner uses `.autodiff()` on it).
    pub device: Device,
    /// Called after every iteration (logging, progress bars, tests).
    pub on_iteration: Option<&'a mut dyn FnMut(&IterationReport)>,
}

fn strip_evaluation_episodes(mut r: EvalReport) -> EvalReport {
    // Per-episode rows make metrics lines huge; the summary is what the log needs.
    r.episodes.clear();
    r
}

/// The learner of a new run: a fresh actor, or `init_policy`'s; the critic is always new.
fn new_learner(cfg: &TeacherConfig, device: &Device) -> Result<PpoLearner, LearnerError> {
    let Some(path) = &cfg.init_policy else {
        return PpoLearner::new(
            cfg.ppo.clone(),
            cfg.actor_config(),
            cfg.critic.clone(),
            cfg.num_envs,
            cfg.seed,
            device,
        );
    };
    // The path comes from the config, so an unreadable one is a config mistake (exit code 64).
    let bytes = fs::read(path).map_err(|e| LearnerError::Config {
        key: "init_policy",
        reason: format!("cannot read {}: {e}", path.display()),
    })?;
    let init = Policy::from_bytes(&bytes, device)?;
    if init.config().obs_dim() != TEACHER_OBS_DIM {
        return Err(LearnerError::Config {
            key: "init_policy",
            reason: format!(
                "{} takes {}-d observations, a teacher the {TEACHER_OBS_DIM}-d privileged state",
                path.display(),
                init.config().obs_dim()
            ),
        });
    }
    let critic = Critic::new(&cfg.critic, &mut Rng::derive(cfg.seed, 0x7eac_0001), device)?;
    let mut learner = PpoLearner::from_policy(
        cfg.ppo.clone(),
        &init,
        cfg.critic.clone(),
        critic,
        cfg.num_envs,
        cfg.seed,
        device,
    )?;
    learner.set_deterministic(cfg.actor.deterministic);
    Ok(learner)
}

/// Train a teacher on the track `cfg.env` names (or carries) until `cfg.total_steps` env steps.
pub fn train(cfg: &TeacherConfig, mut opts: TrainOptions<'_>) -> Result<TeacherOutcome, LearnerError> {
    cfg.validate()?;
    let track = cfg.env.resolve_track()?;
    let mut env_cfg = cfg.env.clone();
    env_cfg.student_obs = false;
    env_cfg.action_noise = ActionNoise::default();
    env_cfg.obs_noise = ObsNoise::default();
    let train_env = EnvConfig { action_noise: cfg.action_noise, obs_noise: cfg.obs_noise, ..env_cfg.clone() };

    let (mut learner, mut state) = match opts.resume {
        Some(dir) => {
            crate::checkpoint::recover_interrupted(dir)?;
            let mut learner = PpoLearner::load(dir, &opts.device)?;
            // The deterministic action is the config's, whatever the checkpoint was written with.
            learner.set_deterministic(cfg.actor.deterministic);
            let p = dir.join("train.json");
            let bytes = fs::read(&p).map_err(|e| LearnerError::io(&p, e))?;
            let mut state: TrainState = serde_json::from_slice(&bytes).map_err(|e| {
                LearnerError::Checkpoint { path: p.display().to_string(), reason: e.to_string() }
            })?;
            state.best = BestSoFar::reconcile(state.best.take(), opts.out_dir);
            (learner, state)
        }
        None => (new_learner(cfg, &opts.device)?, TrainState::default()),
    };
    // A resumed run's envs restart from fresh episodes: episode state is not checkpointed (the
    // seed is shifted so it does not replay the first run's starts).
    let env_seed = cfg.seed.wrapping_add(state.iteration.wrapping_mul(0x9E37_79B9));
    let venv = VecEnv::with_track(&train_env, track.clone(), cfg.num_envs, env_seed)?;
    let mut source = VecEnvSource::new(venv, cfg.rollout_steps, ActorInput::Teacher, cfg.seed)?;
    if opts.resume.is_some() {
        source.set_rng_state(state.source_rng);
    }

    let mut metrics = match opts.out_dir {
        Some(dir) => {
            fs::create_dir_all(dir).map_err(|e| LearnerError::io(dir, e))?;
            let toml = toml::to_string_pretty(cfg)
                .map_err(|e| LearnerError::Config { key: "config", reason: e.to_string() })?;
            let p = dir.join("config.toml");
            fs::write(&p, toml).map_err(|e| LearnerError::io(&p, e))?;
            let p = dir.join("metrics.jsonl");
            Some((
                fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(&p)
                    .map_err(|e| LearnerError::io(&p, e))?,
                p,
            ))
        }
        None => None,
    };

    let spec = source.spec();
    let mut batch = RolloutBatch::with_capacity(
        spec.t_len,
        spec.n_envs,
        spec.actor_obs_dim,
        spec.critic_obs_dim,
        spec.action_dim,
    );
    let batch_size = cfg.batch_size() as u64;
    let started = Instant::now();
    let wall0 = state.wall_s;
    let save = |learner: &PpoLearner, state: &TrainState| -> Result<(), LearnerError> {
        let Some(dir) = opts.out_dir else {
            return Ok(());
        };
        let mut files = learner.checkpoint_files()?;
        files.push((
            "train.json",
            serde_json::to_vec_pretty(state)
                .map_err(|e| LearnerError::Checkpoint { path: "train.json".into(), reason: e.to_string() })?,
        ));
        write_dir_atomic(&dir.join("checkpoint"), &files)
    };

    // Warm up the observation statistics on one rollout before the first update, so the first
    // gradient steps do not see raw positions and velocities (those samples count).
    if state.iteration == 0 && learner.version() == 0 {
        source.set_policy(&learner.policy()?, 0)?;
        source.next_rollout(&mut batch)?;
        learner.update_normalizers(&batch)?;
        state.env_steps += batch_size;
    }

    let mut last_eval = None;
    while state.env_steps < cfg.total_steps {
        let t0 = Instant::now();
        if cfg.anneal_lr {
            let frac = 1.0 - state.env_steps as f64 / cfg.total_steps as f64;
            learner.hyper.lr_actor = cfg.ppo.lr_actor * frac;
            learner.hyper.lr_critic = cfg.ppo.lr_critic * frac;
        }
        learner.hyper.train_actor = state.iteration >= cfg.critic_warmup;
        source.set_policy(&learner.policy()?, learner.version())?;
        source.next_rollout(&mut batch)?;
        let t1 = Instant::now();
        let update = learner.update(&batch)?;
        let t2 = Instant::now();
        state.iteration += 1;
        state.env_steps += batch_size;
        state.wall_s = wall0 + started.elapsed().as_secs_f64();
        state.source_rng = source.rng_state();

        let want_eval =
            cfg.eval.trials > 0 && cfg.eval_every > 0 && state.iteration % cfg.eval_every as u64 == 0;
        let eval = if want_eval {
            let policy = learner.policy()?;
            let r = evaluate_policy(&policy, ActorInput::Teacher, &env_cfg, track.clone(), &cfg.eval)?;
            let candidate = BestSoFar::of(state.iteration, state.env_steps, &r);
            BestSoFar::offer(&mut state.best, candidate, &policy, opts.out_dir)?;
            last_eval = Some(r.clone());
            Some(strip_evaluation_episodes(r))
        } else {
            None
        };
        let report = IterationReport {
            iteration: state.iteration,
            env_steps: state.env_steps,
            wall_s: state.wall_s,
            sps: (state.env_steps as f64) / state.wall_s.max(1e-9),
            collect_s: (t1 - t0).as_secs_f64(),
            update_s: (t2 - t1).as_secs_f64(),
            lr_actor: learner.hyper.lr_actor,
            lr_critic: learner.hyper.lr_critic,
            episodes: EpisodeSummary::from_batch(&batch),
            update,
            eval,
        };
        if let Some((file, path)) = metrics.as_mut() {
            let mut line = serde_json::to_vec(&report).map_err(|e| LearnerError::Checkpoint {
                path: path.display().to_string(),
                reason: e.to_string(),
            })?;
            line.push(b'\n');
            file.write_all(&line).map_err(|e| LearnerError::io(path, e))?;
        }
        if let Some(cb) = opts.on_iteration.as_mut() {
            cb(&report);
        }
        if cfg.checkpoint_every > 0 && state.iteration % cfg.checkpoint_every as u64 == 0 {
            save(&learner, &state)?;
        }
    }

    let policy = learner.policy()?;
    let final_eval = if cfg.eval.trials > 0 {
        match last_eval {
            Some(r) if cfg.eval_every > 0 && state.iteration % cfg.eval_every as u64 == 0 => Some(r),
            _ => Some(evaluate_policy(&policy, ActorInput::Teacher, &env_cfg, track, &cfg.eval)?),
        }
    } else {
        None
    };
    save(&learner, &state)?;
    if let Some(dir) = opts.out_dir {
        let p = dir.join("policy.bin");
        fs::write(&p, policy.to_bytes()?).map_err(|e| LearnerError::io(&p, e))?;
        if let Some(r) = &final_eval {
            let p = dir.join("eval.json");
            let json = serde_json::to_vec_pretty(r).map_err(|e| LearnerError::Checkpoint {
                path: p.display().to_string(),
                reason: e.to_string(),
            })?;
            fs::write(&p, json).map_err(|e| LearnerError::io(&p, e))?;
        }
    }
    Ok(TeacherOutcome {
        learner,
        policy,
        env_steps: state.env_steps,
        iterations: state.iteration,
        wall_s: state.wall_s,
        final_eval,
        best: state.best,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A partial `[ppo]` table changes the keys it names and keeps the teacher's epochs and
    /// minibatches (not `PpoConfig::default()`'s); a misspelt key still fails, by name.
    #[test]
    fn a_partial_ppo_table_keeps_the_teacher_defaults() {
        let cfg: TeacherConfig = toml::from_str("[ppo]\ntarget_kl = 0.02\n").unwrap();
        let d = TeacherConfig::default();
        assert_eq!((cfg.ppo.epochs, cfg.ppo.minibatches), (d.ppo.epochs, d.ppo.minibatches));
        assert_ne!(d.ppo.epochs, PpoConfig::default().epochs, "the test needs the defaults to differ");
        assert_eq!(cfg.ppo, PpoConfig { target_kl: Some(0.02), ..d.ppo });
        let err = toml::from_str::<TeacherConfig>("[ppo]\nepoch = 3\n").unwrap_err();
        assert!(err.to_string().contains("unknown field `epoch`"), "{err}");
    }

    /// The shipped Kidney recipe changes only what its header says (track, perception weight,
    /// target KL, evaluation cadence) and keeps the teacher's PPO epochs and minibatches.
    #[test]
    fn the_kidney_teacher_config_changes_only_what_it_says() {
        let cfg: TeacherConfig = toml::from_str(include_str!("../../configs/teacher-kidney.toml")).unwrap();
        cfg.validate().unwrap();
        let d = TeacherConfig::default();
        assert_eq!((cfg.env.track.as_str(), cfg.env.reward.perception), ("kidney", 0.005));
        assert_eq!(cfg.ppo.target_kl, Some(0.03));
        let mut reset = TeacherConfig { eval_every: d.eval_every, eval: d.eval, ..cfg };
        reset.env.track = d.env.track.clone();
        reset.env.reward.perception = d.env.reward.perception;
        reset.ppo.target_kl = d.ppo.target_kl;
        assert_eq!(reset, d);
    }

    /// The shipped robust-teacher stage parses, is valid, and changes only what it says: the
    /// budget, the evaluation cadence and the training-time actuation noise.
    #[test]
    fn the_robust_teacher_config_turns_on_actuation_noise_only_for_training() {
        let cfg: TeacherConfig =
            toml::from_str(include_str!("../../configs/teacher-splits-robust.toml")).unwrap();
        cfg.validate().unwrap();
        assert_eq!(cfg.action_noise, ActionNoise { std: 0.1, tau: 0.05 });
        assert!(!cfg.env.action_noise.is_on(), "evaluation and the shared env stay clean");
        let reset = TeacherConfig {
            total_steps: TeacherConfig::default().total_steps,
            eval_every: 0,
            eval: EvalConfig::default(),
            action_noise: ActionNoise::default(),
            ..cfg
        };
        assert_eq!(reset, TeacherConfig::default());
        let bad = TeacherConfig {
            action_noise: ActionNoise { std: f64::NAN, tau: 0.1 },
            ..TeacherConfig::default()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("teacher.action_noise"));
        let bad = TeacherConfig {
            obs_noise: ObsNoise { velocity: -0.1, ..ObsNoise::default() },
            ..TeacherConfig::default()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("teacher.obs_noise"));
    }

    /// The shipped randomisation stage starts from the robust teacher and randomises the vehicle,
    /// and the gate size by the section's default ±10 %, on the nominal aerodynamics.
    #[test]
    fn the_randomised_teacher_config_fine_tunes_the_robust_teacher_on_randomised_vehicles() {
        let cfg: TeacherConfig =
            toml::from_str(include_str!("../../configs/teacher-splits-dr.toml")).unwrap();
        cfg.validate().unwrap();
        assert_eq!(
            cfg.init_policy.as_deref(),
            Some(std::path::Path::new("artifacts/teacher-splits-robust.bin"))
        );
        let r = cfg.env.randomization;
        assert!(r.enabled);
        assert_eq!((r.mass, r.thrust_map, r.drag, r.gate_scale), (0.1, 0.2, 0.5, 0.1));
        assert_eq!(cfg.env.aero, sim::AeroModel::Nominal, "the realistic mode stays unseen");
        assert_eq!(cfg.action_noise, ActionNoise { std: 0.1, tau: 0.05 });
    }

    /// The shipped realistic-mode stages (Figure 8's and SplitS's) are one recipe in the realistic
    /// mode itself, with its default coefficients, from each track's earlier teacher.
    #[test]
    fn the_realistic_configs_fine_tune_in_the_realistic_mode_on_randomised_vehicles() {
        for (text, init) in [
            (include_str!("../../configs/teacher-figure8-realistic.toml"), "artifacts/teacher-figure8.bin"),
            (
                include_str!("../../configs/teacher-splits-realistic.toml"),
                "artifacts/teacher-splits-robust.bin",
            ),
        ] {
            let cfg: TeacherConfig = toml::from_str(text).unwrap();
            cfg.validate().unwrap();
            assert_eq!(cfg.init_policy.as_deref(), Some(std::path::Path::new(init)));
            assert_eq!(cfg.env.aero, sim::AeroModel::Realistic(sim::AeroCoeffs::default()));
            let r = cfg.env.randomization;
            assert!(r.enabled);
            assert_eq!((r.mass, r.thrust_map, r.drag, r.gate_scale), (0.1, 0.2, 0.5, 0.1));
        }
    }
}
