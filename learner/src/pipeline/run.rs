//! Running a pipeline: teacher (train or load) → imitation (BC / DAgger) → RL (method) → final
//! evaluation, table and plots, in one run directory. A run resumes phase by phase: finished
//! phases are loaded from their outputs, an interrupted one continues from its checkpoint.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use policy::burn::tensor::Device;
use policy::{FrozenEncoder, Policy};
use serde::{Deserialize, Serialize};
use sim::{EnvConfig, TEACHER_OBS_DIM, Track};

use crate::best;
use crate::checkpoint::write_dir_atomic;
use crate::encoder_pretrain::pretrain;
use crate::error::LearnerError;
use crate::eval::evaluate_policy;
use crate::finetune::{self, RlSetup, run_finetune};
use crate::imitation::{self, Expert, IlSetup, run_imitation};
use crate::metrics::{MetricsLine, MetricsSink, read_metrics, remove_phase, truncate_phase};
use crate::observe::{ActorInput, PixelCamera, StudentObs};
use crate::pipeline::config::PipelineConfig;
use crate::pipeline::report::{EvalRow, EvalTable, write_plots};
use crate::teacher::{IterationReport, TrainOptions, train};

/// Where to stop early (after that phase's checkpoint) — interruption tests, time slicing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    AfterIlRounds(usize),
    AfterRlIterations(u64),
}

/// How to run (not part of the experiment's definition).
pub struct RunOptions<'a> {
    /// Plain device; training uses `.autodiff()` on it.
    pub device: Device,
    /// Continue the run in the directory instead of refusing to touch it.
    pub resume: bool,
    /// Every metrics line, as it is written (progress output).
    pub on_metrics: Option<&'a mut dyn FnMut(&MetricsLine)>,
    pub stop: Option<Stop>,
}

/// Env steps and wall time of each phase (`summary.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub method: String,
    pub track: String,
    /// Pretraining the frozen encoder of a pixel student (0 when loaded or unused).
    pub encoder_wall_s: f64,
    pub teacher_steps: u64,
    pub teacher_wall_s: f64,
    pub il_steps: u64,
    pub il_wall_s: f64,
    pub rl_steps: u64,
    pub rl_wall_s: f64,
    pub eval_wall_s: f64,
    /// Wall time of this invocation (a resumed run counts only what it ran).
    pub wall_s: f64,
}

impl RunSummary {
    /// What an earlier invocation of a resumed run recorded: the phases it finished keep their
    /// steps and wall times (a phase found finished on disk is not run again, so nothing else
    /// could report them). A fresh run, or one without the file, starts from zero.
    fn earlier(dir: &Path, resume: bool) -> Result<Self, LearnerError> {
        let path = dir.join("summary.json");
        if !resume || !path.is_file() {
            return Ok(Self::default());
        }
        serde_json::from_slice(&read(&path)?).map_err(|e| LearnerError::Config {
            key: "summary.json",
            reason: format!("{}: {e}", path.display()),
        })
    }

    /// Written after every phase and at the end, so an interrupted run leaves what it finished.
    fn save(&mut self, dir: &Path, started: Instant) -> Result<(), LearnerError> {
        self.wall_s = started.elapsed().as_secs_f64();
        write(&dir.join("summary.json"), &serde_json::to_vec_pretty(self).map_err(cfg_err)?)
    }
}

pub struct PipelineOutcome {
    /// False when stopped early by [`RunOptions::stop`].
    pub finished: bool,
    pub student: Option<Policy>,
    pub table: Option<EvalTable>,
    pub summary: RunSummary,
}

fn cfg_err(e: impl ToString) -> LearnerError {
    LearnerError::Config { key: "config", reason: e.to_string() }
}

fn read(path: &Path) -> Result<Vec<u8>, LearnerError> {
    fs::read(path).map_err(|e| LearnerError::io(path, e))
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), LearnerError> {
    fs::write(path, bytes).map_err(|e| LearnerError::io(path, e))
}

