//! `bootfly pipeline`: teacher → imitation → RL for one track and method in one process, into a
//! run directory (resolved config, checkpoints, metrics, evaluation table, SVG curves).
//!
//! ```text
//! bootfly pipeline --preset quick --track splits --method ours
//! bootfly pipeline --preset paper --method dagger --teacher runs/teacher-splits/policy.bin --seed 2
//! bootfly pipeline --out runs/splits-ours-quick-s1 --resume
//! ```

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};
use learner::metrics::MetricsLine;
use learner::pipeline::{Method, ObsMode, PipelineConfig, RunOptions, run_pipeline};
use policy::burn::tensor::Device;
use sim::{AeroCoeffs, AeroModel, EnvConfig, VehicleParams};

use crate::cli::SimMode;
use crate::config_error::ConfigError;

use super::env_setup::{config_error, embed_track, parse_toml, read, set_track};

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// a few minutes on 2 cores (short teacher, 200k IL + 200k RL samples)
    Quick,
    /// the paper's budgets: 5M IL + 5M RL samples, 100-trial evaluation
    Paper,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MethodArg {
    Bc,
    Dagger,
    Pirlnav,
    Vanilla,
    Scratch,
    Ours,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Bc => Method::Bc,
            MethodArg::Dagger => Method::Dagger,
            MethodArg::Pirlnav => Method::Pirlnav,
            MethodArg::Vanilla => Method::Vanilla,
            MethodArg::Scratch => Method::Scratch,
            MethodArg::Ours => Method::Ours,
        }
    }
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObsArg {
    /// projected gate corners
    Corners,
    /// frozen-encoder embeddings of rendered camera frames
    Pixels,
    /// corners and embeddings, each through its own TCN
    Both,
    /// the privileged state through the student's TCN (a diagnostic: what imitation reaches when
    /// the input carries everything)
    State,
    /// corners and the previous action in one TCN stream (an ablation: not the paper's input)
    CornersAction,
    /// corners and the privileged velocity and body rates in one TCN stream (a diagnostic: what
    /// the corner student reaches when it need not infer its motion)
    CornersVelocity,
    /// corners and the privileged attitude, velocity and body rates in one TCN stream (a
    /// diagnostic: what is left when only the position relative to the gates must be inferred)
    CornersOdometry,
    /// corners, the attitude and the body rates in one TCN stream (a variant, not the paper's
    /// input: what an on-board IMU adds to the camera)
    CornersImu,
    /// corners (briefly dropped ones filled in) and each corner's motion per step in one TCN
    /// stream, computed from the corner history (in u order through a corner tracker)
    CornersDelta,
    /// embeddings and their change since the last frame in one TCN stream (a variant: the pixel
    /// student's counterpart of corners-delta)
    PixelsDelta,
    /// corners and an on-board filter's attitude, velocity and body rates (gyro and commanded
    /// thrust fused with the corner detections against the gate map) in one TCN stream (a
    /// variant, not the paper's vision-only input)
    CornersEkf,
}

impl From<ObsArg> for ObsMode {
    fn from(o: ObsArg) -> Self {
        match o {
            ObsArg::Corners => ObsMode::Corners,
            ObsArg::Pixels => ObsMode::Pixels,
            ObsArg::Both => ObsMode::Both,
            ObsArg::State => ObsMode::State,
            ObsArg::CornersAction => ObsMode::CornersAction,
            ObsArg::CornersVelocity => ObsMode::CornersVelocity,
            ObsArg::CornersOdometry => ObsMode::CornersOdometry,
            ObsArg::CornersImu => ObsMode::CornersImu,
            ObsArg::CornersDelta => ObsMode::CornersDelta,
            ObsArg::PixelsDelta => ObsMode::PixelsDelta,
            ObsArg::CornersEkf => ObsMode::CornersEkf,
        }
    }
}

