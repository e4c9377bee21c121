//! The distributed service as real processes on loopback: `bootfly train` with 2 actors meets the
//! budget exactly and leaves a readable MCAP file; an actor killed with SIGKILL mid-run does not
//! change the count; a learner killed and restarted resumes from its checkpoint; bad configs and
//! unsafe binds exit 64; a three-phase plan (teacher → DAgger → adaptive fine-tuning) runs to each
//! phase's budget with α from the coordinator's evaluations. Everything waits by polling with
//! deadlines.

mod support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use support::{
    BIN, Kill, accepted_in, log_of, poll, signal, spawn, start_coordinator, start_coordinator_on,
    start_learner, teacher_run_config, temp_dir, wait_exit,
};

/// 16 envs × 32 steps per update; actors bring 8 envs each; an evaluation every 2048 samples.
fn tiny_config(dir: &Path, total_steps: u64) -> PathBuf {
    teacher_run_config(dir, total_steps, 2048, "")
}

#[test]
fn train_with_two_actors_meets_the_budget_exactly_and_writes_mcap() {
    let dir = temp_dir("train");
    let cfg = tiny_config(&dir, 4096);
    let text = std::fs::read_to_string(&cfg).unwrap().replace("[plan]\n", "[plan]\neval_camera_every = 40\n");
    std::fs::write(&cfg, text).unwrap();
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
        // Every process of the run, and `train`'s own status poll, then need the token.
        .env("BOOTFLY_TOKEN", "train-test-token")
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
    assert!(text.contains(" actors  "), "no progress line from the status poll:\n{text}");

    // The MCAP file reads back with its channels and schemas.
    let bytes = std::fs::read(run.join("run.mcap")).unwrap();
    let mut topics = std::collections::BTreeMap::new();
    let (mut scene_ids, mut tf_frames) =
        (std::collections::BTreeSet::new(), std::collections::BTreeSet::new());
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().map(|s| (s.name.clone(), s.encoding.clone())).unwrap();
        assert_eq!(m.channel.message_encoding, "json");
        let v: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON message");
        match m.channel.topic.as_str() {
            "/eval/scene" => {
                for e in v["entities"].as_array().unwrap() {
                    scene_ids.insert(e["id"].as_str().unwrap().to_string());
                }
            }
            "/eval/tf" => {
                assert_eq!(v["parent_frame_id"], "world");
                tf_frames.insert(v["child_frame_id"].as_str().unwrap().to_string());
            }
            "/eval/camera" => {
                assert_eq!(v["format"], "png");
                assert!(v["data"].as_str().is_some_and(|d| d.len() > 100), "a base64 PNG");
            }
            _ => {}
        }
        topics.insert(m.channel.topic.clone(), schema);
    }
    // The track's gates, and per recorded evaluation trial a path and a moving drone frame.
    assert!(scene_ids.contains("gate_0"), "{scene_ids:?}");
    let paths: Vec<&String> = scene_ids.iter().filter(|id| id.starts_with("path_")).collect();
    assert!(!paths.is_empty(), "{scene_ids:?}");
    for p in paths {
        assert!(tf_frames.contains(p.trim_start_matches("path_")), "{p} has no transforms: {tf_frames:?}");
    }
    let want = [
        ("/config", "bootfly.RunConfig"),
        ("/status", "bootfly.RunStatus"),
        ("/eval", "bootfly.Evaluation"),
        ("losses/value_loss", "bootfly.Scalar"),
        ("losses/policy_loss", "bootfly.Scalar"),
        ("charts/SPS", "bootfly.Scalar"),
        ("perf/update_s", "bootfly.Scalar"),
        ("/eval/scene", "foxglove.SceneUpdate"),
        ("/eval/tf", "foxglove.FrameTransform"),
        ("/eval/camera", "foxglove.CompressedImage"),
        ("/eval/camera/corners", "foxglove.ImageAnnotations"),
    ];
    for (topic, schema) in want {
        let got = topics.get(topic).unwrap_or_else(|| panic!("no {topic} in {:?}", topics.keys()));
        assert_eq!(got, &(schema.to_string(), "jsonschema".to_string()), "{topic}");
    }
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

