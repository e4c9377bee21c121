//! `bootfly pretrain-encoder`: render frames along perturbed scripted-pilot flights, pretrain the
//! compact image encoder on privileged targets, freeze it and write the artifact (plus a JSON
//! report with the loss curve next to it).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use learner::encoder_pretrain::{PretrainConfig, pretrain};
use policy::burn::tensor::Device;
use sim::RenderConfig;

use super::env_setup::{config_error, parse_toml, read, resolve_env};
use crate::cli::EnvArgs;
use crate::config_error::ConfigError;

#[derive(Args, Debug)]
pub struct PretrainEncoderArgs {
    #[command(flatten)]
    pub env: EnvArgs,
    /// render config TOML (sim::RenderConfig); the encoder is trained at its resolution
    #[arg(long)]
    pub render_config: Option<PathBuf>,
    /// pretraining config TOML (learner::encoder_pretrain::PretrainConfig); flags below override it
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// the frozen encoder artifact to write (its directory is created)
    #[arg(long, default_value = "runs/encoder/encoder.bin")]
    pub out: PathBuf,
    /// training frames
    #[arg(long)]
    pub frames: Option<usize>,
    /// held-out frames
    #[arg(long)]
    pub heldout: Option<usize>,
    /// Adam steps
    #[arg(long)]
    pub steps: Option<usize>,
    #[arg(long)]
    pub batch: Option<usize>,
    #[arg(long)]
    pub lr: Option<f64>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(a: PretrainEncoderArgs) -> anyhow::Result<()> {
    let (env_cfg, track) = resolve_env(&a.env)?;
    let render = match &a.render_config {
        Some(p) => parse_toml::<RenderConfig>(&read(p, "render_config")?, "render")?,
        None => RenderConfig::default(),
    };
    render.validate().map_err(ConfigError::from)?;
    let mut cfg = match &a.config {
        Some(p) => parse_toml::<PretrainConfig>(&read(p, "config")?, "pretrain")?,
        None => PretrainConfig::default(),
    };
    cfg.frames = a.frames.unwrap_or(cfg.frames);
    cfg.heldout = a.heldout.unwrap_or(cfg.heldout);
    cfg.steps = a.steps.unwrap_or(cfg.steps);
    cfg.batch = a.batch.unwrap_or(cfg.batch);
    cfg.lr = a.lr.unwrap_or(cfg.lr);
    cfg.validate(&render).map_err(config_error)?;
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }

    println!(
        "pretraining a {}×{} encoder on {} frames ({} held out), {} steps of {}",
        render.width, render.height, cfg.frames, cfg.heldout, cfg.steps, cfg.batch
    );
    let out = pretrain(&cfg, &env_cfg, &track, &render, a.seed, &Device::flex(), |p| {
        println!("step {:>6}  train_mse {:.5}  heldout_mse {:.5}", p.step, p.train, p.heldout);
    })
    .map_err(config_error)?;
    let r = &out.report;
    println!(
        "held-out baseline (predict the mean) {:.5}; rendering {:.1} s, training {:.1} s",
        r.heldout_baseline, r.render_seconds, r.train_seconds
    );
    for g in &r.heldout_groups {
        println!("  {:<10} held-out mse {:.5}  (mean baseline {:.5})", g.name, g.heldout, g.baseline);
    }
    let bytes = out.encoder.to_bytes()?;
    std::fs::write(&a.out, &bytes).with_context(|| format!("writing {}", a.out.display()))?;
    let report_path = a.out.with_extension("json");
    let json = serde_json::json!({
        "config": cfg,
        "render": render,
        "track": track.name,
        "seed": a.seed,
        "report": r,
    });
    std::fs::write(&report_path, serde_json::to_vec_pretty(&json)?)
        .with_context(|| format!("writing {}", report_path.display()))?;
    println!("wrote {} ({} bytes) and {}", a.out.display(), bytes.len(), report_path.display());
    Ok(())
}
