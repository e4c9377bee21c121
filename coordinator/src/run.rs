//! The coordinator's loop: serve actors and status, poll the learner, evaluate, log, finish.

use std::future::Future;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use learner::ActorInput;
use policy::Policy;
use policy::burn::tensor::Device;
use proto::v1::learner_service_client::LearnerServiceClient;
use proto::v1::policy_service_client::PolicyServiceClient;
use proto::v1::transition_service_client::TransitionServiceClient;
use proto::v1::{
    ControlRequest, Evaluation, GetIngestStatsRequest, GetPolicyRequest, GetProgressRequest, LearnerProgress,
    LearnerThroughput, Phase, PhaseProgress, RunStatus,
};
use serde_json::json;
use tokio::net::TcpListener;
use transport::{AuthChannel, AuthToken, ClientConfig, GrpcServer, ServerConfig};

use crate::config::RunConfig;
use crate::error::CoordinatorError;
use crate::mcap_log::{CONFIG_SCHEMA, EVAL_SCHEMA, RunLog, SCALAR_SCHEMA, STATUS_SCHEMA};
use crate::service::CoordinatorService;

pub struct CoordinatorOptions {
    /// The learner's address (`host:port`), handed to actors.
    pub learner_addr: String,
    pub token: Option<AuthToken>,
    /// `run.mcap` goes here.
    pub run_dir: PathBuf,
    pub client: ClientConfig,
}

#[derive(Clone, Debug, PartialEq)]
pub struct RunOutcome {
    pub accepted_samples: u64,
    pub budget_samples: u64,
    pub evaluations: Vec<Evaluation>,
    pub dead_actors: u64,
    pub mcap: PathBuf,
}

