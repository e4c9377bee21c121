//! What the learner reports to the coordinator (`LearnerService.GetProgress`) and the stop signal
//! it takes from it (`Control`).

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use proto::v1::learner_service_server::{LearnerService, LearnerServiceServer};
use proto::v1::{ControlRequest, ControlResponse, GetProgressRequest, IterationMetrics, LearnerProgress};
use tokio::sync::Notify;
use tonic::{Request, Response, Status};

/// Shared between the training thread (writer) and the service (reader). Keeps the last
/// `keep_metrics` iterations' metrics; the coordinator polls often enough to see them all.
#[derive(Clone)]
pub struct Progress {
    inner: Arc<Mutex<(LearnerProgress, VecDeque<IterationMetrics>)>>,
    keep_metrics: usize,
}

impl Progress {
    pub fn new(initial: LearnerProgress, keep_metrics: usize) -> Self {
        Self { inner: Arc::new(Mutex::new((initial, VecDeque::new()))), keep_metrics: keep_metrics.max(1) }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, (LearnerProgress, VecDeque<IterationMetrics>)> {
        // A poisoned lock only means a panicking writer; the counters are still the latest.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn update(&self, f: impl FnOnce(&mut LearnerProgress)) {
        f(&mut self.lock().0);
    }

    pub fn push_metrics(&self, m: IterationMetrics) {
        let mut g = self.lock();
        if g.1.len() == self.keep_metrics {
            g.1.pop_front();
        }
        g.1.push_back(m);
    }

    pub fn snapshot(&self, metrics_after: u64) -> LearnerProgress {
        let g = self.lock();
        let mut p = g.0.clone();
        p.metrics = g.1.iter().filter(|m| m.iteration > metrics_after).cloned().collect();
        p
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
        Ok(Response::new(self.progress.snapshot(request.into_inner().metrics_after_iteration)))
    }

    async fn control(&self, request: Request<ControlRequest>) -> Result<Response<ControlResponse>, Status> {
        let r = request.into_inner();
        if let Some(a) = r.alpha {
            // Phase III hands α to the learner; the teacher phase only records it.
            self.progress.update(|p| p.alpha = Some(a));
        }
        if r.stop {
            self.stop.notify_one();
        }
        Ok(Response::new(ControlResponse {}))
    }
}
