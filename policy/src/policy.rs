//! The deployable policy: actor weights + observation statistics + config, with batched,
//! autodiff-free inference and a self-describing byte format.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use sim::Rng;

use crate::actor::{Actor, ActorConfig};
use crate::bytes::{self, Reader};
use crate::deterministic::{DeterministicAction, executed_mean};
use crate::error::PolicyError;
use crate::gaussian;
use crate::normalizer::RunningNorm;

const MAGIC: &[u8; 8] = b"BFLYPOL1";

/// One policy version as rollout workers use it. Immutable: the learner publishes a new one.
#[derive(Clone, Debug)]
pub struct Policy {
    config: ActorConfig,
    actor: Actor,
    obs_norm: RunningNorm,
    /// Cached on the CPU: sampling happens on the CPU next to the simulator.
    log_std: Vec<f32>,
    device: Device,
}

impl Policy {
    /// A freshly initialised policy (orthogonal init from `seed`) on `device`.
    pub fn new(config: &ActorConfig, seed: u64, device: &Device) -> Result<Self, PolicyError> {
        let mut rng = Rng::new(seed);
        let actor = Actor::new(config, &mut rng, device)?;
        Self::from_parts(config.clone(), actor, RunningNorm::new(config.obs_dim()))
    }

    /// Bundle trained parts. `actor` may live on an autodiff device; inference uses a detached
    /// snapshot of it.
    pub fn from_parts(config: ActorConfig, actor: Actor, obs_norm: RunningNorm) -> Result<Self, PolicyError> {
        config.validate()?;
        PolicyError::check_len("normaliser dim", config.obs_dim(), obs_norm.dim())?;
        let actor = actor.valid();
        let log_std = actor
            .log_std()
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| PolicyError::Format(format!("log_std: {e:?}")))?;
        PolicyError::check_len("log_std", config.action_dim, log_std.len())?;
        let device = actor.log_std.val().device();
        Ok(Self { config, actor, obs_norm, log_std, device })
    }

    pub fn config(&self) -> &ActorConfig {
        &self.config
    }

    pub fn actor(&self) -> &Actor {
        &self.actor
    }

    pub fn obs_norm(&self) -> &RunningNorm {
        &self.obs_norm
    }

    pub fn log_std(&self) -> &[f32] {
        &self.log_std
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    pub fn obs_dim(&self) -> usize {
        self.config.obs_dim()
    }

    pub fn action_dim(&self) -> usize {
        self.config.action_dim
    }

    /// Raw observations → the network's input tensor (normalised when configured, blind inputs 0).
    pub fn input_tensor(&self, obs: &[f32], n: usize) -> Result<Tensor<2>, PolicyError> {
        let d = self.obs_dim();
        PolicyError::check_len("obs", n * d, obs.len())?;
        let mut x = Vec::new();
        self.config.network_input_into(&self.obs_norm, obs, &mut x)?;
        Ok(Tensor::from_data(TensorData::new(x, [n, d]), &self.device))
    }

    /// The same policy acting deterministically by `mode` instead (a property of the file, not
    /// of the weights: training and sampling do not depend on it).
    pub fn with_deterministic(mut self, mode: DeterministicAction) -> Self {
        self.config.deterministic = mode;
        self
    }

    /// The Gaussian's centres (the tanh-squashed network output) for `n` observations: what
    /// exploration samples around.
    pub fn gaussian_means(&self, obs: &[f32], n: usize, out: &mut [f32]) -> Result<(), PolicyError> {
        PolicyError::check_len("actions", n * self.action_dim(), out.len())?;
        let mean = self.actor.mean(self.input_tensor(obs, n)?).into_data();
        let mean = mean.as_slice::<f32>().map_err(|e| PolicyError::Format(format!("mean: {e:?}")))?;
        out.copy_from_slice(mean);
        Ok(())
    }

    /// Deterministic actions for `n` observations (evaluation; teacher labels for IL), as the
    /// config's [`DeterministicAction`] defines them.
    pub fn mean_actions(&self, obs: &[f32], n: usize, out: &mut [f32]) -> Result<(), PolicyError> {
        self.gaussian_means(obs, n, out)?;
        self.centres_to_deterministic(out);
        Ok(())
    }

    fn centres_to_deterministic(&self, actions: &mut [f32]) {
        if self.config.deterministic == DeterministicAction::ExecutedMean {
            for row in actions.chunks_exact_mut(self.action_dim()) {
                for (x, ls) in row.iter_mut().zip(&self.log_std) {
                    *x = executed_mean(*x, ls.exp());
                }
            }
        }
    }

    /// Batched action selection for rollout workers.
    ///
    /// With `explore = Some(rng)`: `a = mean + σ·ε` around the [Gaussian's
    /// centre](Self::gaussian_means), ε ~ N(0, I) drawn from `rng` in row-major order (so a
    /// seeded worker is reproducible), and `out_logp` gets `log π(a|o)`. With `None`: the
    /// [deterministic action](Self::mean_actions) and its log-density. Actions are not clamped
    /// here; the simulator clamps.
    pub fn act(
        &self,
        obs: &[f32],
        n: usize,
        explore: Option<&mut Rng>,
        out_actions: &mut [f32],
        out_logp: &mut [f32],
    ) -> Result<(), PolicyError> {
        let a = self.action_dim();
        PolicyError::check_len("log-probs", n, out_logp.len())?;
        match explore {
            Some(rng) => {
                self.gaussian_means(obs, n, out_actions)?;
                let mut eps = [0.0f32; 16];
                let eps = if a <= eps.len() {
                    &mut eps[..a]
                } else {
                    return Err(PolicyError::Config {
                        key: "actor.action_dim",
                        reason: "exploration supports at most 16 action dims".into(),
                    });
                };
                for (row, lp) in out_actions.chunks_exact_mut(a).zip(out_logp.iter_mut()) {
                    for ((x, e), ls) in row.iter_mut().zip(eps.iter_mut()).zip(&self.log_std) {
                        *e = rng.normal() as f32;
                        *x += ls.exp() * *e;
                    }
                    *lp = gaussian::log_prob_from_eps(eps, &self.log_std);
                }
            }
            None => {
                let mut centres = vec![0.0f32; out_actions.len()];
                self.gaussian_means(obs, n, &mut centres)?;
                out_actions.copy_from_slice(&centres);
                self.centres_to_deterministic(out_actions);
                for ((row, c), lp) in
                    out_actions.chunks_exact(a).zip(centres.chunks_exact(a)).zip(out_logp.iter_mut())
                {
                    *lp = gaussian::log_prob_cpu(row, c, &self.log_std);
                }
            }
        }
        Ok(())
    }

    /// `MAGIC ‖ JSON(ActorConfig) ‖ normaliser ‖ burnpack(actor)`.
    pub fn to_bytes(&self) -> Result<Vec<u8>, PolicyError> {
        let mut out = Vec::new();
        bytes::put_header(&mut out, MAGIC, &self.config)?;
        let mut norm = Vec::new();
        self.obs_norm.write_bytes(&mut norm);
        bytes::put_blob(&mut out, &norm);
        bytes::put_blob(&mut out, &bytes::module_to_bytes(&self.actor)?);
        Ok(out)
    }

    /// Rebuild a policy from [`to_bytes`](Self::to_bytes) output on `device`. Malformed or
    /// mismatched bytes are an error, never a panic.
    pub fn from_bytes(data: &[u8], device: &Device) -> Result<Self, PolicyError> {
        let mut r = Reader::new(data);
        let config: ActorConfig = bytes::read_header(&mut r, MAGIC)?;
        config.validate()?;
        let (obs_norm, used) = RunningNorm::read_bytes(r.blob()?)?;
        let _ = used;
        let weights = r.blob()?;
        if !r.rest().is_empty() {
            return Err(PolicyError::Format("trailing bytes after policy".into()));
        }
        // The architecture comes from the config; its init values are overwritten by the load.
        let skeleton = Actor::new(&config, &mut Rng::new(0), device)?;
        let actor = bytes::module_from_bytes(skeleton, weights)?;
        Self::from_parts(config, actor, obs_norm)
    }
}