/// SIGINT mid-phase: the learner stops serving and exits, its checkpoints kept; in a plan's last
/// phase too, where it used to wait forever for its training thread, which waited for batches
/// nobody could send any more. Started again, it resumes the phase where its checkpoint is.
#[test]
fn a_learner_interrupted_mid_phase_exits_and_resumes_from_its_checkpoint() {
    let dir = temp_dir("interrupt-learner");
    let budget = 16 * 32 * 48;
    let cfg = three_phase_config(&dir);
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("[rl]\ntotal_steps = 2048", &format!("[rl]\ntotal_steps = {budget}"));
    std::fs::write(&cfg, text).unwrap();
    let (mut learner, laddr) = start_learner(&dir, &cfg, "127.0.0.1:0");
    let (coord, caddr) = start_coordinator(&dir, &cfg, &laddr);
    let mut kids = Kill(vec![coord]);
    for i in 0..2 {
        kids.0.push(spawn(&["actor", "--coordinator", &caddr], &dir.join(format!("actor-{i}.log"))));
    }
    let rl = dir.join("learner/rl");
    poll(Duration::from_secs(120), "fine-tuning under way", || accepted_in(&rl).filter(|&a| a > 0));
    signal(learner.id(), "INT");
    let status = wait_exit(&mut learner, Duration::from_secs(60), "the interrupted learner to exit");
    let log = log_of(&dir.join("learner.log"));
    assert!(!status.success(), "{log}");
    assert!(log.contains("stopped before the plan was done"), "{log}");
    let kept = accepted_in(&rl).unwrap();
    assert!(kept > 0 && kept < budget, "{kept}");

    // Restarted on the same port, it reloads its finished phases and resumes the fine-tuning; the
    // actors stay in the RL phase throughout (they used to be sent back to the teacher's and the
    // imitation's phases as the learner passed through them).
    let (learner2, _) = start_learner(&dir, &cfg, &laddr);
    kids.0.push(learner2);
    let mut coord = kids.0.remove(0);
    let status = wait_exit(&mut coord, Duration::from_secs(300), "the coordinator to finish");
    let log = strip_ansi(&log_of(&dir.join("coordinator.log")));
    assert!(status.success(), "{log}");
    assert!(log.contains(&format!("run finished: {0}/{0} samples", 2048 + 2048 + budget)), "{log}");
    let moves: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("actors reassigned"))
        .filter_map(|l| l.split("phase=\"").nth(1)?.split('"').next())
        .collect();
    assert_eq!(moves, ["il", "rl"], "{log}");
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
    // The auxiliary imitation loss needs the privileged state the wire does not carry.
    let shipped = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/quick-3phase.toml"));
    let text = shipped.unwrap().replace("[il]\n", "[il]\naux_weight = 0.5\n");
    let cfg = dir.join("aux.toml");
    std::fs::write(&cfg, text).unwrap();
    let out = Command::new(BIN).args(["train", "--config", cfg.to_str().unwrap()]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(64), "{stderr}");
    assert!(stderr.contains("il.aux_weight"), "{stderr}");
    // Observation error in the env the student phases share would corrupt labels and the critic.
    let shipped = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/quick-3phase.toml"));
    let cfg = dir.join("obs-noise.toml");
    std::fs::write(&cfg, shipped.unwrap() + "\n[teacher.env.obs_noise]\nposition = 0.1\n").unwrap();
    let out = Command::new(BIN).args(["train", "--config", cfg.to_str().unwrap()]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(64), "{stderr}");
    assert!(stderr.contains("teacher.env.obs_noise"), "{stderr}");
    // A track that is neither builtin nor a readable file is refused before anything starts.
    for track in ["nowhere", "missing-track.toml"] {
        let cfg = tiny_config(&dir, 4096);
        let text = std::fs::read_to_string(&cfg)
            .unwrap()
            .replace("track = \"kidney\"", &format!("track = {track:?}"));
        std::fs::write(&cfg, text).unwrap();
        let out = Command::new(BIN).args(["train", "--config", cfg.to_str().unwrap()]).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(64), "{track}: {stderr}");
        assert!(stderr.contains("key `teacher.env.track`"), "{track}: {stderr}");
    }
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

