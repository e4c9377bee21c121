//! `bootfly coordinator`: the run's coordinator.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use policy::burn::tensor::Device;

use super::service_setup::{
    client_config, ctrl_c, listen_addr, load_run_config, server_tls, token, write_addr_file,
};

#[derive(Args, Debug)]
pub struct CoordinatorArgs {
    #[arg(long)]
    pub config: PathBuf,
    /// the learner's address (host:port)
    #[arg(long)]
    pub learner: String,
    #[arg(long, default_value = "127.0.0.1:50051")]
    pub listen: String,
    #[arg(long)]
    pub token: Option<String>,
    /// run directory (run.mcap)
    #[arg(long, default_value = "runs/run")]
    pub run_dir: PathBuf,
    #[arg(long)]
    pub addr_file: Option<PathBuf>,
}

pub fn run(a: CoordinatorArgs) -> anyhow::Result<()> {
    let cfg = load_run_config(&a.config)?;
    let token = token(a.token.as_deref())?;
    let addr = listen_addr(&a.listen, token.as_ref())?;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async move {
        let listener = transport::bind::bind(addr, token.as_ref()).await?;
        let bound = listener.local_addr()?;
        eprintln!("bootfly coordinator listening on {bound}");
        if let Some(p) = &a.addr_file {
            write_addr_file(p, bound)?;
        }
        let opts = coordinator::CoordinatorOptions {
            learner_addr: a.learner,
            token,
            tls: server_tls()?,
            run_dir: a.run_dir,
            client: client_config()?,
            device: Device::flex(),
        };
        let out = coordinator::run::run(cfg, opts, listener, ctrl_c()).await.context("coordinator")?;
        eprintln!(
            "bootfly coordinator: run finished: {}/{} samples, {} evaluations, {} dead actors, log {}",
            out.accepted_samples,
            out.budget_samples,
            out.evaluations.len(),
            out.dead_actors,
            out.mcap.display()
        );
        Ok(())
    })
}
