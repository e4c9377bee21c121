//! `bootfly actor`: a stateless rollout worker.

use clap::Args;
use policy::burn::tensor::Device;

use super::service_setup::{client_config, ctrl_c, token};

#[derive(Args, Debug)]
pub struct ActorArgs {
    /// coordinator address (host:port or http://host:port)
    #[arg(long)]
    pub coordinator: String,
    /// shared token (else $BOOTFLY_TOKEN)
    #[arg(long)]
    pub token: Option<String>,
    /// threads for the vectorised env (rayon)
    #[arg(long, default_value_t = 1)]
    pub threads: u32,
    /// name shown in the status (default: actor-PID)
    #[arg(long)]
    pub name: Option<String>,
}

pub fn run(a: ActorArgs) -> anyhow::Result<()> {
    let token = token(a.token.as_deref())?;
    // Parallelism comes from running several actors; each one's env stepping gets `threads`.
    let _ = rayon_threads(a.threads);
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let opts = actor::ActorOptions {
        coordinator: a.coordinator,
        token,
        name: a.name.unwrap_or_else(|| format!("actor-{}", std::process::id())),
        threads: a.threads,
        client: client_config()?,
        device: Device::flex(),
    };
    let s = rt.block_on(actor::run(opts, ctrl_c()))?;
    eprintln!("bootfly actor: stopped after {} batches ({} samples)", s.batches_sent, s.samples_sent);
    Ok(())
}

/// rayon reads RAYON_NUM_THREADS when its global pool first starts.
fn rayon_threads(n: u32) -> Option<()> {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: called before any other thread exists in this process.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", n.max(1).to_string()) };
    }
    Some(())
}
