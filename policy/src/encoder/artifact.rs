//! The frozen encoder as one artifact file:
//! `MAGIC ‖ u32 JSON length ‖ JSON {format_version, config, norm} ‖ u64 length ‖ burnpack(weights)`.
//!
//! The header is enough to rebuild the architecture and check it against the renderer before any
//! weight is read; a wrong magic, format version or resolution is a clear error, never a panic.

use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use sim::Rng;

use crate::bytes::{self, Reader};
use crate::encoder::FrameEncoder;
use crate::encoder::cnn::{ConvEncoder, EncoderConfig};
use crate::encoder::input::InputNorm;
use crate::error::PolicyError;

const MAGIC: &[u8; 8] = b"BFLYENC1";

/// Bumped whenever the header or the network's meaning changes; older files are refused.
pub const ENCODER_FORMAT_VERSION: u32 = 1;

/// Frames per forward pass inside [`FrozenEncoder::encode`]: bounds the im2col buffers of a large
/// batch without costing throughput (measured flat from 128 up).
const MAX_CHUNK: usize = 256;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    format_version: u32,
    config: EncoderConfig,
    norm: InputNorm,
}

/// A trained encoder, detached from autodiff: inference only.
#[derive(Clone, Debug)]
pub struct FrozenEncoder {
    config: EncoderConfig,
    norm: InputNorm,
    encoder: ConvEncoder,
    device: Device,
}

impl FrozenEncoder {
    /// Freezes trained parts. `encoder` may live on an autodiff device; a detached copy is kept.
    pub fn from_parts(
        config: EncoderConfig,
        norm: InputNorm,
        encoder: ConvEncoder,
    ) -> Result<Self, PolicyError> {
        config.validate()?;
        norm.validate()?;
        let encoder = encoder.valid();
        let device = encoder.embed.weight.val().device();
        Ok(Self { config, norm, encoder, device })
    }

    /// A randomly initialised (untrained) encoder, for tests and benchmarks.
    pub fn random(config: &EncoderConfig, seed: u64, device: &Device) -> Result<Self, PolicyError> {
        let encoder = ConvEncoder::new(config, &mut Rng::new(seed), device)?;
        Self::from_parts(config.clone(), InputNorm::default(), encoder)
    }

    pub fn config(&self) -> &EncoderConfig {
        &self.config
    }

    pub fn norm(&self) -> &InputNorm {
        &self.norm
    }

    pub fn module(&self) -> &ConvEncoder {
        &self.encoder
    }

    /// An error unless the encoder takes `width × height` frames.
    pub fn check_resolution(&self, width: usize, height: usize) -> Result<(), PolicyError> {
        let (w, h) = (self.config.width, self.config.height);
        if (w, h) == (width, height) {
            Ok(())
        } else {
            Err(PolicyError::Config {
                key: "render.width",
                reason: format!(
                    "the encoder artifact was trained on {w}×{h} frames but the renderer makes \
                     {width}×{height}; set render.width/height to {w}×{h} or pretrain a new encoder"
                ),
            })
        }
    }

    pub fn to_bytes(&self) -> Result<Vec<u8>, PolicyError> {
        let header = Header {
            format_version: ENCODER_FORMAT_VERSION,
            config: self.config.clone(),
            norm: self.norm.clone(),
        };
        let mut out = Vec::new();
        bytes::put_header(&mut out, MAGIC, &header)?;
        bytes::put_blob(&mut out, &bytes::module_to_bytes(&self.encoder)?);
        Ok(out)
    }

    /// The network config of a [`to_bytes`](Self::to_bytes) artifact, with the artifact's
    /// framing checked (its header, a whole weights blob, nothing after it) but the weights not
    /// decoded, so no device is needed: enough for a config check of a student's input width.
    pub fn read_config(data: &[u8]) -> Result<EncoderConfig, PolicyError> {
        let mut r = Reader::new(data);
        let header = read_header(&mut r)?;
        read_weights(&mut r)?;
        Ok(header.config)
    }

    /// Rebuilds an encoder from [`to_bytes`](Self::to_bytes) output on `device`.
    pub fn from_bytes(data: &[u8], device: &Device) -> Result<Self, PolicyError> {
        let mut r = Reader::new(data);
        let header = read_header(&mut r)?;
        let weights = read_weights(&mut r)?;
        let skeleton = ConvEncoder::new(&header.config, &mut Rng::new(0), device)?;
        let encoder = bytes::module_from_bytes(skeleton, weights)?;
        Self::from_parts(header.config, header.norm, encoder)
    }

    /// [`from_bytes`](Self::from_bytes), then [`check_resolution`](Self::check_resolution).
    pub fn from_bytes_for(
        data: &[u8],
        device: &Device,
        width: usize,
        height: usize,
    ) -> Result<Self, PolicyError> {
        let e = Self::from_bytes(data, device)?;
        e.check_resolution(width, height)?;
        Ok(e)
    }
}

/// The artifact's header, checked: format version, network config, input normalisation.
fn read_header(r: &mut Reader) -> Result<Header, PolicyError> {
    // Read the version before the rest of the header, so a future format is reported as such
    // rather than as an unknown field.
    let raw: serde_json::Value = bytes::read_header(r, MAGIC)?;
    let version = raw.get("format_version").and_then(serde_json::Value::as_u64);
    if version != Some(ENCODER_FORMAT_VERSION as u64) {
        return Err(PolicyError::Format(format!(
            "encoder artifact format version {} is not supported (this build reads version \
             {ENCODER_FORMAT_VERSION})",
            version.map_or("missing".to_string(), |v| v.to_string())
        )));
    }
    let header: Header =
        serde_json::from_value(raw).map_err(|e| PolicyError::Format(format!("encoder header: {e}")))?;
    header.config.validate()?;
    header.norm.validate()?;
    Ok(header)
}

/// The weights blob, which must end the artifact.
fn read_weights<'a>(r: &mut Reader<'a>) -> Result<&'a [u8], PolicyError> {
    let weights = r.blob()?;
    if !r.rest().is_empty() {
        return Err(PolicyError::Format("trailing bytes after the encoder weights".into()));
    }
    Ok(weights)
}

impl FrameEncoder for FrozenEncoder {
    fn resolution(&self) -> (usize, usize) {
        (self.config.width, self.config.height)
    }

    fn embed_dim(&self) -> usize {
        self.config.embed
    }

    fn encode(&self, frames: &[u8], n: usize, out: &mut [f32]) -> Result<(), PolicyError> {
        let (w, h) = self.resolution();
        let (f, e) = (w * h * 3, self.config.embed);
        PolicyError::check_len("frames", n * f, frames.len())?;
        PolicyError::check_len("embeddings", n * e, out.len())?;
        for (src, dst) in frames.chunks(MAX_CHUNK * f).zip(out.chunks_mut(MAX_CHUNK * e)) {
            let m = src.len() / f;
            let x = self.norm.to_tensor(src, m, (w, h), self.config.patch, &self.device)?;
            let y = self.encoder.forward(x).into_data();
            let y = y.as_slice::<f32>().map_err(|err| PolicyError::Format(format!("embedding: {err:?}")))?;
            dst.copy_from_slice(y);
        }
        Ok(())
    }
}
