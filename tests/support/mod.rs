//! What the process tests share: temp dirs, spawning `bootfly` subcommands with their output in a
//! log file, polling with a deadline (no test sleeps for a condition), children that die with
//! the test, and a look at a process's TCP connections in `/proc` (Linux).

// Each test crate that includes this module uses a different subset of it.
#![allow(dead_code)]

use std::collections::HashSet;

use learner::pipeline::{Method, PipelineConfig};
use policy::NetConfig;
use sim::EvalConfig;
use std::ops::Deref;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

pub const BIN: &str = env!("CARGO_BIN_EXE_bootfly");

/// A fresh directory for one test (the pid keeps concurrent `cargo test` runs apart).
pub fn temp_dir(name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("bootfly-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// A test's [`temp_dir`], removed when the test passes; kept when it fails, for its logs.
pub struct Scratch(PathBuf);

impl Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Children killed (and reaped) when the test ends, also when it fails.
pub struct Kill(pub Vec<Child>);

impl Drop for Kill {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// `bootfly ARGS` with stdout and stderr in `log`.
pub fn spawn(args: &[&str], log: &Path) -> Child {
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
pub fn poll<T>(within: Duration, what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + within;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out after {within:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub fn wait_exit(c: &mut Child, within: Duration, what: &str) -> ExitStatus {
    poll(within, what, || c.try_wait().unwrap())
}

pub fn log_of(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

/// The learner's accepted count from its checkpoint (written every update).
pub fn accepted_in(learner_dir: &Path) -> Option<u64> {
    let s = std::fs::read_to_string(learner_dir.join("checkpoint/service.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&s).ok()?;
    v["accepted"].as_u64()
}

fn arg(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

/// `bootfly learner` on `listen` with its state in `dir/learner`; returns it and its address.
pub fn start_learner(dir: &Path, cfg: &Path, listen: &str) -> (Child, String) {
    let laddr = dir.join("learner.addr");
    let _ = std::fs::remove_file(&laddr);
    let args = ["learner", "--config", &arg(cfg), "--listen", listen];
    let rest = ["--run-dir", &arg(&dir.join("learner")), "--addr-file", &arg(&laddr)];
    let c = spawn(&[&args[..], &rest[..]].concat(), &dir.join("learner.log"));
    let addr = poll(Duration::from_secs(30), "learner address", || std::fs::read_to_string(&laddr).ok());
    (c, addr)
}

/// `bootfly coordinator` for the learner at `learner`, run dir `dir`, on a free port.
pub fn start_coordinator(dir: &Path, cfg: &Path, learner: &str) -> (Child, String) {
    start_coordinator_on(dir, cfg, learner, "127.0.0.1:0", "coordinator.log")
}

/// [`start_coordinator`] listening on `listen` (a restart on the address the actors know), its
/// output in `dir/log`.
pub fn start_coordinator_on(
    dir: &Path,
    cfg: &Path,
    learner: &str,
    listen: &str,
    log: &str,
) -> (Child, String) {
    let caddr = dir.join("coordinator.addr");
    let _ = std::fs::remove_file(&caddr);
    let args = ["coordinator", "--config", &arg(cfg), "--learner", learner, "--listen", listen];
    let rest = ["--run-dir", &arg(dir), "--addr-file", &arg(&caddr)];
    let c = spawn(&[&args[..], &rest[..]].concat(), &dir.join(log));
    let addr = poll(Duration::from_secs(30), "coordinator address", || std::fs::read_to_string(&caddr).ok());
    (c, addr)
}

/// `bootfly status --addr ADDR` (stdout), or None while it fails.
pub fn status_text(coordinator: &str) -> Option<String> {
    let out = Command::new(BIN).args(["status", "--addr", coordinator]).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Sends `sig` (`STOP`, `CONT`, ...) with kill(1): the tests need no libc binding for it.
pub fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill").args([&format!("-{sig}"), &pid.to_string()]).status().unwrap();
    assert!(ok.success(), "kill -{sig} {pid}");
}

/// A child stopped with SIGSTOP: continued and killed when the test ends, however it ends.
pub struct Stopped(pub Child);

impl Stopped {
    pub fn stop(child: Child) -> Self {
        signal(child.id(), "STOP");
        Self(child)
    }
}

impl Drop for Stopped {
    fn drop(&mut self) {
        let _ = Command::new("kill").args(["-CONT", &self.0.id().to_string()]).status();
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// TCP_ESTABLISHED in `/proc/net/tcp` (include/net/tcp_states.h).
pub const TCP_ESTABLISHED: u8 = 0x01;

/// `pid`'s TCP sockets as (local port, remote port, state): the process's socket inodes from
/// `/proc/PID/fd`, looked up in `/proc/net/tcp{,6}`. Works on a stopped process, whose sockets
/// the kernel keeps. A socket the process has closed is not listed (an orphan has no inode).
pub fn tcp_sockets(pid: u32) -> Vec<(u16, u16, u8)> {
    let Ok(fds) = std::fs::read_dir(format!("/proc/{pid}/fd")) else { return Vec::new() };
    let inodes: HashSet<String> = fds
        .flatten()
        .filter_map(|e| std::fs::read_link(e.path()).ok())
        .filter_map(|l| {
            let l = l.to_string_lossy().into_owned();
            Some(l.strip_prefix("socket:[")?.strip_suffix(']')?.to_string())
        })
        .collect();
    let port = |addr: &str| addr.rsplit(':').next().and_then(|p| u16::from_str_radix(p, 16).ok());
    let mut out = Vec::new();
    for table in ["/proc/net/tcp", "/proc/net/tcp6"] {
        for line in std::fs::read_to_string(table).unwrap_or_default().lines().skip(1) {
            // sl local_address rem_address st tx:rx tr:when retrnsmt uid timeout inode ...
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() < 10 || !inodes.contains(f[9]) {
                continue;
            }
            if let (Some(local), Some(remote)) = (port(f[1]), port(f[2])) {
                out.push((local, remote, u8::from_str_radix(f[3], 16).unwrap_or(0)));
            }
        }
    }
    out
}

/// The port of a `host:port` address.
pub fn port_of(addr: &str) -> u16 {
    addr.trim().rsplit(':').next().and_then(|p| p.parse().ok()).expect("host:port")
}

/// `bootfly ARGS`, waited for.
pub fn bootfly(args: &[&str]) -> std::process::Output {
    Command::new(BIN).args(args).output().expect("run bootfly")
}

/// The pipeline's quick preset shrunk to seconds: H = 4, a tiny student, a few hundred steps per
/// phase (160 IL, 512 RL), 2-3 trial evaluations.
pub fn tiny_pipeline_config() -> PipelineConfig {
    let mut c = PipelineConfig::quick(Method::Ours, "splits");
    c.set_history(4);
    if let NetConfig::Tcn { tcn, hidden, .. } = &mut c.student.net {
        tcn.channels = 8;
        tcn.embed = 16;
        *hidden = vec![32];
    }
    let t = &mut c.teacher.train;
    (t.num_envs, t.rollout_steps, t.total_steps) = (8, 16, 8 * 16 * 2);
    (t.ppo.epochs, t.ppo.minibatches) = (1, 2);
    (c.il.total_steps, c.il.num_envs, c.il.rounds, c.il.batch_size, c.il.epochs) = (160, 8, 2, 32, 1.0);
    let small = EvalConfig { trials: 2, max_steps: 40, ..EvalConfig::default() };
    c.il.eval = small;
    (c.rl.total_steps, c.rl.num_envs, c.rl.rollout_steps) = (8 * 16 * 4, 8, 16);
    (c.rl.ppo.epochs, c.rl.ppo.minibatches, c.rl.adaptive.interval, c.rl.checkpoint_every) = (1, 2, 2, 2);
    c.rl.eval = small;
    c.rl.select = EvalConfig { seed: c.rl.select.seed, ..small };
    c.eval = EvalConfig { trials: 3, max_steps: 60, ..EvalConfig::default() };
    c
}

/// A teacher-only run config: 16 envs × 32 steps per update on Kidney, actors bring 8 envs each;
/// `learner` is appended to the `[learner]` section.
pub fn teacher_run_config(dir: &Path, total_steps: u64, eval_every: u64, learner: &str) -> PathBuf {
    let text = format!(
        r#"
[plan]
name = "tiny"
eval_every_samples = {eval_every}
[service]
actor_envs = 8
heartbeat_interval_ms = 100
lease_ms = 1000
poll_ms = 50
[learner]
checkpoint_every = 1
queue_batches = 2
{learner}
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
