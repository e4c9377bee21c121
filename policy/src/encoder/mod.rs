//! The frozen image encoder of pixel students (DESIGN.md §5, issue 5): an RGB frame from
//! `sim::Renderer` → a 128-float embedding, computed once per frame and never trained by
//! imitation or RL (the student's TCN sees H such embeddings).
//!
//! - [`FrameEncoder`]: what the rest of bootfly needs from an encoder — its input resolution, its
//!   embedding width and batched encoding of RGB8 frames. Everything downstream (pixel
//!   observations, rollouts, actors) is written against this trait.
//! - [`ConvEncoder`] / [`EncoderConfig`]: bootfly's own compact CNN (strided 3×3/5×5 convs, ReLU,
//!   a linear layer to the embedding, ReLU). The paper uses an ImageNet ResNet50; bootfly cannot
//!   download weights, so it pretrains this network on rendered frames (`learner::encoder_pretrain`)
//!   and freezes it.
//! - [`EncoderHead`]: the encoder plus the small regression head used only while pretraining.
//! - [`FrozenEncoder`]: the deployable artifact — weights, resolution, per-channel input
//!   normalisation and a format version in one file, validated when loaded.
//!
//! **Bringing your own encoder.** A user-supplied network (e.g. an ONNX ResNet) can replace the
//! CNN: import it with burn's ONNX tooling (`burn-import`/`burn-onnx` generates a burn `Module`
//! with a `forward(Tensor<4>) -> Tensor<2>`), wrap it in a type that converts RGB8 to its input
//! convention and implements [`FrameEncoder`] with the same `encode` contract, and hand that to
//! the pixel-observation code. Nothing else changes: the student only sees `embed_dim` floats per
//! frame. bootfly does not depend on the importer itself (it generates code at build time).

mod artifact;
mod cnn;
mod head;
mod input;

pub use artifact::{ENCODER_FORMAT_VERSION, FrozenEncoder};
pub use cnn::{ConvEncoder, EncoderConfig};
pub use head::EncoderHead;
pub use input::InputNorm;

use crate::error::PolicyError;

/// A frozen frame → embedding map.
///
/// Contract of [`encode`](FrameEncoder::encode): `frames` holds `n` RGB8 frames of
/// `width × height × 3` bytes each (row-major from the top row, the layout `sim::Renderer`
/// writes); `out` receives `n × embed_dim` floats, row `i` the embedding of frame `i`. The result
/// is a pure function of the frame: no state, no randomness, independent of `n` and of how
/// frames are batched (up to float rounding of the backend's batched kernels).
pub trait FrameEncoder: Send + Sync {
    /// Input resolution (width, height) in pixels.
    fn resolution(&self) -> (usize, usize);
    /// Floats per embedding.
    fn embed_dim(&self) -> usize;
    /// Encodes `n` frames into `out` (see the trait docs).
    fn encode(&self, frames: &[u8], n: usize, out: &mut [f32]) -> Result<(), PolicyError>;

    /// Bytes in one input frame.
    fn frame_len(&self) -> usize {
        let (w, h) = self.resolution();
        w * h * 3
    }
}
