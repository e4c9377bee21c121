//! Partial config tables that keep their container's defaults.
//!
//! With `#[serde(default)]` on a config struct, a *missing* table takes the container's default,
//! but a *present* one is deserialised on its own and fills its missing keys from the field
//! type's `Default`. Where the two differ — a teacher's PPO runs 5 epochs × 16 minibatches,
//! `PpoConfig::default()` 10 × 32 — a file that names one key of `[ppo]` (say `target_kl`) would
//! silently change the others. Fields that use [`overlay`] start from the container's value instead.

use serde::de::{DeserializeOwned, Deserializer, Error};
use serde::{Deserialize, Serialize};

/// Deserialise a table as `base` with the keys it names replaced (one level deep: the tables this
/// is used for are flat). Unknown keys still fail in `T`'s own deserialisation.
pub fn overlay<'de, D, T>(d: D, base: T) -> Result<T, D::Error>
where
    D: Deserializer<'de>,
    T: Serialize + DeserializeOwned,
{
    let given = toml::Table::deserialize(d)?;
    let mut table = toml::Table::try_from(base).map_err(D::Error::custom)?;
    table.extend(given);
    table.try_into().map_err(D::Error::custom)
}