/// A tiny teacher → DAgger → ours plan of the default corner student, 2048 samples per phase:
/// the point is the plumbing, not the skill.
/// `bootfly train --config cfg --actors 2` into `run`, which must succeed within `secs`: its
/// stdout + stderr and the coordinator's log.
fn train_with_two_actors(cfg: &Path, run: &Path, secs: u64) -> (String, String) {
    let args =
        ["train", "--config", cfg.to_str().unwrap(), "--actors", "2", "--run-dir", run.to_str().unwrap()];
    let mut c = Command::new(BIN).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let status = wait_exit(&mut c, Duration::from_secs(secs), "bootfly train");
    let out = c.wait_with_output().unwrap();
    let text = format!("{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let log = strip_ansi(&log_of(&run.join("coordinator.log")));
    assert!(status.success(), "{text}\n{log}");
    (text, log)
}

fn three_phase_config(dir: &Path) -> PathBuf {
    let cfg = tiny_config(dir, 2048);
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("[plan]\n", "[plan]\nil = \"dagger\"\nrl = \"ours\"\n")
        .replace("[service]\n", "[service]\nil_rollout_steps = 32\n")
        + "
[il]
total_steps = 2048
num_envs = 16
rounds = 2
epochs = 1.0
batch_size = 256
norm_samples = 512
[il.eval]
trials = 0
[rl]
total_steps = 2048
num_envs = 16
rollout_steps = 32
[rl.adaptive]
interval = 1
[rl.eval]
trials = 2
max_laps = 1
max_steps = 120
[rl.select]
trials = 2
max_laps = 1
max_steps = 120
";
    std::fs::write(&cfg, text).unwrap();
    cfg
}

#[test]
fn a_three_phase_plan_meets_every_budget_with_alpha_from_the_coordinator() {
    let dir = temp_dir("three-phase");
    let cfg = three_phase_config(&dir);
    // Periodic evaluations within every phase, a DAgger round's (1024 samples) included.
    let every = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("eval_every_samples = 2048", "eval_every_samples = 512");
    std::fs::write(&cfg, every).unwrap();
    let run = dir.join("run");
    let (text, log) = train_with_two_actors(&cfg, &run, 240);

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    let phases: Vec<(String, String, u64, u64)> = summary["phases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let s = |k: &str| p[k].as_str().unwrap().to_string();
            (
                s("phase"),
                s("algorithm"),
                p["accepted_samples"].as_u64().unwrap(),
                p["budget_samples"].as_u64().unwrap(),
            )
        })
        .collect();
    let want = [("teacher", "ppo", 2048), ("il", "dagger", 2048), ("rl", "ours", 2048)];
    assert_eq!(phases.len(), 3, "{summary}");
    for ((phase, algo, accepted, budget), (wp, wa, wb)) in phases.iter().zip(want) {
        assert_eq!((phase.as_str(), algo.as_str(), *budget), (wp, wa, wb), "{summary}");
        assert_eq!(accepted, budget, "{phase}: {summary}");
    }
    for f in ["learner/policy.bin", "learner/il/student.bin", "learner/rl/policy.bin"] {
        assert!(run.join(f).is_file(), "no {f}");
    }
    // Each phase ends with the coordinator's evaluation, and Algorithm 1's α comes from it.
    for phase in ["teacher", "il", "rl"] {
        assert!(log.contains(&format!("phase done phase=\"{phase}\"")), "{log}");
    }
    assert!(log.contains("sent alpha"), "{log}");
    assert!(log.contains("run finished: 6144/6144 samples"), "{log}");

    // The coordinator keeps the fine-tuning phase's best-evaluated policy: ranked on `rl.select`,
    // which it runs beside every RL evaluation (r_init's of the DAgger student included) and logs
    // on /eval/select; the first of the highest returns.
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("coordinator.json")).unwrap()).unwrap();
    let rl_evals = state["evals"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["phase"] == proto::v1::Phase::Rl as i32)
        .count();
    // Evaluations sit where their policy was trained, whenever the coordinator polled: PPO
    // versions advance one per batch of 16 envs × 32 steps from the phase's first (the
    // teacher's 0, r_init's for Ours), DAgger's one per round of 1024 samples after the
    // teacher's last, and each phase's last evaluation is at its whole budget.
    let evals = state["evals"].as_array().unwrap();
    let of = |phase: proto::v1::Phase| -> Vec<(u64, u64)> {
        let here = evals.iter().filter(|e| e["phase"] == phase as i32);
        here.map(|e| (e["policy_version"].as_u64().unwrap(), e["at_samples"].as_u64().unwrap())).collect()
    };
    let (teacher, il, rl) =
        (of(proto::v1::Phase::Teacher), of(proto::v1::Phase::Il), of(proto::v1::Phase::Rl));
    for (phase, e) in [("teacher", &teacher), ("il", &il), ("rl", &rl)] {
        assert_eq!(e.last().map(|e| e.1), Some(2048), "{phase}: {state}");
    }
    assert!(teacher.iter().all(|&(v, at)| at == v * 512), "{teacher:?}");
    let t = teacher.last().unwrap().0;
    assert!(il.iter().all(|&(v, at)| at == (v - t - 1) * 1024), "{il:?} after the teacher's v{t}");
    // A round's student is evaluated once, however many periods its round spans (the phase's
    // final evaluation may repeat a periodic one of the final student).
    let periodic = &il[..il.len() - 1];
    assert!(periodic.windows(2).all(|w| w[0].0 < w[1].0), "{il:?}");
    let r_init = rl[0];
    assert_eq!(r_init.1, 0, "{rl:?}");
    assert!(rl.iter().all(|&(v, at)| at == (v - r_init.0) * 512), "{rl:?}");
    let bytes = std::fs::read(run.join("run.mcap")).unwrap();
    let selections: Vec<serde_json::Value> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .filter_map(Result::ok)
        .filter(|m| m.channel.topic == "/eval/select")
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    assert!(selections.len() >= 2, "r_init, α and the phase's end: {selections:?}");
    assert_eq!(selections.len(), rl_evals, "{selections:?} vs {state}");
    let want = selections.iter().fold(&selections[0], |b, e| {
        if e["mean_return"].as_f64() > b["mean_return"].as_f64() { e } else { b }
    });
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("rl/best.json")).unwrap()).unwrap();
    assert_eq!(best["iteration"], want["policy_version"], "{best} vs {want}");
    assert_eq!(best["env_steps"], want["at_samples"], "{best} vs {want}");
    assert_eq!(best["mean_return"], want["mean_return"], "{best} vs {want}");
    assert_eq!(summary["best_rl"], best, "{summary}");
    let weights = std::fs::read(run.join("rl/best_policy.bin")).unwrap();
    let device = policy::burn::tensor::Device::flex();
    assert!(policy::Policy::from_bytes(&weights, &device).is_ok(), "rl/best_policy.bin does not load");
    assert!(text.contains("best fine-tuning evaluation: policy v"), "{text}");
}

