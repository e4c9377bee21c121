//! `bootfly pipeline` end to end with a tiny config (seconds): a complete run directory and the
//! table on stdout, resume of a finished run, and bad configs exiting 64 with the offending key.

mod support;

use std::process::Command;

use support::{bootfly, temp_dir, tiny_pipeline_config};

fn tiny_toml() -> String {
    toml::to_string_pretty(&tiny_pipeline_config()).unwrap()
}

#[test]
fn pipeline_writes_a_run_directory_and_resumes_a_finished_run() {
    let dir = temp_dir("cli-pipe-run");
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, tiny_toml()).unwrap();
    let out_dir = dir.join("run");
    let (c, o) = (cfg.to_str().unwrap(), out_dir.to_str().unwrap());
    let out = bootfly(&["pipeline", "--config", c, "--method", "ours", "--out", o, "--quiet"]);
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("| policy | SR % | MGE [m] | LT [s]"), "{stdout}");
    assert!(stdout.contains("| ours |") && stdout.contains("| dagger (init) |"), "{stdout}");
    for f in ["config.toml", "metrics.jsonl", "eval.json", "eval.md", "student.bin", "summary.json"] {
        assert!(out_dir.join(f).is_file(), "{f} missing");
    }
    // The student it wrote flies under `bootfly eval --policy` (H from the policy, corners by
    // default); told it sees the state, the widths disagree and eval refuses.
    let student = out_dir.join("student.bin");
    let s = student.to_str().unwrap();
    let ev = bootfly(&["eval", "--policy", s, "--trials", "2", "--max-steps", "60"]);
    let ev_out = String::from_utf8_lossy(&ev.stdout);
    assert!(ev.status.success(), "{ev_out}\n{}", String::from_utf8_lossy(&ev.stderr));
    assert!(ev_out.contains("trials    2 (≤ 10 laps or 60 steps)"), "{ev_out}");
    assert!(ev_out.lines().any(|l| l.starts_with("SR")), "{ev_out}");
    // A fine-tuned student acts at its executed mean (PPO trained its σ), unless told otherwise.
    assert!(ev_out.contains("action    deterministic = ExecutedMean\n"), "{ev_out}");
    let centre =
        bootfly(&["eval", "--policy", s, "--trials", "1", "--max-steps", "10", "--deterministic", "mean"]);
    assert!(String::from_utf8_lossy(&centre.stdout).contains("deterministic = Mean\n"));
    let wrong = bootfly(&["eval", "--policy", s, "--obs", "state", "--trials", "2"]);
    assert_eq!(wrong.status.code(), Some(64), "a policy that does not fit --obs is a usage error");
    assert!(String::from_utf8_lossy(&wrong.stderr).contains("eval.policy"));
    // The saved config is what a resume reads; the finished run only re-evaluates: the same
    // student, and the same table (evaluation is deterministic).
    let trained = std::fs::read(&student).unwrap();
    let again = bootfly(&["pipeline", "--out", o, "--resume", "--quiet"]);
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    assert!(std::fs::read(&student).unwrap() == trained, "a finished run's resume trained again");
    let rows = |text: &str| -> Vec<String> {
        text.lines().filter(|l| l.starts_with("| ")).map(String::from).collect()
    };
    assert_eq!(rows(&String::from_utf8_lossy(&again.stdout)), rows(&stdout));
    // Without --resume an existing run is not touched.
    let refused = bootfly(&["pipeline", "--config", c, "--out", o, "--quiet"]);
    assert_eq!(refused.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("`out`"));
}

