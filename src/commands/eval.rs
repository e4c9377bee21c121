//! `bootfly eval`: the paper's evaluation protocol on the scripted pilot or a trained policy.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::ValueEnum;
use learner::pipeline::ObsMode;
use learner::{ActorInput, PixelCamera, StudentObs, evaluate_policy};
use policy::burn::tensor::Device;
use policy::{NetConfig, Policy};
use sim::{
    Disturbances, EnvConfig, EvalConfig, EvalReport, FilterTuning, RateSource, ScriptedPilot, Track, VecEnv,
};

use crate::cli::{EvalArgs, PilotKind};
use crate::commands::pipeline::ObsArg;
use crate::config_error::ConfigError;

use super::env_setup::{config_error, read, resolve_env, with_env_flags};
use super::pipeline::parse_pipeline;

/// What `policy` is fed: the state for an MLP (a teacher); for a TCN student the H frames of
/// `mode`, with the env's H set to the policy's.
fn policy_input(
    policy: &Policy,
    mode: ObsMode,
    encoder: Option<&Path>,
    filter: FilterTuning,
    env: &mut EnvConfig,
) -> anyhow::Result<ActorInput> {
    let NetConfig::Tcn { tcn, .. } = &policy.config().net else { return Ok(ActorInput::Teacher) };
    env.history = tcn.history;
    let obs = match (mode, encoder) {
        (m, Some(p)) if m.uses_pixels() => {
            let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
            StudentObs::from_encoder_artifact(m, &bytes, &Device::flex())?
        }
        (m, None) if m.uses_pixels() => {
            bail!("--obs pixels, both and pixels-delta need --encoder (the student's frozen encoder)")
        }
        (m, _) => StudentObs::new(m, None)?.with_filter(filter),
    };
    if policy.obs_dim() != obs.window_dim(env) {
        let (given, frame) = (obs.frame_dim(env), policy.obs_dim() / env.history.max(1));
        let why = format!(
            "the policy takes {} obs ({} frames of {frame}), --obs {} gives {} frames of {given}{}",
            policy.obs_dim(),
            env.history,
            obs_name(mode),
            env.history,
            mode_hint(frame, obs.camera(), env)
        );
        return Err(ConfigError::new("eval.policy", why).into());
    }
    Ok(ActorInput::Student(obs))
}

/// What a user types after `--obs` for `mode` (the clap name, not the enum's).
fn obs_name(mode: ObsMode) -> String {
    ObsArg::value_variants()
        .iter()
        .find(|v| ObsMode::from(**v) == mode)
        .and_then(|v| v.to_possible_value())
        .map_or_else(|| format!("{mode:?}"), |v| v.get_name().to_owned())
}

/// The `--obs` modes whose frame is `frame` floats wide: what a mismatched policy was most likely
/// trained on. Pixel modes are only measured when an encoder (`camera`) was given.
fn mode_hint(frame: usize, camera: Option<&PixelCamera>, env: &EnvConfig) -> String {
    let fits: Vec<String> = ObsArg::value_variants()
        .iter()
        .map(|v| ObsMode::from(*v))
        .filter(|m| !m.uses_pixels() || camera.is_some())
        .filter_map(|m| StudentObs::new(m, camera.cloned()).ok())
        .filter(|o| o.frame_dim(env) == frame)
        .map(|o| obs_name(o.mode()))
        .collect();
    match (fits.is_empty(), camera.is_some()) {
        (false, _) => format!(" (frames of {frame} are --obs {})", fits.join(" or --obs ")),
        (true, false) => {
            " (no corner-based --obs gives that frame; a pixel student also needs --encoder)".into()
        }
        (true, true) => String::new(),
    }
}

/// IMU noise only reaches a student whose frames read the IMU (`--obs corners-imu` and the
/// odometry diagnostics); anything else would fly as if it were off.
fn refuse_imu_noise() -> ConfigError {
    ConfigError::new(
        "env.imu_noise",
        "only a student whose frames read the IMU (e.g. --obs corners-imu) senses it",
    )
}

