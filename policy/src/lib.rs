//! `policy` — bootfly's neural networks, built on burn 0.22.
//!
//! - [`Actor`]: a Gaussian policy whose mean is a tanh-squashed network output and whose log-std
//!   is a learned, state-independent vector. Its body is a [`Net`]: an MLP on flat features (the
//!   paper's teacher, 2×256) or the TCN student (3 dilated causal conv layers over the last H
//!   frames → 128-d embedding → 2-layer MLP).
//! - [`DeterministicAction`]: whether the deterministic action is the Gaussian's centre or the
//!   mean of the clamped action the simulator executes (PPO teachers).
//! - [`Critic`]: a value network, usually an MLP on the privileged state.
//! - [`encoder`]: the frozen image encoder of pixel students ([`FrameEncoder`], the compact CNN
//!   [`FrozenEncoder`] and its versioned artifact file).
//! - [`RunningNorm`]: running observation statistics, saved with the weights.
//! - [`Policy`]: one published policy version — actor + normaliser + config — with batched
//!   inference that needs no autodiff, and a self-describing byte format for checkpoints and the
//!   wire.
//!
//! Backend at the edge: nothing here names a backend. Callers pass a burn [`Device`]
//! (`Device::flex()` on CPU; `.autodiff()` on it for training), and the binary chooses it.
//! The crate feature `x86-v4` turns on burn's AVX-512 matmul kernels; they are selected at run
//! time only when the CPU reports AVX-512F, so a build with it still runs on older x86 CPUs.
//!
//! Initialisation is orthogonal (CleanRL gains: √2 hidden, 0.01 policy head, 1 value head) and
//! drawn from bootfly's own seeded RNG, so the same seed gives the same network everywhere.
//!
//! [`Device`]: burn::tensor::Device

pub mod activation;
pub mod actor;
pub mod bytes;
pub mod critic;
pub mod deterministic;
pub mod encoder;
pub mod ensemble;
pub mod error;
pub mod gaussian;
pub mod init;
pub mod mlp;
pub mod net;
pub mod normalizer;
pub mod policy;
pub mod tcn;

pub use activation::Activation;
pub use actor::{Actor, ActorConfig};
pub use bytes::{module_from_bytes, module_to_bytes};
pub use critic::{Critic, CriticConfig};
pub use deterministic::DeterministicAction;
pub use encoder::{EncoderConfig, FrameEncoder, FrozenEncoder};
pub use error::PolicyError;
pub use net::{Net, NetConfig};
pub use normalizer::RunningNorm;
pub use policy::Policy;
pub use tcn::{TcnConfig, TcnEncoder};

/// Re-exported so downstream crates name the same burn types without their own dependency.
pub use burn;
