//! `bootfly learner`: the learner service for a run config.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use policy::burn::tensor::Device;

use super::service_setup::{ctrl_c, listen_addr, load_run_config, server_tls, token, write_addr_file};

#[derive(Args, Debug)]
pub struct LearnerArgs {
    /// run config TOML (configs/quick.toml)
    #[arg(long)]
    pub config: PathBuf,
    /// address to serve on; non-loopback needs --token
    #[arg(long, default_value = "127.0.0.1:50052")]
    pub listen: String,
    /// shared token (else $BOOTFLY_TOKEN)
    #[arg(long)]
    pub token: Option<String>,
    /// learner directory: config, checkpoint (resumed from when present), final policy
    #[arg(long, default_value = "runs/learner")]
    pub run_dir: PathBuf,
    /// write the bound address here once listening
    #[arg(long)]
    pub addr_file: Option<PathBuf>,
}

pub fn run(a: LearnerArgs) -> anyhow::Result<()> {
    let mut cfg = load_run_config(&a.config)?;
    cfg.learner.tls = server_tls()?;
    let token = token(a.token.as_deref())?;
    let addr = listen_addr(&a.listen, token.as_ref())?;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let result = rt.block_on(async move {
        let listener = transport::bind::bind(addr, token.as_ref()).await?;
        let bound = listener.local_addr()?;
        eprintln!("bootfly learner listening on {bound}");
        if let Some(p) = &a.addr_file {
            write_addr_file(p, bound)?;
        }
        let out = if cfg.is_multi_phase() {
            learner::service::run_plan(
                &cfg.service_plan(),
                &cfg.learner,
                listener,
                token,
                &a.run_dir,
                Device::flex(),
                ctrl_c(),
            )
            .await
        } else {
            learner::service::run_teacher(
                &cfg.teacher,
                &cfg.learner,
                listener,
                token,
                &a.run_dir,
                Device::flex(),
                ctrl_c(),
            )
            .await
        }
        .context("learner")?;
        eprintln!(
            "bootfly learner: plan done: {} samples accepted in the last phase, {} updates, policy v{}",
            out.accepted_samples, out.iterations, out.policy_version
        );
        Ok(())
    });
    // A dropped runtime waits for its blocking threads without end; the service stops its training
    // thread before it returns, and this bounds the wait should one still run.
    rt.shutdown_timeout(std::time::Duration::from_secs(5));
    result
}