/// A plan on a track file: the learner and the coordinator read the file, and the actors (which
/// never see it) fly its gates from the config in their assignment. The file is a renamed
/// Figure 8 (6 gates; the default plan's Kidney has 7), so the evaluations' scene shows which.
#[test]
fn a_plan_on_a_track_file_flies_that_track_in_every_process() {
    let dir = temp_dir("track-file-plan");
    let eight = std::fs::read_to_string("configs/tracks/figure8.toml").unwrap();
    let renamed = eight.replacen("name = \"figure8\"", "name = \"my-eight\"", 1);
    assert_ne!(renamed, eight, "the shipped file names its track");
    let track = dir.join("my-eight.toml");
    std::fs::write(&track, renamed).unwrap();
    let cfg = three_phase_config(&dir);
    let text = std::fs::read_to_string(&cfg).unwrap();
    let on_file = text.replacen("track = \"kidney\"", &format!("track = {:?}", track.to_str().unwrap()), 1);
    assert_ne!(on_file, text);
    std::fs::write(&cfg, on_file).unwrap();
    let run = dir.join("run");
    let (_, log) = train_with_two_actors(&cfg, &run, 240);
    assert!(log.contains("run finished: 6144/6144 samples"), "{log}");
    let bytes = std::fs::read(run.join("run.mcap")).unwrap();
    let mut gates = std::collections::BTreeSet::new();
    for m in mcap::MessageStream::new(&bytes).unwrap().filter_map(Result::ok) {
        if m.channel.topic == "/eval/scene" {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            for e in v["entities"].as_array().unwrap() {
                let id = e["id"].as_str().unwrap();
                if id.starts_with("gate_") {
                    gates.insert(id.to_string());
                }
            }
        }
    }
    let want: std::collections::BTreeSet<String> = (0..6).map(|i| format!("gate_{i}")).collect();
    assert_eq!(gates, want);
}

