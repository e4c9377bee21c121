//! What the learner reports to the coordinator (`LearnerService.GetProgress`) and what it takes
//! from it (`Control`: stop, start the next phase, Algorithm 1's α).

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};

use proto::v1::learner_service_server::{LearnerService, LearnerServiceServer};
use proto::v1::{ControlRequest, ControlResponse, GetProgressRequest, IterationMetrics, LearnerProgress};
use tokio::sync::Notify;
use tonic::{Request, Response, Status};

/// What `Control` delivered and the training thread has not consumed yet.
#[derive(Default)]
struct Mail {
    /// The newest phase the coordinator said to start (`v1::Phase` as i32; 0: none).
    start_phase: i32,
    /// α and the r_init it was computed against.
    alpha: Option<(f64, Option<f64>)>,
    stopped: bool,
}

struct Shared {
    state: Mutex<(LearnerProgress, VecDeque<IterationMetrics>)>,
    mail: Mutex<Mail>,
    wake: Condvar,
}

/// Shared between the training thread (writer) and the service (reader). Keeps the last
/// `keep_metrics` metric records; the coordinator polls often enough to see them all.
#[derive(Clone)]
pub struct Progress {
    inner: Arc<Shared>,
    keep_metrics: usize,
}

/// Order of the plan's phases (teacher < il < rl), for "has this phase been started".
fn rank(phase: i32) -> i32 {
    match proto::v1::Phase::try_from(phase) {
        Ok(proto::v1::Phase::Teacher) => 1,
        Ok(proto::v1::Phase::Il) => 2,
        Ok(proto::v1::Phase::Rl) => 3,
        _ => 0,
    }
}

impl Progress {
    pub fn new(initial: LearnerProgress, keep_metrics: usize) -> Self {
        Self {
            inner: Arc::new(Shared {
                state: Mutex::new((initial, VecDeque::new())),
                mail: Mutex::new(Mail::default()),
                wake: Condvar::new(),
            }),
            keep_metrics: keep_metrics.max(1),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, (LearnerProgress, VecDeque<IterationMetrics>)> {
        // A poisoned lock only means a panicking writer; the counters are still the latest.
        self.inner.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn mail(&self) -> std::sync::MutexGuard<'_, Mail> {
        self.inner.mail.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn update(&self, f: impl FnOnce(&mut LearnerProgress)) {
        f(&mut self.lock().0);
    }

    /// Stamps the record with the next cursor and, unless set, the current phase.
    pub fn push_metrics(&self, mut m: IterationMetrics) {
        let mut g = self.lock();
        g.0.metrics_cursor += 1;
        m.cursor = g.0.metrics_cursor;
        if m.phase == 0 {
            m.phase = g.0.phase;
        }
        if g.1.len() == self.keep_metrics {
            g.1.pop_front();
        }
        g.1.push_back(m);
    }

    pub fn snapshot(&self, req: &GetProgressRequest) -> LearnerProgress {
        let g = self.lock();
        let mut p = g.0.clone();
        p.metrics =
            g.1.iter()
                .filter(|m| match req.metrics_after_cursor {
                    Some(c) => m.cursor > c,
                    None => m.iteration > req.metrics_after_iteration,
                })
                .cloned()
                .collect();
        p
    }

    /// Blocks the training thread until the coordinator says to start `phase` (or a later one).
    /// False when the run was stopped instead.
    pub fn wait_for_start(&self, phase: proto::v1::Phase) -> bool {
        let want = rank(phase.into());
        let mut m = self.mail();
        loop {
            if m.stopped {
                return false;
            }
            if rank(m.start_phase) >= want {
                return true;
            }
            m = self.inner.wake.wait(m).unwrap_or_else(|p| p.into_inner());
        }
    }

    /// Asks the coordinator for α computed from an evaluation of policy `version` and blocks
    /// until it arrives: `(α, r_init)`. None when the run was stopped instead.
    pub fn request_alpha(&self, version: u64) -> Option<(f64, Option<f64>)> {
        self.mail().alpha = None;
        self.update(|p| p.alpha_request_version = Some(version));
        let mut m = self.mail();
        let got = loop {
            if m.stopped {
                break None;
            }
            if let Some(a) = m.alpha.take() {
                break Some(a);
            }
            m = self.inner.wake.wait(m).unwrap_or_else(|p| p.into_inner());
        };
        drop(m);
        self.update(|p| p.alpha_request_version = None);
        got
    }

    /// Wakes every wait of the training thread with "stopped" (the server has gone).
    pub fn stop_waits(&self) {
        self.deliver(|m| m.stopped = true);
    }

    fn deliver(&self, f: impl FnOnce(&mut Mail)) {
        f(&mut self.mail());
        self.inner.wake.notify_all();
    }
}

/// The `LearnerService` implementation.
#[derive(Clone)]
pub struct LearnerControl {
    pub progress: Progress,
    /// Notified when the coordinator says the run is over.
    pub stop: Arc<Notify>,
}

impl LearnerControl {
    pub fn into_server(self) -> LearnerServiceServer<Self> {
        LearnerServiceServer::new(self)
    }
}

#[tonic::async_trait]
impl LearnerService for LearnerControl {
    async fn get_progress(
        &self,
        request: Request<GetProgressRequest>,
    ) -> Result<Response<LearnerProgress>, Status> {
        Ok(Response::new(self.progress.snapshot(&request.into_inner())))
    }

    async fn control(&self, request: Request<ControlRequest>) -> Result<Response<ControlResponse>, Status> {
        let r = request.into_inner();
        if let Some(a) = r.alpha {
            // Recorded for the status in every phase; the RL phase also waits for it.
            self.progress.update(|p| p.alpha = Some(a));
            self.progress.deliver(|m| m.alpha = Some((a, r.r_init)));
        }
        if rank(r.start_phase) > 0 {
            self.progress.deliver(|m| m.start_phase = m.start_phase.max(r.start_phase));
        }
        if r.stop {
            self.progress.deliver(|m| m.stopped = true);
            self.stop.notify_one();
        }
        Ok(Response::new(ControlResponse {}))
    }
}
