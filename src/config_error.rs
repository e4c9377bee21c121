//! Configuration errors: reported with the offending key and exit code 64 (EX_USAGE of sysexits.h).

/// sysexits.h EX_USAGE: the command was used incorrectly (bad config or arguments).
pub const EXIT_CONFIG: u8 = 64;

#[derive(Debug)]
pub struct ConfigError {
    pub key: Option<String>,
    pub message: String,
}

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.key {
            Some(k) => write!(f, "invalid config: key `{k}`: {}", self.message),
            None => write!(f, "invalid config: {}", self.message),
        }
    }
}

impl std::error::Error for ConfigError {}

impl From<sim::SimError> for ConfigError {
    fn from(e: sim::SimError) -> Self {
        Self { key: e.key().map(str::to_string), message: e.to_string() }
    }
}

impl ConfigError {
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self { key: Some(key.into()), message: message.into() }
    }
}
