//! `bootfly sweep`: how to split one student budget B between imitation and RL (the paper's
//! Fig. 5, right). For every IL fraction f it runs the pipeline (the code of `bootfly pipeline`)
//! with f·B imitation and (1 − f)·B RL samples — f = 0 is RL from scratch with the student net,
//! f = 1 DAgger alone, anything between DAgger then ours — one after the other, each into
//! `DIR/f=<f>/`, all imitating one teacher (trained once into `DIR/teacher/`, or `--teacher`).
//! Then `DIR/sweep.csv` (one row per fraction) and `DIR/sweep.svg` (deployment return and SR
//! against f).
//!
//! ```text
//! bootfly sweep --il-fractions 0,0.2,0.4,0.6,0.8,1.0 --budget 10M --track splits --preset paper
//! ```

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use learner::LearnerError;
use learner::pipeline::svg::{Chart, Series, side_by_side};
use learner::pipeline::{Method, PipelineConfig, RunOptions, run_pipeline};
use learner::teacher::{TrainOptions, train};
use policy::burn::tensor::Device;

use super::env_setup::{config_error, embed_track, set_track};
use super::pipeline::Preset;
use crate::config_error::ConfigError;

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// IL fractions f of the budget, comma-separated, each in [0, 1]
    #[arg(long, default_value = "0,0.2,0.4,0.6,0.8,1.0")]
    pub il_fractions: String,
    /// the budget B split between IL and RL, env steps (suffixes k, M, G: 500k, 10M)
    #[arg(long)]
    pub budget: String,
    /// builtin track (splits, figure8, kidney) or a path to a track TOML file [default: splits]
    #[arg(long)]
    pub track: Option<String>,
    /// preset for everything but the budgets
    #[arg(long, value_enum, default_value = "quick")]
    pub preset: Preset,
    /// a pipeline config TOML replacing the preset (its method and budgets are set per fraction)
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// a trained teacher's policy.bin, or `scripted`, for every fraction (else one is trained
    /// into DIR/teacher)
    #[arg(long)]
    pub teacher: Option<PathBuf>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// sweep directory [default: runs/sweep-<track>-<preset>-s<seed>]
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// continue a sweep in --out (finished fractions are only evaluated again)
    #[arg(long)]
    pub resume: bool,
}

/// Env steps with an optional decimal suffix: `10M`, `500k`, `2.5M`, `2_000_000`. Decimal
/// arithmetic on the digits (not f64), so `2.3M` is exactly 2 300 000.
pub fn parse_steps(s: &str) -> Result<u64, String> {
    let t = s.trim().replace('_', "");
    let (num, scale) = match t.char_indices().last() {
        Some((i, 'k' | 'K')) => (&t[..i], 1_000u64),
        Some((i, 'm' | 'M')) => (&t[..i], 1_000_000),
        Some((i, 'g' | 'G')) => (&t[..i], 1_000_000_000),
        _ => (t.as_str(), 1),
    };
    let bad = || format!("`{s}` is not a number of env steps (e.g. 10M, 500k, 20000)");
    let (int, frac) = num.split_once('.').unwrap_or((num, ""));
    let digits = |d: &str| d.chars().all(|c| c.is_ascii_digit());
    if (int.is_empty() && frac.is_empty()) || !digits(int) || !digits(frac) {
        return Err(bad());
    }
    let parse = |d: &str| if d.is_empty() { Some(0) } else { d.parse::<u64>().ok() };
    let den = 10u64.checked_pow(frac.len() as u32).ok_or_else(bad)?;
    let frac_steps = parse(frac).and_then(|f| f.checked_mul(scale)).ok_or_else(bad)?;
    if frac_steps % den != 0 {
        return Err(format!("`{s}` is not a whole number of env steps"));
    }
    let v = parse(int).and_then(|i| i.checked_mul(scale)?.checked_add(frac_steps / den)).ok_or_else(bad)?;
    if v == 0 {
        return Err(format!("`{s}`: the budget must be ≥ 1 env step"));
    }
    Ok(v)
}

/// Distinct fractions in [0, 1], ascending.
pub fn parse_fractions(s: &str) -> Result<Vec<f64>, String> {
    let mut out = Vec::new();
    for part in s.split(',') {
        let f: f64 = part.trim().parse().map_err(|_| format!("`{}` is not a number", part.trim()))?;
        if !(0.0..=1.0).contains(&f) {
            return Err(format!("{f} is not in [0, 1]"));
        }
        if out.contains(&f) {
            return Err(format!("{f} is listed twice"));
        }
        out.push(f);
    }
    out.sort_by(f64::total_cmp);
    Ok(out)
}

/// One point of the sweep: its method and budgets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Split {
    pub fraction: f64,
    pub method: Method,
    pub il_steps: u64,
    pub rl_steps: u64,
}

