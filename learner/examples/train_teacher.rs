//! Train a teacher from the command line until the CLI's `bootfly train teacher` wraps it:
//!
//! ```text
//! cargo run --release -p learner --example train_teacher -- \
//!     [--config teacher.toml] [--track splits] [--steps 20000000] [--seed 1] \
//!     [--envs 128] [--rollout 128] [--epochs 5] [--minibatches 16] [--eval-every 20] \
//!     [--eval-trials 20] [--lr 3e-4] [--ent 0] [--gamma 0.99] [--init-log-std 0] [--threads 2] \
//!     [--out runs/teacher-splits] [--resume runs/teacher-splits/checkpoint]
//! ```
//! Prints one line per iteration; writes the run directory described in `learner::teacher`.

use std::path::PathBuf;

use learner::teacher::{IterationReport, TeacherConfig, TrainOptions, train};
use policy::burn::tensor::Device;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let mut cfg = TeacherConfig::default();
    let mut out: Option<PathBuf> = None;
    let mut resume: Option<PathBuf> = None;
    let mut overrides = Vec::new();
    while let Some(a) = args.next() {
        let mut v = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--config" => cfg = toml::from_str(&std::fs::read_to_string(v()?)?)?,
            "--out" => out = Some(v()?.into()),
            "--resume" => resume = Some(v()?.into()),
            other => overrides.push((other.to_string(), v()?)),
        }
    }
    for (k, v) in overrides {
        match k.as_str() {
            "--track" => cfg.env.track = v,
            "--steps" => cfg.total_steps = v.parse()?,
            "--seed" => cfg.seed = v.parse()?,
            "--envs" => cfg.num_envs = v.parse()?,
            "--rollout" => cfg.rollout_steps = v.parse()?,
            "--epochs" => cfg.ppo.epochs = v.parse()?,
            "--minibatches" => cfg.ppo.minibatches = v.parse()?,
            "--eval-every" => cfg.eval_every = v.parse()?,
            "--eval-trials" => cfg.eval.trials = v.parse()?,
            "--lr" => {
                cfg.ppo.lr_actor = v.parse()?;
                cfg.ppo.lr_critic = cfg.ppo.lr_actor;
            }
            "--ent" => cfg.ppo.ent_coef = v.parse()?,
            "--gamma" => cfg.ppo.gamma = v.parse()?,
            "--init-log-std" => cfg.actor.init_log_std = v.parse()?,
            "--threads" => cfg.ppo.threads = v.parse()?,
            _ => return Err(format!("unknown option {k}").into()),
        }
    }
    let mut print = |r: &IterationReport| {
        let e = &r.episodes;
        let u = &r.update;
        let mut line = format!(
            "it {:4} steps {:9} sps {:6.0} (collect {:.2}s update {:.2}s) | ep {:3} ret {:7.2} len {:6.1} gates {:5.2} laps {:4.2} crash {:.2} | pl {:+.4} vl {:.4} ent {:.2} kl {:.4} cf {:.3} ev {:.2} std {:.3}",
            r.iteration,
            r.env_steps,
            r.sps,
            r.collect_s,
            r.update_s,
            e.episodes,
            e.mean_return,
            e.mean_length,
            e.mean_gates,
            e.mean_laps,
            e.crash_rate,
            u.policy_loss,
            u.value_loss,
            u.entropy,
            u.approx_kl,
            u.clip_frac,
            u.explained_variance,
            u.action_std
        );
        if let Some(ev) = &r.eval {
            line += &format!(
                " || eval SR {:.0}% laps {:.2} LT {:?} MGE {:?}",
                ev.success_rate, ev.mean_laps, ev.lap_time, ev.mean_gate_error
            );
        }
        println!("{line}");
    };
    let outcome = train(
        &cfg,
        TrainOptions {
            out_dir: out.as_deref(),
            resume: resume.as_deref(),
            device: Device::flex(),
            on_iteration: Some(&mut print),
        },
    )?;
    println!(
        "done: {} iterations, {} env steps, {:.0} s",
        outcome.iterations, outcome.env_steps, outcome.wall_s
    );
    if let Some(ev) = outcome.final_eval {
        println!("final eval: {}", ev.summary());
    }
    Ok(())
}
