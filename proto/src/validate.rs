//! The checks that turn a [`BatchData`] into a [`ValidatedBatch`]: dims in range, every array
//! exactly as long as its dims say, indices that point at truncated steps, finite floats.

use crate::batch::{BatchData, ValidatedBatch};
use crate::domain::CriticInput;
use crate::error::BatchError;
use crate::limits::BatchLimits;

impl BatchData {
    /// Checks everything except the encoded size (which only the wire form has; see
    /// [`ValidatedBatch::from_wire`]).
    pub fn validate(self, limits: &BatchLimits) -> Result<ValidatedBatch, BatchError> {
        let (t, e) = (self.steps, self.envs);
        range("steps", t, 1, usize::MAX, "T ≥ 1")?;
        range("envs", e, 1, usize::MAX, "E ≥ 1")?;
        // Dims are bounded before any product is formed, so T·E·dim cannot overflow.
        let n = t.checked_mul(e).filter(|&n| n <= limits.max_samples).ok_or(BatchError::TooManySamples {
            samples: (t as u64).saturating_mul(e as u64),
            steps: t.try_into().unwrap_or(u32::MAX),
            envs: e.try_into().unwrap_or(u32::MAX),
            limit: limits.max_samples,
        })?;
        let max_dim = format!("1 ≤ dim ≤ {} (the learner's max_dim)", limits.max_dim);
        range("obs_dim", self.obs_dim, 1, limits.max_dim, &max_dim)?;
        range("action_dim", self.action_dim, 1, limits.max_dim, &max_dim)?;
        if let CriticInput::Privileged { dim } = self.critic_input {
            range("privileged_dim", dim, 1, limits.max_dim, &max_dim)?;
        }
        if self.obs_mode.is_frames() {
            let rule = format!("1 ≤ H ≤ {} in a frame mode", limits.max_history);
            range("history_len", self.history_len, 1, limits.max_history, &rule)?;
            if self.critic_input == CriticInput::Obs {
                return Err(BatchError::InvalidField {
                    field: "critic_input",
                    reason: "a critic cannot take single frames; use CRITIC_INPUT_PRIVILEGED".into(),
                });
            }
        } else {
            range("history_len", self.history_len, 0, 0, "0 in state mode")?;
        }

        let (d, a, dc, h) = (self.obs_dim, self.action_dim, self.critic_dim(), self.history_len);
        let privileged = match self.critic_input {
            CriticInput::Privileged { dim } => n * dim,
            CriticInput::None | CriticInput::Obs => 0,
        };
        length("env_seeds", self.tag.env_seeds.len(), e, || format!("E ({e})"))?;
        length("obs", self.obs.len(), n * d, || format!("T·E·obs_dim ({t}·{e}·{d})"))?;
        let context = e * h.saturating_sub(1) * d;
        length("history_context", self.history_context.len(), context, || {
            format!("E·(H−1)·obs_dim ({e}·{}·{d})", h.saturating_sub(1))
        })?;
        length("privileged_obs", self.privileged_obs.len(), privileged, || {
            format!("T·E·privileged_dim ({t}·{e}·{dc}) for this critic_input")
        })?;
        length("actions", self.actions.len(), n * a, || format!("T·E·action_dim ({t}·{e}·{a})"))?;
        for (field, got) in [
            ("log_probs", self.log_probs.len()),
            ("rewards", self.rewards.len()),
            ("terminated", self.terminated.len()),
            ("truncated", self.truncated.len()),
        ] {
            length(field, got, n, || format!("T·E ({t}·{e})"))?;
        }
        if let Some(labels) = &self.teacher_actions {
            length("teacher_actions", labels.len(), n * a, || format!("T·E·action_dim ({t}·{e}·{a}) or 0"))?;
        }
        self.check_finals(n, dc)?;
        length("last_critic_obs", self.last_critic_obs.len(), e * dc, || format!("E·Dc ({e}·{dc})"))?;
        for ep in &self.episodes {
            if ep.env as usize >= e {
                return Err(BatchError::Range {
                    field: "episodes.env",
                    value: ep.env.into(),
                    rule: format!("< E ({e})"),
                });
            }
            if !ep.episode_return.is_finite() {
                return Err(BatchError::NonFinite {
                    field: "episodes.episode_return",
                    index: ep.env as usize,
                    value: ep.episode_return as f32,
                    at: format!("episode of env {}", ep.env),
                });
            }
        }
        self.check_finite(d, dc, a, h)?;
        Ok(ValidatedBatch::new_unchecked(self))
    }

