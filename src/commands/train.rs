//! `bootfly train`: the whole service on one machine — the learner, the coordinator and N actor
//! processes (children of this binary) on loopback ports picked by the OS, with progress on
//! stdout and everything left in a run directory: `learner/` (config, checkpoint, policy.bin),
//! `run.mcap`, one log per process and `summary.json`.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use proto::v1::GetStatusRequest;
use proto::v1::status_service_client::StatusServiceClient;

use super::service_setup::{client_config, load_run_config, token};

#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct TrainArgs {
    #[command(subcommand)]
    pub target: Option<TrainTarget>,
    /// run config TOML (`[plan]`, `[service]`, `[learner]`, `[teacher]`, …)
    #[arg(long, required = true)]
    pub config: Option<PathBuf>,
    /// actor processes
    #[arg(long, default_value_t = 2)]
    pub actors: usize,
    /// run directory (default runs/<plan.name>-<unix time>)
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// seconds between progress lines
    #[arg(long, default_value_t = 2.0)]
    pub progress_every: f64,
}

#[derive(Subcommand, Debug)]
pub enum TrainTarget {
    /// Phase I only, in this process: PPO on the privileged state for one track.
    Teacher(super::train_teacher::TeacherArgs),
}

/// Children are killed when this drops (an error or Ctrl-C must not leave actors behind).
struct Children(Vec<(String, Child)>);

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn spawn(name: &str, args: &[&str], dir: &Path, envs: &[(&str, &str)]) -> anyhow::Result<Child> {
    let log = std::fs::File::create(dir.join(format!("{name}.log")))?;
    let mut cmd = Command::new(std::env::current_exe()?);
    cmd.args(args).stdin(Stdio::null()).stdout(log.try_clone()?).stderr(log);
    for (k, v) in envs {
        cmd.env(k, v);
    }
    cmd.spawn().with_context(|| format!("starting the {name}"))
}