/// A pixel student across processes: the coordinator hands the encoder to the actors, which
/// render their envs, encode the frames and stream embeddings (not images) for DAgger and the
/// fine-tuning; the coordinator evaluates the student through the same encoder.
#[test]
fn a_pixel_plan_streams_embeddings_from_the_actors() {
    let dir = temp_dir("pixel-plan");
    let enc = dir.join("encoder.bin");
    let pre = Command::new(BIN)
        .args(["pretrain-encoder", "--frames", "32", "--heldout", "8", "--steps", "2", "--batch", "16"])
        .args(["--out", enc.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(pre.status.success(), "{}", String::from_utf8_lossy(&pre.stderr));
    #[derive(serde::Serialize)]
    struct Student {
        student: policy::ActorConfig,
    }
    let mut student = policy::ActorConfig::student_corners(32);
    if let policy::NetConfig::Tcn { tcn, .. } = &mut student.net {
        tcn.streams = vec![128];
    }
    let cfg = three_phase_config(&dir);
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("[plan]\n", &format!("[plan]\nencoder = {:?}\n", enc.to_str().unwrap()))
        + &toml::to_string(&Student { student }).unwrap();
    std::fs::write(&cfg, text).unwrap();
    let run = dir.join("run");
    let (_, log) = train_with_two_actors(&cfg, &run, 300);
    assert!(log.contains("run finished: 6144/6144 samples"), "{log}");
    for phase in ["il", "rl"] {
        assert!(log.contains(&format!("phase done phase=\"{phase}\"")), "{log}");
    }
    let device = policy::burn::tensor::Device::flex();
    for f in ["learner/il/student.bin", "learner/rl/policy.bin"] {
        let p = policy::Policy::from_bytes(&std::fs::read(run.join(f)).unwrap(), &device).unwrap();
        assert_eq!(p.obs_dim(), 32 * 128, "{f}: H × embedding");
    }
}

/// The log without terminal colour codes (`ESC [ … m`).
fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            chars.by_ref().take_while(|&c| c != 'm').for_each(drop);
        } else {
            out.push(c);
        }
    }
    out
}

