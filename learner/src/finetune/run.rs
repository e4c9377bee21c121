//! The Phase III driver: PPO on the corner student with an asymmetric critic (privileged
//! state), the method's schedule of rates / clip / frozen actor, evaluations, checkpoints and
//! exact resume.
//!
//! Per iteration k: the schedule sets [`PpoHyper`] (Algorithm 1 first
//! re-evaluates α when k is a multiple of N), one rollout is collected with the current policy,
//! and PPO updates. Environments restart at every checkpoint boundary from a seed derived from
//! (seed, segment), so a resumed run continues exactly where it stopped. Under `dir`:
//! `checkpoint/` (the PPO learner's files + `finetune.json`), `best_policy.bin` + `best.json`
//! (the best-evaluated policy of the phase on `rl.select`, every method's starting policy
//! included, see [`BestSoFar`]) and, at the end, `policy.bin`.

use std::fs;
use std::path::Path;
use std::time::Instant;

use policy::burn::tensor::Device;
use policy::{ActorConfig, Critic, CriticConfig, DeterministicAction, Policy};
use serde::{Deserialize, Serialize};
use sim::{EnvConfig, EvalConfig, EvalReport, Rng, TEACHER_OBS_DIM, Track, VecEnv};

use crate::best::BestSoFar;
use crate::checkpoint::write_dir_atomic;
use crate::error::LearnerError;
use crate::eval::evaluate_policy;
use crate::finetune::adaptive::{AdaptiveState, AlphaSource};
use crate::finetune::config::{FinetuneConfig, RlMethod};
use crate::imitation::run::{episode_metrics, eval_metrics};
use crate::metrics::{MetricsLine, MetricsSink, remove_phase, truncate_phase};
use crate::observe::{ActorInput, StudentObs};
use crate::ppo::{PpoHyper, PpoLearner, UpdateStats};
use crate::rollout::{RolloutBatch, RolloutSource};
use crate::vec_source::VecEnvSource;

/// Metrics phase of Phase III lines (iteration = PPO updates done; 0 = the initial evaluation).
pub const PHASE: &str = "rl";

/// Counters and schedule state saved with the checkpoint.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct RlState {
    iteration: u64,
    env_steps: u64,
    wall_s: f64,
    source_rng: Option<[u64; 4]>,
    adaptive: Option<AdaptiveState>,
    /// Training-episode returns since the last α update (`AlphaSource::Rollout`): sum, count.
    window: (f64, u64),
    /// Absent in checkpoints written before the phase kept its best policy.
    #[serde(default)]
    best: Option<BestSoFar>,
}

/// Everything one Phase III run needs.
pub struct RlSetup<'a> {
    pub cfg: &'a FinetuneConfig,
    pub method: RlMethod,
    /// The student's env: `student_obs = true`, `history` = H.
    pub env: &'a EnvConfig,
    /// What a student frame is.
    pub obs: &'a StudentObs,
    pub track: &'a Track,
    /// The imitation-trained student (`None` only for `scratch`).
    pub init: Option<&'a Policy>,
    /// Architecture of a `scratch` student.
    pub student: &'a ActorConfig,
    pub seed: u64,
    pub device: Device,
    pub dir: Option<&'a Path>,
    pub resume: bool,
    /// Stop (after checkpointing) once this many updates are done.
    pub stop_after_iterations: Option<u64>,
}

pub struct RlOutcome {
    pub policy: Policy,
    pub env_steps: u64,
    pub iterations: u64,
    pub finished: bool,
    pub adaptive: Option<AdaptiveState>,
    pub last_eval: Option<EvalReport>,
    pub wall_s: f64,
}

fn json_err(e: impl ToString) -> LearnerError {
    LearnerError::Checkpoint { path: "finetune.json".into(), reason: e.to_string() }
}

fn read_state(ckpt: &Path) -> Result<RlState, LearnerError> {
    let p = ckpt.join("finetune.json");
    serde_json::from_slice(&fs::read(&p).map_err(|e| LearnerError::io(&p, e))?).map_err(json_err)
}

/// Before resuming from `dir/checkpoint`: drops the Phase III lines of `metrics` written after
/// it (all of them when there is no checkpoint: the phase restarts). Call before opening the
/// metrics sink.
pub fn rewind_metrics(dir: &Path, metrics: &Path) -> Result<(), LearnerError> {
    let c = dir.join("checkpoint");
    if c.join("finetune.json").is_file() {
        truncate_phase(metrics, PHASE, read_state(&c)?.iteration)
    } else {
        remove_phase(metrics, PHASE)
    }
}

