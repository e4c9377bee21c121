//! Evaluating the learner's current policy with the run's protocol (`sim::evaluate` through the
//! learner crate), whatever the phase: the teacher on the privileged state with `teacher.eval`,
//! a student on its corner (or embedding) history with `rl.eval` (the protocol of Algorithm 1's r_init and
//! r_rollout) when the plan fine-tunes, else `il.eval`.

use learner::ActorInput;
use policy::Policy;
use policy::burn::tensor::Device;
use proto::v1::policy_service_client::PolicyServiceClient;
use proto::v1::{Evaluation, GetPolicyRequest, ObsMode, Phase};
use serde_json::json;
use sim::Flight;
use transport::{AuthChannel, ClientConfig};

use crate::config::RunConfig;
use crate::error::CoordinatorError;

/// The lowercase name of a phase, as configs, the run log and `bootfly status` spell it.
pub fn phase_name(p: Phase) -> &'static str {
    match p {
        Phase::Teacher => "teacher",
        Phase::Il => "il",
        Phase::Rl => "rl",
        Phase::Eval => "eval",
        Phase::Unspecified => "-",
    }
}

/// What one evaluation of the learner's policy gave.
pub struct Evaluated {
    pub evaluation: Evaluation,
    /// The recorded flights (`plan.eval_flights` of them) for the run log.
    pub flights: Vec<Flight>,
    /// The evaluated policy, as the learner served it (`Policy::to_bytes`).
    pub weights: Vec<u8>,
    /// A fine-tuned student's evaluation on `rl.select` (its own starts), which ranks the
    /// phase's best policy; `None` outside the RL phase or with `rl.select.trials = 0`.
    pub selection: Option<sim::EvalReport>,
}

/// Evaluates the policy the learner serves now for `phase` (off the async runtime, on `device`),
/// placed on the sample axis by the samples that policy was trained on (the snapshot's count).
///
/// A learner that reports a phase begun can still serve the previous phase's policy for a moment
/// (it publishes the new one once the phase is set up); that is
/// [`LearnerUnreachable`](CoordinatorError::LearnerUnreachable), to be tried again, and costs no
/// evaluation. So is a policy no newer than version `newer_than` (a periodic evaluation of a
/// DAgger round's student, which stays the same for the whole round, evaluated already).
pub async fn evaluate(
    cfg: &RunConfig,
    policy: &mut PolicyServiceClient<AuthChannel>,
    client: &ClientConfig,
    (phase, newer_than): (Phase, Option<u64>),
    device: &Device,
) -> Result<Evaluated, CoordinatorError> {
    let snap = policy.get_policy(client.unary(GetPolicyRequest { known_version: newer_than })).await;
    let snap = snap.map_err(|s| CoordinatorError::from_learner(&s))?.into_inner();
    if snap.unchanged {
        let why = match newer_than {
            Some(k) => format!("the learner serves no policy newer than v{k}, evaluated already"),
            None => "the learner has no policy to evaluate yet".into(),
        };
        return Err(CoordinatorError::LearnerUnreachable(why));
    }
    if snap.phase() != phase {
        let (want, have) = (phase_name(phase), phase_name(snap.phase()));
        return Err(CoordinatorError::LearnerUnreachable(format!(
            "the learner serves the {have} phase's policy, not the {want} phase's yet"
        )));
    }
    let cfg = cfg.clone();
    let (version, at_samples) = (snap.version, snap.trained_samples);
    let student = snap.obs_mode() != ObsMode::State;
    let flights = cfg.plan.eval_flights;
    let weights = snap.weights;
    let device = device.clone();
    let evaluated = tokio::task::spawn_blocking(move || -> Result<_, CoordinatorError> {
        let policy = Policy::from_bytes(&weights, &device).map_err(learner::LearnerError::from)?;
        let mut env = cfg.teacher.env.clone();
        let (input, protocol) = if student {
            env.student_obs = true;
            env.history = snap.history_len as usize;
            let protocol = if cfg.plan.rl.is_some() { &cfg.rl.eval } else { &cfg.il.eval };
            (ActorInput::Student(cfg.service_plan().student_obs(&device)?), *protocol)
        } else {
            env.student_obs = false;
            (ActorInput::Teacher, cfg.teacher.eval)
        };
        let track = env.resolve_track().map_err(learner::LearnerError::from)?;
        let selection = if phase == Phase::Rl && student && cfg.rl.select.trials > 0 {
            Some(learner::evaluate_policy(&policy, input.clone(), &env, track.clone(), &cfg.rl.select)?)
        } else {
            None
        };
        let (report, flights) =
            learner::evaluate_policy_recorded(&policy, input, &env, track, &protocol, flights)?;
        Ok((report, flights, weights, selection))
    })
    .await
    // A panicked evaluation is this process's failure, not the learner's (which a retry may cure).
    .map_err(|e| learner::LearnerError::Source(format!("evaluation task: {e}")))??;
    let (report, flights, weights, selection) = evaluated;
    let evaluation = Evaluation {
        phase: phase.into(),
        policy_version: version,
        at_samples,
        episodes: report.trials as u32,
        success_rate: report.success_rate,
        mean_gate_error: report.mean_gate_error.unwrap_or(f64::NAN),
        mean_lap_time: report.lap_time.unwrap_or(f64::NAN),
        mean_return: report.mean_return,
        lap_rate: report.lap_rate,
        unix_time_ms: crate::run::unix_ms(),
    };
    Ok(Evaluated { evaluation, flights, weights, selection })
}

pub fn eval_json(e: &Evaluation) -> serde_json::Value {
    let finite = |x: f64| if x.is_finite() { json!(x) } else { serde_json::Value::Null };
    json!({
        "phase": phase_name(e.phase()), "policy_version": e.policy_version, "at_samples": e.at_samples,
        "episodes": e.episodes, "success_rate": e.success_rate, "mean_gate_error": finite(e.mean_gate_error),
        "mean_lap_time": finite(e.mean_lap_time), "mean_return": e.mean_return, "lap_rate": e.lap_rate,
    })
}