/// Creates the run directory (or checks the one being resumed) and writes `config.toml`.
fn prepare_dir(cfg: &PipelineConfig, dir: &Path, resume: bool) -> Result<(), LearnerError> {
    let cfg_path = dir.join("config.toml");
    if cfg_path.is_file() {
        if !resume {
            return Err(LearnerError::Config {
                key: "out",
                reason: format!(
                    "{} already holds a run; resume it or choose another directory",
                    dir.display()
                ),
            });
        }
        let text = String::from_utf8_lossy(&read(&cfg_path)?).into_owned();
        let saved: PipelineConfig = toml::from_str(&text).map_err(cfg_err)?;
        if &saved != cfg {
            return Err(LearnerError::Config {
                key: "config",
                reason: format!("differs from the one of the run being resumed ({})", cfg_path.display()),
            });
        }
        return Ok(());
    }
    fs::create_dir_all(dir).map_err(|e| LearnerError::io(dir, e))?;
    write(&cfg_path, toml::to_string_pretty(cfg).map_err(cfg_err)?.as_bytes())
}

/// Teacher metrics lines after the teacher's checkpoint are written again on resume.
fn rewind_teacher_metrics(teacher_dir: &Path, metrics: &Path) -> Result<(), LearnerError> {
    let state = teacher_dir.join("checkpoint").join("train.json");
    if !state.is_file() {
        return remove_phase(metrics, "teacher");
    }
    let v: serde_json::Value = serde_json::from_slice(&read(&state)?).map_err(cfg_err)?;
    truncate_phase(metrics, "teacher", v.get("iteration").and_then(|i| i.as_u64()).unwrap_or(0))
}

fn teacher_line(r: &IterationReport) -> MetricsLine {
    let mut l = MetricsLine::new("teacher", r.iteration, r.env_steps);
    let (e, u) = (&r.episodes, &r.update);
    if e.episodes > 0 {
        l.set("charts/episodic_return", e.mean_return)
            .set("charts/episodic_length", e.mean_length)
            .set("charts/gates_passed", e.mean_gates)
            .set("charts/crash_rate", e.crash_rate);
    }
    l.set("charts/lr_actor", r.lr_actor)
        .set("charts/lr_critic", r.lr_critic)
        .set("losses/policy_loss", u.policy_loss as f64)
        .set("losses/value_loss", u.value_loss as f64)
        .set("losses/approx_kl", u.approx_kl as f64)
        .set("losses/explained_variance", u.explained_variance as f64)
        .set("charts/action_std", u.action_std as f64)
        .set("perf/SPS", r.sps);
    if let Some(ev) = &r.eval {
        crate::imitation::run::eval_metrics(&mut l, ev);
    }
    l
}

/// Phase I: the scripted pilot, the configured teacher, a finished one in the run directory, or
/// a fresh training on the run's track.
fn teacher_phase(
    cfg: &PipelineConfig,
    dir: &Path,
    opts: &RunOptions<'_>,
    metrics: &mut MetricsSink<'_>,
    summary: &mut RunSummary,
) -> Result<Expert, LearnerError> {
    if let Some(pilot) = cfg.teacher.pilot {
        return Ok(Expert::Scripted(pilot));
    }
    let from_file = |p: &Path| -> Result<Policy, LearnerError> {
        let policy = Policy::from_bytes(&read(p)?, &opts.device)?;
        if policy.obs_dim() != TEACHER_OBS_DIM {
            return Err(LearnerError::Config {
                key: "teacher.path",
                reason: format!(
                    "{} takes {} inputs, not the {TEACHER_OBS_DIM}-d privileged state",
                    p.display(),
                    policy.obs_dim()
                ),
            });
        }
        Ok(policy)
    };
    if let Some(p) = &cfg.teacher.path {
        return from_file(p).map(|p| Expert::Learned(Box::new(p)));
    }
    let tdir = dir.join("teacher");
    if tdir.join("policy.bin").is_file() {
        return from_file(&tdir.join("policy.bin")).map(|p| Expert::Learned(Box::new(p)));
    }
    let ckpt = tdir.join("checkpoint");
    let resume = (opts.resume && ckpt.join("train.json").is_file()).then_some(ckpt.as_path());
    let mut failed: Option<LearnerError> = None;
    let mut cb = |r: &IterationReport| {
        if failed.is_none()
            && let Err(e) = metrics.write(&teacher_line(r))
        {
            failed = Some(e);
        }
    };
    let out = train(
        &cfg.teacher.train,
        TrainOptions {
            out_dir: Some(&tdir),
            resume,
            device: opts.device.clone(),
            on_iteration: Some(&mut cb),
        },
    )?;
    if let Some(e) = failed {
        return Err(e);
    }
    summary.teacher_steps = out.env_steps;
    summary.teacher_wall_s = out.wall_s;
    Ok(Expert::Learned(Box::new(out.policy)))
}