    /// Final observations exist exactly for the listed truncated steps.
    fn check_finals(&self, n: usize, dc: usize) -> Result<(), BatchError> {
        let k = self.final_index.len();
        let mut prev: Option<u32> = None;
        for &i in &self.final_index {
            if prev.is_some_and(|p| i <= p) || i as usize >= n || !self.truncated[i as usize] {
                return Err(BatchError::Range {
                    field: "final_index",
                    value: i.into(),
                    rule: format!("increasing indices < T·E ({n}) of truncated steps"),
                });
            }
            prev = Some(i);
        }
        if dc == 0 && k > 0 {
            return Err(BatchError::InvalidField {
                field: "final_index",
                reason: "final observations are for bootstrapping a critic; this batch has none".into(),
            });
        }
        length("final_critic_obs", self.final_critic_obs.len(), k * dc, || {
            format!("len(final_index)·Dc ({k}·{dc})")
        })
    }

    fn check_finite(&self, d: usize, dc: usize, a: usize, h: usize) -> Result<(), BatchError> {
        let e = self.envs;
        let per_step = |dim: usize| move |i: usize| step_env(i / dim, e);
        finite("obs", &self.obs, per_step(d))?;
        let ctx_frames = h.saturating_sub(1).max(1);
        finite("history_context", &self.history_context, |i| {
            let frame = i / d;
            format!("env {}, context frame {}", frame / ctx_frames, frame % ctx_frames)
        })?;
        finite("privileged_obs", &self.privileged_obs, per_step(dc.max(1)))?;
        finite("actions", &self.actions, per_step(a))?;
        finite("log_probs", &self.log_probs, per_step(1))?;
        finite("rewards", &self.rewards, per_step(1))?;
        if let Some(labels) = &self.teacher_actions {
            finite("teacher_actions", labels, per_step(a))?;
        }
        finite("final_critic_obs", &self.final_critic_obs, |i| {
            let j = i / dc.max(1);
            format!("final observation {j}, step index {}", self.final_index.get(j).copied().unwrap_or(0))
        })?;
        finite("last_critic_obs", &self.last_critic_obs, |i| format!("env {}", i / dc.max(1)))
    }
}

fn step_env(sample: usize, envs: usize) -> String {
    format!("step {}, env {}", sample / envs, sample % envs)
}

fn range(field: &'static str, v: usize, lo: usize, hi: usize, rule: &str) -> Result<(), BatchError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(BatchError::Range { field, value: v as u64, rule: rule.to_owned() })
    }
}

/// `rule` is built only on failure: formatting it for every field of every batch would cost more
/// than the check.
fn length(
    field: &'static str,
    got: usize,
    expected: usize,
    rule: impl FnOnce() -> String,
) -> Result<(), BatchError> {
    if got == expected { Ok(()) } else { Err(BatchError::Length { field, got, expected, rule: rule() }) }
}

fn finite(field: &'static str, v: &[f32], at: impl Fn(usize) -> String) -> Result<(), BatchError> {
    // A branch-free `&` over fixed chunks vectorises (a short-circuiting `all` does not); the
    // position is looked up only on failure.
    let ok = v.chunks(64).all(|c| c.iter().fold(true, |ok, x| ok & x.is_finite()));
    if ok {
        return Ok(());
    }
    let index = v.iter().position(|x| !x.is_finite()).unwrap_or_default();
    Err(BatchError::NonFinite { field, index, value: v[index], at: at(index) })
}
