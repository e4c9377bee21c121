//! `bootfly status`: prints a run's status from the coordinator's StatusService.

use clap::Args;
use proto::v1::status_service_client::StatusServiceClient;
use proto::v1::{GetStatusRequest, RunStatus};

use super::service_setup::{client_config, token};

#[derive(Args, Debug)]
pub struct StatusArgs {
    /// coordinator address (host:port)
    #[arg(long)]
    pub addr: String,
    #[arg(long)]
    pub token: Option<String>,
}

pub use coordinator::phase_name;

/// The human-readable status block (also what `bootfly train` prints at the end).
pub fn render(s: &RunStatus) -> String {
    let mut out =
        format!("run {}  phase {}  policy v{}\n", s.run_id, phase_name(s.phase()), s.policy_version);
    for p in &s.phases {
        let mark = if p.phase == s.phase && !s.finished { " <" } else { "" };
        out += &format!(
            "  {} ({}): {}/{} samples{mark}\n",
            phase_name(p.phase()),
            p.algorithm,
            p.accepted_samples,
            p.budget_samples
        );
    }
    out += &format!("  LR_pi {:.2e}  LR_V {:.2e}  eps {:.3}", s.lr_actor, s.lr_critic, s.clip_epsilon);
    if let Some(a) = s.alpha {
        out += &format!("  alpha {a:.3}");
    }
    out += "\n";
    if let Some(l) = &s.learner {
        out += &format!("  learner: {:.0} samples/s, {} updates\n", l.samples_per_second, l.updates);
    }
    if let Some(e) = &s.last_evaluation {
        // NaN: nothing measured (no gate passed, no lap completed)
        let or_dash = |x: f64, digits: usize, unit: &str| {
            if x.is_finite() { format!("{x:.digits$} {unit}") } else { "-".into() }
        };
        out += &format!(
            "  last eval (v{} at {}): SR {:.1}%  ≥ 1 lap {:.1}%  MGE {}  LT {}  return {:.1}\n",
            e.policy_version,
            e.at_samples,
            e.success_rate,
            e.lap_rate,
            or_dash(e.mean_gate_error, 3, "m"),
            or_dash(e.mean_lap_time, 2, "s"),
            e.mean_return
        );
    }
    if let Some(i) = &s.ingest {
        let reasons: Vec<String> =
            i.rejections.iter().map(|r| format!("{:?} {}", r.reason(), r.batches)).collect();
        out += &format!(
            "  ingest: {} batches accepted; not trained on: [{}]\n",
            i.accepted_batches,
            reasons.join(", ")
        );
    }
    for a in &s.actors {
        out += &format!(
            "  actor {} {}: v{} {} samples {:.0}/s (heartbeat {} ms ago)\n",
            a.actor_id, a.name, a.policy_version, a.samples_sent, a.samples_per_second, a.heartbeat_age_ms
        );
    }
    if s.finished {
        out += "  finished\n";
    }
    out
}

pub fn run(a: StatusArgs) -> anyhow::Result<()> {
    let token = token(a.token.as_deref())?;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let s = rt.block_on(async {
        let uri = if a.addr.contains("://") { a.addr.clone() } else { format!("http://{}", a.addr) };
        let cfg = client_config()?;
        let ch = transport::client::connect(&uri, &cfg, token.as_ref()).await?;
        let s = StatusServiceClient::new(ch).get_status(cfg.unary(GetStatusRequest {})).await?;
        anyhow::Ok(s.into_inner())
    })?;
    print!("{}", render(&s));
    Ok(())
}
