//! The coordinator's loop: serve actors and status, poll the learner, evaluate, log, switch
//! phases, finish.
//!
//! Phases follow the plan (teacher → il → rl, as configured). When the learner reports a phase's
//! budget met it has published the phase's final policy and waits: the coordinator evaluates it,
//! reassigns the actors to the next phase and tells the learner to start it. In the RL phase
//! with Algorithm 1 the learner asks for α: the coordinator evaluates the requested version
//! (the first request gives r_init, the IL student's return) and answers with
//! α = `AdaptiveState::ratio` (the in-process code's guard for r_init ≤ 0).

use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use learner::best::BestSoFar;
use learner::finetune::AdaptiveState;
use policy::burn::tensor::Device;
use proto::v1::learner_service_client::LearnerServiceClient;
use proto::v1::policy_service_client::PolicyServiceClient;
use proto::v1::transition_service_client::TransitionServiceClient;
use proto::v1::{
    ControlRequest, Evaluation, GetIngestStatsRequest, GetProgressRequest, LearnerProgress,
    LearnerThroughput, Phase, PhaseProgress, RunStatus,
};
use serde_json::json;
use tokio::net::TcpListener;
use transport::{AuthChannel, AuthToken, ClientConfig, GrpcServer, ServerConfig};

use crate::checkpoint::{self, CoordinatorState, SavedEval};
use crate::config::RunConfig;
use crate::error::CoordinatorError;
use crate::eval::{Evaluated, eval_json, evaluate, phase_name};
use crate::mcap_log::{CONFIG_SCHEMA, EVAL_SCHEMA, RunLog, SCALAR_SCHEMA, STATUS_SCHEMA, now_ns};
use crate::schedule::EvalSchedule;
use sim::RenderConfig;

use crate::camera_log::{ANNOTATIONS_SCHEMA, CameraLog, IMAGE_SCHEMA};
use crate::scene::{SCENE_SCHEMA, TF_SCHEMA, flight_transforms, flights_update, gates_update};
use crate::service::CoordinatorService;

pub struct CoordinatorOptions {
    /// The learner's address (`host:port`), handed to actors.
    pub learner_addr: String,
    pub token: Option<AuthToken>,
    /// Serve TLS with this identity (the client config's `tls` is for dialling the learner).
    pub tls: Option<transport::ServerTls>,
    /// `run.mcap` goes here.
    pub run_dir: PathBuf,
    pub client: ClientConfig,
    /// Where evaluations run the policy (the binary picks the backend).
    pub device: Device,
}

#[derive(Clone, Debug, PartialEq)]
pub struct RunOutcome {
    /// Over all phases.
    pub accepted_samples: u64,
    pub budget_samples: u64,
    /// Per phase, in plan order.
    pub phases: Vec<PhaseProgress>,
    pub evaluations: Vec<Evaluation>,
    pub dead_actors: u64,
    pub mcap: PathBuf,
}

pub(crate) fn unix_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64)
}

fn uri(addr: &str) -> String {
    if addr.contains("://") { addr.to_string() } else { format!("http://{addr}") }
}

struct Clients {
    learner: LearnerServiceClient<AuthChannel>,
    policy: PolicyServiceClient<AuthChannel>,
    ingest: TransitionServiceClient<AuthChannel>,
    cfg: ClientConfig,
}

/// The status phases: the plan's, with the learner's counts (finished phases at their count,
/// the current one live).
fn phase_rows(plan: &[PhaseProgress], p: &LearnerProgress, done: &[(i32, u64)]) -> Vec<PhaseProgress> {
    plan.iter()
        .map(|q| {
            let accepted = if q.phase == p.phase {
                p.accepted_samples
            } else {
                done.iter().find(|d| d.0 == q.phase).map_or(0, |d| d.1)
            };
            PhaseProgress { accepted_samples: accepted, ..q.clone() }
        })
        .collect()
}