/// Flies one protocol run (the pilot or policy is already loaded).
type Flyer = dyn FnMut(&EvalConfig) -> anyhow::Result<EvalReport>;

/// How a student is flown: its file, what it sees, its filter and its encoder.
struct StudentSetup {
    policy: Option<PathBuf>,
    obs: ObsMode,
    filter: FilterTuning,
    encoder: Option<PathBuf>,
}

/// The environment and student setup of a pipeline run directory (`eval --run`): its
/// `config.toml`'s env, obs and filter, its `student.bin` (or `--policy`) and its encoder.
fn run_setup(dir: &Path, a: &EvalArgs) -> anyhow::Result<(EnvConfig, Track, StudentSetup)> {
    let cfg = parse_pipeline(&read(&dir.join("config.toml"), "eval.run")?)?;
    cfg.validate().map_err(config_error)?;
    let (env, track) = with_env_flags(cfg.env.clone(), &a.env)?;
    let encoder = a
        .encoder
        .clone()
        .or_else(|| cfg.pixels.encoder.clone())
        .or_else(|| cfg.obs.uses_pixels().then(|| dir.join("encoder").join("encoder.bin")));
    let policy = Some(a.policy.clone().unwrap_or_else(|| dir.join("student.bin")));
    Ok((env, track, StudentSetup { policy, obs: cfg.obs, filter: cfg.filter, encoder }))
}

