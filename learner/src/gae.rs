//! Generalised advantage estimation (Schulman et al. 2016) as a pure function.
//!
//! Layout is time-major: index `t * n_envs + e`. Two kinds of episode end are distinguished:
//! - **terminated** (crash, missed gate): the next state has value 0;
//! - **truncated** (time limit): the episode was cut, not ended, so the step bootstraps from the
//!   value of the *final* observation (the one before the auto-reset), `final_values[i]`.
//!
//! Either way the recursion does not flow across the boundary into the next episode. The last
//! step of the rollout bootstraps from `last_values[e]` (the value of the observation the next
//! rollout starts from).

use crate::error::LearnerError;

/// Episode-boundary and bootstrap inputs of one rollout.
pub struct GaeInput<'a> {
    pub t_len: usize,
    pub n_envs: usize,
    pub rewards: &'a [f32],
    /// V(s_t) for every step.
    pub values: &'a [f32],
    pub terminated: &'a [bool],
    pub truncated: &'a [bool],
    /// V(final obs) at truncated steps; other entries are ignored.
    pub final_values: &'a [f32],
    /// V(s_T) per env.
    pub last_values: &'a [f32],
}

/// Fill `advantages` and `returns` (`= advantages + values`, the value targets).
pub fn gae(
    input: &GaeInput<'_>,
    gamma: f32,
    lambda: f32,
    advantages: &mut [f32],
    returns: &mut [f32],
) -> Result<(), LearnerError> {
    let (t_len, n) = (input.t_len, input.n_envs);
    let total = t_len * n;
    let lens = [
        ("rewards", input.rewards.len(), total),
        ("values", input.values.len(), total),
        ("terminated", input.terminated.len(), total),
        ("truncated", input.truncated.len(), total),
        ("final_values", input.final_values.len(), total),
        ("last_values", input.last_values.len(), n),
        ("advantages", advantages.len(), total),
        ("returns", returns.len(), total),
    ];
    for (name, got, want) in lens {
        if got != want {
            return Err(LearnerError::Batch(format!("gae: `{name}` has {got} entries, expected {want}")));
        }
    }
    for e in 0..n {
        let mut carry = 0.0f32;
        for t in (0..t_len).rev() {
            let i = t * n + e;
            let (term, trunc) = (input.terminated[i], input.truncated[i]);
            let next_value = if term {
                0.0
            } else if trunc {
                input.final_values[i]
            } else if t + 1 == t_len {
                input.last_values[e]
            } else {
                input.values[i + n]
            };
            let delta = input.rewards[i] + gamma * next_value - input.values[i];
            // The recursion stops at any episode end.
            let cont = if term || trunc { 0.0 } else { gamma * lambda };
            carry = delta + cont * carry;
            advantages[i] = carry;
            returns[i] = carry + input.values[i];
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Straight from the definition: Â_t = Σ_k (γλ)^k δ_{t+k}, summed until the episode ends or
    /// the rollout does, each δ with its own bootstrap rule.
    fn naive(inp: &GaeInput<'_>, gamma: f64, lambda: f64) -> Vec<f64> {
        let (t_len, n) = (inp.t_len, inp.n_envs);
        let delta = |t: usize, e: usize| -> f64 {
            let i = t * n + e;
            let next = if inp.terminated[i] {
                0.0
            } else if inp.truncated[i] {
                inp.final_values[i] as f64
            } else if t + 1 == t_len {
                inp.last_values[e] as f64
            } else {
                inp.values[i + n] as f64
            };
            inp.rewards[i] as f64 + gamma * next - inp.values[i] as f64
        };
        let mut out = vec![0.0; t_len * n];
        for e in 0..n {
            for t in 0..t_len {
                let mut sum = 0.0;
                let mut w = 1.0;
                for j in t..t_len {
                    sum += w * delta(j, e);
                    let i = j * n + e;
                    if inp.terminated[i] || inp.truncated[i] {
                        break;
                    }
                    w *= gamma * lambda;
                }
                out[t * n + e] = sum;
            }
        }
        out
    }

    fn run(inp: &GaeInput<'_>, g: f32, l: f32) -> (Vec<f32>, Vec<f32>) {
        let total = inp.t_len * inp.n_envs;
        let (mut a, mut r) = (vec![0.0; total], vec![0.0; total]);
        gae(inp, g, l, &mut a, &mut r).unwrap();
        (a, r)
    }

    proptest! {
        #[test]
        fn matches_the_naive_definition(
            t_len in 1usize..24,
            n_envs in 1usize..5,
            seed in any::<u64>(),
            gamma in 0.5f32..1.0,
            lambda in 0.0f32..1.0,
            p_end in 0.0f64..0.4,
        ) {
            let total = t_len * n_envs;
            let mut rng = sim::Rng::new(seed);
            let mut f = |lo: f64, hi: f64| rng.range(lo, hi) as f32;
            let rewards: Vec<f32> = (0..total).map(|_| f(-5.0, 10.0)).collect();
            let values: Vec<f32> = (0..total).map(|_| f(-20.0, 20.0)).collect();
            let final_values: Vec<f32> = (0..total).map(|_| f(-20.0, 20.0)).collect();
            let last_values: Vec<f32> = (0..n_envs).map(|_| f(-20.0, 20.0)).collect();
            let ends: Vec<f32> = (0..total).map(|_| f(0.0, 1.0)).collect();
            let terminated: Vec<bool> = ends.iter().map(|&u| (u as f64) < p_end / 2.0).collect();
            let truncated: Vec<bool> = ends
                .iter()
                .map(|&u| (u as f64) >= p_end / 2.0 && (u as f64) < p_end)
                .collect();
            let inp = GaeInput {
                t_len, n_envs, rewards: &rewards, values: &values, terminated: &terminated,
                truncated: &truncated, final_values: &final_values, last_values: &last_values,
            };
            let (adv, ret) = run(&inp, gamma, lambda);
            let want = naive(&inp, gamma as f64, lambda as f64);
            for i in 0..total {
                prop_assert!((adv[i] as f64 - want[i]).abs() < 1e-3 * (1.0 + want[i].abs()),
                    "i={} got {} want {}", i, adv[i], want[i]);
                prop_assert!((ret[i] - (adv[i] + values[i])).abs() < 1e-5 * (1.0 + ret[i].abs()));
            }
        }
    }

    #[test]
    fn hand_checked_episode_ends() {
        // One env, 3 steps, γ = 0.5, λ = 1: step 0 normal, step 1 truncated, step 2 terminated.
        let inp = GaeInput {
            t_len: 3,
            n_envs: 1,
            rewards: &[1.0, 2.0, 3.0],
            values: &[0.0, 0.0, 0.0],
            terminated: &[false, false, true],
            truncated: &[false, true, false],
            final_values: &[99.0, 4.0, 99.0],
            last_values: &[99.0],
        };
        let (adv, _) = run(&inp, 0.5, 1.0);
        // t2: terminal → 3. t1: truncated → 2 + 0.5·4 = 4 (no flow from t2). t0: 1 + 0.5·4 = 3.
        assert_eq!(adv, vec![3.0, 4.0, 3.0]);
        // Same rewards without ends and λ = 1: Monte-Carlo return + bootstrap from last_values.
        let inp2 = GaeInput { terminated: &[false; 3], truncated: &[false; 3], last_values: &[8.0], ..inp };
        let (adv2, ret2) = run(&inp2, 0.5, 1.0);
        assert_eq!(ret2[0], 1.0 + 0.5 * 2.0 + 0.25 * 3.0 + 0.125 * 8.0);
        assert_eq!(adv2, ret2);
    }

    #[test]
    fn wrong_lengths_are_rejected() {
        let inp = GaeInput {
            t_len: 2,
            n_envs: 1,
            rewards: &[1.0],
            values: &[0.0, 0.0],
            terminated: &[false; 2],
            truncated: &[false; 2],
            final_values: &[0.0; 2],
            last_values: &[0.0],
        };
        let (mut a, mut r) = (vec![0.0; 2], vec![0.0; 2]);
        assert!(gae(&inp, 0.99, 0.95, &mut a, &mut r).is_err());
    }
}
