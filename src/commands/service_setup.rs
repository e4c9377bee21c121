//! What the service subcommands share: the run config (exit 64 naming the key), the token, the
//! bind policy (checked before any port opens), and the address file `bootfly train` waits for.

use std::net::SocketAddr;
use std::path::Path;

use anyhow::Context;
use coordinator::{CoordinatorError, RunConfig};
use transport::{AuthToken, ClientConfig, ClientTls, ServerTls};

use super::env_setup::embed_track;
use crate::config_error::ConfigError;

/// Reads and validates a run config; every problem is a [`ConfigError`] naming its key. A track file
/// named by `teacher.env.track` is read here and carried in the config (see [`embed_track`]), which
/// is how it reaches the actors.
pub fn load_run_config(path: &Path) -> anyhow::Result<RunConfig> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| ConfigError::new("config", format!("cannot read {}: {e}", path.display())))?;
    let mut cfg = RunConfig::from_toml(&text).map_err(|e| match e {
        CoordinatorError::Config { key, reason } => anyhow::Error::from(ConfigError::new(key, reason)),
        other => anyhow::Error::from(other),
    })?;
    embed_track(&mut cfg.teacher.env).map_err(|e| ConfigError {
        key: Some(format!("teacher.env.{}", e.key.as_deref().unwrap_or("track").trim_start_matches("env."))),
        message: e.message,
    })?;
    Ok(cfg)
}

/// `--token`, else `BOOTFLY_TOKEN`.
pub fn token(flag: Option<&str>) -> anyhow::Result<Option<AuthToken>> {
    let raw =
        flag.map(str::to_string).or_else(|| std::env::var("BOOTFLY_TOKEN").ok().filter(|t| !t.is_empty()));
    raw.map(|t| AuthToken::new(t).map_err(|e| ConfigError::new("token", e.to_string()).into())).transpose()
}

/// A non-empty environment variable.
fn env(name: &str) -> Option<String> {
    std::env::var(name).ok().filter(|v| !v.is_empty())
}

/// The server identity from `BOOTFLY_TLS_CERT` and `BOOTFLY_TLS_KEY` (PEM files; both or neither).
pub fn server_tls() -> anyhow::Result<Option<ServerTls>> {
    match (env("BOOTFLY_TLS_CERT"), env("BOOTFLY_TLS_KEY")) {
        (None, None) => Ok(None),
        (Some(cert), Some(key)) => ServerTls::from_files(Path::new(&cert), Path::new(&key))
            .map(Some)
            .map_err(|e| ConfigError::new("BOOTFLY_TLS_CERT", e.to_string()).into()),
        (Some(_), None) => {
            Err(ConfigError::new("BOOTFLY_TLS_KEY", "BOOTFLY_TLS_CERT is set: set the key too").into())
        }
        (None, Some(_)) => {
            Err(ConfigError::new("BOOTFLY_TLS_CERT", "BOOTFLY_TLS_KEY is set: set the certificate too")
                .into())
        }
    }
}

/// The client settings: the defaults, with TLS when `BOOTFLY_TLS_CA` names the PEM file to trust
/// (`BOOTFLY_TLS_DOMAIN`: the name to verify instead of the dialled host).
pub fn client_config() -> anyhow::Result<ClientConfig> {
    let tls = env("BOOTFLY_TLS_CA")
        .map(|ca| ClientTls::from_file(Path::new(&ca), env("BOOTFLY_TLS_DOMAIN")))
        .transpose()
        .map_err(|e| ConfigError::new("BOOTFLY_TLS_CA", e.to_string()))?;
    Ok(ClientConfig { tls, ..ClientConfig::default() })
}

/// Parses `--listen` and applies the bind policy: a non-loopback address without a token is a
/// usage error (exit 64), before anything binds.
pub fn listen_addr(s: &str, token: Option<&AuthToken>) -> anyhow::Result<SocketAddr> {
    let addr: SocketAddr = s.parse().map_err(|e| ConfigError::new("listen", format!("`{s}`: {e}")))?;
    transport::check_bind(addr, token).map_err(|e| ConfigError::new("listen", e.to_string()))?;
    Ok(addr)
}

/// Writes the bound address atomically (temp file + rename), so a reader never sees half of it.
pub fn write_addr_file(path: &Path, addr: SocketAddr) -> anyhow::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, addr.to_string()).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

/// Ctrl-C / SIGTERM-free shutdown future for the services (ctrl-c only; `train` kills children).
pub async fn ctrl_c() {
    let _ = tokio::signal::ctrl_c().await;
}
