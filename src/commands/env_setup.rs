//! Builds the environment config and track from files and flags (the only place that reads them).

use std::path::{Path, PathBuf};

use learner::LearnerError;
use sim::{AeroCoeffs, AeroModel, EnvConfig, Track, VehicleParams};

use crate::cli::{EnvArgs, SimMode};
use crate::config_error::ConfigError;

/// A config file's text; a missing or unreadable file is a config error under `key`.
pub(super) fn read(path: &Path, key: &str) -> Result<String, ConfigError> {
    std::fs::read_to_string(path)
        .map_err(|e| ConfigError::new(key, format!("cannot read {}: {e}", path.display())))
}

/// A learner error for the CLI: configuration errors (the learner's own and the sim's) exit 64 naming
/// their key, others stay errors.
pub(super) fn config_error(e: LearnerError) -> anyhow::Error {
    match e {
        LearnerError::Config { key, reason } => ConfigError::new(key, reason).into(),
        LearnerError::Sim(e) if e.key().is_some() => ConfigError::from(e).into(),
        other => anyhow::Error::new(other),
    }
}

/// Parses a TOML document into `T`, naming the offending key on error.
pub fn parse_toml<T: serde::de::DeserializeOwned>(text: &str, prefix: &str) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::from(sim::toml_parse_error(text, e, prefix)))
}

/// A builtin track name, or a path to a track TOML file.
pub fn resolve_track(name_or_path: &str) -> Result<Track, ConfigError> {
    Ok(resolve_track_source(name_or_path)?.0)
}

/// [`resolve_track`], with the text of the track file it read (`None` for a builtin track).
pub fn resolve_track_source(name_or_path: &str) -> Result<(Track, Option<String>), ConfigError> {
    let path = Path::new(name_or_path);
    if name_or_path.ends_with(".toml") || path.exists() {
        let text = read(path, "track")?;
        Ok((Track::from_toml_str(&text)?, Some(text)))
    } else {
        Ok((Track::builtin(name_or_path)?, None))
    }
}

/// Where a pipeline run directory keeps the track file it flew (absent for a builtin track): its
/// `config.toml` names the track, and `--resume` and `eval --run` need the file itself.
pub fn run_track_file(run_dir: &Path) -> PathBuf {
    run_dir.join("track.toml")
}

/// The track a run directory flew: the copy it keeps of a track file, or else `named` (its
/// config's track name).
pub fn run_track(run_dir: &Path, named: &str) -> String {
    let kept = run_track_file(run_dir);
    if kept.is_file() { kept.display().to_string() } else { named.to_owned() }
}

pub fn resolve_env(args: &EnvArgs) -> Result<(EnvConfig, Track), ConfigError> {
    let cfg = match &args.env_config {
        Some(p) => parse_toml::<EnvConfig>(&read(p, "env_config")?, "env")?,
        None => EnvConfig::default(),
    };
    with_env_flags(cfg, args, "splits")
}

/// `cfg` with `args`' `--vehicle` and `--mode` applied, on `--track`, or else on `default_track`
/// (a name or a path).
pub fn with_env_flags(
    mut cfg: EnvConfig,
    args: &EnvArgs,
    default_track: &str,
) -> Result<(EnvConfig, Track), ConfigError> {
    if let Some(p) = &args.vehicle {
        let text = read(p, "vehicle")?;
        cfg.vehicle = parse_toml::<VehicleParams>(&text, "vehicle")?;
    }
    match args.mode {
        Some(SimMode::Nominal) => cfg.aero = AeroModel::Nominal,
        Some(SimMode::Realistic) => cfg.aero = AeroModel::Realistic(AeroCoeffs::default()),
        None => {}
    }
    let track = resolve_track(args.track.as_deref().unwrap_or(default_track))?;
    cfg.track = track.name.clone();
    cfg.validate()?;
    Ok((cfg, track))
}
