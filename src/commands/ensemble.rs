//! `bootfly ensemble`: joins trained policies (an imitation run's `il/snapshots/`, or students of
//! one run's statistics) into one ensemble policy file.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use policy::Policy;
use policy::burn::tensor::Device;

use crate::config_error::ConfigError;

#[derive(Args, Debug)]
pub struct EnsembleArgs {
    /// policy files to join; the first one's first network stays the first member and its
    /// log-std is kept
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    /// where to write the joined policy
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(a: EnsembleArgs) -> anyhow::Result<()> {
    let parts = a
        .parts
        .iter()
        .map(|p| {
            let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
            Policy::from_bytes(&bytes, &Device::flex())
                .with_context(|| format!("{} is not a policy", p.display()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let joined = Policy::ensemble_of(&parts).map_err(|e| ConfigError::new("parts", e.to_string()))?;
    std::fs::write(&a.out, joined.to_bytes()?).with_context(|| format!("writing {}", a.out.display()))?;
    println!("{}: {} networks from {} files", a.out.display(), joined.config().ensemble, parts.len());
    Ok(())
}