/// What the student sees. Pixel modes need the frozen encoder: the configured artifact, the one
/// an earlier invocation of this run pretrained, or a fresh pretraining into `<run>/encoder/`
/// (its loss curve goes to the metrics as phase `encoder`).
fn student_obs(
    cfg: &PipelineConfig,
    track: &Track,
    dir: &Path,
    opts: &RunOptions<'_>,
    metrics: &mut MetricsSink<'_>,
    summary: &mut RunSummary,
) -> Result<StudentObs, LearnerError> {
    if !cfg.obs.uses_pixels() {
        return Ok(StudentObs::new(cfg.obs, None)?.with_filter(cfg.filter));
    }
    let own = dir.join("encoder");
    let path = cfg.pixels.encoder.clone().unwrap_or_else(|| own.join("encoder.bin"));
    if cfg.pixels.encoder.is_none() && !path.is_file() {
        let started = Instant::now();
        let mut failed = None;
        let out = pretrain(
            &cfg.pixels.pretrain,
            &cfg.env,
            track,
            &cfg.pixels.render,
            cfg.seed,
            &opts.device,
            |p| {
                let mut l = MetricsLine::new("encoder", p.step as u64, 0);
                l.set("losses/encoder_train_mse", p.train).set("losses/encoder_heldout_mse", p.heldout);
                if let Err(e) = metrics.write(&l)
                    && failed.is_none()
                {
                    failed = Some(e);
                }
            },
        )?;
        if let Some(e) = failed {
            return Err(e);
        }
        let report = serde_json::to_vec_pretty(&out.report).map_err(cfg_err)?;
        write_dir_atomic(&own, &[("encoder.bin", out.encoder.to_bytes()?), ("report.json", report)])?;
        summary.encoder_wall_s = started.elapsed().as_secs_f64();
    }
    let encoder = FrozenEncoder::from_bytes(&read(&path)?, &opts.device)?;
    let camera = PixelCamera::new(cfg.pixels.render, Arc::new(encoder))?;
    let obs = StudentObs::new(cfg.obs, Some(camera))?;
    let have = obs.streams(&cfg.student_env());
    if have != cfg.student_streams() {
        return Err(LearnerError::Config {
            key: "pixels.encoder",
            reason: format!(
                "{} gives {:?}-float frames, the student's TCN streams are {:?} (pixels.pretrain.embed)",
                path.display(),
                have,
                cfg.student_streams()
            ),
        });
    }
    Ok(obs)
}

