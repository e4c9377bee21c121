//! Builds the environment config and track from files and flags (the only place that reads them).

use std::path::Path;

use learner::LearnerError;
use sim::{AeroCoeffs, AeroModel, EnvConfig, Track, TrackSpec, VehicleParams};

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

/// The track `env.track` names: the track `env` carries, a builtin, or a path to a track TOML file.
/// A file's track is put into `env` (`track_spec`, with `track` its name), so the config alone
/// defines the gates from then on: in a run directory's config (for `--resume` and `eval --run`) and
/// on the wire to the learner, the coordinator and stateless actors. A carried track whose name is
/// not `track` is refused, naming `env.track`.
pub fn embed_track(env: &mut EnvConfig) -> Result<Track, ConfigError> {
    let path = Path::new(&env.track);
    if env.track_spec.is_some() || !(env.track.ends_with(".toml") || path.exists()) {
        return Ok(env.resolve_track()?);
    }
    let spec = TrackSpec::from_toml_str(&read(path, "track")?)?;
    let track = Track::from_spec(&spec)?;
    env.track = spec.name.clone();
    env.track_spec = Some(spec);
    Ok(track)
}

/// `--track`: another track (a builtin name or a file's path) in place of whatever `env` names or
/// carries; [`embed_track`] then resolves it.
pub fn set_track(env: &mut EnvConfig, name_or_path: &str) {
    env.track = name_or_path.to_owned();
    env.track_spec = None;
}

pub fn resolve_env(args: &EnvArgs) -> Result<(EnvConfig, Track), ConfigError> {
    let cfg = match &args.env_config {
        Some(p) => parse_toml::<EnvConfig>(&read(p, "env_config")?, "env")?,
        None => EnvConfig::default(),
    };
    with_env_flags(cfg, args)
}

/// `cfg` with `args`' `--vehicle` and `--mode` applied, on `--track` or else on `cfg`'s own track.
pub fn with_env_flags(mut cfg: EnvConfig, args: &EnvArgs) -> Result<(EnvConfig, Track), ConfigError> {
    if let Some(p) = &args.vehicle {
        let text = read(p, "vehicle")?;
        cfg.vehicle = parse_toml::<VehicleParams>(&text, "vehicle")?;
    }
    match args.mode {
        Some(SimMode::Nominal) => cfg.aero = AeroModel::Nominal,
        Some(SimMode::Realistic) => cfg.aero = AeroModel::Realistic(AeroCoeffs::default()),
        None => {}
    }
    if let Some(t) = &args.track {
        set_track(&mut cfg, t);
    }
    let track = embed_track(&mut cfg)?;
    cfg.validate()?;
    Ok((cfg, track))
}