pub(crate) fn new_learner(s: &RlSetup<'_>) -> Result<PpoLearner, LearnerError> {
    let cfg = s.cfg;
    let ppo = cfg.ppo_for(s.method);
    let critic_cfg = CriticConfig::privileged(TEACHER_OBS_DIM);
    match (s.method, s.init) {
        (RlMethod::Scratch, _) => {
            Ok(PpoLearner::new(ppo, s.student.clone(), critic_cfg, cfg.num_envs, s.seed, &s.device)?)
        }
        (_, Some(init)) => {
            let critic = Critic::new(&critic_cfg, &mut Rng::derive(s.seed, 0xc217_0001), &s.device)?;
            let mut l =
                PpoLearner::from_policy(ppo, init, critic_cfg, critic, cfg.num_envs, s.seed, &s.device)?;
            l.set_log_std(&vec![cfg.init_log_std; init.action_dim()])?;
            Ok(l)
        }
        (m, None) => Err(LearnerError::Config {
            key: "rl.method",
            reason: format!("{m:?} needs an imitation-trained student"),
        }),
    }
}

/// Once PPO has updated the actor, the student's σ has been trained with the simulator's clamp
/// in the loop, as a teacher's is, so its deterministic action (evaluations, `best_policy.bin`,
/// the final student) becomes the executed mean `E[clamp(μ + σε)]`. Before that — r_init, the
/// critic warm-up — it is still the imitation student, whose σ is a placeholder and whose centre
/// is what it was trained to fly. Flying the centre of a student fine-tuned at σ 0.05 crashed in
/// 96 of 100 trials where its executed mean crashed in 49 (docs/results.md, "Algorithm 1 from a
/// student that flies").
pub(crate) fn acts_at_executed_mean_once_trained(learner: &mut PpoLearner, update: &PpoHyper) {
    if update.train_actor {
        learner.set_deterministic(DeterministicAction::ExecutedMean);
    }
}

fn source_for_segment(
    s: &RlSetup<'_>,
    segment: u64,
    rng: Option<[u64; 4]>,
) -> Result<VecEnvSource, LearnerError> {
    let env_seed = Rng::derive(s.seed, 0x5e6_0000 + segment).next_u64();
    let venv = VecEnv::with_track(s.env, s.track.clone(), s.cfg.num_envs, env_seed)?;
    let mut src = VecEnvSource::new(venv, s.cfg.rollout_steps, ActorInput::Student(s.obs.clone()), s.seed)?;
    if let Some(r) = rng {
        src.set_rng_state(r);
    }
    Ok(src)
}

fn evaluate(s: &RlSetup<'_>, policy: &Policy, protocol: &EvalConfig) -> Result<EvalReport, LearnerError> {
    let mut r =
        evaluate_policy(policy, ActorInput::Student(s.obs.clone()), s.env, s.track.clone(), protocol)?;
    r.episodes.clear();
    Ok(r)
}

/// Evaluates the learner's current policy on `rl.eval` (returned, and logged into `line`) and
/// offers it as the phase's best so far, ranked on `rl.select` (logged as `select/…`) when that
/// has trials; `best_policy.bin` is written when it beats the last one.
fn evaluate_and_offer(
    s: &RlSetup<'_>,
    learner: &PpoLearner,
    best: &mut Option<BestSoFar>,
    (iteration, env_steps): (u64, u64),
    line: &mut MetricsLine,
) -> Result<EvalReport, LearnerError> {
    let policy = learner.policy()?;
    let r = evaluate(s, &policy, &s.cfg.eval)?;
    eval_metrics(line, &r);
    let candidate = if s.cfg.select.trials > 0 {
        let sel = evaluate(s, &policy, &s.cfg.select)?;
        line.set("select/mean_return", sel.mean_return).set("select/success_rate", sel.success_rate);
        BestSoFar::of(iteration, env_steps, &sel)
    } else {
        BestSoFar::of(iteration, env_steps, &r)
    };
    BestSoFar::offer(best, candidate, &policy, s.dir)?;
    Ok(r)
}

fn update_metrics(line: &mut MetricsLine, u: &UpdateStats) {
    line.set("losses/policy_loss", u.policy_loss as f64)
        .set("losses/value_loss", u.value_loss as f64)
        .set("losses/entropy", u.entropy as f64)
        .set("losses/approx_kl", u.approx_kl as f64)
        .set("losses/clipfrac", u.clip_frac as f64)
        .set("losses/explained_variance", u.explained_variance as f64)
        .set("charts/action_std", u.action_std as f64)
        .set("charts/reward_scale", u.reward_scale as f64);
}

