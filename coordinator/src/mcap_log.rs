//! The run's MCAP file: JSON messages, one JSON-schema per message type, one channel per topic
//! (`/config`, `/status`, `/eval`, and one per metric name such as `losses/value_loss`), so the
//! file opens in Foxglove and each metric plots on its own.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use crate::error::CoordinatorError;

/// Schemas of what the run log holds (JSON Schema, draft 7 subset).
pub const SCALAR_SCHEMA: (&str, &str) = (
    "bootfly.Scalar",
    r#"{"type":"object","properties":{"phase":{"type":"string"},"iteration":{"type":"integer"},"global_step":{"type":"integer"},"value":{"type":"number"}}}"#,
);
pub const CONFIG_SCHEMA: (&str, &str) = ("bootfly.RunConfig", r#"{"type":"object"}"#);
pub const STATUS_SCHEMA: (&str, &str) = (
    "bootfly.RunStatus",
    r#"{"type":"object","properties":{"phase":{"type":"string"},"accepted_samples":{"type":"integer"},"budget_samples":{"type":"integer"},"policy_version":{"type":"integer"},"actors":{"type":"integer"},"finished":{"type":"boolean"}}}"#,
);
pub const EVAL_SCHEMA: (&str, &str) = (
    "bootfly.Evaluation",
    r#"{"type":"object","properties":{"phase":{"type":"string"},"policy_version":{"type":"integer"},"at_samples":{"type":"integer"},"success_rate":{"type":"number"},"mean_gate_error":{"type":"number"},"mean_lap_time":{"type":"number"},"mean_return":{"type":"number"},"lap_rate":{"type":"number"}}}"#,
);

pub struct RunLog {
    writer: mcap::Writer<BufWriter<File>>,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, (u16, u32)>,
}

pub fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

impl RunLog {
    pub fn create(path: &Path) -> Result<Self, CoordinatorError> {
        let f = File::create(path)
            .map_err(|source| CoordinatorError::Io { path: path.display().to_string(), source })?;
        Ok(Self {
            writer: mcap::Writer::new(BufWriter::new(f))?,
            schemas: HashMap::new(),
            channels: HashMap::new(),
        })
    }

    /// Writes `value` as JSON on `topic` now, registering schema and channel on first use.
    pub fn write(
        &mut self,
        topic: &str,
        schema: (&'static str, &'static str),
        value: &serde_json::Value,
    ) -> Result<(), CoordinatorError> {
        self.write_at(topic, schema, value, now_ns())
    }

    /// [`RunLog::write`] with log time `t` (ns since the Unix epoch), e.g. a replayed flight's.
    pub fn write_at(
        &mut self,
        topic: &str,
        schema: (&'static str, &'static str),
        value: &serde_json::Value,
        t: u64,
    ) -> Result<(), CoordinatorError> {
        let schema_id = match self.schemas.get(schema.0) {
            Some(&id) => id,
            None => {
                let id = self.writer.add_schema(schema.0, "jsonschema", schema.1.as_bytes())?;
                self.schemas.insert(schema.0, id);
                id
            }
        };
        if !self.channels.contains_key(topic) {
            let id = self.writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
            self.channels.insert(topic.to_string(), (id, 0));
        }
        let (channel_id, seq) = self.channels.get_mut(topic).expect("inserted above");
        *seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: *channel_id,
            sequence: *seq,
            log_time: t,
            publish_time: t,
        };
        let bytes = serde_json::to_vec(value).expect("JSON values serialise");
        self.writer.write_to_known_channel(&header, &bytes)?;
        Ok(())
    }

    pub fn finish(mut self) -> Result<(), CoordinatorError> {
        self.writer.finish()?;
        Ok(())
    }
}