#[derive(Args, Debug)]
pub struct PipelineArgs {
    /// budget preset the flags below modify
    #[arg(long, value_enum, default_value = "quick")]
    pub preset: Preset,
    /// [default: ours]
    #[arg(long, value_enum)]
    pub method: Option<MethodArg>,
    /// builtin track (splits, figure8, kidney) or a path to a track TOML file [default: splits]
    #[arg(long)]
    pub track: Option<String>,
    #[arg(long, value_enum)]
    pub obs: Option<ObsArg>,
    /// student history length H
    #[arg(long)]
    pub history: Option<usize>,
    /// K student networks trained side by side on the same imitation data, acting as the mean
    /// of their actions (the student's `ensemble`) [default: 1]
    #[arg(long)]
    pub ensemble: Option<usize>,
    /// also join the students of the last M imitation round ends into the final student as
    /// ensemble members (`il.snapshots`) [default: 0]
    #[arg(long)]
    pub snapshots: Option<usize>,
    /// imitation budget, env steps
    #[arg(long)]
    pub il_steps: Option<u64>,
    /// RL budget, env steps (RL from scratch gets IL + RL)
    #[arg(long)]
    pub rl_steps: Option<u64>,
    /// teacher training budget, env steps (ignored with --teacher)
    #[arg(long)]
    pub teacher_steps: Option<u64>,
    /// a trained teacher's policy.bin, or `scripted` to imitate sim's scripted pilot (either
    /// skips Phase I)
    #[arg(long)]
    pub teacher: Option<PathBuf>,
    /// a frozen encoder artifact for --obs pixels/both (`bootfly pretrain-encoder`); without one
    /// the run pretrains its own into <out>/encoder/
    #[arg(long)]
    pub encoder: Option<PathBuf>,
    /// an imitation-trained student.bin to fine-tune (skips Phase II; methods with IL + RL)
    #[arg(long)]
    pub il_init: Option<PathBuf>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// trials of the final evaluation
    #[arg(long)]
    pub eval_trials: Option<usize>,
    /// a full pipeline config TOML (learner::pipeline::PipelineConfig) replacing the preset;
    /// the flags still override it
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// environment config TOML (sim::EnvConfig)
    #[arg(long)]
    pub env_config: Option<PathBuf>,
    #[arg(long, value_enum)]
    pub mode: Option<SimMode>,
    /// vehicle TOML (sim::VehicleParams)
    #[arg(long)]
    pub vehicle: Option<PathBuf>,
    /// run directory [default: runs/<track>-<method>-<preset>-s<seed>]
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// continue the run in --out with its saved config (other config flags are ignored)
    #[arg(long)]
    pub resume: bool,
    /// print the resolved config and exit
    #[arg(long)]
    pub print_config: bool,
    /// no per-iteration progress lines
    #[arg(long)]
    pub quiet: bool,
}

/// A pipeline TOML; parse errors name the key (`rl.adaptive.interval`).
pub(super) fn parse_pipeline(text: &str) -> Result<PipelineConfig, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let err = sim::toml_parse_error(text, e, "");
        ConfigError {
            key: err.key().map(|k| k.trim_start_matches('.').to_string()),
            message: err.to_string(),
        }
    })
}

/// The preset or config file, with the flags applied.
fn build_config(a: &PipelineArgs) -> Result<PipelineConfig, ConfigError> {
    let method = Method::from(a.method.unwrap_or(MethodArg::Ours));
    let track_name = a.track.clone().unwrap_or_else(|| "splits".into());
    let mut cfg = match &a.config {
        Some(p) => parse_pipeline(&read(p, "config")?)?,
        None => {
            let preset = match a.preset {
                Preset::Quick => "quick",
                Preset::Paper => "paper",
            };
            PipelineConfig::preset(preset, method, &track_name)
                .map_err(|e| ConfigError::new("preset", e.to_string()))?
        }
    };
    if a.config.is_none() || a.method.is_some() {
        cfg.method = method;
    }
    if let Some(p) = &a.env_config {
        let env = parse_toml::<EnvConfig>(&read(p, "env_config")?, "env")?;
        cfg.env = EnvConfig { track: cfg.env.track.clone(), track_spec: cfg.env.track_spec.take(), ..env };
    }
    if let Some(p) = &a.vehicle {
        cfg.env.vehicle = parse_toml::<VehicleParams>(&read(p, "vehicle")?, "vehicle")?;
    }
    match a.mode {
        Some(SimMode::Nominal) => cfg.env.aero = AeroModel::Nominal,
        Some(SimMode::Realistic) => cfg.env.aero = AeroModel::Realistic(AeroCoeffs::default()),
        None => {}
    }
    if let Some(t) = &a.track {
        set_track(&mut cfg.env, t);
    }
    if let Some(o) = a.obs {
        cfg.set_obs(o.into());
    }
    if let Some(p) = &a.encoder {
        cfg.pixels.encoder = Some(p.clone());
    }
    if let Some(h) = a.history {
        cfg.set_history(h);
    }
    if let Some(k) = a.ensemble {
        cfg.student.ensemble = k;
    }
    if let Some(m) = a.snapshots {
        cfg.il.snapshots = m;
    }
    if let Some(n) = a.il_steps {
        cfg.il.total_steps = n;
    }
    if let Some(n) = a.rl_steps {
        cfg.rl.total_steps = n;
    }
    if let Some(n) = a.teacher_steps {
        cfg.teacher.train.total_steps = n;
    }
    match &a.teacher {
        Some(p) if p.as_os_str() == "scripted" => {
            cfg.teacher.pilot = Some(sim::ScriptedPilot::default());
            cfg.teacher.path = None;
        }
        Some(p) => {
            cfg.teacher.path = Some(p.clone());
            cfg.teacher.pilot = None;
        }
        None => {}
    }
    if let Some(p) = &a.il_init {
        cfg.il_init = Some(p.clone());
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if let Some(n) = a.eval_trials {
        cfg.eval.trials = n;
    }
    Ok(cfg)
}

fn progress(l: &MetricsLine) {
    let g = |k: &str| l.get(k).map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into());
    // Learning rates span 1e-3 to 1e-6; three decimals would print most of them as 0.000.
    let e = |k: &str| l.get(k).map(|v| format!("{v:.2e}")).unwrap_or_else(|| "-".into());
    let n = |k: &str| l.get(k).map(|v| format!("{v:.0}")).unwrap_or_else(|| "-".into());
    match l.phase.as_str() {
        "teacher" if l.iteration.is_multiple_of(10) => println!(
            "[teacher] it {:5} steps {:9} return {} gates {} crash {} sps {}",
            l.iteration,
            l.global_step,
            g("charts/episodic_return"),
            g("charts/gates_passed"),
            g("charts/crash_rate"),
            g("perf/SPS")
        ),
        "il" => println!(
            "[il] grad step {:6} steps {:9} loss {} lr {}",
            l.iteration,
            l.global_step,
            g("losses/bc_loss"),
            e("charts/learning_rate")
        ),
        "il_round" => println!(
            "[il] round {:3} steps {:9} beta {} teacher acted {} data {} | eval SR {} return {} gates {}",
            l.iteration,
            l.global_step,
            g("charts/beta"),
            g("charts/teacher_fraction"),
            n("charts/dataset_size"),
            g("eval/success_rate"),
            g("eval/mean_return"),
            g("eval/mean_gates_passed")
        ),
        "rl" => println!(
            "[rl] it {:4} steps {:9} return {} | lr_pi {} lr_v {} clip {} alpha {} frozen {} | vl {} kl {} | eval SR {} return {}",
            l.iteration,
            l.global_step,
            g("charts/episodic_return"),
            e("charts/lr_actor"),
            e("charts/lr_critic"),
            g("charts/clip"),
            g("charts/alpha"),
            g("charts/actor_frozen"),
            g("losses/value_loss"),
            g("losses/approx_kl"),
            g("eval/success_rate"),
            g("eval/mean_return")
        ),
        _ => {}
    }
}