fn build_status(
    run_id: &str,
    plan: &[PhaseProgress],
    p: &LearnerProgress,
    done: &[(i32, u64)],
    last_eval: Option<&Evaluation>,
    finished: bool,
) -> RunStatus {
    RunStatus {
        run_id: run_id.to_string(),
        phase: if p.phase == 0 { plan.first().map_or(0, |q| q.phase) } else { p.phase },
        phases: phase_rows(plan, p, done),
        policy_version: p.policy_version,
        alpha: p.alpha,
        lr_actor: p.lr_actor,
        lr_critic: p.lr_critic,
        clip_epsilon: p.clip_epsilon,
        last_evaluation: last_eval.cloned(),
        actors: Vec::new(),
        learner: Some(LearnerThroughput {
            samples_per_second: p.samples_per_second,
            batches_per_second: 0.0,
            updates_per_second: p.updates_per_second,
            updates: p.iterations,
        }),
        ingest: None,
        unix_time_ms: unix_ms(),
        finished,
    }
}

/// Runs the plan to its end (`shutdown` ends it early). The MCAP file is finished either way.
pub async fn run(
    cfg: RunConfig,
    opts: CoordinatorOptions,
    listener: TcpListener,
    shutdown: impl Future<Output = ()>,
) -> Result<RunOutcome, CoordinatorError> {
    cfg.validate()?;
    std::fs::create_dir_all(&opts.run_dir)
        .map_err(|source| CoordinatorError::Io { path: opts.run_dir.display().to_string(), source })?;
    // A restarted coordinator continues the run's bookkeeping; the learner holds the counts.
    let saved = CoordinatorState::load(&opts.run_dir)?;
    let restarts = saved.as_ref().map_or(0, |s| s.restarts + 1);
    // A restart continues the best-so-far it wrote; a new run in an old directory starts afresh.
    let best = if saved.is_some() { learner::best::read(&best_rl_dir(&opts.run_dir)) } else { None };
    let mcap_path = checkpoint::mcap_path(&opts.run_dir, restarts);
    let mut log = RunLog::create(&mcap_path)?;
    log.write("/config", CONFIG_SCHEMA, &serde_json::to_value(&cfg).unwrap_or_default())?;

    let run_id =
        saved.as_ref().map_or_else(|| format!("{}-{}", cfg.plan.name, unix_ms()), |s| s.run_id.clone());
    if let Some(s) = &saved {
        tracing::info!(
            run_id,
            restarts,
            phases_done = s.done.len(),
            evaluations = s.evals.len(),
            "resuming the run"
        );
    }
    // Saved before any actor can register, so that a start killed before its first evaluation
    // still counts as one: the next start's actor ids must differ from this start's.
    let state = CoordinatorState { run_id: run_id.clone(), restarts, ..saved.unwrap_or_default() };
    state.save(&opts.run_dir)?;
    let (done, evals) = (state.done, state.evals.iter().map(Evaluation::from).collect());
    let plan = cfg.phases();
    let svc = CoordinatorService::new(
        cfg.clone(),
        opts.learner_addr.clone(),
        build_status(&run_id, &plan, &LearnerProgress::default(), &[], None, false),
        restarts,
    );
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server_cfg = ServerConfig { tls: opts.tls.clone(), ..ServerConfig::default() };
    let server = GrpcServer::new(server_cfg, opts.token.clone())
        .add_service(svc.actor_server())
        .add_service(svc.status_server());
    let serving = tokio::spawn(server.serve(listener, async move {
        let _ = stop_rx.await;
    }));

    let ch = transport::client::connect_lazy(&uri(&opts.learner_addr), &opts.client, opts.token.as_ref())?;
    let mut c = Clients {
        learner: LearnerServiceClient::new(ch.clone()),
        policy: PolicyServiceClient::new(ch.clone()).max_decoding_message_size(64 << 20),
        ingest: TransitionServiceClient::new(ch),
        cfg: opts.client.clone(),
    };
    let mut d = Driver {
        cfg: &cfg,
        device: &opts.device,
        svc: &svc,
        log: &mut log,
        run_id: &run_id,
        plan: plan.clone(),
        run_dir: &opts.run_dir,
        restarts,
        done,
        evals,
        cursor: 0,
        schedule: EvalSchedule::new(&cfg),
        r_init: None,
        answered: None,
        unsent: None,
        gates_logged: false,
        best,
    };
    let result = d.drive(&mut c, shutdown).await;
    let done = std::mem::take(&mut d.done);
    // Actors see STOP on their next heartbeat; give them that long before the server goes.
    let deadline = Instant::now() + Duration::from_millis(u64::from(cfg.service.heartbeat_interval_ms) * 3);
    while !svc.registry().is_empty() && Instant::now() < deadline && result.is_ok() {
        tokio::time::sleep(Duration::from_millis(20)).await;
        svc.registry().reap(Instant::now());
    }
    let _ = c.learner.control(c.cfg.unary(ControlRequest { stop: true, ..ControlRequest::default() })).await;
    let _ = stop_tx.send(());
    let _ = serving.await;
    log.finish()?;
    let evaluations = result?;
    let phases = phase_rows(&plan, &LearnerProgress::default(), &done);
    Ok(RunOutcome {
        accepted_samples: phases.iter().map(|p| p.accepted_samples).sum(),
        budget_samples: phases.iter().map(|p| p.budget_samples).sum(),
        phases,
        evaluations,
        dead_actors: svc.registry().dead,
        mcap: mcap_path,
    })
}

