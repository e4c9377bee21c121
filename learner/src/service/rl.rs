//! Phase III (RL fine-tuning) served over gRPC: the on-policy loop of `finetune::run_finetune`
//! — the same learner construction (`new_learner`: the IL student plus a fresh privileged critic,
//! or a fresh student for `scratch`) and the same per-update schedule (`apply_schedule`: ours,
//! vanilla, PIRLNav, scratch) — fed by [`GrpcSource`] instead of an in-process vec-env.
//!
//! Algorithm 1's evaluations are the coordinator's: before the first rollout the learner asks
//! for r_init (an evaluation of the IL student), and every N updates it publishes the policy,
//! asks for α (`alpha_request_version`) and waits for `Control { alpha }`, which it applies with
//! `AdaptiveState::apply`. Writes `rl/checkpoint/` (PPO files + `service.json`) and
//! `rl/policy.bin`; a restarted learner resumes from the checkpoint.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use policy::burn::tensor::Device;
use policy::{ActorConfig, Policy};
use proto::v1::{IterationMetrics, LearnerProgress};
use proto::{CriticInput, ObsMode, Phase};
use serde::{Deserialize, Serialize};
use sim::{EnvConfig, TEACHER_OBS_DIM};
use tokio::sync::mpsc;
use transport::ingest::VersionCell;

use crate::checkpoint::write_dir_atomic;
use crate::error::LearnerError;
use crate::finetune::run::{acts_at_executed_mean_once_trained, apply_schedule, new_learner};
use crate::finetune::{AdaptiveState, FinetuneConfig, RlMethod, RlSetup};
use crate::observe::StudentObs;
use crate::ppo::PpoLearner;
use crate::rollout::{RolloutBatch, RolloutSource, SourceSpec};
use crate::service::hub::PolicyHub;
use crate::service::ledger::Ledger;
use crate::service::progress::Progress;
use crate::service::run::io_err;
use crate::service::sink::{Admission, BatchShape, LearnerSink, pacing};
use crate::service::source::GrpcSource;
use crate::teacher::EpisodeSummary;

/// Counters and Algorithm 1's state a restarted learner continues from (`rl/checkpoint/service.json`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
struct RlState {
    accepted: u64,
    iterations: u64,
    warmed: bool,
    restarts: u32,
    adaptive: Option<AdaptiveState>,
    /// The iteration whose α (or r_init) `adaptive` already holds: saved before that iteration's
    /// update, so a learner restarted in between must not apply it a second time.
    #[serde(default)]
    alpha_at: Option<u64>,
}

/// What the RL phase needs from the plan.
pub struct RlPhase<'a> {
    pub method: RlMethod,
    pub cfg: &'a FinetuneConfig,
    /// The student's env (history H).
    pub env: &'a EnvConfig,
    /// Corner or embedding frames.
    pub obs: &'a StudentObs,
    pub student: &'a ActorConfig,
    /// The IL student (`None` for `scratch`).
    pub init: Option<&'a Policy>,
    pub seed: u64,
    /// Published versions are `base_version + updates (+1 after the warm-up)`.
    pub base_version: u64,
    pub dir: PathBuf,
    pub device: Device,
    pub checkpoint_every: u64,
    pub queue: usize,
    pub max_policy_lag: u64,
}

pub struct RlWires {
    pub sink: LearnerSink,
    pub hub: PolicyHub,
    pub version: VersionCell,
    pub progress: Progress,
}

fn read_state(p: &Path) -> Result<RlState, LearnerError> {
    let bytes = fs::read(p).map_err(|e| io_err(p, e))?;
    serde_json::from_slice(&bytes).map_err(|e| io_err(p, e))
}

fn save(dir: &Path, learner: &PpoLearner, st: &RlState) -> Result<(), LearnerError> {
    let mut files = learner.checkpoint_files()?;
    files.push(("service.json", serde_json::to_vec_pretty(st).map_err(|e| io_err(dir, e))?));
    write_dir_atomic(&dir.join("checkpoint"), &files)
}

