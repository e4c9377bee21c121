//! The `bootfly` entry points run as real processes: `eval` prints the metrics table, `render` writes
//! PNG frames, and a bad config exits with code 64 naming the offending key.

use std::process::Command;

fn bootfly(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_bootfly")).args(args).output().expect("run bootfly")
}

#[test]
fn eval_prints_the_metrics_table() {
    let out =
        bootfly(&["eval", "--pilot", "scripted", "--track", "kidney", "--trials", "8", "--max-laps", "1"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let sr_line = stdout.lines().find(|l| l.starts_with("SR")).expect("an SR line");
    assert!(sr_line.contains("100.0%"), "{stdout}");
    assert!(stdout.lines().any(|l| l.starts_with("MGE [m]")), "{stdout}");
    // One lap per trial: the first lap holds every gate attempt, the later laps none.
    let cells = |prefix: &str| -> Vec<String> {
        let line = stdout.lines().find(|l| l.trim_start().starts_with(prefix)).expect(prefix);
        line.split_whitespace().filter(|c| c.contains(':')).map(str::to_string).collect()
    };
    let (all, first, later) = (cells("crashes by gate"), cells("on the first lap"), cells("on later laps"));
    assert_eq!(all.len(), first.len(), "{stdout}");
    assert_eq!(first, all, "{stdout}");
    assert!(all.iter().any(|c| !c.ends_with(":0/0")), "{stdout}");
    assert!(later.iter().all(|c| c.ends_with("/0")) && later.len() == all.len(), "{stdout}");
}

/// `--seeds` runs the protocol once per seed and pools the trials: the pooled report holds exactly
/// the trials of the single-seed runs, in seed order.
#[test]
fn eval_pools_the_trials_of_several_seeds() {
    let dir = std::env::temp_dir().join(format!("bootfly-eval-seeds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |seeds: (&str, &str), name: &str| -> serde_json::Value {
        let json = dir.join(name);
        let base = ["eval", "--track", "kidney", "--trials", "3", "--max-laps", "1", seeds.0, seeds.1];
        let out = bootfly(&[&base[..], &["--json", json.to_str().unwrap()]].concat());
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
        if seeds.0 == "--seeds" {
            assert_eq!(stdout.lines().filter(|l| l.starts_with("seed ")).count(), 2, "{stdout}");
        }
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
    };
    let pooled = run(("--seeds", "5,9"), "pooled.json");
    let (a, b) = (run(("--seed", "5"), "a.json"), run(("--seed", "9"), "b.json"));
    assert_eq!(pooled["trials"], 6);
    let episodes = |v: &serde_json::Value| v["episodes"].as_array().unwrap().clone();
    assert_eq!(episodes(&pooled), [episodes(&a), episodes(&b)].concat());
    assert_ne!(episodes(&a), episodes(&b), "the two seeds fly different starts");
    let both = bootfly(&["eval", "--seed", "5", "--seeds", "5,9", "--trials", "1"]);
    assert!(!both.status.success(), "--seed and --seeds together are refused");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The shipped robust SplitS teacher flies a lap through `--policy` (an MLP: the privileged state).
#[test]
fn eval_flies_a_trained_teacher() {
    let teacher = concat!(env!("CARGO_MANIFEST_DIR"), "/artifacts/teacher-splits-robust.bin");
    let out = bootfly(&["eval", "--policy", teacher, "--trials", "4", "--max-laps", "1"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("policy    "), "{stdout}");
    let sr_line = stdout.lines().find(|l| l.starts_with("SR")).expect("an SR line");
    assert!(sr_line.contains("100.0%"), "{stdout}");
    let missing = bootfly(&["eval", "--policy", "/nonexistent/policy.bin", "--trials", "1"]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/policy.bin"));
    // the teacher reads the true state: the shipped IMU model would not reach it, so it is refused
    let imu = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/env/imu-noise.toml");
    let out = bootfly(&["eval", "--policy", teacher, "--env-config", imu, "--trials", "1"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(64), "{stderr}");
    assert!(stderr.contains("env.imu_noise"), "{stderr}");
}

/// The shipped randomisation-tuned SplitS teacher flies the realistic mode, which it never trained
/// on; `--randomize` flies randomised vehicles and gates, and changes the flights.
#[test]
fn eval_flies_the_randomised_teacher_in_the_realistic_mode_and_on_randomised_vehicles() {
    let teacher = concat!(env!("CARGO_MANIFEST_DIR"), "/artifacts/teacher-splits-dr.bin");
    let args = ["eval", "--policy", teacher, "--trials", "4", "--max-laps", "1"];
    let run = |extra: &[&str]| {
        let out = bootfly(&[&args[..], extra].concat());
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
        stdout
    };
    let sr_100 = |out: &str| out.lines().any(|l| l.starts_with("SR") && l.contains("100.0%"));
    let realistic = run(&["--mode", "realistic"]);
    assert!(realistic.contains("mode      realistic, TWR 2.70\n") && sr_100(&realistic), "{realistic}");
    let randomized = run(&["--randomize"]);
    assert!(
        randomized.contains("mode      nominal, TWR 2.70, randomised vehicles and gates"),
        "{randomized}"
    );
    let mge = |out: &str| out.lines().find(|l| l.starts_with("MGE")).map(str::to_owned);
    let plain = run(&[]);
    assert!(mge(&randomized).is_some() && mge(&randomized) != mge(&plain), "{randomized}\n{plain}");
}

/// The shipped Figure 8 teacher fine-tuned in the realistic mode flies it (its predecessor,
/// `teacher-figure8.bin`, crashes there).
#[test]
fn eval_flies_the_realistic_figure8_teacher_in_the_realistic_mode() {
    let teacher = concat!(env!("CARGO_MANIFEST_DIR"), "/artifacts/teacher-figure8-realistic.bin");
    let args = ["eval", "--policy", teacher, "--track", "figure8", "--mode", "realistic", "--trials", "4"];
    let out = bootfly(&[&args[..], &["--max-laps", "1"]].concat());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.lines().any(|l| l.starts_with("SR") && l.contains("100.0%")), "{stdout}");
}

#[test]
fn malformed_track_file_exits_64_naming_the_key() {
    let dir = std::env::temp_dir().join(format!("bootfly-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/tracks/kidney.toml"))
        .unwrap()
        .replacen("yaw_deg = 170.4", "yaw_deg = \"north\"", 1);
    let path = dir.join("bad.toml");
    std::fs::write(&path, text).unwrap();
    let out = bootfly(&["eval", "--track", path.to_str().unwrap(), "--trials", "2"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(64), "{stderr}");
    assert!(stderr.contains("gates[1].yaw_deg"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unknown_builtin_track_exits_64() {
    let out = bootfly(&["eval", "--track", "monaco", "--trials", "2"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(64), "{stderr}");
    assert!(stderr.contains("track") && stderr.contains("splits"), "{stderr}");
}

#[test]
fn invalid_eval_option_exits_64() {
    let out = bootfly(&["eval", "--trials", "2", "--blackout", "1.5"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(64), "{stderr}");
    assert!(stderr.contains("blackout_prob"), "{stderr}");
}

#[test]
fn missing_init_policy_exits_64() {
    let out_dir = std::env::temp_dir().join(format!("bootfly-init-{}", std::process::id()));
    let out = bootfly(&[
        "train",
        "teacher",
        "--init-policy",
        "/nonexistent/teacher.bin",
        "--steps",
        "1000",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(64), "{stderr}");
    assert!(stderr.contains("init_policy") && stderr.contains("/nonexistent/teacher.bin"), "{stderr}");
    let _ = std::fs::remove_dir_all(&out_dir);
}

#[test]
fn render_writes_png_frames() {
    let dir = std::env::temp_dir().join(format!("bootfly-render-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = bootfly(&[
        "render",
        "--track",
        "figure8",
        "--out",
        dir.to_str().unwrap(),
        "--steps",
        "20",
        "--every",
        "10",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut names: Vec<String> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    names.sort();
    assert_eq!(names, ["frame_00000.png", "frame_00010.png", "frame_00020.png"]);
    let bytes = std::fs::read(dir.join("frame_00010.png")).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The run configs users are pointed at (README, deploy/) load and validate as they are.
#[test]
fn shipped_run_configs_load() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    for (name, phases) in [
        ("quick.toml", 1),
        ("quick-3phase.toml", 3),
        ("dagger-splits-1M.toml", 1),
        ("paper-splits-ours.toml", 2),
    ] {
        let text = std::fs::read_to_string(dir.join(name)).unwrap();
        let cfg = coordinator::RunConfig::from_toml(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(cfg.phases().len(), phases, "{name}");
    }
}

/// The shipped realistic-mode student recipe resolves to a gyro-free filter student trained in the
/// realistic mode, with the realistic aerodynamics in its filter, from the shipped teacher trained
/// there.
#[test]
fn the_realistic_student_config_imitates_the_realistic_teacher_in_the_realistic_mode() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/student-splits-realistic.toml");
    let out = bootfly(&["pipeline", "--config", path, "--print-config"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let cfg: learner::pipeline::PipelineConfig = toml::from_str(&text).unwrap();
    let realistic = sim::AeroModel::Realistic(sim::AeroCoeffs::default());
    assert_eq!((cfg.env.aero, cfg.filter.aero), (realistic, realistic));
    assert_eq!(cfg.filter.rates, sim::RateSource::Model);
    assert!(cfg.filter.fill_missing);
    assert_eq!(cfg.il.total_steps, 1_000_000);
    let teacher = cfg.teacher.path.unwrap();
    assert_eq!(teacher, std::path::Path::new("artifacts/teacher-splits-realistic.bin"));
    assert!(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(teacher).is_file());
}

/// The gRPC twin of the `paper` preset (`configs/paper-splits-ours.toml`) imitates and fine-tunes
/// with the preset's settings, so the two paths' numbers compare.
#[test]
fn the_distributed_paper_config_matches_the_paper_preset() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-splits-ours.toml");
    let run = coordinator::RunConfig::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap();
    let preset = learner::pipeline::PipelineConfig::paper(learner::pipeline::Method::Ours, "splits");
    assert_eq!(run.il, preset.il);
    assert_eq!(run.rl.init_log_std, preset.rl.init_log_std);
    assert_eq!(run.rl.adaptive, preset.rl.adaptive);
    assert_eq!((run.rl.eval, run.rl.select), (preset.rl.eval, preset.rl.select));
    assert_eq!(run.student, preset.student);
}

/// `bootfly train teacher` trains Phase I in-process into a run directory (on a builtin track or a
/// track file) and refuses a malformed teacher config with exit code 64 naming the key.
#[test]
fn train_teacher_writes_a_run_directory() {
    let dir = std::env::temp_dir().join(format!("bootfly-cli-teacher-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut cfg = learner::TeacherConfig::default();
    (cfg.num_envs, cfg.rollout_steps, cfg.eval_every, cfg.checkpoint_every) = (8, 16, 0, 1);
    (cfg.ppo.epochs, cfg.ppo.minibatches) = (1, 2);
    cfg.eval = sim::EvalConfig { trials: 2, max_steps: 40, ..sim::EvalConfig::default() };
    let path = dir.join("teacher.toml");
    std::fs::write(&path, toml::to_string_pretty(&cfg).unwrap()).unwrap();
    let run = dir.join("run");
    let (c, o) = (path.to_str().unwrap(), run.to_str().unwrap());
    let args = ["train", "teacher", "--track", "kidney", "--config", c, "--steps", "256", "--out", o];
    let out = bootfly(&args);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("final eval: SR"), "{stdout}");
    for f in ["config.toml", "metrics.jsonl", "policy.bin", "eval.json", "checkpoint"] {
        assert!(run.join(f).exists(), "{f} missing");
    }
    let saved: learner::TeacherConfig =
        toml::from_str(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
    assert_eq!((saved.env.track.as_str(), saved.total_steps), ("kidney", 256));

    let bad = dir.join("bad.toml");
    std::fs::write(&bad, std::fs::read_to_string(&path).unwrap().replace("[ppo]\n", "[ppo]\nepoks = 3\n"))
        .unwrap();
    let out = bootfly(&["train", "teacher", "--config", bad.to_str().unwrap(), "--out", o]);
    assert_eq!(out.status.code(), Some(64));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("`teacher.ppo.epoks`"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // a well-formed value the env refuses (a negative reward weight) is a config error too
    let text = std::fs::read_to_string(&path).unwrap();
    let negative = text.replace("gate_offset = 0.0", "gate_offset = -1.0");
    assert_ne!(negative, text, "the fixture must carry the reward table");
    std::fs::write(&bad, negative).unwrap();
    let out = bootfly(&["train", "teacher", "--config", bad.to_str().unwrap(), "--out", o]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(64), "{stderr}");
    assert!(stderr.contains("env.reward.gate_offset"), "{stderr}");
    // `bootfly train` without the subcommand still needs its run config.
    assert_eq!(bootfly(&["train"]).status.code(), Some(2));
    // on a track file, whose gates the saved config then carries
    let kidney = std::fs::read_to_string("configs/tracks/kidney.toml").unwrap();
    let track = dir.join("my-kidney.toml");
    std::fs::write(&track, kidney.replacen("name = \"kidney\"", "name = \"my-kidney\"", 1)).unwrap();
    let run = dir.join("run-file");
    let (t, o) = (track.to_str().unwrap(), run.to_str().unwrap());
    let out = bootfly(&["train", "teacher", "--track", t, "--config", c, "--steps", "256", "--out", o]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let saved: learner::TeacherConfig =
        toml::from_str(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
    assert_eq!(saved.env.track, "my-kidney");
    assert_eq!(saved.env.resolve_track().unwrap().gates, sim::Track::builtin("kidney").unwrap().gates);
    let _ = std::fs::remove_dir_all(&dir);
}