/// The method's schedule for update `k` (0-based) after `env_steps` training steps: learning
/// rates, clip range and whether the actor trains. `adaptive` is Algorithm 1's state (`ours`;
/// `None` before r_init is known: the configured starting values). Shared with the learner
/// service, which feeds the same loop from remote actors.
pub fn apply_schedule(
    method: RlMethod,
    cfg: &FinetuneConfig,
    k: u64,
    env_steps: u64,
    adaptive: Option<&AdaptiveState>,
    hyper: &mut PpoHyper,
) {
    match method {
        RlMethod::Ours => {
            let a = &cfg.adaptive;
            hyper.train_actor = !a.actor_frozen(k);
            let (lr_actor, lr_critic, clip) = match adaptive {
                Some(state) => (state.lr_actor, state.lr_critic, state.clip),
                None => (a.lr_actor, a.lr_critic, a.clip),
            };
            hyper.lr_actor = lr_actor;
            hyper.lr_critic = lr_critic;
            hyper.clip = clip as f32;
        }
        RlMethod::Pirlnav => {
            let r = cfg.pirlnav.rates(k, cfg.planned_updates());
            hyper.train_actor = r.train_actor;
            hyper.lr_actor = r.lr_actor;
            hyper.lr_critic = r.lr_critic;
            hyper.clip = cfg.pirlnav.clip as f32;
        }
        RlMethod::Vanilla | RlMethod::Scratch => {
            let frac = if cfg.anneal_lr { 1.0 - env_steps as f64 / cfg.total_steps as f64 } else { 1.0 };
            hyper.train_actor = true;
            hyper.lr_actor = cfg.ppo.lr_actor * frac;
            hyper.lr_critic = cfg.ppo.lr_critic * frac;
            hyper.clip = cfg.ppo.clip;
        }
    }
}