/// The run loop's state.
struct Driver<'a> {
    cfg: &'a RunConfig,
    device: &'a Device,
    svc: &'a CoordinatorService,
    log: &'a mut RunLog,
    run_id: &'a str,
    plan: Vec<PhaseProgress>,
    run_dir: &'a Path,
    /// Earlier starts of the coordinator for this run.
    restarts: u32,
    /// Finished phases and their accepted samples.
    done: Vec<(i32, u64)>,
    evals: Vec<Evaluation>,
    /// The learner's metrics stream position.
    cursor: u64,
    /// The periodic evaluations still to come.
    schedule: EvalSchedule,
    /// r_init of Algorithm 1 and the last α request answered, as (version, request id).
    r_init: Option<f64>,
    answered: Option<(u64, u64)>,
    /// An α computed for that key whose `Control` did not get through: sent again, not
    /// re-evaluated (the evaluation is already logged and saved).
    unsent: Option<((u64, u64), ControlRequest, f64)>,
    /// Whether this start's MCAP segment has the track's gates yet.
    gates_logged: bool,
    /// The fine-tuning phase's best evaluation; its policy is under [`best_rl_dir`].
    best: Option<BestSoFar>,
}

/// Whether the learner reports a phase this coordinator has already evaluated as finished, with
/// that phase's whole budget accepted: a restarted learner passing through it (it reloads finished
/// phases in order), not one that needs the actors there. A learner that lost its checkpoint and
/// trains the phase again reports less, and is followed.
fn replays_a_finished_phase(done: &[(i32, u64)], p: &LearnerProgress) -> bool {
    is_done(done, p.phase) && p.accepted_samples >= p.budget_samples
}

/// Whether this poll's periodic evaluation waits: the phase's final evaluation (phase done) and
/// Algorithm 1's α evaluation (a pending request) evaluate that same policy first, and a learner
/// replaying a finished phase has nothing new to evaluate.
fn holds_periodic_evaluation(done: &[(i32, u64)], p: &LearnerProgress) -> bool {
    p.phase_done || p.alpha_request_version.is_some() || replays_a_finished_phase(done, p)
}

/// Whether `done` (finished phases and their accepted samples) holds `phase`.
fn is_done(done: &[(i32, u64)], phase: i32) -> bool {
    done.iter().any(|d| d.0 == phase)
}

/// Where the coordinator keeps the fine-tuning phase's best-evaluated policy:
/// `<run dir>/rl/best_policy.bin` + `best.json`, as the in-process pipeline does (PPO can lose a
/// good policy late; the learner's `rl/policy.bin` is the last one).
pub fn best_rl_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("rl")
}