impl Split {
    pub fn new(fraction: f64, budget: u64) -> Result<Self, String> {
        let il_steps = (fraction * budget as f64).round() as u64;
        let rl_steps = budget - il_steps.min(budget);
        let method = if fraction == 0.0 {
            Method::Scratch
        } else if fraction == 1.0 {
            Method::Dagger
        } else if il_steps == 0 || rl_steps == 0 {
            return Err(format!("{budget} env steps are too few to split at f = {fraction}"));
        } else {
            Method::Ours
        };
        Ok(Self { fraction, method, il_steps, rl_steps })
    }

    /// `base` with this split's method and budgets. Scratch's RL phase is IL + RL, so its IL
    /// budget is 0 and the whole budget is RL.
    pub fn apply(&self, base: &PipelineConfig) -> PipelineConfig {
        let mut c = base.clone();
        c.method = self.method;
        c.il.total_steps = self.il_steps;
        c.rl.total_steps = self.rl_steps;
        if self.method == Method::Scratch {
            (c.teacher.path, c.teacher.pilot) = (None, None);
        }
        c
    }

    pub fn dir_name(&self) -> String {
        format!("f={}", self.fraction)
    }
}

/// The result of one fraction: a `sweep.csv` row.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepRow {
    pub split: Split,
    pub success_rate: f64,
    pub mean_gate_error: Option<f64>,
    pub lap_time: Option<f64>,
    /// The final evaluation's mean return of the deployed student.
    pub deployment_return: f64,
    pub wall_s: f64,
}

pub const CSV_HEADER: &str = "fraction,il_steps,rl_steps,SR,MGE,LT,deployment_return,wall_s";

pub fn to_csv(rows: &[SweepRow]) -> String {
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.4}")).unwrap_or_default();
    let mut s = format!("{CSV_HEADER}\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{:.2},{},{},{:.4},{:.1}",
            r.split.fraction,
            r.split.il_steps,
            r.split.rl_steps,
            r.success_rate,
            opt(r.mean_gate_error),
            opt(r.lap_time),
            r.deployment_return,
            r.wall_s
        );
    }
    s
}

pub fn to_svg(rows: &[SweepRow], budget: u64) -> String {
    let x = "IL fraction f of the budget";
    let chart = |title: String, y: &str, name: &str, v: &dyn Fn(&SweepRow) -> f64| {
        let mut c = Chart::new(&title, x, y);
        c.series.push(Series {
            name: name.into(),
            points: rows.iter().map(|r| (r.split.fraction, v(r))).collect(),
        });
        c
    };
    side_by_side(&[
        chart(format!("Deployment return, budget {budget}"), "return", "mean return", &|r| {
            r.deployment_return
        }),
        chart(format!("Success rate, budget {budget}"), "SR %", "SR", &|r| r.success_rate),
    ])
}

fn base_config(a: &SweepArgs) -> Result<PipelineConfig, ConfigError> {
    let track = a.track.clone().unwrap_or_else(|| "splits".into());
    let mut cfg = match &a.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| ConfigError::new("config", format!("cannot read {}: {e}", p.display())))?;
            toml::from_str::<PipelineConfig>(&text).map_err(|e| {
                let err = sim::toml_parse_error(&text, e, "");
                ConfigError {
                    key: err.key().map(|k| k.trim_start_matches('.').to_string()),
                    message: err.to_string(),
                }
            })?
        }
        None => {
            let name = if a.preset == Preset::Quick { "quick" } else { "paper" };
            PipelineConfig::preset(name, Method::Ours, &track)
                .map_err(|e| ConfigError::new("preset", e.to_string()))?
        }
    };
    if let Some(t) = &a.track {
        set_track(&mut cfg.env, t);
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    match &a.teacher {
        Some(p) if p.as_os_str() == "scripted" => {
            cfg.teacher.pilot = Some(sim::ScriptedPilot::default());
            cfg.teacher.path = None;
        }
        Some(p) => (cfg.teacher.path, cfg.teacher.pilot) = (Some(p.clone()), None),
        None => {}
    }
    cfg.il_init = None;
    Ok(cfg)
}

/// Phase I once for the whole sweep, into `dir/teacher` (resumed or reused when there).
fn shared_teacher(cfg: &PipelineConfig, dir: &Path, resume: bool) -> Result<PathBuf, LearnerError> {
    let tdir = dir.join("teacher");
    let policy = tdir.join("policy.bin");
    if policy.is_file() {
        return Ok(policy);
    }
    let ckpt = tdir.join("checkpoint");
    if resume {
        learner::checkpoint::recover_interrupted(&tdir)?;
    }
    let resume = (resume && ckpt.join("train.json").is_file()).then_some(ckpt.as_path());
    println!(
        "sweep: training the shared teacher ({} env steps) → {}",
        cfg.teacher.train.total_steps,
        tdir.display()
    );
    let out = train(
        &cfg.teacher.train,
        TrainOptions { out_dir: Some(&tdir), resume, device: Device::flex(), on_iteration: None },
    )?;
    println!("sweep: teacher done in {:.1} s", out.wall_s);
    Ok(policy)
}