/// Polls for the child's address file; fails if the child exits first.
fn wait_addr(path: &Path, child: &mut Child, what: &str, within: Duration) -> anyhow::Result<String> {
    let deadline = Instant::now() + within;
    loop {
        if let Ok(s) = std::fs::read_to_string(path) {
            return Ok(s.trim().to_string());
        }
        if let Some(status) = child.try_wait()? {
            bail!("the {what} exited ({status}) before listening; see its log");
        }
        if Instant::now() > deadline {
            bail!("the {what} did not start listening within {within:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub fn run(a: TrainArgs) -> anyhow::Result<()> {
    if let Some(TrainTarget::Teacher(t)) = a.target {
        return super::train_teacher::run(t);
    }
    let config_path = a.config.clone().expect("clap requires --config without a subcommand");
    let cfg = load_run_config(&config_path)?;
    if a.actors == 0 {
        return Err(crate::config_error::ConfigError::new("actors", "need at least one actor").into());
    }
    // The children read `BOOTFLY_TOKEN` from the environment they inherit; so does the status
    // poll below. A bad one is refused before anything starts.
    let token = token(None)?;
    let stamp = SystemTime::now().duration_since(UNIX_EPOCH)?.as_secs();
    let dir = a.run_dir.clone().unwrap_or_else(|| PathBuf::from(format!("runs/{}-{stamp}", cfg.plan.name)));
    std::fs::create_dir_all(&dir)?;
    // The children read the resolved config (a track file's gates in it), not the file again.
    let resolved = dir.join("run.toml");
    std::fs::write(&resolved, toml::to_string(&cfg)?)?;
    let config = resolved.to_str().context("run directory path is not UTF-8")?;
    let d = |p: &str| dir.join(p).to_string_lossy().into_owned();
    let started = Instant::now();
    let mut kids = Children(Vec::new());

    let (learner_addr_file, coord_addr_file) = (dir.join("learner.addr"), dir.join("coordinator.addr"));
    let _ = std::fs::remove_file(&learner_addr_file);
    let _ = std::fs::remove_file(&coord_addr_file);
    let learner_dir = d("learner");
    let laf = d("learner.addr");
    let mut learner = spawn(
        "learner",
        &[
            "learner",
            "--config",
            config,
            "--listen",
            "127.0.0.1:0",
            "--run-dir",
            &learner_dir,
            "--addr-file",
            &laf,
        ],
        &dir,
        &[("RAYON_NUM_THREADS", "1")],
    )?;
    let learner_addr = wait_addr(&learner_addr_file, &mut learner, "learner", Duration::from_secs(60))?;
    kids.0.push(("learner".into(), learner));
    let (run_dir, caf) = (d(""), d("coordinator.addr"));
    let mut coord = spawn(
        "coordinator",
        &[
            "coordinator",
            "--config",
            config,
            "--learner",
            &learner_addr,
            "--listen",
            "127.0.0.1:0",
            "--run-dir",
            &run_dir,
            "--addr-file",
            &caf,
        ],
        &dir,
        &[],
    )?;
    let coord_addr = wait_addr(&coord_addr_file, &mut coord, "coordinator", Duration::from_secs(60))?;
    println!("learner {learner_addr}  coordinator {coord_addr}  run directory {}", dir.display());
    for i in 0..a.actors {
        let name = format!("actor-{i}");
        let c = spawn(
            &name,
            &["actor", "--coordinator", &coord_addr, "--name", &name],
            &dir,
            &[("RAYON_NUM_THREADS", "1")],
        )?;
        kids.0.push((name, c));
    }

    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let uri = format!("http://{coord_addr}");
    let ccfg = client_config()?;
    let mut last = None;
    let every = Duration::from_secs_f64(a.progress_every.max(0.1));
    let mut next_print = Instant::now();
    let code = loop {
        if let Some(status) = coord.try_wait()? {
            break status;
        }
        if let Some((_, l)) = kids.0.iter_mut().find(|(n, _)| n == "learner")
            && let Some(status) = l.try_wait()?
            && !status.success()
        {
            bail!("the learner exited ({status}); see {}", dir.join("learner.log").display());
        }
        if Instant::now() >= next_print {
            next_print += every;
            let s = rt.block_on(async {
                let ch = transport::client::connect(&uri, &ccfg, token.as_ref()).await.ok()?;
                StatusServiceClient::new(ch).get_status(ccfg.unary(GetStatusRequest {})).await.ok()
            });
            if let Some(s) = s.map(|r| r.into_inner()) {
                if let Some(p) = s.phases.iter().find(|p| p.phase == s.phase) {
                    let alpha = s.alpha.map(|a| format!("  alpha {a:.3}")).unwrap_or_default();
                    println!(
                        "[{:6.1}s] {} ({}) {}/{} samples  v{}  {} actors  {:.0} samples/s{alpha}",
                        started.elapsed().as_secs_f64(),
                        super::status::phase_name(s.phase()),
                        p.algorithm,
                        p.accepted_samples,
                        p.budget_samples,
                        s.policy_version,
                        s.actors.len(),
                        s.learner.as_ref().map_or(0.0, |l| l.samples_per_second)
                    );
                }
                last = Some(s);
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let wall = started.elapsed().as_secs_f64();
    if !code.success() {
        bail!("the coordinator exited ({code}); see {}", dir.join("coordinator.log").display());
    }
    // The learner exits on the coordinator's stop; actors on their STOP heartbeat.
    let deadline = Instant::now() + Duration::from_secs(10);
    for (_, c) in &mut kids.0 {
        while c.try_wait()?.is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    // Per phase, the learner's checkpointed counts (what it trained on).
    let read = |p: &str| -> serde_json::Value {
        let s = std::fs::read_to_string(dir.join(p)).unwrap_or_default();
        serde_json::from_str(&s).unwrap_or_default()
    };
    let mut phases = Vec::new();
    for p in cfg.phases() {
        let accepted = match p.phase() {
            proto::v1::Phase::Teacher => read("learner/checkpoint/service.json")["accepted"].as_u64(),
            proto::v1::Phase::Il => read("learner/il/checkpoint/state.json")["env_steps"].as_u64(),
            proto::v1::Phase::Rl => read("learner/rl/checkpoint/service.json")["accepted"].as_u64(),
            _ => None,
        };
        phases.push(serde_json::json!({
            "phase": super::status::phase_name(p.phase()), "algorithm": p.algorithm,
            "accepted_samples": accepted.unwrap_or(0), "budget_samples": p.budget_samples,
        }));
    }
    let accepted: u64 = phases.iter().map(|p| p["accepted_samples"].as_u64().unwrap_or(0)).sum();
    let budget: u64 = cfg.phases().iter().map(|p| p.budget_samples).sum();
    let learner_sps = last.as_ref().and_then(|s| s.learner.as_ref()).map_or(0.0, |l| l.samples_per_second);
    // The fine-tuning phase's best evaluation (by the coordinator, ranked on `rl.select` where it
    // runs, else on `rl.eval`); its policy is `rl/best_policy.bin`, the last one
    // `learner/rl/policy.bin`.
    let best_rl = learner::best::read(&coordinator::best_rl_dir(&dir));
    let summary = serde_json::json!({
        "accepted_samples": accepted,
        "budget_samples": budget,
        "phases": phases,
        "actors": a.actors,
        "wall_s": wall,
        "samples_per_second_wall": accepted as f64 / wall.max(1e-9),
        "learner_samples_per_second": learner_sps,
        "best_rl": best_rl,
    });
    std::fs::write(dir.join("summary.json"), serde_json::to_vec_pretty(&summary)?)?;
    println!(
        "done: {accepted}/{budget} samples in {wall:.1} s ({:.0} samples/s end to end); run directory {}",
        accepted as f64 / wall.max(1e-9),
        dir.display()
    );
    if let Some(b) = &best_rl {
        println!(
            "best fine-tuning evaluation: policy v{} at {} samples, SR {:.1} %, return {:.2}: {}",
            b.iteration,
            b.env_steps,
            b.success_rate,
            b.mean_return,
            coordinator::best_rl_dir(&dir).join("best_policy.bin").display()
        );
    }
    if let Some(mut s) = last {
        // The last poll can predate the final update; the counts are the learner's checkpoints.
        for row in &mut s.phases {
            let name = super::status::phase_name(row.phase());
            if let Some(p) = phases.iter().find(|p| p["phase"] == name) {
                row.accepted_samples = p["accepted_samples"].as_u64().unwrap_or(row.accepted_samples);
            }
        }
        print!("{}", super::status::render(&s));
    }
    Ok(())
}