/// Phase II: a finished student in the run directory, or imitation of `teacher` (resumed when a
/// checkpoint exists). `None` without a teacher (no imitation phase) or when stopped early.
#[allow(clippy::too_many_arguments)]
fn imitation_phase(
    cfg: &PipelineConfig,
    obs: &StudentObs,
    track: &Track,
    il_dir: &Path,
    teacher: Option<&Expert>,
    opts: &RunOptions<'_>,
    metrics: &mut MetricsSink<'_>,
    summary: &mut RunSummary,
) -> Result<Option<Policy>, LearnerError> {
    let Some(teacher) = teacher else { return Ok(None) };
    if il_dir.join("student.bin").is_file() {
        return Ok(Some(Policy::from_bytes(&read(&il_dir.join("student.bin"))?, &opts.device)?));
    }
    let student_env = cfg.student_env();
    let out = run_imitation(
        &IlSetup {
            cfg: &cfg.il,
            student: &cfg.student,
            env: &student_env,
            obs,
            track,
            teacher,
            seed: cfg.seed,
            device: opts.device.clone(),
            dir: Some(il_dir),
            resume: opts.resume,
            stop_after_rounds: match opts.stop {
                Some(Stop::AfterIlRounds(k)) => Some(k),
                _ => None,
            },
        },
        metrics,
    )?;
    summary.il_steps = out.env_steps;
    summary.il_wall_s = out.wall_s;
    Ok(out.finished.then_some(out.policy))
}