impl Driver<'_> {
    async fn eval_now(
        &mut self,
        c: &mut Clients,
        what: (Phase, Option<u64>),
    ) -> Result<Evaluation, CoordinatorError> {
        let t0 = now_ns();
        let Evaluated { evaluation: e, flights, weights, selection } =
            evaluate(self.cfg, &mut c.policy, &c.cfg, what, self.device).await?;
        self.log.write("/eval", EVAL_SCHEMA, &eval_json(&e))?;
        if e.phase() == Phase::Rl {
            // Ranked on `rl.select` where it runs (as the in-process pipeline does), and written
            // before `self.save()`: a restart reads the pair back.
            let (success_rate, mean_return) = selection
                .as_ref()
                .map_or((e.success_rate, e.mean_return), |r| (r.success_rate, r.mean_return));
            if let Some(r) = &selection {
                let msg = json!({"phase": "rl", "policy_version": e.policy_version, "at_samples": e.at_samples,
                                 "episodes": r.trials, "success_rate": r.success_rate, "mean_return": r.mean_return});
                self.log.write("/eval/select", EVAL_SCHEMA, &msg)?;
            }
            let candidate =
                BestSoFar { iteration: e.policy_version, env_steps: e.at_samples, success_rate, mean_return };
            BestSoFar::offer_bytes(&mut self.best, candidate, &weights, &best_rl_dir(self.run_dir))?;
        }
        if !flights.is_empty() {
            let env = &self.cfg.teacher.env;
            let track = env.resolve_track().map_err(|err| CoordinatorError::Config {
                key: "teacher.env.track".into(),
                reason: err.to_string(),
            })?;
            if !self.gates_logged {
                self.log.write_at("/eval/scene", SCENE_SCHEMA, &gates_update(&track, t0), t0)?;
                self.gates_logged = true;
            }
            let paths = flights_update(&flights, e.policy_version, t0);
            self.log.write_at("/eval/scene", SCENE_SCHEMA, &paths, t0)?;
            for f in &flights {
                for (t, tf) in flight_transforms(f, e.policy_version, t0) {
                    self.log.write_at("/eval/tf", TF_SCHEMA, &tf, t)?;
                }
            }
            let every = self.cfg.plan.eval_camera_every;
            if every > 0 {
                let camera = CameraLog::new(env, &RenderConfig::default(), every)?;
                for f in &flights {
                    for c in camera.frames(f, &track, e.policy_version, t0)? {
                        self.log.write_at("/eval/camera", IMAGE_SCHEMA, &c.image, c.t_ns)?;
                        self.log.write_at("/eval/camera/corners", ANNOTATIONS_SCHEMA, &c.corners, c.t_ns)?;
                    }
                }
            }
        }
        self.evals.push(e);
        self.save()?;
        Ok(e)
    }

    /// The checkpoint (see [`checkpoint`]).
    fn save(&self) -> Result<(), CoordinatorError> {
        let state = CoordinatorState {
            run_id: self.run_id.to_string(),
            restarts: self.restarts,
            done: self.done.clone(),
            evals: self.evals.iter().map(SavedEval::from).collect(),
        };
        state.save(self.run_dir)
    }

    /// Follows the learner after a coordinator restart: phases before the learner's current one
    /// are finished (the earlier coordinator evaluated them), and actors roll out the learner's
    /// phase.
    fn sync_phase(&mut self, p: &LearnerProgress) {
        if p.phase_done {
            return;
        }
        if let Some(i) = p.phases.iter().position(|q| q.phase == p.phase) {
            for q in &p.phases[..i] {
                if !is_done(&self.done, q.phase) {
                    self.done.push((q.phase, q.accepted_samples));
                }
            }
        }
        if self.svc.current_phase() != p.phase() && !replays_a_finished_phase(&self.done, p) {
            tracing::info!(phase = phase_name(p.phase()), "following the learner's phase");
            self.svc.set_phase(p.phase());
        }
    }

    /// Answers the learner's α request (Algorithm 1, lines 2 and 7–8).
    async fn answer_alpha(&mut self, c: &mut Clients, p: &LearnerProgress) -> Result<(), CoordinatorError> {
        let Some(v) = p.alpha_request_version else { return Ok(()) };
        let key = (v, p.alpha_request_id);
        if self.answered == Some(key) {
            return Ok(());
        }
        let (req, r_rollout) = match self.unsent.take() {
            Some((k, req, r)) if k == key => (req, r),
            _ => {
                let e = self.eval_now(c, (p.phase(), None)).await?;
                if e.policy_version != v {
                    // The learner published after asking: it asks again.
                    return Ok(());
                }
                let a = &self.cfg.rl.adaptive;
                let r_init = self.r_init.or(p.r_init);
                let (alpha, r_init) = match r_init {
                    None => (1.0, e.mean_return),
                    Some(r0) => (AdaptiveState::new(a, r0).ratio(a, e.mean_return), r0),
                };
                self.r_init = Some(r_init);
                let req = ControlRequest {
                    alpha: Some(alpha),
                    r_init: Some(r_init),
                    alpha_request_id: p.alpha_request_id,
                    ..ControlRequest::default()
                };
                (req, e.mean_return)
            }
        };
        if let Err(s) = c.learner.control(c.cfg.unary(req)).await {
            self.unsent = Some((key, req, r_rollout));
            return Err(CoordinatorError::from_learner(&s));
        }
        self.answered = Some(key);
        let (alpha, r_init) = (req.alpha.unwrap_or(1.0), req.r_init.unwrap_or(0.0));
        let msg = json!({"phase": "rl", "iteration": p.iterations, "global_step": p.accepted_samples,
                         "value": alpha, "r_init": r_init, "r_rollout": r_rollout, "policy_version": v});
        self.log.write("/alpha", SCALAR_SCHEMA, &msg)?;
        tracing::info!(alpha, r_init, r_rollout, version = v, "sent alpha");
        Ok(())
    }

    fn next_phase(&self, phase: i32) -> Option<Phase> {
        let i = self.plan.iter().position(|q| q.phase == phase)?;
        self.plan.get(i + 1).map(|q| q.phase())
    }

    /// Polls until the learner reports the last phase done; returns the evaluations.
    async fn drive(
        &mut self,
        c: &mut Clients,
        shutdown: impl Future<Output = ()>,
    ) -> Result<Vec<Evaluation>, CoordinatorError> {
        tokio::pin!(shutdown);
        let poll = Duration::from_millis(self.cfg.service.poll_ms.max(10));
        loop {
            tokio::select! {
                () = tokio::time::sleep(poll) => {}
                () = &mut shutdown => return Err(CoordinatorError::LearnerRpc("shut down before the run finished".into())),
            }
            for id in self.svc.registry().reap(Instant::now()) {
                tracing::warn!(actor_id = id, "actor lease expired: declared dead");
            }
            let req = GetProgressRequest {
                metrics_after_cursor: Some(self.cursor),
                ..GetProgressRequest::default()
            };
            // An unreachable learner (restarting) is waited for; budgets come only from it.
            let Ok(p) = c.learner.get_progress(c.cfg.unary(req)).await else { continue };
            let p = p.into_inner();
            // A restarted learner's metrics stream starts again.
            if p.metrics_cursor < self.cursor {
                self.cursor = 0;
            }
            for m in &p.metrics {
                self.cursor = self.cursor.max(m.cursor);
                let phase = phase_name(m.phase());
                for (name, v) in &m.values {
                    let msg = json!({"phase": phase, "series": m.series, "iteration": m.iteration,
                                     "global_step": m.global_step, "value": v});
                    self.log.write(name, SCALAR_SCHEMA, &msg)?;
                }
            }
            if p.phase == 0 {
                continue;
            }
            self.sync_phase(&p);
            let ingest = c
                .ingest
                .get_ingest_stats(c.cfg.unary(GetIngestStatsRequest {}))
                .await
                .ok()
                .map(|r| r.into_inner());
            // A learner that cannot be reached for a moment (restarting, say) asks again; a
            // refusal that will not change, or the run's own failure (its log), ends it.
            if let Err(e) = self.answer_alpha(c, &p).await {
                if !matches!(e, CoordinatorError::LearnerUnreachable(_)) {
                    return Err(e);
                }
                tracing::warn!(error = %e, "alpha not answered yet; trying again");
            }
            let due = if holds_periodic_evaluation(&self.done, &p) {
                None
            } else {
                self.schedule.take(p.phase(), p.accepted_samples)
            };
            if let Some(due) = due {
                // A policy evaluated already (a DAgger round's student) waits for the next one.
                let last = self.evals.iter().rev().find(|e| e.phase == p.phase).map(|e| e.policy_version);
                match self.eval_now(c, (p.phase(), last)).await {
                    Ok(_) => {}
                    // Not yet possible (the learner restarting, still serving the previous
                    // phase's policy, or no newer one): due again at the next poll.
                    Err(CoordinatorError::LearnerUnreachable(e)) => {
                        tracing::debug!(error = %e, "periodic evaluation deferred");
                        self.schedule.defer(due);
                    }
                    // An evaluation can race a phase switch inside the learner; it is only a curve.
                    Err(e) => tracing::warn!(error = %e, "periodic evaluation skipped"),
                }
            }
            let mut finished = false;
            if p.phase_done {
                if !is_done(&self.done, p.phase) {
                    match self.eval_now(c, (p.phase(), None)).await {
                        Err(CoordinatorError::LearnerUnreachable(e)) => {
                            tracing::warn!(error = %e, "final evaluation of the phase failed; trying again");
                            continue;
                        }
                        r => r?,
                    };
                    self.done.push((p.phase, p.accepted_samples));
                    self.save()?;
                    tracing::info!(
                        phase = phase_name(p.phase()),
                        accepted = p.accepted_samples,
                        "phase done"
                    );
                }
                match self.next_phase(p.phase) {
                    Some(next) => {
                        // Reassign the actors, then let the learner start (repeated until it has:
                        // the request is idempotent, and a restarted learner waits again). A
                        // restarted learner passes through its finished phases on its way back to
                        // the one it resumes; the actors wait there instead of following it.
                        if !is_done(&self.done, next.into()) {
                            self.svc.set_phase(next);
                        }
                        let req = ControlRequest { start_phase: next.into(), ..ControlRequest::default() };
                        let _ = c.learner.control(c.cfg.unary(req)).await;
                    }
                    None => finished = true,
                }
            }
            let mut s = build_status(self.run_id, &self.plan, &p, &self.done, self.evals.last(), finished);
            s.ingest = ingest;
            if let (Some(l), Some(i)) = (s.learner.as_mut(), s.ingest.as_ref()) {
                l.batches_per_second = i.accepted_batches as f64
                    / (p.accepted_samples.max(1) as f64 / p.samples_per_second.max(1e-9));
            }
            let n_actors = self.svc.registry().len();
            self.log.write(
                "/status",
                STATUS_SCHEMA,
                &json!({"phase": phase_name(p.phase()), "accepted_samples": p.accepted_samples,
                        "budget_samples": p.budget_samples, "policy_version": p.policy_version,
                        "actors": n_actors, "finished": finished, "alpha": p.alpha,
                        "lr_actor": p.lr_actor, "lr_critic": p.lr_critic, "clip_epsilon": p.clip_epsilon,
                        "dead_actors": self.svc.registry().dead}),
            )?;
            self.svc.status.send_replace(s);
            if finished {
                self.svc.finished.store(true, Ordering::Release);
                return Ok(std::mem::take(&mut self.evals));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A restarted learner passing through its finished phases does not take the actors back to
    /// them; one that trains a finished phase again (its checkpoint lost) does.
    #[test]
    fn only_a_finished_phase_at_its_whole_budget_is_a_replay() {
        let done = [(Phase::Teacher as i32, 100), (Phase::Il as i32, 50)];
        let at = |phase: Phase, accepted| LearnerProgress {
            phase: phase.into(),
            accepted_samples: accepted,
            budget_samples: if phase == Phase::Il { 50 } else { 100 },
            ..LearnerProgress::default()
        };
        assert!(replays_a_finished_phase(&done, &at(Phase::Teacher, 100)));
        assert!(replays_a_finished_phase(&done, &at(Phase::Il, 50)));
        assert!(!replays_a_finished_phase(&done, &at(Phase::Teacher, 0)), "trained again");
        assert!(!replays_a_finished_phase(&done, &at(Phase::Rl, 100)), "not finished here");
        assert!(!replays_a_finished_phase(&[], &at(Phase::Teacher, 100)), "not evaluated yet");
    }

    /// A periodic evaluation runs only while the phase trains with nothing else to evaluate.
    #[test]
    fn a_periodic_evaluation_waits_for_the_phase_end_an_alpha_request_and_a_replay() {
        let done = [(Phase::Teacher as i32, 100)];
        let training = |phase: Phase| LearnerProgress {
            phase: phase.into(),
            accepted_samples: 60,
            budget_samples: 100,
            ..LearnerProgress::default()
        };
        assert!(!holds_periodic_evaluation(&done, &training(Phase::Rl)));
        let ended = LearnerProgress { phase_done: true, ..training(Phase::Rl) };
        assert!(holds_periodic_evaluation(&done, &ended), "the final evaluation comes first");
        let asking = LearnerProgress { alpha_request_version: Some(7), ..training(Phase::Rl) };
        assert!(holds_periodic_evaluation(&done, &asking), "the α evaluation comes first");
        let replay = LearnerProgress { accepted_samples: 100, ..training(Phase::Teacher) };
        assert!(holds_periodic_evaluation(&done, &replay), "a restarted learner passing through");
        assert!(!holds_periodic_evaluation(&done, &training(Phase::Teacher)), "trained again");
    }
}
