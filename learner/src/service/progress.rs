//! What the learner reports to the coordinator (`LearnerService.GetProgress`) and what it takes
//! from it (`Control`: stop, start the next phase, Algorithm 1's α).

use std::collections::VecDeque;
use std::hash::{BuildHasher, Hasher};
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
    /// α, the r_init it was computed against, and the request it answers.
    alpha: Option<(f64, Option<f64>, u64)>,
    /// α requests made so far by this process.
    requests: u64,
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
    /// Random per process: the base of its α request ids.
    instance: u64,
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
            instance: std::collections::hash_map::RandomState::new().build_hasher().finish(),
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
    /// until the answer to this request arrives: `(α, r_init)`. None when the run was stopped
    /// instead.
    pub fn request_alpha(&self, version: u64) -> Option<(f64, Option<f64>)> {
        let id = {
            let mut m = self.mail();
            m.alpha = None;
            m.requests += 1;
            self.instance.wrapping_add(m.requests).max(1)
        };
        self.update(|p| {
            p.alpha_request_version = Some(version);
            p.alpha_request_id = id;
        });
        let mut m = self.mail();
        let got = loop {
            if m.stopped {
                break None;
            }
            match m.alpha.take() {
                // 0: a coordinator that predates request ids.
                Some((a, r_init, answers)) if answers == id || answers == 0 => break Some((a, r_init)),
                Some((_, _, answers)) => tracing::warn!(answers, id, "dropped an α for another request"),
                None => {}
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
            self.progress.deliver(|m| m.alpha = Some((a, r.r_init, r.alpha_request_id)));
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

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    fn control(progress: &Progress) -> LearnerControl {
        LearnerControl { progress: progress.clone(), stop: Arc::new(Notify::new()) }
    }

    fn alpha_for(id: u64, alpha: f64) -> Request<ControlRequest> {
        Request::new(ControlRequest {
            alpha: Some(alpha),
            r_init: Some(10.0),
            alpha_request_id: id,
            ..ControlRequest::default()
        })
    }

    /// The id of the request the training thread is waiting on (polled: it asks from its thread).
    fn pending_request(p: &Progress) -> u64 {
        for _ in 0..500 {
            let s = p.snapshot(&GetProgressRequest::default());
            if s.alpha_request_version.is_some() {
                return s.alpha_request_id;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        panic!("no α request");
    }

    /// A learner restarted from the same checkpoint asks for the same policy version again; its
    /// request has a new id, so the coordinator answers it, and an α sent for the dead process's
    /// request is not taken as the answer.
    #[tokio::test]
    async fn an_alpha_answers_only_its_own_request() {
        let (dead, restarted) =
            (Progress::new(LearnerProgress::default(), 8), Progress::new(LearnerProgress::default(), 8));
        let waiting = {
            let p = dead.clone();
            std::thread::spawn(move || p.request_alpha(3))
        };
        let old_id = pending_request(&dead);
        drop(control(&dead).control(alpha_for(old_id, 0.5)).await.unwrap());
        assert_eq!(waiting.join().unwrap(), Some((0.5, Some(10.0))));

        let waiting = {
            let p = restarted.clone();
            std::thread::spawn(move || p.request_alpha(3))
        };
        let new_id = pending_request(&restarted);
        assert_ne!(new_id, old_id, "the same version asked again is a new request");
        drop(control(&restarted).control(alpha_for(old_id, 0.5)).await.unwrap());
        std::thread::sleep(Duration::from_millis(20));
        assert!(!waiting.is_finished(), "an α for another request is not the answer");
        drop(control(&restarted).control(alpha_for(new_id, 1.25)).await.unwrap());
        assert_eq!(waiting.join().unwrap(), Some((1.25, Some(10.0))));
        assert_eq!(restarted.snapshot(&GetProgressRequest::default()).alpha_request_version, None);
    }
}
