//! The Phase II driver: rounds of collect → aggregate → train, with checkpoints at round
//! boundaries and exact resume.
//!
//! Round r collects on fresh environments seeded from (seed, r) with its own mixing stream, so a
//! run resumed at a round boundary replays exactly what an uninterrupted run does. Under `dir`:
//! `data/round-NNN.bin` (that round's frames, written once), `checkpoint/` (student, Adam,
//! `state.json`), `snapshots/round-NNN.bin` with `il.snapshots` and, at the end, `student.bin`.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use policy::burn::tensor::Device;
use policy::{ActorConfig, Policy};
use serde::{Deserialize, Serialize};
use sim::{EnvConfig, EvalReport, Rng, Track};

use crate::checkpoint::{write_dir_atomic, write_file_atomic};
use crate::error::LearnerError;
use crate::eval::evaluate_policy;
use crate::imitation::aux_target;
use crate::imitation::collect::{CollectOutput, CollectSpec, collect};
use crate::imitation::config::ImitationConfig;
use crate::imitation::dataset::FrameDataset;
use crate::imitation::expert::Expert;
use crate::imitation::snapshots::Snapshots;
use crate::imitation::trainer::StudentTrainer;
use crate::metrics::{MetricsLine, MetricsSink, remove_phase, truncate_phase};
use crate::observe::{ActorInput, StudentObs};

/// Metrics phase of the loss lines (iteration = gradient step).
pub const PHASE_STEPS: &str = "il";
/// Metrics phase of the per-round lines (iteration = rounds done).
pub const PHASE_ROUNDS: &str = "il_round";

/// Counters saved with the checkpoint.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct IlState {
    rounds_done: usize,
    env_steps: u64,
    grad_steps: u64,
    shuffle_rng: [u64; 4],
    wall_s: f64,
}

/// Everything one Phase II run needs.
pub struct IlSetup<'a> {
    pub cfg: &'a ImitationConfig,
    pub student: &'a ActorConfig,
    /// The student's env: `student_obs = true`, `history` = H.
    pub env: &'a EnvConfig,
    /// What a student frame is.
    pub obs: &'a StudentObs,
    pub track: &'a Track,
    pub teacher: &'a Expert,
    pub seed: u64,
    /// Plain device (training uses `.autodiff()` on it).
    pub device: Device,
    /// Where data, checkpoints and the final student go (`None`: memory only, no resume).
    pub dir: Option<&'a Path>,
    /// Continue from `dir/checkpoint` when it exists.
    pub resume: bool,
    /// Stop (after checkpointing) once this many rounds are done — for interruption tests and
    /// time-sliced runs.
    pub stop_after_rounds: Option<usize>,
}

/// What a Phase II run hands back.
pub struct IlOutcome {
    pub policy: Policy,
    pub env_steps: u64,
    pub grad_steps: u64,
    pub rounds_done: usize,
    /// False when stopped early by `stop_after_rounds`.
    pub finished: bool,
    pub last_eval: Option<EvalReport>,
    pub wall_s: f64,
}

fn data_path(dir: &Path, round: usize) -> PathBuf {
    dir.join("data").join(format!("round-{round:03}.bin"))
}

fn json_err(path: &str, e: impl ToString) -> LearnerError {
    LearnerError::Checkpoint { path: path.into(), reason: e.to_string() }
}

/// Where a round's data comes from: [`collect`] on in-process environments, or remote actors
/// (the learner service). Given the round's spec, the expert and the student being trained, it
/// returns `spec.num_envs × spec.steps_per_env` labelled samples of the β-mixture.
pub trait RoundSource {
    fn collect_round(
        &mut self,
        round: usize,
        spec: &CollectSpec<'_>,
        teacher: &Expert,
        student: &StudentTrainer,
        mix: &mut Rng,
    ) -> Result<CollectOutput, LearnerError>;
}

/// [`collect`] on fresh in-process environments (what [`run_imitation`] uses).
pub struct InProcessRounds;

