//! The imitation dataset: one corner *frame* per env step plus the teacher's label, with episode
//! links, and the H-frame windows built from them when a minibatch is sampled.
//!
//! Storing H-frame windows would cost H times the memory (5M samples × 32 frames × 32 floats =
//! 20 GB); storing frames costs 128 bytes a sample. Each sample keeps the index of the previous
//! frame of the same episode (`prev`), so a window is the sample's frame and the H − 1 frames
//! reached by following the links, padded with `pad` (−1, an empty corner slot — the convention of
//! `sim::FrameHistory`) where the episode started less than H frames ago. This reproduces
//! `VecEnv::student_obs()` exactly, whatever order samples were stored in.

use crate::error::LearnerError;

/// `prev` of the first frame of an episode.
pub const NO_PREV: u32 = u32::MAX;

const MAGIC: &[u8; 8] = b"BFLYDAT1";

/// Frames, labels and episode links, in collection order.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameDataset {
    frame_dim: usize,
    action_dim: usize,
    pad: f32,
    frames: Vec<f32>,
    labels: Vec<f32>,
    prev: Vec<u32>,
}

impl Default for FrameDataset {
    fn default() -> Self {
        FrameDataset::new(0, 0, -1.0)
    }
}

impl FrameDataset {
    pub fn new(frame_dim: usize, action_dim: usize, pad: f32) -> Self {
        Self { frame_dim, action_dim, pad, frames: Vec::new(), labels: Vec::new(), prev: Vec::new() }
    }

    /// Room for `n` more samples without reallocating.
    pub fn reserve(&mut self, n: usize) {
        self.frames.reserve(n * self.frame_dim);
        self.labels.reserve(n * self.action_dim);
        self.prev.reserve(n);
    }

    pub fn len(&self) -> usize {
        self.prev.len()
    }

    pub fn is_empty(&self) -> bool {
        self.prev.is_empty()
    }

    pub fn frame_dim(&self) -> usize {
        self.frame_dim
    }

    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Appends one sample; `prev` is the index of the same episode's previous frame.
    ///
    /// # Panics
    /// If the slices have the wrong width, `prev` is not an earlier sample, or the dataset would
    /// exceed `u32::MAX − 1` samples.
    pub fn push(&mut self, frame: &[f32], label: &[f32], prev: Option<usize>) -> usize {
        assert_eq!(frame.len(), self.frame_dim, "frame width");
        assert_eq!(label.len(), self.action_dim, "label width");
        let i = self.len();
        assert!(i < NO_PREV as usize, "dataset full");
        let link = match prev {
            Some(p) => {
                assert!(p < i, "a frame links to an earlier one");
                p as u32
            }
            None => NO_PREV,
        };
        self.frames.extend_from_slice(frame);
        self.labels.extend_from_slice(label);
        self.prev.push(link);
        i
    }

    pub fn frame(&self, i: usize) -> &[f32] {
        &self.frames[i * self.frame_dim..(i + 1) * self.frame_dim]
    }

    pub fn label(&self, i: usize) -> &[f32] {
        &self.labels[i * self.action_dim..(i + 1) * self.action_dim]
    }

    /// Overwrites sample `i`'s label (collectors push a frame before the label is known).
    pub fn set_label(&mut self, i: usize, label: &[f32]) {
        self.labels[i * self.action_dim..(i + 1) * self.action_dim].copy_from_slice(label);
    }

    pub fn prev(&self, i: usize) -> Option<usize> {
        let p = self.prev[i];
        (p != NO_PREV).then_some(p as usize)
    }

    /// Writes the `history`-frame window ending at sample `i`, oldest frame first, into `out`
    /// (`history · frame_dim` floats).
    pub fn write_window(&self, i: usize, history: usize, out: &mut [f32]) {
        let f = self.frame_dim;
        assert_eq!(out.len(), history * f, "window buffer length");
        let mut cur = Some(i);
        for slot in (0..history).rev() {
            let dst = &mut out[slot * f..(slot + 1) * f];
            match cur {
                Some(c) => {
                    dst.copy_from_slice(self.frame(c));
                    cur = self.prev(c);
                }
                None => dst.fill(self.pad),
            }
        }
    }