pub fn run(a: SweepArgs) -> anyhow::Result<()> {
    let budget = parse_steps(&a.budget).map_err(|m| ConfigError::new("budget", m))?;
    let fractions = parse_fractions(&a.il_fractions).map_err(|m| ConfigError::new("il-fractions", m))?;
    let splits = fractions
        .iter()
        .map(|&f| Split::new(f, budget))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|m| ConfigError::new("budget", m))?;
    let mut base = base_config(&a)?;
    embed_track(&mut base.env)?;
    base.resolve();
    base.env.validate().map_err(ConfigError::from)?;
    // Every fraction's config is checked before anything trains.
    for s in &splits {
        let mut c = s.apply(&base);
        c.resolve();
        c.validate().map_err(config_error)?;
    }
    let preset = if a.config.is_some() {
        "custom"
    } else if a.preset == Preset::Quick {
        "quick"
    } else {
        "paper"
    };
    let dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/sweep-{}-{preset}-s{}", base.env.track, base.seed)));
    if !a.resume
        && let Some(s) = splits.iter().find(|s| dir.join(s.dir_name()).join("config.toml").is_file())
    {
        let held = dir.join(s.dir_name());
        return Err(ConfigError::new(
            "out",
            format!("{} already holds a run; pass --resume or choose another directory", held.display()),
        )
        .into());
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;

    let needs_teacher = splits.iter().any(|s| s.method.needs_teacher());
    if needs_teacher && base.teacher.path.is_none() && base.teacher.pilot.is_none() {
        base.teacher.path = Some(shared_teacher(&base, &dir, a.resume).map_err(config_error)?);
    }

    let mut rows = Vec::new();
    for s in &splits {
        let cfg = s.apply(&base);
        let out = dir.join(s.dir_name());
        println!(
            "sweep: f = {} ({}): IL {} + RL {} env steps → {}",
            s.fraction,
            s.method.name(),
            s.il_steps,
            s.rl_steps,
            out.display()
        );
        let started = Instant::now();
        let opts = RunOptions { device: Device::flex(), resume: a.resume, on_metrics: None, stop: None };
        let outcome = run_pipeline(&cfg, &out, opts)
            .map_err(config_error)
            .with_context(|| format!("sweep run in {}", out.display()))?;
        let table = outcome.table.context("the pipeline finished without an evaluation table")?;
        let last = table.rows.last().context("the evaluation table has no rows")?;
        let row = SweepRow {
            split: *s,
            success_rate: last.success_rate,
            mean_gate_error: last.mean_gate_error,
            lap_time: last.lap_time,
            deployment_return: last.mean_return,
            wall_s: started.elapsed().as_secs_f64(),
        };
        println!(
            "sweep: f = {}: SR {:.1} %  return {:.2}  ({:.1} s)",
            s.fraction, row.success_rate, row.deployment_return, row.wall_s
        );
        rows.push(row);
        // Written after every fraction, so an interrupted sweep keeps what it measured.
        std::fs::write(dir.join("sweep.csv"), to_csv(&rows))?;
    }
    std::fs::write(dir.join("sweep.svg"), to_svg(&rows, budget))?;
    println!("\n{}", to_csv(&rows));
    println!("sweep directory: {} (sweep.csv, sweep.svg)", dir.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budgets_take_suffixes_and_refuse_the_rest() {
        assert_eq!(parse_steps("10M"), Ok(10_000_000));
        assert_eq!(parse_steps("500k"), Ok(500_000));
        assert_eq!(parse_steps("1.5M"), Ok(1_500_000));
        assert_eq!(parse_steps("2.3M"), Ok(2_300_000));
        assert_eq!(parse_steps(".5k"), Ok(500));
        assert_eq!(parse_steps("2_048"), Ok(2048));
        for bad in ["", "M", ".", "ten", "-5", "0", "1.5", "1e6", "5 M", "1.2345k", "1.2.3k", "99999999999G"]
        {
            assert!(parse_steps(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn fractions_are_checked_and_sorted() {
        assert_eq!(parse_fractions("1, 0,0.5"), Ok(vec![0.0, 0.5, 1.0]));
        for bad in ["", "0,x", "1.5", "-0.1", "0.2,0.2"] {
            assert!(parse_fractions(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn splits_map_fractions_to_methods_and_budgets() {
        let b = 10_000_000;
        let s = Split::new(0.0, b).unwrap();
        assert_eq!((s.method, s.il_steps, s.rl_steps), (Method::Scratch, 0, b));
        let s = Split::new(0.2, b).unwrap();
        assert_eq!((s.method, s.il_steps, s.rl_steps), (Method::Ours, 2_000_000, 8_000_000));
        let s = Split::new(1.0, b).unwrap();
        assert_eq!((s.method, s.il_steps, s.rl_steps), (Method::Dagger, b, 0));
        assert!(Split::new(0.001, 100).is_err());
        // Scratch trains RL on IL + RL: with IL 0 that is exactly the budget.
        let base = PipelineConfig::quick(Method::Ours, "splits");
        let c = Split::new(0.0, b).unwrap().apply(&base);
        assert_eq!(c.rl_phase().total_steps, b);
        assert_eq!(Split::new(0.4, b).unwrap().dir_name(), "f=0.4");
    }
}
