//! `learner` — bootfly's learning algorithms, independent of where experience comes from.
//!
//! - [`gae`]: generalised advantage estimation with terminated/truncated episode ends.
//! - [`rollout`]: the [`RolloutBatch`] buffer and the [`RolloutSource`] trait — the source/sink
//!   boundary. Algorithms pull batches from a source; the in-process source drives a
//!   `sim::VecEnv`, a gRPC source will decode remote actors' batches into the same struct.
//! - [`ppo`]: PPO after CleanRL's continuous-control script (clipped surrogate, clipped value
//!   loss, entropy bonus, per-network global grad-norm clipping, per-minibatch advantage
//!   normalisation, Adam ε = 1e-5), with separate actor/critic learning rates, a mutable clip
//!   range and a freezable actor ([`PpoHyper`]) for Algorithm 1 and PIRLNav, and an optional
//!   asymmetric critic (the critic's input is the batch's privileged `critic_obs`).
//! - [`teacher`]: Phase I — `teacher::train` runs PPO on a track with checkpoints and metrics.
//! - [`best`]: the best-evaluated policy of a training run, kept beside its rolling checkpoint.
//! - [`checkpoint`]: save/restore a learner (weights, normalisers, Adam state, RNG, counters).
//! - [`imitation`]: Phase II — BC and DAgger on a frame dataset with H-frame windows built on
//!   demand.
//! - [`finetune`]: Phase III — Algorithm 1 (adaptive fine-tuning), PIRLNav, vanilla fine-tuning
//!   and RL from scratch, with an asymmetric critic.
//! - [`pipeline`]: teacher → imitation → RL for one track and method, writing a run directory.
//! - [`encoder_pretrain`]: pretraining the frozen image encoder of pixel students on rendered
//!   frames of perturbed scripted-pilot flights (regressing gate corners and the next gate's pose).
//! - [`corner_tracker`]: corner identities across frames for u-sorted corners (a nearest-first
//!   tracker), so a student can be handed each corner's motion.
//! - [`observe`]: what an actor network is fed — state, corner windows, or windows of frozen-encoder
//!   embeddings of rendered frames (pixel students), built the same way for every consumer.
//! - [`metrics`]: CleanRL-named JSON-lines metrics shared by the phases.
//! - [`service`]: the learner as a gRPC service (remote actors feed the same algorithms).
//!
//! Invariant: nothing here names a burn backend; callers hand in a `Device`.

pub mod best;
pub mod checkpoint;
pub mod corner_tracker;
pub mod encoder_pretrain;
pub mod error;
pub mod eval;
pub mod finetune;
pub mod gae;
pub mod imitation;
pub mod metrics;
pub mod observe;
pub mod overlay;
pub mod pipeline;
pub mod ppo;
pub mod reward_norm;
pub mod rollout;
pub mod service;
pub mod teacher;
pub mod vec_source;

pub use error::LearnerError;
pub use eval::{evaluate_policy, evaluate_policy_recorded};
pub use observe::{ActorInput, ObsMode, Observer, PixelCamera, StudentObs};
pub use ppo::{PpoConfig, PpoHyper, PpoLearner, UpdateStats};
pub use rollout::{BatchMeta, EpisodeInfo, RolloutBatch, RolloutSource, SourceSpec};
pub use teacher::{TeacherConfig, TeacherOutcome, TrainOptions};
pub use vec_source::VecEnvSource;