impl RoundSource for InProcessRounds {
    fn collect_round(
        &mut self,
        _round: usize,
        spec: &CollectSpec<'_>,
        teacher: &Expert,
        student: &StudentTrainer,
        mix: &mut Rng,
    ) -> Result<CollectOutput, LearnerError> {
        // The student acts with its current weights (only needed when it can act).
        let student = if spec.beta < 1.0 { Some(student.policy()?) } else { None };
        collect(spec, teacher, student.as_ref(), mix)
    }
}

/// Runs (or continues) Phase II until its budget is collected and trained on.
pub fn run_imitation(s: &IlSetup<'_>, metrics: &mut MetricsSink<'_>) -> Result<IlOutcome, LearnerError> {
    run_imitation_with(s, &mut InProcessRounds, metrics)
}

/// [`run_imitation`] with the rounds' data from `source`.
pub fn run_imitation_with(
    s: &IlSetup<'_>,
    source: &mut dyn RoundSource,
    metrics: &mut MetricsSink<'_>,
) -> Result<IlOutcome, LearnerError> {
    let cfg = s.cfg;
    cfg.validate()?;
    if !s.env.student_obs || s.student.obs_dim() != s.obs.window_dim(s.env) {
        return Err(LearnerError::Config {
            key: "il.student",
            reason: format!(
                "student input {} must be the env's H × student frame = {}",
                s.student.obs_dim(),
                s.obs.window_dim(s.env)
            ),
        });
    }
    let label_dim = aux_target::label_dim(cfg.aux_weight > 0.0);
    let new_dataset = || FrameDataset::new(s.obs.frame_dim(s.env), label_dim, s.obs.mode().pad());
    let ckpt = s.dir.map(|d| d.join("checkpoint"));
    let resume_from = ckpt.as_ref().filter(|c| s.resume && c.join("state.json").is_file());
    let (mut trainer, mut st, mut data) = match resume_from {
        Some(c) => {
            let trainer = StudentTrainer::load(c, &s.device, cfg.threads, cfg.max_grad_norm, cfg.aux_weight)?
                .with_loss(cfg.loss);
            let st = read_state(c)?;
            let dir = s.dir.expect("resume has a dir");
            let mut data = new_dataset();
            for r in 0..st.rounds_done {
                let p = data_path(dir, r);
                let bytes = fs::read(&p).map_err(|e| LearnerError::io(&p, e))?;
                data.append(&FrameDataset::from_bytes(&bytes)?)?;
            }
            (trainer, st, data)
        }
        None => {
            let trainer = StudentTrainer::new(
                s.student,
                s.seed,
                &s.device,
                cfg.threads,
                cfg.max_grad_norm,
                cfg.aux_weight,
            )?
            .with_loss(cfg.loss);
            let st = IlState { shuffle_rng: Rng::derive(s.seed, 0x5bad_0001).state(), ..IlState::default() };
            (trainer, st, new_dataset())
        }
    };
    let mut snapshots = Snapshots::new(cfg.snapshots, cfg.rounds, st.rounds_done, s.dir, &s.device)?;
    let mut shuffle = Rng::from_state(st.shuffle_rng);
    let plan = cfg.steps_per_env();
    let started = Instant::now();
    let wall0 = st.wall_s;
    let mut last_eval = None;
    let (mut idx, mut windows, mut labels, mut perm) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::<u32>::new());

    while st.rounds_done < cfg.rounds {
        let r = st.rounds_done;
        let beta = cfg.beta_at(r);
        // 1. Collect with the β-mixture; the student acts with its current weights.
        let t0 = Instant::now();
        let spec = CollectSpec {
            env: s.env,
            obs: s.obs,
            track: s.track,
            num_envs: cfg.num_envs,
            steps_per_env: plan[r],
            env_seed: Rng::derive(s.seed, 0xda99_0000 + r as u64).next_u64(),
            beta,
            rollin: cfg.rollin,
            record_executed: false,
            aux_labels: cfg.aux_weight > 0.0,
        };
        let mut mix = Rng::derive(s.seed, 0xda99_1000 + r as u64);
        let out = source.collect_round(r, &spec, s.teacher, &trainer, &mut mix)?;
        if let Some(dir) = s.dir {
            write_file_atomic(&data_path(dir, r), &out.data.to_bytes())?;
        }
        data.append(&out.data)?;
        st.env_steps += out.data.len() as u64;
        if r == 0 {
            let n = data.len();
            let k = cfg.norm_samples.clamp(1, n);
            let sample: Vec<usize> = (0..k).map(|i| i * n / k).collect();
            trainer.fit_normalizer(&data, &sample, s.env.history)?;
        }
        let collect_s = t0.elapsed().as_secs_f64();

        // 2. Train on the aggregate: this round's share of the gradient steps, minibatches
        //    drawn without replacement from a fresh permutation, reshuffled when exhausted.
        let t1 = Instant::now();
        let until = cfg.grad_steps_through(r);
        perm.clear();
        let mut pos = usize::MAX;
        let (mut loss_sum, mut aux_sum, mut loss_n) = (0.0f64, 0.0f64, 0usize);
        let round_start = st.grad_steps;
        while st.grad_steps < until {
            let b = cfg.batch_size.min(data.len());
            if pos == usize::MAX || pos + b > perm.len() {
                perm.clear();
                perm.extend(0..data.len() as u32);
                shuffle_u32(&mut perm, &mut shuffle);
                pos = 0;
            }
            idx.clear();
            idx.extend(perm[pos..pos + b].iter().map(|&i| i as usize));
            pos += b;
            data.gather_windows(&idx, s.env.history, &mut windows);
            data.gather_labels(&idx, &mut labels);
            let rate = cfg.lr_at(r, st.grad_steps);
            let loss = trainer.step(&windows, &labels, b, rate)?;
            st.grad_steps += 1;
            loss_sum += loss.action as f64;
            aux_sum += loss.aux.unwrap_or(0.0) as f64;
            loss_n += 1;
            if st.grad_steps.is_multiple_of(cfg.log_every as u64) || st.grad_steps == until {
                let mut line = MetricsLine::new(PHASE_STEPS, st.grad_steps, st.env_steps);
                line.set("losses/bc_loss", loss_sum / loss_n as f64)
                    .set("charts/learning_rate", rate)
                    .set("charts/round", r as f64)
                    .set(
                        "perf/grad_steps_per_s",
                        (st.grad_steps - round_start) as f64 / t1.elapsed().as_secs_f64().max(1e-9),
                    );
                if cfg.aux_weight > 0.0 {
                    line.set("losses/aux_odometry_loss", aux_sum / loss_n as f64);
                }
                metrics.write(&line)?;
                loss_sum = 0.0;
                aux_sum = 0.0;
                loss_n = 0;
            }
        }
        let train_s = t1.elapsed().as_secs_f64();
        st.rounds_done += 1;
        st.shuffle_rng = shuffle.state();
        st.wall_s = wall0 + started.elapsed().as_secs_f64();

        // 3. Round summary (with an evaluation of the student) and checkpoint.
        let mut line = MetricsLine::new(PHASE_ROUNDS, st.rounds_done as u64, st.env_steps);
        line.set("charts/beta", beta)
            .set("charts/teacher_fraction", out.teacher_fraction())
            .set("charts/dataset_size", data.len() as f64)
            .set("charts/grad_steps", st.grad_steps as f64)
            .set("perf/collect_s", collect_s)
            .set("perf/train_s", train_s)
            .set("perf/wall_s", st.wall_s);
        episode_metrics(&mut line, &out.episodes);
        if cfg.eval.trials > 0 {
            let report = evaluate_policy(
                &trainer.policy()?,
                ActorInput::Student(s.obs.clone()),
                s.env,
                s.track.clone(),
                &cfg.eval,
            )?;
            eval_metrics(&mut line, &report);
            last_eval = Some(report);
        }
        metrics.write(&line)?;
        // Before the checkpoint, so a resumed run finds every snapshot of the rounds it skips.
        snapshots.after_round(st.rounds_done, || trainer.policy(), s.dir)?;
        if let Some(c) = &ckpt {
            let mut files = trainer.checkpoint_files()?;
            files.push((
                "state.json",
                serde_json::to_vec_pretty(&st).map_err(|e| json_err("il state.json", e))?,
            ));
            write_dir_atomic(c, &files)?;
        }
        if s.stop_after_rounds.is_some_and(|k| st.rounds_done >= k) && st.rounds_done < cfg.rounds {
            return Ok(IlOutcome {
                policy: trainer.policy()?,
                env_steps: st.env_steps,
                grad_steps: st.grad_steps,
                rounds_done: st.rounds_done,
                finished: false,
                last_eval,
                wall_s: st.wall_s,
            });
        }
    }

    let policy = snapshots.join(trainer.policy()?)?;
    if let Some(dir) = s.dir {
        write_file_atomic(&dir.join("student.bin"), &policy.to_bytes()?)?;
        if !cfg.keep_data {
            let d = dir.join("data");
            if d.exists() {
                fs::remove_dir_all(&d).map_err(|e| LearnerError::io(&d, e))?;
            }
        }
    }
    Ok(IlOutcome {
        policy,
        env_steps: st.env_steps,
        grad_steps: st.grad_steps,
        rounds_done: st.rounds_done,
        finished: true,
        last_eval,
        wall_s: st.wall_s,
    })
}