#[test]
fn bad_pipeline_configs_exit_64_naming_the_key() {
    let dir = temp_dir("cli-pipe-bad");
    let cases = [
        (
            tiny_toml().replace("[rl.adaptive]\ninterval = 2", "[rl.adaptive]\ninterval = 0"),
            "rl.adaptive.interval",
        ),
        (tiny_toml().replace("[il]\n", "[il]\nbogus_knob = 1\n"), "il.bogus_knob"),
        (tiny_toml().replace("[il.rollin]\nprob = 0.0", "[il.rollin]\nprob = 1.5"), "il.rollin.prob"),
    ];
    for (text, key) in cases {
        assert!(text != tiny_toml(), "the edit for {key} must apply");
        let p = dir.join("bad.toml");
        std::fs::write(&p, text).unwrap();
        let out =
            bootfly(&["pipeline", "--config", p.to_str().unwrap(), "--out", dir.join("r").to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(64), "{key}: {stderr}");
        assert!(stderr.contains(&format!("`{key}`")), "{key}: {stderr}");
    }
    // A pixel student whose TCN still reads corner frames.
    let mut c = tiny_pipeline_config();
    c.obs = learner::pipeline::ObsMode::Pixels;
    let p = dir.join("pixels.toml");
    std::fs::write(&p, toml::to_string_pretty(&c).unwrap()).unwrap();
    let out = bootfly(&["pipeline", "--config", p.to_str().unwrap(), "--print-config"]);
    assert_eq!(out.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&out.stderr).contains("`student`"));
    let out = bootfly(&["pipeline", "--track", "nowhere", "--print-config"]);
    assert_eq!(out.status.code(), Some(64));
}

/// Pixels and corners together (two TCN streams): the run pretrains its encoder first, renders
/// and encodes every step of imitation, fine-tuning and evaluation, and leaves a complete run.
#[test]
fn a_pixel_pipeline_pretrains_its_encoder_and_writes_a_run_directory() {
    let dir = temp_dir("cli-pipe-pixels");
    let mut c = tiny_pipeline_config();
    let pre = &mut c.pixels.pretrain;
    (pre.frames, pre.heldout, pre.steps, pre.batch, pre.eval_every, pre.embed) = (48, 16, 4, 16, 2, 24);
    c.set_obs(learner::pipeline::ObsMode::Both);
    let cfg = dir.join("pixels.toml");
    std::fs::write(&cfg, toml::to_string_pretty(&c).unwrap()).unwrap();
    let out_dir = dir.join("run");
    let (cf, o) = (cfg.to_str().unwrap(), out_dir.to_str().unwrap());
    let out = bootfly(&["pipeline", "--config", cf, "--out", o, "--quiet"]);
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("| ours |"), "{stdout}");
    for f in [
        "encoder/encoder.bin",
        "encoder/report.json",
        "config.toml",
        "eval.json",
        "student.bin",
        "summary.json",
    ] {
        assert!(out_dir.join(f).is_file(), "{f} missing");
    }
    let metrics = std::fs::read_to_string(out_dir.join("metrics.jsonl")).unwrap();
    assert!(metrics.contains("\"phase\":\"encoder\""), "the encoder's loss curve is logged");
    let student = std::fs::read(out_dir.join("student.bin")).unwrap();
    let student = policy::Policy::from_bytes(&student, &policy::burn::tensor::Device::flex()).unwrap();
    assert_eq!(student.obs_dim(), 4 * (32 + 24), "H × (corners ‖ embedding)");
    // `bootfly eval` flies the two-stream student through the same encoder.
    let (sp, ep) = (out_dir.join("student.bin"), out_dir.join("encoder/encoder.bin"));
    let (sp, ep) = (sp.to_str().unwrap(), ep.to_str().unwrap());
    let eval = |extra: &[&str]| {
        let mut args = vec!["eval", "--policy", sp, "--trials", "2", "--max-steps", "50"];
        args.extend_from_slice(extra);
        bootfly(&args)
    };
    let flown = eval(&["--obs", "both", "--encoder", ep]);
    let flown_out = String::from_utf8_lossy(&flown.stdout);
    assert!(flown.status.success(), "{flown_out}\n{}", String::from_utf8_lossy(&flown.stderr));
    assert!(flown_out.contains("trials    2"), "{flown_out}");
    let no_encoder = eval(&["--obs", "both"]);
    assert!(!no_encoder.status.success());
    assert!(String::from_utf8_lossy(&no_encoder.stderr).contains("--encoder"));
    let wrong_mode = eval(&["--obs", "pixels", "--encoder", ep]);
    assert!(!wrong_mode.status.success(), "a two-stream student is not a one-stream pixel student");
    let wrong_err = String::from_utf8_lossy(&wrong_mode.stderr);
    assert!(
        wrong_err.contains("frames of 56 are --obs both"),
        "the refusal names the mode that fits: {wrong_err}"
    );
    // A given encoder of another width is refused before anything trains.
    let mut other = c.clone();
    other.pixels.encoder = Some(out_dir.join("encoder/encoder.bin"));
    other.set_obs(learner::pipeline::ObsMode::Pixels);
    other.pixels.pretrain.embed = 128;
    other.set_obs(learner::pipeline::ObsMode::Pixels);
    let p = dir.join("other.toml");
    std::fs::write(&p, toml::to_string_pretty(&other).unwrap()).unwrap();
    let refused =
        bootfly(&["pipeline", "--config", p.to_str().unwrap(), "--out", dir.join("r2").to_str().unwrap()]);
    assert_eq!(refused.status.code(), Some(64), "{}", String::from_utf8_lossy(&refused.stderr));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("`pixels.encoder`"));
}

