//! Rebuilding the student's H-frame windows from single frames. Actors send each frame once
//! (DESIGN.md §5: the student sees the last H frames); the learner calls this to get what the
//! policy saw, so the wire carries H times less observation data for the same information.

use crate::batch::BatchData;

impl BatchData {
    /// Writes the window (H frames, oldest first, `H·obs_dim` floats) that the policy saw at step
    /// `t` of env `e`: frames from `obs`, then from `history_context` before step 0, with
    /// [`ObsMode::fill`](crate::ObsMode::fill) in the slots before the episode's first frame (a
    /// window restarts after a terminated or truncated step), as `sim`'s frame history does. In
    /// state mode the window is the observation itself.
    ///
    /// # Panics
    /// If `t`, `e` or `out.len()` do not fit the batch (a validated batch's shapes always do).
    pub fn write_window(&self, t: usize, e: usize, out: &mut [f32]) {
        let (d, envs) = (self.obs_dim, self.envs);
        let h = self.history_len.max(1);
        assert!(t < self.steps && e < envs, "step {t} / env {e} outside a {}×{envs} batch", self.steps);
        assert_eq!(out.len(), h * d, "window buffer length");
        let fill = self.obs_mode.fill();
        let ended = |s: usize| self.terminated[s * envs + e] || self.truncated[s * envs + e];
        let mut episode_began = false;
        // Slot h−1−k holds step t−k.
        for k in 0..h {
            let slot = &mut out[(h - 1 - k) * d..(h - k) * d];
            if k > 0 && k <= t && ended(t - k) {
                episode_began = true;
            }
            if episode_began {
                slot.fill(fill);
            } else if k <= t {
                let i = ((t - k) * envs + e) * d;
                slot.copy_from_slice(&self.obs[i..i + d]);
            } else {
                // Step t−k < 0: context frame (H−1) − (k−t), already padded by the actor.
                let c = e * (h - 1) + (h - 1) - (k - t);
                slot.copy_from_slice(&self.history_context[c * d..(c + 1) * d]);
            }
        }
    }

    /// Every window, time-major: `[T·E·H·obs_dim]` (the student's actor input for training).
    pub fn windows(&self) -> Vec<f32> {
        let w = self.history_len.max(1) * self.obs_dim;
        let mut out = vec![0.0; self.samples() * w];
        for (i, window) in out.chunks_exact_mut(w).enumerate() {
            self.write_window(i / self.envs, i % self.envs, window);
        }
        out
    }
}
