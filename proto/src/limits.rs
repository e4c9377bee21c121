//! Size limits a learner puts on incoming batches.

/// Limits checked by [`ValidatedBatch::from_wire`](crate::ValidatedBatch::from_wire). The defaults
/// fit this project's largest rollouts (E 128 × T 128 = 16 384 samples, ≈ 2.7 MB for a student
/// with an asymmetric critic) with room to spare, and keep a single batch well under memory that
/// matters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BatchLimits {
    /// Most samples (T·E) in one batch.
    pub max_samples: usize,
    /// Most encoded bytes of one batch.
    pub max_bytes: usize,
    /// Widest obs / privileged / action vector. Bounds T·E·dim, so no product can overflow.
    pub max_dim: usize,
    /// Longest frame window H.
    pub max_history: usize,
}

impl Default for BatchLimits {
    fn default() -> Self {
        Self { max_samples: 65_536, max_bytes: 32 << 20, max_dim: 4096, max_history: 256 }
    }
}
