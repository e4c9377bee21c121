//! Running observation normalisation (per-feature mean and variance).
//!
//! Statistics are merged batch by batch with Chan et al.'s parallel update of Welford's
//! algorithm, in f64, so the result does not depend on how samples were split into batches
//! (up to rounding). They are part of a policy version: actors normalise with the statistics that
//! were published with the weights, and the learner only updates them *after* optimising on a
//! batch, so the behaviour and the learner see the same inputs.

use crate::error::PolicyError;

/// Per-feature running mean/variance with clipping of the normalised value.
#[derive(Clone, Debug, PartialEq)]
pub struct RunningNorm {
    mean: Vec<f64>,
    /// Sum of squared deviations from the mean (M2); variance = m2 / count.
    m2: Vec<f64>,
    count: f64,
    /// Normalised values are clipped to `[-clip, clip]` (gym's NormalizeObservation uses 10).
    pub clip: f32,
    /// Added to the variance before the square root.
    pub eps: f64,
    /// When true, `update` is a no-op (e.g. fine-tuning keeps the IL statistics).
    pub frozen: bool,
}

impl RunningNorm {
    pub fn new(dim: usize) -> Self {
        Self { mean: vec![0.0; dim], m2: vec![0.0; dim], count: 0.0, clip: 10.0, eps: 1e-8, frozen: false }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    pub fn count(&self) -> f64 {
        self.count
    }

    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Whether `other` normalises every input exactly as `self` does (whether either is frozen
    /// does not matter).
    pub fn same_statistics(&self, other: &RunningNorm) -> bool {
        self.mean == other.mean
            && self.m2 == other.m2
            && self.count == other.count
            && self.clip == other.clip
            && self.eps == other.eps
    }

    /// Population variance per feature (1 before any data, so normalising is the identity).
    pub fn var(&self) -> Vec<f64> {
        if self.count == 0.0 {
            return vec![1.0; self.dim()];
        }
        self.m2.iter().map(|m| m / self.count).collect()
    }

    /// Merge `n` rows of `dim` features (row-major) into the statistics.
    pub fn update(&mut self, rows: &[f32], n: usize) -> Result<(), PolicyError> {
        let d = self.dim();
        PolicyError::check_len("normaliser rows", n * d, rows.len())?;
        if self.frozen || n == 0 {
            return Ok(());
        }
        let nb = n as f64;
        let mut bmean = vec![0.0f64; d];
        for row in rows.chunks_exact(d) {
            bmean.iter_mut().zip(row).for_each(|(m, &x)| *m += x as f64);
        }
        bmean.iter_mut().for_each(|m| *m /= nb);
        let mut bm2 = vec![0.0f64; d];
        for row in rows.chunks_exact(d) {
            for ((s, &x), m) in bm2.iter_mut().zip(row).zip(&bmean) {
                let dx = x as f64 - m;
                *s += dx * dx;
            }
        }
        let na = self.count;
        let total = na + nb;
        for i in 0..d {
            let delta = bmean[i] - self.mean[i];
            self.mean[i] += delta * nb / total;
            self.m2[i] += bm2[i] + delta * delta * na * nb / total;
        }
        self.count = total;
        Ok(())
    }

    /// `out = clip((x - mean) / sqrt(var + eps))`, row by row; `x.len()` must be a multiple of dim.
    pub fn normalize_into(&self, x: &[f32], out: &mut [f32]) -> Result<(), PolicyError> {
        let d = self.dim();
        PolicyError::check_len("normaliser output", x.len(), out.len())?;
        if d == 0 || !x.len().is_multiple_of(d) {
            return Err(PolicyError::Shape {
                what: "normaliser input (multiple of dim)",
                expected: d,
                got: x.len(),
            });
        }
        let (scale, shift) = self.affine();
        for (xr, or) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
            for i in 0..d {
                or[i] = ((xr[i] - shift[i]) * scale[i]).clamp(-self.clip, self.clip);
            }
        }
        Ok(())
    }

    /// Normalise into a new vector (what burn needs anyway: tensors own their data).
    pub fn normalize(&self, x: &[f32]) -> Result<Vec<f32>, PolicyError> {
        let mut out = vec![0.0; x.len()];
        self.normalize_into(x, &mut out)?;
        Ok(out)
    }

    /// `(1/σ, μ)` in f32, the form the per-element loop uses.
    fn affine(&self) -> (Vec<f32>, Vec<f32>) {
        let var = self.var();
        let scale = var.iter().map(|v| (1.0 / (v + self.eps).sqrt()) as f32).collect();
        let shift = self.mean.iter().map(|&m| m as f32).collect();
        (scale, shift)
    }

    /// Little-endian binary form: dim (u64), count, clip, eps, frozen, mean[dim], m2[dim].
    pub fn write_bytes(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&(self.dim() as u64).to_le_bytes());
        out.extend_from_slice(&self.count.to_le_bytes());
        out.extend_from_slice(&(self.clip as f64).to_le_bytes());
        out.extend_from_slice(&self.eps.to_le_bytes());
        out.push(self.frozen as u8);
        for v in self.mean.iter().chain(&self.m2) {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }

    /// Inverse of [`write_bytes`](Self::write_bytes); returns the value and the bytes consumed.
    pub fn read_bytes(bytes: &[u8]) -> Result<(Self, usize), PolicyError> {
        let mut r = crate::bytes::Reader::new(bytes);
        let dim = r.u64()? as usize;
        let count = r.f64()?;
        let clip = r.f64()? as f32;
        let eps = r.f64()?;
        let frozen = r.u8()? != 0;
        if dim > (bytes.len() / 16) {
            return Err(PolicyError::Format(format!("normaliser dim {dim} exceeds the data")));
        }
        let mut mean = Vec::with_capacity(dim);
        for _ in 0..dim {
            mean.push(r.f64()?);
        }
        let mut m2 = Vec::with_capacity(dim);
        for _ in 0..dim {
            m2.push(r.f64()?);
        }
        let all_finite = mean.iter().chain(&m2).all(|v| v.is_finite()) && count.is_finite();
        if !all_finite || count < 0.0 || m2.iter().any(|&v| v < 0.0) {
            return Err(PolicyError::Format("normaliser statistics invalid".into()));
        }
        Ok((Self { mean, m2, count, clip, eps, frozen }, r.pos()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn naive(rows: &[f32], d: usize) -> (Vec<f64>, Vec<f64>) {
        let n = (rows.len() / d) as f64;
        let mut mean = vec![0.0; d];
        for r in rows.chunks(d) {
            for i in 0..d {
                mean[i] += r[i] as f64 / n;
            }
        }
        let mut var = vec![0.0; d];
        for r in rows.chunks(d) {
            for i in 0..d {
                var[i] += (r[i] as f64 - mean[i]).powi(2) / n;
            }
        }
        (mean, var)
    }

    proptest! {
        #[test]
        fn chunked_updates_match_the_two_pass_formula(
            data in prop::collection::vec(-50.0f32..50.0, 3..300),
            split in 1usize..7,
        ) {
            let d = 3;
            let n = data.len() / d;
            let rows = &data[..n * d];
            let mut norm = RunningNorm::new(d);
            let chunk = n.div_ceil(split).max(1);
            for c in rows.chunks(chunk * d) {
                norm.update(c, c.len() / d).unwrap();
            }
            let (m, v) = naive(rows, d);
            prop_assert_eq!(norm.count(), n as f64);
            for i in 0..d {
                prop_assert!((norm.mean()[i] - m[i]).abs() < 1e-9 * (1.0 + m[i].abs()));
                prop_assert!((norm.var()[i] - v[i]).abs() < 1e-7 * (1.0 + v[i]));
            }
        }
    }

    #[test]
    fn normalises_clips_and_freezes() {
        let mut n = RunningNorm::new(2);
        // Feature 0: {1, 3} → mean 2, var 1. Feature 1: constant 5 → var 0.
        n.update(&[1.0, 5.0, 3.0, 5.0], 2).unwrap();
        let out = n.normalize(&[4.0, 5.0, 1e9, 6.0]).unwrap();
        assert!((out[0] - 2.0).abs() < 1e-6);
        assert_eq!(out[1], 0.0);
        assert_eq!(out[2], 10.0, "clipped");
        assert_eq!(out[3], 10.0, "tiny variance → clipped, not inf");
        n.frozen = true;
        n.update(&[100.0, 100.0], 1).unwrap();
        assert_eq!(n.count(), 2.0);
    }

    #[test]
    fn identity_before_data_and_bytes_round_trip() {
        let n = RunningNorm::new(3);
        assert_eq!(n.normalize(&[1.0, -2.0, 3.0]).unwrap(), vec![1.0, -2.0, 3.0]);
        let mut m = RunningNorm::new(3);
        m.update(&[0.1, 0.2, 0.3, 1.5, -2.5, 3.5], 2).unwrap();
        let mut bytes = Vec::new();
        m.write_bytes(&mut bytes);
        let (back, used) = RunningNorm::read_bytes(&bytes).unwrap();
        assert_eq!(used, bytes.len());
        assert_eq!(back, m);
        assert!(RunningNorm::read_bytes(&bytes[..bytes.len() - 1]).is_err());
    }

    #[test]
    fn shape_errors_are_reported() {
        let mut n = RunningNorm::new(3);
        assert!(n.update(&[1.0, 2.0], 1).is_err());
        let mut out = [0.0; 4];
        assert!(n.normalize_into(&[1.0; 4], &mut out).is_err());
    }
}