#[test]
fn a_restarted_coordinator_resumes_the_plan_where_the_learner_is() {
    let dir = temp_dir("restart-coordinator");
    let cfg = three_phase_config(&dir);
    // A longer last phase, so that the kill lands before the end.
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("[rl]\ntotal_steps = 2048", "[rl]\ntotal_steps = 8192");
    std::fs::write(&cfg, text).unwrap();
    let (learner, laddr) = start_learner(&dir, &cfg, "127.0.0.1:0");
    let (mut coord, caddr) = start_coordinator(&dir, &cfg, &laddr);
    let mut kids = Kill(vec![learner]);
    for i in 0..2 {
        kids.0.push(spawn(&["actor", "--coordinator", &caddr], &dir.join(format!("actor-{i}.log"))));
    }
    poll(Duration::from_secs(120), "the teacher phase to be evaluated and released", || {
        strip_ansi(&log_of(&dir.join("coordinator.log")))
            .contains("phase done phase=\"teacher\"")
            .then_some(())
    });
    coord.kill().unwrap(); // SIGKILL: no chance to write anything more
    coord.wait().unwrap();
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("coordinator.json")).unwrap()).unwrap();
    assert_eq!(state["restarts"], 0);
    assert!(!state["done"].as_array().unwrap().is_empty(), "{state}");

    let (mut coord2, _) = start_coordinator_on(&dir, &cfg, &laddr, &caddr, "coordinator-2.log");
    let status = wait_exit(&mut coord2, Duration::from_secs(240), "the restarted coordinator to finish");
    let log = strip_ansi(&log_of(&dir.join("coordinator-2.log")));
    assert!(status.success(), "{log}");
    assert!(log.contains("resuming the run"), "{log}");
    // Every phase's budget, counted by the learner, the teacher's included.
    assert!(log.contains("run finished: 12288/12288 samples"), "{log}");
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("coordinator.json")).unwrap()).unwrap();
    assert_eq!(state["restarts"], 1);
    assert_eq!(state["done"].as_array().unwrap().len(), 3, "{state}");
    // The first start's log is kept; the second start wrote its own segment, with the gates.
    assert!(dir.join("run.mcap").is_file());
    let bytes = std::fs::read(dir.join("run.1.mcap")).unwrap();
    let gates = mcap::MessageStream::new(&bytes).unwrap().filter_map(Result::ok).any(|m| {
        m.channel.topic == "/eval/scene"
            && serde_json::from_slice::<serde_json::Value>(&m.data).unwrap()["entities"][0]["id"] == "gate_0"
    });
    assert!(gates, "run.1.mcap has no gates on /eval/scene");
}

#[test]
fn train_runs_every_connection_over_tls_when_the_environment_says_so() {
    let dir = temp_dir("tls");
    let cfg = tiny_config(&dir, 2048);
    let run = dir.join("run");
    let tls = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tls");
    let out = Command::new(BIN)
        .args([
            "train",
            "--config",
            cfg.to_str().unwrap(),
            "--actors",
            "2",
            "--run-dir",
            run.to_str().unwrap(),
        ])
        .env("BOOTFLY_TLS_CERT", tls.join("server.cert.pem"))
        .env("BOOTFLY_TLS_KEY", tls.join("server.key.pem"))
        .env("BOOTFLY_TLS_CA", tls.join("server.cert.pem"))
        .output()
        .unwrap();
    let text = format!("{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let log = strip_ansi(&log_of(&run.join("coordinator.log")));
    assert!(out.status.success(), "{text}\n{log}");
    assert!(log.contains("run finished: 2048/2048 samples"), "{log}");
    for server in ["coordinator.log", "learner.log"] {
        let l = strip_ansi(&log_of(&run.join(server)));
        assert!(l.contains("gRPC server listening") && l.contains("tls=true"), "{server}: {l}");
    }
    // Half a TLS setting is a usage error naming what is missing.
    let half = Command::new(BIN)
        .args(["learner", "--config", cfg.to_str().unwrap()])
        .env("BOOTFLY_TLS_CERT", tls.join("server.cert.pem"))
        .env_remove("BOOTFLY_TLS_KEY")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&half.stderr);
    assert_eq!(half.status.code(), Some(64), "{stderr}");
    assert!(stderr.contains("BOOTFLY_TLS_KEY"), "{stderr}");
}