fn read_state(ckpt: &Path) -> Result<IlState, LearnerError> {
    let p = ckpt.join("state.json");
    let bytes = fs::read(&p).map_err(|e| LearnerError::io(&p, e))?;
    serde_json::from_slice(&bytes).map_err(|e| json_err("il state.json", e))
}

/// Before resuming from `dir/checkpoint`: drops the lines of `metrics` that Phase II wrote after
/// that checkpoint (it will write them again). Call before opening the metrics sink.
pub fn rewind_metrics(dir: &Path, metrics: &Path) -> Result<(), LearnerError> {
    let c = dir.join("checkpoint");
    if !c.join("state.json").is_file() {
        remove_phase(metrics, PHASE_STEPS)?;
        return remove_phase(metrics, PHASE_ROUNDS);
    }
    let st = read_state(&c)?;
    truncate_phase(metrics, PHASE_STEPS, st.grad_steps)?;
    truncate_phase(metrics, PHASE_ROUNDS, st.rounds_done as u64)
}

/// Fisher–Yates with bootfly's RNG (minibatch order is part of the seeded run).
fn shuffle_u32(v: &mut [u32], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.below(i as u64 + 1) as usize;
        v.swap(i, j);
    }
}

/// `charts/episodic_*` over finished episodes (nothing when none finished).
pub fn episode_metrics(line: &mut MetricsLine, episodes: &[sim::EpisodeStats]) {
    if episodes.is_empty() {
        return;
    }
    let n = episodes.len() as f64;
    let mean = |f: &dyn Fn(&sim::EpisodeStats) -> f64| episodes.iter().map(f).sum::<f64>() / n;
    line.set("charts/episodes", n)
        .set("charts/episodic_return", mean(&|e| e.episode_return))
        .set("charts/episodic_length", mean(&|e| e.length as f64))
        .set("charts/gates_passed", mean(&|e| e.gates_passed as f64))
        .set("charts/crash_rate", mean(&|e| matches!(e.outcome, sim::Outcome::Crashed(_)) as u8 as f64));
}

/// `eval/*` of an evaluation report.
pub fn eval_metrics(line: &mut MetricsLine, r: &EvalReport) {
    line.set("eval/success_rate", r.success_rate)
        .set("eval/mean_return", r.mean_return)
        .set("eval/mean_gates_passed", r.mean_gates_passed)
        .set("eval/mean_laps", r.mean_laps);
    if let Some(v) = r.mean_gate_error {
        line.set("eval/mean_gate_error", v);
    }
    if let Some(v) = r.lap_time {
        line.set("eval/lap_time", v);
    }
}