/// Runs the pipeline of `cfg` (resolved and validated here) into `dir`, on the track `cfg.env`
/// names or carries.
pub fn run_pipeline(
    cfg: &PipelineConfig,
    dir: &Path,
    mut opts: RunOptions<'_>,
) -> Result<PipelineOutcome, LearnerError> {
    let mut cfg = cfg.clone();
    cfg.resolve();
    cfg.validate()?;
    let track = &cfg.env.resolve_track()?;
    let started = Instant::now();
    if opts.resume {
        crate::checkpoint::recover_interrupted(dir)?;
    }
    prepare_dir(&cfg, dir, opts.resume)?;
    let metrics_path = dir.join("metrics.jsonl");
    let (il_dir, rl_dir): (PathBuf, PathBuf) = (dir.join("il"), dir.join("rl"));
    if opts.resume {
        // Lines written after a phase's checkpoint are written again by the resumed phase.
        if cfg.method.needs_teacher()
            && cfg.teacher.path.is_none()
            && !dir.join("teacher/policy.bin").is_file()
        {
            rewind_teacher_metrics(&dir.join("teacher"), &metrics_path)?;
        }
        if !il_dir.join("student.bin").is_file() {
            imitation::rewind_metrics(&il_dir, &metrics_path)?;
        }
        if !rl_dir.join("policy.bin").is_file() {
            finetune::rewind_metrics(&rl_dir, &metrics_path)?;
        }
    }
    let mut metrics = MetricsSink::new(Some(&metrics_path), opts.on_metrics.take())?;
    let mut summary = RunSummary {
        method: cfg.method.name().into(),
        track: track.name.clone(),
        ..RunSummary::earlier(dir, opts.resume)?
    };
    let student_env = cfg.student_env();
    let unfinished = |mut summary: RunSummary| -> Result<PipelineOutcome, LearnerError> {
        summary.save(dir, started)?;
        Ok(PipelineOutcome { finished: false, student: None, table: None, summary })
    };

    let obs = student_obs(&cfg, track, dir, &opts, &mut metrics, &mut summary)?;
    let student_input = ActorInput::Student(obs.clone());
    let teacher = if cfg.has_teacher() {
        Some(teacher_phase(&cfg, dir, &opts, &mut metrics, &mut summary)?)
    } else {
        None
    };
    summary.save(dir, started)?;

    let il_student = if let Some(p) = &cfg.il_init {
        let s = Policy::from_bytes(&read(p)?, &opts.device)?;
        if s.obs_dim() != obs.window_dim(&student_env) {
            return Err(LearnerError::Config {
                key: "il_init",
                reason: format!(
                    "{} takes {} inputs, H × {:?} frame is {}",
                    p.display(),
                    s.obs_dim(),
                    cfg.obs,
                    obs.window_dim(&student_env)
                ),
            });
        }
        Some(s)
    } else {
        imitation_phase(&cfg, &obs, track, &il_dir, teacher.as_ref(), &opts, &mut metrics, &mut summary)?
    };
    if cfg.method.il().is_some() && il_student.is_none() {
        return unfinished(summary);
    }
    summary.save(dir, started)?;

    let final_student = match cfg.method.rl() {
        Some(_) if rl_dir.join("policy.bin").is_file() => {
            Policy::from_bytes(&read(&rl_dir.join("policy.bin"))?, &opts.device)?
        }
        Some(method) => {
            let rl = cfg.rl_phase();
            let out = run_finetune(
                &RlSetup {
                    cfg: &rl,
                    method,
                    env: &student_env,
                    obs: &obs,
                    track,
                    init: il_student.as_ref(),
                    student: &cfg.student,
                    seed: cfg.seed,
                    device: opts.device.clone(),
                    dir: Some(&rl_dir),
                    resume: opts.resume,
                    stop_after_iterations: match opts.stop {
                        Some(Stop::AfterRlIterations(k)) => Some(k),
                        _ => None,
                    },
                },
                &mut metrics,
            )?;
            summary.rl_steps = out.env_steps;
            summary.rl_wall_s = out.wall_s;
            if !out.finished {
                return unfinished(summary);
            }
            out.policy
        }
        None => il_student.clone().expect("a method without RL has an imitation phase"),
    };
    write(&dir.join("student.bin"), &final_student.to_bytes()?)?;

    // Final evaluation with the paper's protocol: the teacher for reference, the imitation
    // student a fine-tuning method started from, and the final student.
    let t_eval = Instant::now();
    let mut rows = Vec::new();
    if let Some(t) = &teacher {
        let env = EnvConfig { student_obs: false, ..cfg.env.clone() };
        let r = sim::evaluate(&env, track.clone(), &cfg.eval, &mut &*t)?;
        let name = if matches!(t, Expert::Scripted(_)) { "teacher (scripted pilot)" } else { "teacher" };
        rows.push(EvalRow::new(name, &r));
    }
    if let (Some(s), Some(il), Some(_)) = (&il_student, cfg.method.il(), cfg.method.rl()) {
        let name = match il {
            imitation::IlMethod::Bc => "bc (init)",
            imitation::IlMethod::Dagger => "dagger (init)",
        };
        let r = evaluate_policy(s, student_input.clone(), &student_env, track.clone(), &cfg.eval)?;
        rows.push(EvalRow::new(name, &r));
    }
    let r = evaluate_policy(&final_student, student_input.clone(), &student_env, track.clone(), &cfg.eval)?;
    rows.push(EvalRow::new(cfg.method.name(), &r));
    // The phase's best-evaluated policy, on the same protocol. It was picked on `rl.select`'s
    // starts, not these (with `rl.select.trials = 0` on `rl.eval`'s, which with the default
    // seeds are the first of these, and then the row is an upper bound).
    if let (Some(_), Some(best)) = (cfg.method.rl(), best::read(&rl_dir)) {
        let policy = Policy::from_bytes(&read(&rl_dir.join("best_policy.bin"))?, &opts.device)?;
        let r = evaluate_policy(&policy, student_input, &student_env, track.clone(), &cfg.eval)?;
        let name = format!("{} (best rl eval, update {})", cfg.method.name(), best.iteration);
        rows.push(EvalRow::new(&name, &r));
    }
    summary.eval_wall_s = t_eval.elapsed().as_secs_f64();
    let table = EvalTable {
        track: track.name.clone(),
        method: cfg.method.name().into(),
        history: cfg.history,
        seed: cfg.seed,
        protocol: cfg.eval,
        rows,
    };
    table.write(dir)?;
    write_plots(dir, &read_metrics(&metrics_path)?)?;
    summary.save(dir, started)?;
    Ok(PipelineOutcome { finished: true, student: Some(final_student), table: Some(table), summary })
}