pub fn run(a: PipelineArgs) -> anyhow::Result<()> {
    let mut cfg = build_config(&a)?;
    // A new run carries a track file's gates in its config and names its default directory after
    // the track; a resumed one reads them back from the config it saved (and needs the file only
    // to find that directory without `--out`).
    let fresh_track = if a.resume && a.out.is_some() { None } else { Some(embed_track(&mut cfg.env)?) };
    let default_out = || {
        let preset = if a.config.is_some() {
            "custom"
        } else if a.preset == Preset::Quick {
            "quick"
        } else {
            "paper"
        };
        PathBuf::from(format!("runs/{}-{}-{preset}-s{}", cfg.env.track, cfg.method.name(), cfg.seed))
    };
    let out = a.out.clone().unwrap_or_else(default_out);
    if a.resume {
        let saved = out.join("config.toml");
        if !saved.is_file() {
            return Err(
                ConfigError::new("resume", format!("{} holds no run to resume", out.display())).into()
            );
        }
        cfg = parse_pipeline(&read(&saved, "config")?)?;
    }
    let track = match fresh_track {
        Some(t) if !a.resume => t,
        _ => embed_track(&mut cfg.env)?,
    };
    cfg.resolve();
    cfg.env.validate().map_err(ConfigError::from)?;
    cfg.validate().map_err(config_error)?;
    if a.print_config {
        print!("{}", toml::to_string_pretty(&cfg)?);
        return Ok(());
    }
    println!(
        "pipeline  {} on {} (obs {:?}, H {}, seed {}) → {}",
        cfg.method.name(),
        track.name,
        cfg.obs,
        cfg.history,
        cfg.seed,
        out.display()
    );
    let started = std::time::Instant::now();
    let mut cb = |l: &MetricsLine| {
        if !a.quiet {
            progress(l)
        }
    };
    let outcome = run_pipeline(
        &cfg,
        &out,
        RunOptions { device: Device::flex(), resume: a.resume, on_metrics: Some(&mut cb), stop: None },
    )
    .map_err(config_error)
    .with_context(|| format!("pipeline run in {}", out.display()))?;
    if let Some(table) = &outcome.table {
        println!("\n{}", table.to_markdown());
    }
    let s = &outcome.summary;
    println!(
        "env steps: teacher {} | IL {} | RL {} — wall {:.1} s (teacher {:.1}, IL {:.1}, RL {:.1}, eval {:.1})",
        s.teacher_steps,
        s.il_steps,
        s.rl_steps,
        started.elapsed().as_secs_f64(),
        s.teacher_wall_s,
        s.il_wall_s,
        s.rl_wall_s,
        s.eval_wall_s
    );
    println!("run directory: {}", out.display());
    Ok(())
}
