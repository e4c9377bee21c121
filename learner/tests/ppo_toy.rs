//! PPO end to end on a synthetic task (no simulator): a point in the plane must reach a target.
//! Proves the source → batch → GAE → update → new policy loop learns, and that it is
//! deterministic for a seed.

use learner::{EpisodeInfo, LearnerError, PpoConfig, PpoLearner, RolloutBatch, RolloutSource, SourceSpec};
use policy::burn::tensor::Device;
use policy::{ActorConfig, CriticConfig, Policy};
use sim::Rng;

const OBS: usize = 4;
const PRIV: usize = 6;
const ACT: usize = 4;
const HORIZON: u32 = 40;

/// Point mass with velocity command = first two action dims (clamped), target fixed per episode.
/// The actor sees (position, target - position); the critic additionally sees (t/H, 1), which
/// makes it an asymmetric setup.
struct Toy {
    n: usize,
    t_len: usize,
    pos: Vec<[f32; 2]>,
    target: Vec<[f32; 2]>,
    step: Vec<u32>,
    ret: Vec<f64>,
    rng: Rng,
    policy: Option<Policy>,
    act_rng: Rng,
}

impl Toy {
    fn new(n: usize, t_len: usize, seed: u64) -> Self {
        let mut t = Toy {
            n,
            t_len,
            pos: vec![[0.0; 2]; n],
            target: vec![[0.0; 2]; n],
            step: vec![0; n],
            ret: vec![0.0; n],
            rng: Rng::new(seed),
            policy: None,
            act_rng: Rng::new(seed ^ 77),
        };
        for e in 0..n {
            t.reset(e);
        }
        t
    }

    fn reset(&mut self, e: usize) {
        let r = &mut self.rng;
        self.pos[e] = [r.range(-1.0, 1.0) as f32, r.range(-1.0, 1.0) as f32];
        self.target[e] = [r.range(-1.0, 1.0) as f32, r.range(-1.0, 1.0) as f32];
        self.step[e] = 0;
        self.ret[e] = 0.0;
    }

    fn obs(&self, e: usize, a: &mut Vec<f32>) {
        let (p, g) = (self.pos[e], self.target[e]);
        a.extend_from_slice(&[p[0], p[1], g[0] - p[0], g[1] - p[1]]);
    }

    fn priv_obs(&self, e: usize, c: &mut Vec<f32>) {
        self.obs(e, c);
        c.extend_from_slice(&[self.step[e] as f32 / HORIZON as f32, 1.0]);
    }

    fn dist(&self, e: usize) -> f32 {
        let (p, g) = (self.pos[e], self.target[e]);
        ((p[0] - g[0]).powi(2) + (p[1] - g[1]).powi(2)).sqrt()
    }
}

impl RolloutSource for Toy {
    fn spec(&self) -> SourceSpec {
        SourceSpec {
            n_envs: self.n,
            t_len: self.t_len,
            actor_obs_dim: OBS,
            critic_obs_dim: PRIV,
            action_dim: ACT,
        }
    }

    fn set_policy(&mut self, policy: &Policy, _version: u64) -> Result<(), LearnerError> {
        self.policy = Some(policy.clone());
        Ok(())
    }

    fn next_rollout(&mut self, b: &mut RolloutBatch) -> Result<(), LearnerError> {
        b.clear();
        let n = self.n;
        let mut obs = Vec::with_capacity(n * OBS);
        let mut acts = vec![0.0; n * ACT];
        let mut logp = vec![0.0; n];
        for _t in 0..self.t_len {
            obs.clear();
            for e in 0..n {
                self.obs(e, &mut obs);
                self.priv_obs(e, &mut b.critic_obs);
            }
            b.actor_obs.extend_from_slice(&obs);
            let p = self.policy.as_ref().expect("policy set");
            p.act(&obs, n, Some(&mut self.act_rng), &mut acts, &mut logp)?;
            b.actions.extend_from_slice(&acts);
            b.logp.extend_from_slice(&logp);
            for e in 0..n {
                let before = self.dist(e);
                for k in 0..2 {
                    self.pos[e][k] += 0.1 * acts[e * ACT + k].clamp(-1.0, 1.0);
                }
                self.step[e] += 1;
                let after = self.dist(e);
                let out = self.pos[e].iter().any(|v| v.abs() > 2.0);
                let r = (before - after) * 10.0 - if out { 5.0 } else { 0.0 };
                self.ret[e] += r as f64;
                b.rewards.push(r);
                let trunc = !out && self.step[e] >= HORIZON;
                b.terminated.push(out);
                b.truncated.push(trunc);
                if trunc {
                    b.final_index.push((b.rewards.len() - 1) as u32);
                    let mut c = Vec::new();
                    self.priv_obs(e, &mut c);
                    b.final_critic_obs.extend_from_slice(&c);
                }
                if out || trunc {
                    b.episodes.push(EpisodeInfo {
                        ret: self.ret[e],
                        length: self.step[e],
                        gates_passed: 0,
                        laps: 0,
                        crashed: out,
                    });
                    self.reset(e);
                }
            }
        }
        for e in 0..n {
            self.priv_obs(e, &mut b.last_critic_obs);
        }
        b.t_len = self.t_len;
        b.n_envs = n;
        b.actor_obs_dim = OBS;
        b.critic_obs_dim = PRIV;
        b.action_dim = ACT;
        Ok(())
    }
}

fn train(seed: u64, iters: usize) -> Vec<(f64, f32)> {
    let device = Device::flex();
    let cfg =
        PpoConfig { epochs: 4, minibatches: 4, lr_actor: 1e-3, lr_critic: 1e-3, ..PpoConfig::default() };
    let actor = ActorConfig {
        net: policy::NetConfig::Mlp {
            input_dim: OBS,
            hidden: vec![64, 64],
            activation: policy::Activation::Tanh,
        },
        ..ActorConfig::teacher(OBS)
    };
    let critic = CriticConfig {
        net: policy::NetConfig::Mlp {
            input_dim: PRIV,
            hidden: vec![64, 64],
            activation: policy::Activation::Tanh,
        },
        normalize_obs: true,
    };
    let mut src = Toy::new(16, 64, seed);
    let mut ppo = PpoLearner::new(cfg, actor, critic, 16, seed, &device).unwrap();
    let spec = src.spec();
    let mut batch = RolloutBatch::with_capacity(spec.t_len, spec.n_envs, OBS, PRIV, ACT);
    let mut out = Vec::new();
    for _ in 0..iters {
        src.set_policy(&ppo.policy().unwrap(), ppo.version()).unwrap();
        src.next_rollout(&mut batch).unwrap();
        let stats = ppo.update(&batch).unwrap();
        let mean_ret = batch.episodes.iter().map(|e| e.ret).sum::<f64>() / batch.episodes.len().max(1) as f64;
        out.push((mean_ret, stats.value_loss));
    }
    out
}

#[test]
fn ppo_learns_the_toy_task_and_is_deterministic() {
    let curve = train(3, 30);
    let early: f64 = curve[..3].iter().map(|c| c.0).sum::<f64>() / 3.0;
    let late: f64 = curve[curve.len() - 3..].iter().map(|c| c.0).sum::<f64>() / 3.0;
    // A perfect policy collects ≈ 10 × mean initial distance ≈ 10; random ≈ 0 or negative.
    assert!(late > early + 3.0 && late > 5.0, "early {early:.2}, late {late:.2}: {curve:?}");
    let again = train(3, 3);
    assert_eq!(&curve[..3], &again[..], "same seed, same metrics");
}