/// Runs (or continues) Phase III until its budget of training env steps.
pub fn run_finetune(s: &RlSetup<'_>, metrics: &mut MetricsSink<'_>) -> Result<RlOutcome, LearnerError> {
    let cfg = s.cfg;
    cfg.validate()?;
    if s.method == RlMethod::Ours {
        cfg.adaptive.check_rollout_window(cfg.rollout_steps, s.env.max_steps)?;
    }
    if !s.env.student_obs {
        return Err(LearnerError::Config {
            key: "env.student_obs",
            reason: "the student needs corner frames".into(),
        });
    }
    let ckpt = s.dir.map(|d| d.join("checkpoint"));
    let resume_from = ckpt.as_ref().filter(|c| s.resume && c.join("finetune.json").is_file());
    let (mut learner, mut st) = match resume_from {
        Some(c) => {
            let mut st = read_state(c)?;
            st.best = BestSoFar::reconcile(st.best.take(), s.dir);
            (PpoLearner::load(c, &s.device)?, st)
        }
        None => (new_learner(s)?, RlState::default()),
    };
    let started = Instant::now();
    let wall0 = st.wall_s;
    let batch_size = cfg.batch_size();
    let mut last_eval = None;

    // The starting policy is evaluated once, as the first candidate of every method's selection
    // (a fine-tuning that only loses, as vanilla's first update at lr 3e-4 did with an approx KL
    // of 3.7, keeps what it was given). For Ours it is Algorithm 1, line 2: r_init (with
    // `Rollout` it is the warm-up's training return, measured below; the evaluation is still
    // logged as a baseline).
    let alpha_source = cfg.adaptive.alpha_source;
    let ours = s.method == RlMethod::Ours;
    let evaluate_start = st.iteration == 0
        && if ours { st.adaptive.is_none() } else { st.best.is_none() && cfg.eval_every > 0 };
    if evaluate_start {
        let mut line = MetricsLine::new(PHASE, 0, 0);
        let r = evaluate_and_offer(s, &learner, &mut st.best, (0, 0), &mut line)?;
        if ours && alpha_source == AlphaSource::Eval {
            let state = AdaptiveState::new(&cfg.adaptive, r.mean_return);
            line.set("charts/r_init", state.r_init).set("charts/alpha", 1.0);
            st.adaptive = Some(state);
        }
        metrics.write(&line)?;
        last_eval = Some(r);
    }

    let mut source = source_for_segment(s, st.iteration / cfg.checkpoint_every as u64, st.source_rng)?;
    let spec = source.spec();
    let mut batch = RolloutBatch::with_capacity(
        spec.t_len,
        spec.n_envs,
        spec.actor_obs_dim,
        spec.critic_obs_dim,
        spec.action_dim,
    );
    // Warm up the observation statistics (the critic's are new; a frozen IL normaliser ignores
    // this) on one rollout before the first update. Those samples count.
    if st.iteration == 0 && st.env_steps == 0 {
        source.set_policy(&learner.policy()?, 0)?;
        source.next_rollout(&mut batch)?;
        learner.update_normalizers(&batch)?;
        st.env_steps += batch_size;
    }

    let save = |learner: &PpoLearner, st: &RlState| -> Result<(), LearnerError> {
        let Some(c) = &ckpt else { return Ok(()) };
        let mut files = learner.checkpoint_files()?;
        files.push(("finetune.json", serde_json::to_vec_pretty(st).map_err(json_err)?));
        write_dir_atomic(c, &files)
    };

    while st.env_steps < cfg.total_steps {
        let k = st.iteration;
        if k > 0 && k.is_multiple_of(cfg.checkpoint_every as u64) {
            source = source_for_segment(s, k / cfg.checkpoint_every as u64, Some(source.rng_state()))?;
        }
        let mut line = MetricsLine::new(PHASE, k + 1, 0);
        // The schedule of this update.
        let t0 = Instant::now();
        match s.method {
            RlMethod::Ours => {
                let a = &cfg.adaptive;
                if a.evaluates_at(k) {
                    let ev = evaluate_and_offer(s, &learner, &mut st.best, (k, st.env_steps), &mut line)?;
                    let r = match alpha_source {
                        AlphaSource::Eval => Some(ev.mean_return),
                        AlphaSource::Rollout => {
                            let (sum, n) = std::mem::take(&mut st.window);
                            (n > 0).then(|| sum / n as f64)
                        }
                    };
                    match (r, st.adaptive.as_mut()) {
                        (Some(r), Some(state)) => {
                            state.observe(a, r);
                        }
                        // The first window is the frozen warm-up: r_init.
                        (Some(r), None) => st.adaptive = Some(AdaptiveState::new(a, r)),
                        (None, _) => {}
                    }
                    last_eval = Some(ev);
                }
                if let Some(state) = &st.adaptive {
                    line.set("charts/alpha", state.alpha).set("charts/r_init", state.r_init);
                }
            }
            RlMethod::Pirlnav | RlMethod::Vanilla | RlMethod::Scratch => {}
        }
        apply_schedule(s.method, cfg, k, st.env_steps, st.adaptive.as_ref(), &mut learner.hyper);
        let eval_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        source.set_policy(&learner.policy()?, learner.version())?;
        source.next_rollout(&mut batch)?;
        let t2 = Instant::now();
        let hyper = learner.hyper.clone();
        let u = learner.update(&batch)?;
        acts_at_executed_mean_once_trained(&mut learner, &hyper);
        let update_s = t2.elapsed().as_secs_f64();
        st.iteration += 1;
        st.env_steps += batch_size;
        st.source_rng = Some(source.rng_state());
        st.wall_s = wall0 + started.elapsed().as_secs_f64();
        for e in source.last_episodes() {
            st.window.0 += e.episode_return;
            st.window.1 += 1;
        }

        if s.method != RlMethod::Ours
            && cfg.eval_every > 0
            && st.iteration.is_multiple_of(cfg.eval_every as u64)
        {
            let r = evaluate_and_offer(s, &learner, &mut st.best, (st.iteration, st.env_steps), &mut line)?;
            last_eval = Some(r);
        }
        line.global_step = st.env_steps;
        line.set("charts/lr_actor", if hyper.train_actor { hyper.lr_actor } else { 0.0 })
            .set("charts/lr_critic", hyper.lr_critic)
            .set("charts/clip", hyper.clip as f64)
            .set("charts/actor_frozen", (!hyper.train_actor) as u8 as f64)
            .set("perf/SPS", batch_size as f64 / (t2 - t1).as_secs_f64().max(1e-9))
            .set("perf/collect_s", (t2 - t1).as_secs_f64())
            .set("perf/update_s", update_s)
            .set("perf/eval_s", eval_s)
            .set("perf/wall_s", st.wall_s);
        episode_metrics(&mut line, source.last_episodes());
        update_metrics(&mut line, &u);
        metrics.write(&line)?;

        if st.iteration.is_multiple_of(cfg.checkpoint_every as u64) {
            save(&learner, &st)?;
        }
        if s.stop_after_iterations.is_some_and(|n| st.iteration >= n) && st.env_steps < cfg.total_steps {
            if !st.iteration.is_multiple_of(cfg.checkpoint_every as u64) {
                return Err(LearnerError::Config {
                    key: "rl.stop_after_iterations",
                    reason: "must be a multiple of rl.checkpoint_every (resume happens at checkpoints)"
                        .into(),
                });
            }
            return Ok(RlOutcome {
                policy: learner.policy()?,
                env_steps: st.env_steps,
                iterations: st.iteration,
                finished: false,
                adaptive: st.adaptive.clone(),
                last_eval,
                wall_s: st.wall_s,
            });
        }
    }
    save(&learner, &st)?;
    let policy = learner.policy()?;
    if let Some(dir) = s.dir {
        let p = dir.join("policy.bin");
        fs::write(&p, policy.to_bytes()?).map_err(|e| LearnerError::io(&p, e))?;
    }
    Ok(RlOutcome {
        policy,
        env_steps: st.env_steps,
        iterations: st.iteration,
        finished: true,
        adaptive: st.adaptive,
        last_eval,
        wall_s: st.wall_s,
    })
}