/// Runs `c` with DAgger into `dir/run` (through a config file in `dir`); returns the run directory.
fn train_dagger(dir: &std::path::Path, c: &learner::pipeline::PipelineConfig) -> std::path::PathBuf {
    let p = dir.join("config.toml");
    std::fs::write(&p, toml::to_string_pretty(c).unwrap()).unwrap();
    let out_dir = dir.join("run");
    let (p, o) = (p.to_str().unwrap(), out_dir.to_str().unwrap());
    let out = bootfly(&["pipeline", "--config", p, "--method", "dagger", "--out", o, "--quiet"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    out_dir
}

/// The on-board filter's student (`--obs corners-ekf`) under a noisy gyro: the run completes, and
/// its student flies under `bootfly eval` with the same sensor file, which changes its flights.
#[test]
fn a_corners_ekf_pipeline_trains_and_its_student_evaluates_with_the_gyro_noise() {
    let dir = temp_dir("cli-pipe-ekf");
    let mut c = tiny_pipeline_config();
    c.set_obs(learner::pipeline::ObsMode::CornersEkf);
    c.env.imu_noise = sim::ImuNoise { gyro_bias: 0.02, gyro: 0.05, ..Default::default() };
    let out_dir = train_dagger(&dir, &c);
    let student = out_dir.join("student.bin");
    let s = student.to_str().unwrap();
    let eval = |extra: &[&str]| -> String {
        let base = ["eval", "--policy", s, "--obs", "corners-ekf", "--trials", "2", "--max-steps", "40"];
        let ev = bootfly(&[&base[..], extra].concat());
        let ev_out = String::from_utf8_lossy(&ev.stdout).to_string();
        assert!(ev.status.success(), "{ev_out}\n{}", String::from_utf8_lossy(&ev.stderr));
        assert!(ev_out.lines().any(|l| l.starts_with("SR")), "{ev_out}");
        ev_out.lines().filter(|l| !l.starts_with("wall")).collect::<Vec<_>>().join("\n")
    };
    let noisy = eval(&["--env-config", "configs/env/gyro-noise.toml"]);
    assert!(
        noisy.contains(
            "\nimu       attitude error 0 deg (tau 1 s), gyro bias 0.02 rad/s, gyro noise 0.05 rad/s\n"
        ),
        "{noisy}"
    );
    assert!(!eval(&[]).contains("\nimu "), "an exact IMU is not listed");
}

/// `bootfly eval --run DIR` flies a run's student with the run's own observation and filter: a
/// gyro-free, frame-filling filter student scores the same as with those settings typed as flags.
#[test]
fn eval_run_flies_the_student_with_the_runs_filter() {
    let dir = temp_dir("cli-pipe-eval-run");
    let mut c = tiny_pipeline_config();
    c.set_obs(learner::pipeline::ObsMode::CornersEkf);
    c.filter = sim::FilterTuning {
        rates: sim::RateSource::Model,
        fill_missing: true,
        position: 0.03,
        ..sim::FilterTuning::default()
    };
    let out_dir = train_dagger(&dir, &c);
    let o = out_dir.to_str().unwrap();
    let protocol = ["--trials", "2", "--max-steps", "60", "--blackout", "0.3"];
    let report = |args: &[&str]| {
        let ev = bootfly(&[&["eval"], args, &protocol[..]].concat());
        let text = String::from_utf8_lossy(&ev.stdout).into_owned();
        assert!(ev.status.success(), "{text}\n{}", String::from_utf8_lossy(&ev.stderr));
        // the metric table, without the wall time
        text.lines().filter(|l| l.starts_with("SR") || l.starts_with("return")).collect::<Vec<_>>().join("\n")
    };
    let student = out_dir.join("student.bin");
    let typed = report(&[
        "--policy",
        student.to_str().unwrap(),
        "--obs",
        "corners-ekf",
        "--filter-no-gyro",
        "--filter-fill",
        "--filter-position",
        "0.03",
    ]);
    assert!(typed.contains("return"), "{typed}");
    assert_eq!(report(&["--run", o]), typed);
    // and the settings matter: with the default filter the same student flies otherwise
    let default_filter = report(&["--policy", student.to_str().unwrap(), "--obs", "corners-ekf"]);
    assert_ne!(default_filter, typed);
    // the run fixes what the student sees: --obs beside it is refused
    let both = bootfly(&["eval", "--run", o, "--obs", "corners"]);
    assert!(!both.status.success());
}

/// A run on a track file carries the track in its `config.toml`: the run resumes and its student
/// evaluates with `eval --run` after the original file is gone. Its default directory is named
/// after the track, and `--resume` finds it there.
#[test]
fn a_run_on_a_track_file_carries_the_track_in_its_config_for_resume_and_eval() {
    let dir = temp_dir("cli-pipe-track-file");
    let kidney = std::fs::read_to_string("configs/tracks/kidney.toml").unwrap();
    let renamed = kidney.replacen("name = \"kidney\"", "name = \"my-kidney\"", 1);
    assert_ne!(renamed, kidney, "the shipped file names its track");
    std::fs::write(dir.join("my-kidney.toml"), &renamed).unwrap();
    std::fs::write(dir.join("tiny.toml"), tiny_toml()).unwrap();
    // from `dir`, with relative paths and the default run directory
    let in_dir = |args: &[&str]| Command::new(support::BIN).args(args).current_dir(&dir).output().unwrap();
    let args =
        ["pipeline", "--config", "tiny.toml", "--method", "dagger", "--track", "my-kidney.toml", "--quiet"];
    let out = in_dir(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out_dir = dir.join("runs/my-kidney-dagger-custom-s1");
    let saved: toml::Value =
        toml::from_str(&std::fs::read_to_string(out_dir.join("config.toml")).unwrap()).unwrap();
    assert_eq!(saved["env"]["track"].as_str(), Some("my-kidney"));
    let spec: sim::TrackSpec = saved["env"]["track_spec"].clone().try_into().unwrap();
    assert_eq!(spec, sim::TrackSpec::from_toml_str(&renamed).unwrap());
    let again = in_dir(&[&args[..], &["--resume"]].concat());
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    // The run no longer needs the file.
    std::fs::remove_file(dir.join("my-kidney.toml")).unwrap();
    let o = out_dir.to_str().unwrap();
    let ev = bootfly(&["eval", "--run", o, "--trials", "1", "--max-steps", "20"]);
    let ev_out = String::from_utf8_lossy(&ev.stdout);
    assert!(ev.status.success(), "{ev_out}\n{}", String::from_utf8_lossy(&ev.stderr));
    assert!(ev_out.contains("track     my-kidney ("), "{ev_out}");
    let again = bootfly(&["pipeline", "--out", o, "--resume", "--quiet"]);
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    // A config whose carried track is not the one it names is refused, naming the key.
    let text = std::fs::read_to_string(out_dir.join("config.toml")).unwrap();
    let mismatched = text.replacen("track = \"my-kidney\"", "track = \"kidney\"", 1);
    assert_ne!(mismatched, text);
    std::fs::write(dir.join("mismatched.toml"), mismatched).unwrap();
    let bad = in_dir(&["pipeline", "--config", "mismatched.toml", "--out", "bad", "--quiet"]);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(64), "{stderr}");
    assert!(stderr.contains("key `env.track`"), "{stderr}");
}
