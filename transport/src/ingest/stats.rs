//! Ingest counters: lock-free, updated per batch by every stream, read by the status API.

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

use proto::{RejectReason, v1};

/// `version_diff` histogram buckets: exact diffs 0..=15, then one bucket for 16 and more.
pub const VERSION_DIFF_BUCKETS: usize = 17;

/// How a transition stream ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StreamEnd {
    Completed,
    Rejected,
    IdleTimeout,
    Broken,
}

#[derive(Debug, Default)]
pub struct IngestCounters {
    accepted_batches: AtomicU64,
    accepted_samples: AtomicU64,
    rejected_batches: [AtomicU64; RejectReason::ALL.len()],
    rejected_samples: [AtomicU64; RejectReason::ALL.len()],
    diff_count: AtomicU64,
    diff_sum: AtomicU64,
    diff_max: AtomicU64,
    diff_histogram: [AtomicU64; VERSION_DIFF_BUCKETS],
    streams_opened: AtomicU64,
    streams_active: AtomicU64,
    streams_completed: AtomicU64,
    streams_rejected: AtomicU64,
    streams_idle_timeout: AtomicU64,
    streams_broken: AtomicU64,
}

fn slot(r: RejectReason) -> usize {
    RejectReason::ALL.iter().position(|&x| x == r).expect("ALL lists every reason")
}

impl IngestCounters {
    pub fn accepted(&self, samples: u64) {
        self.accepted_batches.fetch_add(1, Relaxed);
        self.accepted_samples.fetch_add(samples, Relaxed);
    }

    /// `samples` as the rejected batch's header claims it.
    pub fn rejected(&self, reason: RejectReason, samples: u64) {
        self.rejected_batches[slot(reason)].fetch_add(1, Relaxed);
        self.rejected_samples[slot(reason)].fetch_add(samples, Relaxed);
    }

    pub fn version_diff(&self, diff: u64) {
        self.diff_count.fetch_add(1, Relaxed);
        self.diff_sum.fetch_add(diff, Relaxed);
        self.diff_max.fetch_max(diff, Relaxed);
        let bucket = (diff as usize).min(VERSION_DIFF_BUCKETS - 1);
        self.diff_histogram[bucket].fetch_add(1, Relaxed);
    }

    pub fn accepted_samples(&self) -> u64 {
        self.accepted_samples.load(Relaxed)
    }

    pub fn rejected_batches(&self, reason: RejectReason) -> u64 {
        self.rejected_batches[slot(reason)].load(Relaxed)
    }

    pub fn active_streams(&self) -> u64 {
        self.streams_active.load(Relaxed)
    }

    pub fn streams_ended(&self, how: StreamEnd) -> u64 {
        self.stream_end_counter(how).load(Relaxed)
    }

    fn stream_end_counter(&self, how: StreamEnd) -> &AtomicU64 {
        match how {
            StreamEnd::Completed => &self.streams_completed,
            StreamEnd::Rejected => &self.streams_rejected,
            StreamEnd::IdleTimeout => &self.streams_idle_timeout,
            StreamEnd::Broken => &self.streams_broken,
        }
    }

    /// Counts a stream as open until the guard drops. A guard dropped without
    /// [`StreamGuard::end`] (the call was cancelled, or its connection died) counts as broken.
    pub fn open_stream(&self) -> StreamGuard<'_> {
        self.streams_opened.fetch_add(1, Relaxed);
        self.streams_active.fetch_add(1, Relaxed);
        StreamGuard { counters: self, end: None }
    }

    pub fn snapshot(&self, policy_version: u64) -> v1::IngestStats {
        let load = |a: &AtomicU64| a.load(Relaxed);
        let rejections = RejectReason::ALL
            .iter()
            .enumerate()
            .filter(|(i, _)| load(&self.rejected_batches[*i]) > 0)
            .map(|(i, &r)| v1::RejectionCount {
                reason: v1::RejectReason::from(r).into(),
                batches: load(&self.rejected_batches[i]),
                samples: load(&self.rejected_samples[i]),
            })
            .collect();
        let count = load(&self.diff_count);
        v1::IngestStats {
            accepted_batches: load(&self.accepted_batches),
            accepted_samples: load(&self.accepted_samples),
            rejections,
            version_diff: Some(v1::VersionDiffStats {
                count,
                mean: if count == 0 { 0.0 } else { load(&self.diff_sum) as f64 / count as f64 },
                max: load(&self.diff_max),
                histogram: self.diff_histogram.iter().map(load).collect(),
            }),
            policy_version,
            streams: Some(v1::StreamCounters {
                opened: load(&self.streams_opened),
                active: load(&self.streams_active),
                completed: load(&self.streams_completed),
                rejected: load(&self.streams_rejected),
                idle_timeout: load(&self.streams_idle_timeout),
                broken: load(&self.streams_broken),
            }),
        }
    }
}

pub struct StreamGuard<'a> {
    counters: &'a IngestCounters,
    end: Option<StreamEnd>,
}

impl StreamGuard<'_> {
    pub fn end(&mut self, how: StreamEnd) {
        self.end = Some(how);
    }
}

impl Drop for StreamGuard<'_> {
    fn drop(&mut self) {
        self.counters.streams_active.fetch_sub(1, Relaxed);
        let how = self.end.unwrap_or(StreamEnd::Broken);
        self.counters.stream_end_counter(how).fetch_add(1, Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn version_diffs_fill_exact_buckets_then_the_overflow_bucket() {
        let c = IngestCounters::default();
        for d in [0, 0, 3, 40] {
            c.version_diff(d);
        }
        let s = c.snapshot(50).version_diff.unwrap();
        assert_eq!((s.count, s.max), (4, 40));
        assert!((s.mean - 43.0 / 4.0).abs() < 1e-12);
        assert_eq!((s.histogram[0], s.histogram[3], s.histogram[16]), (2, 1, 1));
    }

    #[test]
    fn a_guard_dropped_without_an_end_counts_as_broken() {
        let c = IngestCounters::default();
        {
            let mut g = c.open_stream();
            assert_eq!(c.active_streams(), 1);
            g.end(StreamEnd::Completed);
        }
        drop(c.open_stream());
        assert_eq!(c.active_streams(), 0);
        assert_eq!(c.streams_ended(StreamEnd::Completed), 1);
        assert_eq!(c.streams_ended(StreamEnd::Broken), 1);
    }

    #[test]
    fn only_reasons_that_occurred_are_listed() {
        let c = IngestCounters::default();
        c.rejected(RejectReason::NonFinite, 64);
        c.rejected(RejectReason::NonFinite, 64);
        let s = c.snapshot(0);
        assert_eq!(s.rejections.len(), 1);
        assert_eq!(s.rejections[0].reason(), v1::RejectReason::NonFinite);
        assert_eq!((s.rejections[0].batches, s.rejections[0].samples), (2, 128));
    }
}
