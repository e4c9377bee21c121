//! `bootfly train teacher`: Phase I in this process — PPO on the privileged state on one track
//! (`learner::teacher::train`, rayon over the envs), into a run directory with `config.toml`,
//! `metrics.jsonl`, `checkpoint/` (resumable), `policy.bin`, the final `eval.json` and, with
//! `eval_every > 0`, the best-evaluated `best_policy.bin` + `best.json`.

use std::path::PathBuf;

use clap::Args;
use learner::teacher::{IterationReport, TeacherConfig, TrainOptions, train};
use policy::burn::tensor::Device;

use super::env_setup::{config_error, embed_track, parse_toml, read, set_track};

#[derive(Args, Debug)]
pub struct TeacherArgs {
    /// builtin track (splits, figure8, kidney) or a path to a track TOML file
    #[arg(long)]
    pub track: Option<String>,
    /// teacher config TOML (learner::TeacherConfig); the flags override it
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// env steps
    #[arg(long)]
    pub steps: Option<u64>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// run directory [default: runs/teacher-<track>]
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// continue from <out>/checkpoint
    #[arg(long)]
    pub resume: bool,
    /// start from this teacher policy's actor (a new critic; see `critic_warmup` in the config)
    #[arg(long)]
    pub init_policy: Option<PathBuf>,
    /// print every this many iterations (0: only the end)
    #[arg(long, default_value_t = 10)]
    pub print_every: u64,
}

pub fn run(a: TeacherArgs) -> anyhow::Result<()> {
    let mut cfg = match &a.config {
        Some(p) => parse_toml::<TeacherConfig>(&read(p, "config")?, "teacher")?,
        None => TeacherConfig::default(),
    };
    if let Some(t) = &a.track {
        set_track(&mut cfg.env, t);
    }
    embed_track(&mut cfg.env)?;
    cfg.total_steps = a.steps.unwrap_or(cfg.total_steps);
    cfg.seed = a.seed.unwrap_or(cfg.seed);
    if let Some(p) = a.init_policy {
        cfg.init_policy = Some(p);
    }
    cfg.validate().map_err(config_error)?;
    let out = a.out.unwrap_or_else(|| PathBuf::from(format!("runs/teacher-{}", cfg.env.track)));
    let ckpt = out.join("checkpoint");
    let resume = a.resume.then_some(ckpt.as_path());
    println!(
        "training a teacher on {} for {} env steps into {}",
        cfg.env.track,
        cfg.total_steps,
        out.display()
    );
    let every = a.print_every;
    let mut print = |r: &IterationReport| {
        let e = &r.episodes;
        let show = every > 0 && r.iteration.is_multiple_of(every) || r.eval.is_some();
        if show {
            let mut line = format!(
                "it {:5} steps {:10} sps {:6.0} | return {:8.2} gates {:5.2} laps {:4.2} crash {:.2}",
                r.iteration, r.env_steps, r.sps, e.mean_return, e.mean_gates, e.mean_laps, e.crash_rate
            );
            if let Some(ev) = &r.eval {
                line += &format!(" || eval {}", ev.summary());
            }
            println!("{line}");
        }
    };
    let outcome = train(
        &cfg,
        TrainOptions { out_dir: Some(&out), resume, device: Device::flex(), on_iteration: Some(&mut print) },
    )
    // What only training can check (an `init_policy` that is missing or the wrong size) is still
    // a config mistake: exit 64 naming the key.
    .map_err(config_error)?;
    println!(
        "done: {} iterations, {} env steps, {:.0} s; wrote {}",
        outcome.iterations,
        outcome.env_steps,
        outcome.wall_s,
        out.join("policy.bin").display()
    );
    if let Some(ev) = outcome.final_eval {
        println!("final eval: {}", ev.summary());
    }
    if let Some(b) = &outcome.best {
        println!(
            "best periodic eval: iteration {} ({} env steps), SR {:.1} %, return {:.1}; its policy is {}",
            b.iteration,
            b.env_steps,
            b.success_rate,
            b.mean_return,
            out.join("best_policy.bin").display()
        );
    }
    Ok(())
}