fn unix_ms() -> u64 {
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

/// Evaluates the learner's current policy with the run's protocol (off the async runtime).
async fn evaluate(cfg: &RunConfig, c: &mut Clients, at_samples: u64) -> Result<Evaluation, CoordinatorError> {
    let snap = c.policy.get_policy(c.cfg.unary(GetPolicyRequest { known_version: None })).await;
    let snap = snap.map_err(|s| CoordinatorError::LearnerRpc(s.to_string()))?.into_inner();
    let t = cfg.teacher.clone();
    let report = tokio::task::spawn_blocking(move || -> Result<sim::EvalReport, CoordinatorError> {
        let policy =
            Policy::from_bytes(&snap.weights, &Device::flex()).map_err(learner::LearnerError::from)?;
        let mut env = t.env.clone();
        env.student_obs = false;
        let track = sim::Track::builtin(&env.track).map_err(|e| learner::LearnerError::Sim(e.to_string()))?;
        Ok(learner::evaluate_policy(&policy, ActorInput::Teacher, &env, track, &t.eval)?)
    })
    .await
    .map_err(|e| CoordinatorError::LearnerRpc(format!("evaluation task: {e}")))??;
    Ok(Evaluation {
        phase: Phase::Teacher.into(),
        policy_version: snap.version,
        at_samples,
        episodes: report.trials as u32,
        success_rate: report.success_rate,
        mean_gate_error: report.mean_gate_error.unwrap_or(f64::NAN),
        mean_lap_time: report.lap_time.unwrap_or(f64::NAN),
        mean_return: report.mean_return,
        unix_time_ms: unix_ms(),
    })
}

fn eval_json(e: &Evaluation) -> serde_json::Value {
    let finite = |x: f64| if x.is_finite() { json!(x) } else { serde_json::Value::Null };
    json!({
        "phase": "teacher", "policy_version": e.policy_version, "at_samples": e.at_samples,
        "episodes": e.episodes, "success_rate": e.success_rate, "mean_gate_error": finite(e.mean_gate_error),
        "mean_lap_time": finite(e.mean_lap_time), "mean_return": e.mean_return,
    })
}

fn build_status(
    run_id: &str,
    p: &LearnerProgress,
    last_eval: Option<&Evaluation>,
    finished: bool,
) -> RunStatus {
    RunStatus {
        run_id: run_id.to_string(),
        phase: Phase::Teacher.into(),
        phases: vec![PhaseProgress {
            phase: Phase::Teacher.into(),
            algorithm: "ppo".into(),
            accepted_samples: p.accepted_samples,
            budget_samples: p.budget_samples,
        }],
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
    let mcap_path = opts.run_dir.join("run.mcap");
    let mut log = RunLog::create(&mcap_path)?;
    log.write("/config", CONFIG_SCHEMA, &serde_json::to_value(&cfg).unwrap_or_default())?;

    let run_id = format!("{}-{}", cfg.plan.name, unix_ms());
    let empty = LearnerProgress { budget_samples: cfg.teacher.total_steps, ..LearnerProgress::default() };
    let svc = CoordinatorService::new(
        cfg.clone(),
        opts.learner_addr.clone(),
        build_status(&run_id, &empty, None, false),
    );
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = GrpcServer::new(ServerConfig::default(), opts.token.clone())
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
    let result = drive(&cfg, &svc, &mut c, &mut log, &run_id, shutdown).await;
    // Actors see STOP on their next heartbeat; give them that long before the server goes.
    let deadline = Instant::now() + Duration::from_millis(u64::from(cfg.service.heartbeat_interval_ms) * 3);
    while !svc.registry().is_empty() && Instant::now() < deadline && result.is_ok() {
        tokio::time::sleep(Duration::from_millis(20)).await;
        svc.registry().reap(Instant::now());
    }
    let _ = c.learner.control(c.cfg.unary(ControlRequest { alpha: None, stop: true })).await;
    let _ = stop_tx.send(());
    let _ = serving.await;
    log.finish()?;
    let (accepted, evaluations) = result?;
    Ok(RunOutcome {
        accepted_samples: accepted,
        budget_samples: cfg.teacher.total_steps,
        evaluations,
        dead_actors: svc.registry().dead,
        mcap: mcap_path,
    })
}

/// Polls until the learner reports the phase done, then runs the final evaluation.
async fn drive(
    cfg: &RunConfig,
    svc: &CoordinatorService,
    c: &mut Clients,
    log: &mut RunLog,
    run_id: &str,
    shutdown: impl Future<Output = ()>,
) -> Result<(u64, Vec<Evaluation>), CoordinatorError> {
    tokio::pin!(shutdown);
    let poll = Duration::from_millis(cfg.service.poll_ms.max(10));
    let every = cfg.plan.eval_every_samples;
    let mut next_eval = if every > 0 { every } else { u64::MAX };
    let mut last_iter = 0;
    let mut evals: Vec<Evaluation> = Vec::new();
    loop {
        tokio::select! {
            () = tokio::time::sleep(poll) => {}
            () = &mut shutdown => return Err(CoordinatorError::LearnerRpc("shut down before the run finished".into())),
        }
        for id in svc.registry().reap(Instant::now()) {
            tracing::warn!(actor_id = id, "actor lease expired: declared dead");
        }
        let req = GetProgressRequest { metrics_after_iteration: last_iter };
        // An unreachable learner (restarting) is waited for; budgets come only from it.
        let Ok(p) = c.learner.get_progress(c.cfg.unary(req)).await else { continue };
        let p = p.into_inner();
        // A restarted learner resumes from its checkpoint: its iteration count may go back.
        if p.iterations < last_iter {
            last_iter = p.iterations;
        }
        for m in &p.metrics {
            last_iter = last_iter.max(m.iteration);
            for (name, v) in &m.values {
                let msg = json!({"phase": "teacher", "iteration": m.iteration, "global_step": m.global_step, "value": v});
                log.write(name, SCALAR_SCHEMA, &msg)?;
            }
        }
        let ingest = c
            .ingest
            .get_ingest_stats(c.cfg.unary(GetIngestStatsRequest {}))
            .await
            .ok()
            .map(|r| r.into_inner());
        if p.accepted_samples >= next_eval && !p.phase_done {
            let e = evaluate(cfg, c, p.accepted_samples).await?;
            log.write("/eval", EVAL_SCHEMA, &eval_json(&e))?;
            evals.push(e);
            while next_eval <= p.accepted_samples {
                next_eval = next_eval.saturating_add(every);
            }
        }
        if p.phase_done {
            let e = evaluate(cfg, c, p.accepted_samples).await?;
            log.write("/eval", EVAL_SCHEMA, &eval_json(&e))?;
            evals.push(e);
        }
        let mut s = build_status(run_id, &p, evals.last(), p.phase_done);
        s.ingest = ingest;
        if let (Some(l), Some(i)) = (s.learner.as_mut(), s.ingest.as_ref()) {
            l.batches_per_second = i.accepted_batches as f64
                / (p.accepted_samples.max(1) as f64 / p.samples_per_second.max(1e-9));
        }
        let n_actors = svc.registry().len();
        log.write(
            "/status",
            STATUS_SCHEMA,
            &json!({"phase": "teacher", "accepted_samples": p.accepted_samples, "budget_samples": p.budget_samples,
                    "policy_version": p.policy_version, "actors": n_actors, "finished": p.phase_done,
                    "dead_actors": svc.registry().dead}),
        )?;
        svc.status.send_replace(s);
        if p.phase_done {
            svc.finished.store(true, Ordering::Release);
            return Ok((p.accepted_samples, evals));
        }
    }
}