pub fn algorithm(method: RlMethod) -> &'static str {
    match method {
        RlMethod::Ours => "ours",
        RlMethod::Vanilla => "vanilla",
        RlMethod::Pirlnav => "pirlnav",
        RlMethod::Scratch => "scratch",
    }
}

/// Runs (or resumes) the phase to its budget; returns the fine-tuned student and its version.
/// `None` when the coordinator stopped the run while the learner waited for α.
pub fn run_rl(ph: &RlPhase<'_>, w: &RlWires) -> Result<Option<(Policy, u64)>, LearnerError> {
    let cfg = ph.cfg;
    fs::create_dir_all(&ph.dir).map_err(|e| io_err(&ph.dir, e))?;
    let state_path = ph.dir.join("checkpoint").join("service.json");
    let track = ph.env.resolve_track()?;
    let (mut learner, mut st) = if state_path.is_file() {
        let mut st = read_state(&state_path)?;
        st.restarts += 1;
        (PpoLearner::load(&ph.dir.join("checkpoint"), &ph.device)?, st)
    } else {
        let setup = RlSetup {
            cfg,
            method: ph.method,
            env: ph.env,
            obs: ph.obs,
            track: &track,
            init: ph.init,
            student: ph.student,
            seed: ph.seed,
            device: ph.device.clone(),
            dir: None,
            resume: false,
            stop_after_iterations: None,
        };
        (new_learner(&setup)?, RlState::default())
    };
    let published = |l: &PpoLearner, st: &RlState| ph.base_version + l.version() + u64::from(st.warmed);
    let h = ph.env.history;
    let frame = ph.obs.frame_dim(ph.env);
    let mode = if ph.obs.mode().uses_pixels() { ObsMode::EmbeddingFrames } else { ObsMode::CornerFrames };
    let shape = BatchShape {
        phase: Phase::Rl,
        obs_mode: mode,
        obs_dim: frame,
        critic_input: CriticInput::Privileged { dim: TEACHER_OBS_DIM },
        action_dim: 4,
        steps: cfg.rollout_steps,
        history_len: h,
    };
    let (tx, rx) = mpsc::channel(ph.queue.max(1));
    let spec = SourceSpec {
        n_envs: cfg.num_envs,
        t_len: cfg.rollout_steps,
        actor_obs_dim: h * frame,
        critic_obs_dim: TEACHER_OBS_DIM,
        action_dim: 4,
    };
    let (pacing, position) = pacing(ph.max_policy_lag);
    let meta = (Phase::Rl, mode, h);
    let mut source =
        GrpcSource::new(spec, meta, (rx, position), (w.version.clone(), st.accepted), w.hub.clone());
    w.sink.switch(
        shape,
        Ledger::new(cfg.total_steps, st.accepted, cfg.num_envs, cfg.rollout_steps),
        tx,
        Admission::Paced(pacing),
    );
    let report = |l: &PpoLearner, st: &RlState, wall: f64, done: bool| {
        let (hy, v) = (l.hyper.clone(), published(l, st));
        let (alpha, r_init) = st.adaptive.as_ref().map_or((None, None), |a| (Some(a.alpha), Some(a.r_init)));
        w.progress.update(|p: &mut LearnerProgress| {
            p.accepted_samples = st.accepted;
            p.iterations = st.iterations;
            p.policy_version = v;
            p.phase_done = done;
            p.lr_actor = if hy.train_actor { hy.lr_actor } else { 0.0 };
            p.lr_critic = hy.lr_critic;
            p.clip_epsilon = f64::from(hy.clip);
            p.restarts = st.restarts;
            if alpha.is_some() {
                p.alpha = alpha;
                p.r_init = r_init;
            }
            p.samples_per_second = st.accepted as f64 / wall.max(1e-9);
            p.updates_per_second = st.iterations as f64 / wall.max(1e-9);
        });
    };
    let started = Instant::now();
    let mut batch = RolloutBatch::default();
    report(&learner, &st, 1.0, false);
    while st.accepted < cfg.total_steps {
        let k = st.iterations;
        if ph.method == RlMethod::Ours {
            // Algorithm 1, line 2 (r_init of the pretrained policy) and every N updates (α).
            let first = st.adaptive.is_none();
            if (first || cfg.adaptive.evaluates_at(k)) && st.alpha_at != Some(k) {
                let v = published(&learner, &st);
                source.set_policy(&learner.policy()?, v)?;
                let Some((alpha, r_init)) = w.progress.request_alpha(v) else { return Ok(None) };
                match st.adaptive.as_mut() {
                    None => st.adaptive = Some(AdaptiveState::new(&cfg.adaptive, r_init.unwrap_or(0.0))),
                    Some(a) => a.apply(&cfg.adaptive, alpha),
                }
                st.alpha_at = Some(k);
                save(&ph.dir, &learner, &st)?;
            }
        }
        apply_schedule(ph.method, cfg, k, st.accepted, st.adaptive.as_ref(), &mut learner.hyper);
        source.set_policy(&learner.policy()?, published(&learner, &st))?;
        let t0 = Instant::now();
        source.next_rollout(&mut batch)?;
        let t1 = Instant::now();
        // Versions between the oldest piece's policy and the one this update changes.
        let lag = published(&learner, &st).saturating_sub(batch.meta.policy_version);
        st.accepted += batch.len() as u64;
        if st.warmed {
            let hyper = learner.hyper.clone();
            let u = learner.update(&batch)?;
            acts_at_executed_mean_once_trained(&mut learner, &hyper);
            st.iterations += 1;
            let ep = EpisodeSummary::from_batch(&batch);
            let mut m = IterationMetrics {
                iteration: st.iterations,
                global_step: st.accepted,
                series: "rl".into(),
                ..IterationMetrics::default()
            };
            let mut put = |k: &str, v: f64| {
                if v.is_finite() {
                    m.values.insert(k.to_string(), v);
                }
            };
            if ep.episodes > 0 {
                put("charts/episodic_return", ep.mean_return);
                put("charts/episodic_length", ep.mean_length);
                put("charts/crash_rate", ep.crash_rate);
            }
            put("charts/lr_actor", if hyper.train_actor { hyper.lr_actor } else { 0.0 });
            put("charts/lr_critic", hyper.lr_critic);
            put("charts/clip", f64::from(hyper.clip));
            put("charts/actor_frozen", f64::from(u8::from(!hyper.train_actor)));
            if let Some(a) = &st.adaptive {
                put("charts/alpha", a.alpha);
                put("charts/r_init", a.r_init);
            }
            put("losses/policy_loss", f64::from(u.policy_loss));
            put("losses/value_loss", f64::from(u.value_loss));
            put("losses/entropy", f64::from(u.entropy));
            put("losses/approx_kl", f64::from(u.approx_kl));
            put("losses/explained_variance", f64::from(u.explained_variance));
            put("perf/wait_s", (t1 - t0).as_secs_f64());
            put("perf/update_s", t1.elapsed().as_secs_f64());
            put("perf/policy_lag", lag as f64);
            w.progress.push_metrics(m);
        } else {
            // Warm up the critic's observation statistics on one rollout first, as
            // `run_finetune` does (those samples count).
            learner.update_normalizers(&batch)?;
            st.warmed = true;
        }
        if st.iterations.is_multiple_of(ph.checkpoint_every.max(1)) || st.accepted >= cfg.total_steps {
            save(&ph.dir, &learner, &st)?;
        }
        report(&learner, &st, started.elapsed().as_secs_f64(), false);
    }
    let policy = learner.policy()?;
    let v = published(&learner, &st);
    source.set_policy(&policy, v)?;
    save(&ph.dir, &learner, &st)?;
    let p = ph.dir.join("policy.bin");
    fs::write(&p, policy.to_bytes()?).map_err(|e| io_err(&p, e))?;
    w.sink.close();
    report(&learner, &st, started.elapsed().as_secs_f64(), true);
    tracing::info!(accepted = st.accepted, version = v, "RL phase budget reached");
    Ok(Some((policy, v)))
}
