//! Weight (de)serialisation to plain bytes: for checkpoints now and the gRPC weight stream later.
//!
//! A module's parameters travel as a burnpack buffer (burn's own format, which also keeps the
//! parameter ids that optimiser state is keyed by). Framed values add a magic tag, a format
//! version and a JSON header with the network config, so a loader can rebuild the right
//! architecture before it loads the weights, and reject bytes that are not a bootfly policy.

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;

use crate::error::PolicyError;

/// The parameters of any burn module as a burnpack byte buffer.
pub fn module_to_bytes<M: Module>(module: &M) -> Result<Vec<u8>, PolicyError> {
    let bytes = module.clone().into_record().into_bytes().map_err(|e| PolicyError::Record(e.to_string()))?;
    Ok(bytes.to_vec())
}

/// Load parameters produced by [`module_to_bytes`] into `module` (which fixes the architecture
/// and the device); shapes and names must match exactly.
pub fn module_from_bytes<M: Module>(module: M, bytes: &[u8]) -> Result<M, PolicyError> {
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| PolicyError::Record(e.to_string()))?;
    module.try_load_record(record).map_err(|e| PolicyError::Record(e.to_string()))
}

/// Little-endian cursor over untrusted bytes; every read is bounds-checked.
pub(crate) struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, pos: 0 }
    }

    pub(crate) fn pos(&self) -> usize {
        self.pos
    }

    pub(crate) fn take(&mut self, n: usize) -> Result<&'a [u8], PolicyError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.bytes.len()).ok_or_else(|| {
            PolicyError::Format(format!(
                "truncated: wanted {n} bytes at offset {}, have {}",
                self.pos,
                self.bytes.len()
            ))
        })?;
        let s = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    pub(crate) fn u8(&mut self) -> Result<u8, PolicyError> {
        Ok(self.take(1)?[0])
    }

    pub(crate) fn u32(&mut self) -> Result<u32, PolicyError> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4")))
    }

    pub(crate) fn u64(&mut self) -> Result<u64, PolicyError> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().expect("8")))
    }

    pub(crate) fn f64(&mut self) -> Result<f64, PolicyError> {
        Ok(f64::from_le_bytes(self.take(8)?.try_into().expect("8")))
    }

    /// A `u64`-length-prefixed blob.
    pub(crate) fn blob(&mut self) -> Result<&'a [u8], PolicyError> {
        let n = self.u64()?;
        let n = usize::try_from(n).map_err(|_| PolicyError::Format("blob too large".into()))?;
        self.take(n)
    }

    pub(crate) fn rest(&mut self) -> &'a [u8] {
        let s = &self.bytes[self.pos..];
        self.pos = self.bytes.len();
        s
    }
}

pub(crate) fn put_blob(out: &mut Vec<u8>, blob: &[u8]) {
    out.extend_from_slice(&(blob.len() as u64).to_le_bytes());
    out.extend_from_slice(blob);
}

/// Write `magic ‖ u32 JSON length ‖ JSON header`.
pub(crate) fn put_header<T: serde::Serialize>(
    out: &mut Vec<u8>,
    magic: &[u8; 8],
    header: &T,
) -> Result<(), PolicyError> {
    let json = serde_json::to_vec(header).map_err(|e| PolicyError::Format(e.to_string()))?;
    out.extend_from_slice(magic);
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&json);
    Ok(())
}

/// Check the magic and parse the JSON header written by [`put_header`].
pub(crate) fn read_header<T: serde::de::DeserializeOwned>(
    r: &mut Reader<'_>,
    magic: &[u8; 8],
) -> Result<T, PolicyError> {
    let got = r.take(8)?;
    if got != magic {
        return Err(PolicyError::Format(format!(
            "bad magic {:?} (want {:?})",
            String::from_utf8_lossy(got),
            String::from_utf8_lossy(magic)
        )));
    }
    let n = r.u32()? as usize;
    let json = r.take(n)?;
    serde_json::from_slice(json).map_err(|e| PolicyError::Format(format!("header: {e}")))
}