    /// The windows of `idx` (row-major, `idx.len() × history · frame_dim`), reusing `out`.
    pub fn gather_windows(&self, idx: &[usize], history: usize, out: &mut Vec<f32>) {
        let w = history * self.frame_dim;
        out.clear();
        out.resize(idx.len() * w, 0.0);
        for (&i, dst) in idx.iter().zip(out.chunks_exact_mut(w)) {
            self.write_window(i, history, dst);
        }
    }

    /// The labels of `idx` (row-major), reusing `out`.
    pub fn gather_labels(&self, idx: &[usize], out: &mut Vec<f32>) {
        out.clear();
        for &i in idx {
            out.extend_from_slice(self.label(i));
        }
    }

    /// Appends `other` (links are shifted, so its episodes stay intact).
    pub fn append(&mut self, other: &FrameDataset) -> Result<(), LearnerError> {
        if (other.frame_dim, other.action_dim) != (self.frame_dim, self.action_dim) || other.pad != self.pad {
            return Err(LearnerError::Batch("appending a dataset of another shape".into()));
        }
        let off = self.len();
        if off + other.len() >= NO_PREV as usize {
            return Err(LearnerError::Batch("dataset would exceed u32 indices".into()));
        }
        self.frames.extend_from_slice(&other.frames);
        self.labels.extend_from_slice(&other.labels);
        self.prev.extend(other.prev.iter().map(|&p| if p == NO_PREV { NO_PREV } else { p + off as u32 }));
        Ok(())
    }

    /// `MAGIC ‖ n u64 ‖ frame_dim u32 ‖ action_dim u32 ‖ pad f32 ‖ frames ‖ labels ‖ prev`, little
    /// endian.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(28 + 4 * (self.frames.len() + self.labels.len() + self.prev.len()));
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&(self.len() as u64).to_le_bytes());
        out.extend_from_slice(&(self.frame_dim as u32).to_le_bytes());
        out.extend_from_slice(&(self.action_dim as u32).to_le_bytes());
        out.extend_from_slice(&self.pad.to_le_bytes());
        for v in self.frames.iter().chain(&self.labels) {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for p in &self.prev {
            out.extend_from_slice(&p.to_le_bytes());
        }
        out
    }

    /// Inverse of [`to_bytes`](Self::to_bytes); malformed bytes are an error, never a panic.
    pub fn from_bytes(b: &[u8]) -> Result<Self, LearnerError> {
        let bad = |m: &str| LearnerError::Batch(format!("dataset bytes: {m}"));
        if b.len() < 28 || &b[..8] != MAGIC {
            return Err(bad("bad header"));
        }
        let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"));
        let n = u64::from_le_bytes(b[8..16].try_into().expect("8 bytes")) as usize;
        let (f, a) = (u32_at(16) as usize, u32_at(20) as usize);
        let pad = f32::from_le_bytes(b[24..28].try_into().expect("4 bytes"));
        let want = n.checked_mul(f + a + 1).and_then(|x| x.checked_mul(4)).and_then(|x| x.checked_add(28));
        if want != Some(b.len()) {
            return Err(bad("length does not match the header"));
        }
        let floats = |from: usize, count: usize| -> Vec<f32> {
            b[from..from + 4 * count]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                .collect()
        };
        let frames = floats(28, n * f);
        let labels = floats(28 + 4 * n * f, n * a);
        let at = 28 + 4 * n * (f + a);
        let prev: Vec<u32> =
            b[at..].chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
        if prev.iter().enumerate().any(|(i, &p)| p != NO_PREV && p as usize >= i) {
            return Err(bad("a link points forward"));
        }
        Ok(Self { frame_dim: f, action_dim: a, pad, frames, labels, prev })
    }
}

/// Tracks, per environment, the last stored frame of its current episode, so that consecutive
/// steps of a vec-env become linked samples.
#[derive(Clone, Debug)]
pub struct EpisodeRecorder {
    last: Vec<Option<usize>>,
    current: Vec<usize>,
}

impl EpisodeRecorder {
    pub fn new(n_envs: usize) -> Self {
        Self { last: vec![None; n_envs], current: vec![0; n_envs] }
    }

