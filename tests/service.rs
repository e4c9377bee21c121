//! The distributed service as real processes on loopback: `bootfly train` with 2 actors meets the
//! budget exactly and leaves a readable MCAP file; an actor killed with SIGKILL mid-run does not
//! change the count; a learner killed and restarted resumes from its checkpoint; bad configs and
//! unsafe binds exit 64. Everything waits by polling with deadlines.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_bootfly");

/// 16 envs × 32 steps per update; actors bring 8 envs each.
fn tiny_config(dir: &Path, total_steps: u64) -> PathBuf {
    let text = format!(
        r#"
[plan]
name = "tiny"
eval_every_samples = 2048
[service]
actor_envs = 8
heartbeat_interval_ms = 100
lease_ms = 1000
poll_ms = 50
[learner]
checkpoint_every = 1
queue_batches = 2
[teacher]
num_envs = 16
rollout_steps = 32
total_steps = {total_steps}
[teacher.ppo]
epochs = 2
minibatches = 2
[teacher.env]
track = "kidney"
[teacher.eval]
trials = 2
max_laps = 1
max_steps = 120
"#
    );
    let p = dir.join("tiny.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bootfly-svc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

struct Kill(Vec<Child>);

impl Drop for Kill {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn spawn(args: &[&str], log: &Path) -> Child {
    let f = std::fs::File::create(log).unwrap();
    Command::new(BIN)
        .args(args)
        .stdin(Stdio::null())
        .stdout(f.try_clone().unwrap())
        .stderr(f)
        .spawn()
        .unwrap()
}

/// Polls `f` until it returns Some or `within` passes.
fn poll<T>(within: Duration, what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + within;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out after {within:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn wait_exit(c: &mut Child, within: Duration, what: &str) -> std::process::ExitStatus {
    poll(within, what, || c.try_wait().unwrap())
}

fn accepted_in(learner_dir: &Path) -> Option<u64> {
    let s = std::fs::read_to_string(learner_dir.join("checkpoint/service.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&s).ok()?;
    v["accepted"].as_u64()
}

fn log_of(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

#[test]
fn train_with_two_actors_meets_the_budget_exactly_and_writes_mcap() {
    let dir = temp_dir("train");
    let cfg = tiny_config(&dir, 4096);
    let run = dir.join("run");
    let mut c = Command::new(BIN)
        .args([
            "train",
            "--config",
            cfg.to_str().unwrap(),
            "--actors",
            "2",
            "--run-dir",
            run.to_str().unwrap(),
        ])
        .args(["--progress-every", "0.5"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let status = wait_exit(&mut c, Duration::from_secs(120), "bootfly train");
    let out: Output = c.wait_with_output().unwrap();
    let text = format!("{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(status.success(), "{text}\n{}", log_of(&run.join("coordinator.log")));
    assert_eq!(accepted_in(&run.join("learner")), Some(4096), "{text}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["accepted_samples"], 4096);
    assert!(run.join("learner/policy.bin").exists());
    assert!(log_of(&run.join("coordinator.log")).contains("run finished: 4096/4096 samples"));

    // The MCAP file reads back with its channels and schemas.
    let bytes = std::fs::read(run.join("run.mcap")).unwrap();
    let mut topics = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().map(|s| (s.name.clone(), s.encoding.clone())).unwrap();
        assert_eq!(m.channel.message_encoding, "json");
        let _: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON message");
        topics.insert(m.channel.topic.clone(), schema);
    }
    let want = [
        ("/config", "bootfly.RunConfig"),
        ("/status", "bootfly.RunStatus"),
        ("/eval", "bootfly.Evaluation"),
        ("losses/value_loss", "bootfly.Scalar"),
        ("losses/policy_loss", "bootfly.Scalar"),
        ("charts/SPS", "bootfly.Scalar"),
        ("perf/update_s", "bootfly.Scalar"),
    ];
    for (topic, schema) in want {
        let got = topics.get(topic).unwrap_or_else(|| panic!("no {topic} in {:?}", topics.keys()));
        assert_eq!(got, &(schema.to_string(), "jsonschema".to_string()), "{topic}");
    }
}

fn start_coordinator(dir: &Path, cfg: &Path, learner: &str) -> (Child, String) {
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let caddr = dir.join("coordinator.addr");
    let c = spawn(
        &[
            "coordinator",
            "--config",
            &s(cfg),
            "--learner",
            learner,
            "--listen",
            "127.0.0.1:0",
            "--run-dir",
            &s(dir),
            "--addr-file",
            &s(&caddr),
        ],
        &dir.join("coordinator.log"),
    );
    let addr = poll(Duration::from_secs(30), "coordinator address", || std::fs::read_to_string(&caddr).ok());
    (c, addr)
}

fn start_learner(dir: &Path, cfg: &Path, listen: &str) -> (Child, String) {
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let laddr = dir.join("learner.addr");
    let _ = std::fs::remove_file(&laddr);
    let c = spawn(
        &[
            "learner",
            "--config",
            &s(cfg),
            "--listen",
            listen,
            "--run-dir",
            &s(&dir.join("learner")),
            "--addr-file",
            &s(&laddr),
        ],
        &dir.join(format!("learner-{}.log", listen.replace(':', "_"))),
    );
    let addr = poll(Duration::from_secs(30), "learner address", || std::fs::read_to_string(&laddr).ok());
    (c, addr)
}

#[test]
fn an_actor_killed_mid_run_does_not_change_the_budget() {
    let dir = temp_dir("kill-actor");
    let budget = 16 * 32 * 48;
    let cfg = tiny_config(&dir, budget);
    let (learner, laddr) = start_learner(&dir, &cfg, "127.0.0.1:0");
    let (mut coord, caddr) = start_coordinator(&dir, &cfg, &laddr);
    let mut kids = Kill(vec![learner]);
    let mut a0 = spawn(&["actor", "--coordinator", &caddr], &dir.join("actor-0.log"));
    kids.0.push(spawn(&["actor", "--coordinator", &caddr], &dir.join("actor-1.log")));
    poll(Duration::from_secs(60), "training under way", || {
        accepted_in(&dir.join("learner")).filter(|&a| a > 0)
    });
    a0.kill().unwrap(); // SIGKILL
    a0.wait().unwrap();
    let mid = accepted_in(&dir.join("learner")).unwrap();
    let status = wait_exit(&mut coord, Duration::from_secs(120), "the coordinator to finish");
    let log = log_of(&dir.join("coordinator.log"));
    assert!(status.success(), "{log}");
    assert!(mid < budget, "the kill came too late to test anything ({mid})");
    assert!(log.contains(&format!("run finished: {budget}/{budget} samples")), "{log}");
    assert_eq!(accepted_in(&dir.join("learner")), Some(budget));
}

#[test]
fn a_restarted_learner_resumes_from_its_checkpoint() {
    let dir = temp_dir("restart-learner");
    let budget = 16 * 32 * 48;
    let cfg = tiny_config(&dir, budget);
    let (mut learner, laddr) = start_learner(&dir, &cfg, "127.0.0.1:0");
    let (mut coord, caddr) = start_coordinator(&dir, &cfg, &laddr);
    let mut kids = Kill(vec![]);
    kids.0.push(spawn(&["actor", "--coordinator", &caddr], &dir.join("actor-0.log")));
    kids.0.push(spawn(&["actor", "--coordinator", &caddr], &dir.join("actor-1.log")));
    poll(Duration::from_secs(60), "training under way", || {
        accepted_in(&dir.join("learner")).filter(|&a| a > 0)
    });
    learner.kill().unwrap();
    learner.wait().unwrap();
    let at_kill = accepted_in(&dir.join("learner")).unwrap();
    assert!(at_kill < budget, "the kill came too late to test anything ({at_kill})");
    // Same port, so the coordinator and the actors find it again.
    let (learner2, _) = start_learner(&dir, &cfg, &laddr);
    kids.0.push(learner2);
    let status = wait_exit(&mut coord, Duration::from_secs(120), "the coordinator to finish");
    let log = log_of(&dir.join("coordinator.log"));
    assert!(status.success(), "{log}");
    assert!(log.contains(&format!("run finished: {budget}/{budget} samples")), "{log}");
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("learner/checkpoint/service.json")).unwrap())
            .unwrap();
    assert_eq!(state["accepted"], budget);
    assert_eq!(state["restarts"], 1);
}

#[test]
fn a_malformed_run_config_exits_64_naming_the_key() {
    let dir = temp_dir("bad-config");
    let cfg = tiny_config(&dir, 4096);
    let text = std::fs::read_to_string(&cfg).unwrap().replace("num_envs = 16", "num_envs = \"many\"");
    std::fs::write(&cfg, text).unwrap();
    for cmd in ["train", "learner"] {
        let out = Command::new(BIN).args([cmd, "--config", cfg.to_str().unwrap()]).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(64), "{cmd}: {stderr}");
        assert!(stderr.contains("teacher.num_envs"), "{cmd}: {stderr}");
    }
    let cfg = tiny_config(&dir, 1000); // not a multiple of num_envs = 16
    let out = Command::new(BIN).args(["train", "--config", cfg.to_str().unwrap()]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(64), "{stderr}");
    assert!(stderr.contains("teacher.total_steps"), "{stderr}");
}

#[test]
fn a_non_loopback_bind_without_a_token_is_refused() {
    let dir = temp_dir("bind");
    let cfg = tiny_config(&dir, 4096);
    let out = Command::new(BIN)
        .args(["learner", "--config", cfg.to_str().unwrap(), "--listen", "0.0.0.0:0"])
        .env_remove("BOOTFLY_TOKEN")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(64), "{stderr}");
    assert!(stderr.contains("listen") && stderr.contains("token"), "{stderr}");
}