/// The student setup of the flags (`--policy`, `--obs`, `--filter-*`, `--encoder`).
fn flag_setup(a: &EvalArgs) -> Result<StudentSetup, ConfigError> {
    let rates = if a.filter_no_gyro { RateSource::Model } else { RateSource::Gyro };
    let mut filter = FilterTuning { fill_missing: a.filter_fill, rates, ..FilterTuning::default() };
    if let Some(q) = a.filter_position {
        filter.position = q;
    }
    if let Some(field) = filter.invalid_field() {
        return Err(ConfigError::new(format!("eval.filter_{field}"), "must be finite and ≥ 0"));
    }
    Ok(StudentSetup { policy: a.policy.clone(), obs: a.obs.into(), filter, encoder: a.encoder.clone() })
}

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    let (mut env_cfg, track, student) = match &a.run {
        Some(dir) => run_setup(dir, &a)?,
        None => {
            let (env, track) = resolve_env(&a.env)?;
            (env, track, flag_setup(&a)?)
        }
    };
    env_cfg.randomization.enabled |= a.randomize;
    let seeds = if a.seeds.is_empty() { vec![a.seed] } else { a.seeds.clone() };
    let eval_for = |seed: u64| EvalConfig {
        trials: a.trials,
        max_laps: a.max_laps,
        max_steps: a.max_steps,
        seed,
        disturbances: Disturbances {
            blackout_prob: a.blackout,
            jump_prob: a.jump_prob,
            jump_size: a.jump_size,
        },
    };
    let eval = eval_for(seeds[0]);
    sim::eval_env_config(&env_cfg, &eval).validate().map_err(ConfigError::from)?;
    let start = std::time::Instant::now();
    // Each seed is its own protocol run; several are pooled into one report of all their trials.
    let mut fly: Box<Flyer> = match (&student.policy, a.pilot) {
        (Some(p), _) => {
            let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
            let mut policy = Policy::from_bytes(&bytes, &Device::flex())
                .with_context(|| format!("{} is not a policy", p.display()))?;
            if let Some(mode) = a.deterministic {
                policy = policy.with_deterministic(mode.into());
            }
            println!("action    deterministic = {:?}", policy.config().deterministic);
            let (obs, encoder) = (student.obs, student.encoder.as_deref());
            let input = policy_input(&policy, obs, encoder, student.filter, &mut env_cfg)?;
            let reads_imu = matches!(&input, ActorInput::Student(s) if s.mode().reads_imu());
            if env_cfg.imu_noise.is_on() && !reads_imu {
                return Err(refuse_imu_noise().into());
            }
            let (env_cfg, track) = (env_cfg.clone(), track.clone());
            Box::new(move |eval| Ok(evaluate_policy(&policy, input.clone(), &env_cfg, track.clone(), eval)?))
        }
        (None, PilotKind::Scripted) => {
            if env_cfg.imu_noise.is_on() {
                return Err(refuse_imu_noise().into());
            }
            let pilot = ScriptedPilot::default();
            let (env_cfg, track) = (env_cfg.clone(), track.clone());
            Box::new(move |eval| {
                Ok(sim::evaluate(&env_cfg, track.clone(), eval, &mut |v: &VecEnv, out: &mut [f32]| {
                    pilot.act_batch(v, out)
                })?)
            })
        }
    };
    let report = if seeds.len() == 1 {
        fly(&eval)?
    } else {
        let mut episodes = Vec::new();
        for &seed in &seeds {
            let r = fly(&eval_for(seed))?;
            println!("seed {seed:<8}{}", r.summary());
            episodes.extend(r.episodes);
        }
        EvalReport::from_episodes(episodes)
    };
    let mode = match env_cfg.aero {
        sim::AeroModel::Nominal => "nominal",
        sim::AeroModel::Realistic(_) => "realistic",
    };
    match &student.policy {
        Some(p) => println!("policy    {}", p.display()),
        None => println!("pilot     {:?}", a.pilot),
    }
    println!("track     {} ({} gates, lap ≈ {:.1} m)", track.name, track.gates.len(), track.lap_length());
    let randomized = if env_cfg.randomization.enabled { ", randomised vehicles and gates" } else { "" };
    println!(
        "mode      {mode}, TWR {:.2}{randomized}",
        sim::Vehicle::new(env_cfg.vehicle.clone())?.thrust_to_weight()
    );
    let imu = &env_cfg.imu_noise;
    if imu.is_on() {
        println!(
            "imu       attitude error {} deg (tau {} s), gyro bias {} rad/s, gyro noise {} rad/s",
            imu.attitude_deg, imu.attitude_tau, imu.gyro_bias, imu.gyro
        );
    }
    let over = if seeds.len() > 1 { format!(", pooled over seeds {seeds:?}") } else { String::new() };
    println!("trials    {} (≤ {} laps or {} steps{over})", report.trials, eval.max_laps, eval.max_steps);
    println!("{:<20}{:>10}", "metric", "value");
    println!("{:<20}{:>9.1}%", "SR", report.success_rate);
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".into());
    println!("{:<20}{:>10}", "MGE [m]", opt(report.mean_gate_error));
    println!("{:<20}{:>10}", "LT [s]", opt(report.lap_time));
    println!("{:<20}{:>10}", "LT1 [s]", opt(report.first_lap_time));
    println!("{:<20}{:>10.2}", "laps", report.mean_laps);
    println!("{:<20}{:>9.1}%", "≥ 1 lap", report.lap_rate);
    println!("{:<20}{:>10.2}", "gates", report.mean_gates_passed);
    println!("{:<20}{:>10.1}", "return", report.mean_return);
    for (cause, n) in sim::crash_cause_columns(&report) {
        println!("{:<20}{:>10}", format!("crash:{cause}"), n);
    }
    // Where the trials crashed: per gate, crashes over attempts (the gates a student cannot see
    // are where it fails), and split into the first lap (gate 0 entered from rest) and the later
    // ones (entered at speed from the last gate), where the corner students differ most
    // (docs/results.md, "Where the second lap ends").
    let n_gates = track.gates.len();
    let row = |records: Vec<sim::GateRecord>| -> String {
        let cells: Vec<String> =
            records.iter().enumerate().map(|(g, r)| format!("{g}:{}/{}", r.crashes, r.attempts)).collect();
        cells.join(" ")
    };
    println!("crashes by gate (crashes/attempts) {}", row(sim::gate_records(&report, n_gates)));
    println!("  on the first lap                 {}", row(sim::gate_records_of_laps(&report, n_gates, 0..1)));
    println!(
        "  on later laps                    {}",
        row(sim::gate_records_of_laps(&report, n_gates, 1..usize::MAX))
    );
    println!("wall        {:.2} s", start.elapsed().as_secs_f64());
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&report)?)?;
    }
    Ok(())
}