    /// Stores the newest frame of every env (`frames`: E × frame_dim, e.g.
    /// `VecEnv::corner_frames()`) with its label (E × action_dim); returns the new samples'
    /// indices in env order.
    pub fn record(&mut self, data: &mut FrameDataset, frames: &[f32], labels: &[f32]) -> &[usize] {
        let (f, a) = (data.frame_dim(), data.action_dim());
        for (e, (fr, lb)) in frames.chunks_exact(f).zip(labels.chunks_exact(a)).enumerate() {
            let i = data.push(fr, lb, self.last[e]);
            self.last[e] = Some(i);
            self.current[e] = i;
        }
        &self.current
    }

    /// The samples stored by the last [`record`](Self::record).
    pub fn current(&self) -> &[usize] {
        &self.current
    }

    /// After a vec-env step: envs whose episode ended start a new chain (auto-reset).
    pub fn end_step(&mut self, terminated: &[bool], truncated: &[bool]) {
        for ((l, &te), &tr) in self.last.iter_mut().zip(terminated).zip(truncated) {
            if te || tr {
                *l = None;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim::{EnvConfig, VecEnv};

    #[test]
    fn windows_follow_links_and_pad() {
        let mut d = FrameDataset::new(2, 1, -1.0);
        // two interleaved episodes: a0 b0 a1 b1 a2, then a new episode c0
        let a0 = d.push(&[1.0, 1.5], &[0.1], None);
        let b0 = d.push(&[9.0, 9.5], &[0.9], None);
        let a1 = d.push(&[2.0, 2.5], &[0.2], Some(a0));
        let _b1 = d.push(&[8.0, 8.5], &[0.8], Some(b0));
        let a2 = d.push(&[3.0, 3.5], &[0.3], Some(a1));
        let c0 = d.push(&[7.0, 7.5], &[0.7], None);
        let mut w = vec![0.0; 6];
        d.write_window(a2, 3, &mut w);
        assert_eq!(w, [1.0, 1.5, 2.0, 2.5, 3.0, 3.5]);
        d.write_window(a1, 3, &mut w);
        assert_eq!(w, [-1.0, -1.0, 1.0, 1.5, 2.0, 2.5]);
        d.write_window(c0, 3, &mut w);
        assert_eq!(w, [-1.0, -1.0, -1.0, -1.0, 7.0, 7.5]);
        let mut out = Vec::new();
        d.gather_labels(&[a2, c0], &mut out);
        assert_eq!(out, [0.3, 0.7]);

        let mut e = d.clone();
        e.append(&d).unwrap();
        let mut w2 = vec![0.0; 6];
        e.write_window(a2 + d.len(), 3, &mut w2);
        assert_eq!(w2, [1.0, 1.5, 2.0, 2.5, 3.0, 3.5], "links survive an append");

        let back = FrameDataset::from_bytes(&e.to_bytes()).unwrap();
        assert_eq!(back, e);
        let bytes = e.to_bytes();
        assert!(FrameDataset::from_bytes(&bytes[..bytes.len() - 1]).is_err());
    }

    /// The windows rebuilt from stored frames equal the vec-env's own H-frame history at every
    /// step, across auto-resets (short episodes force several).
    #[test]
    fn windows_equal_the_vec_env_history() {
        let h = 5;
        let cfg = EnvConfig { student_obs: true, history: h, max_steps: 7, ..EnvConfig::default() };
        let n = 3;
        let mut venv = VecEnv::new(&cfg, n, 11).unwrap();
        let f = cfg.corner_dim();
        let mut data = FrameDataset::new(f, 4, -1.0);
        let mut rec = EpisodeRecorder::new(n);
        let labels = vec![0.0; n * 4];
        let mut rng = sim::Rng::new(3);
        let mut actions = vec![0.0f32; n * 4];
        let mut windows = Vec::new();
        let mut resets = 0;
        for _ in 0..40 {
            let idx = rec.record(&mut data, venv.corner_frames(), &labels).to_vec();
            data.gather_windows(&idx, h, &mut windows);
            assert_eq!(windows.as_slice(), venv.student_obs());
            for a in actions.iter_mut() {
                *a = rng.range(-0.4, 0.4) as f32;
            }
            venv.step(&actions);
            resets += venv.terminated().iter().chain(venv.truncated()).filter(|x| **x).count();
            rec.end_step(venv.terminated(), venv.truncated());
        }
        assert!(resets >= 3 * 5, "episodes of ≤ 7 steps must reset often, got {resets}");
    }
}
