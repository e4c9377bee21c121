//! `bootfly pipeline` end to end with a tiny config (seconds): a complete run directory and the
//! table on stdout, resume of a finished run, and bad configs exiting 64 with the offending key.

use std::path::PathBuf;
use std::process::Command;

use learner::pipeline::{Method, PipelineConfig};
use policy::NetConfig;
use sim::EvalConfig;

fn bootfly(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_bootfly")).args(args).output().expect("run bootfly")
}

fn tmp(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("bootfly-cli-pipe-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

/// The quick preset shrunk to seconds (H = 4, a tiny student, a few hundred steps per phase).
fn tiny_toml() -> String {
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
    c.eval = EvalConfig { trials: 3, max_steps: 60, ..EvalConfig::default() };
    toml::to_string_pretty(&c).unwrap()
}

#[test]
fn pipeline_writes_a_run_directory_and_resumes_a_finished_run() {
    let dir = tmp("run");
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
    // The saved config is what a resume reads; the finished run only re-evaluates.
    let again = bootfly(&["pipeline", "--out", o, "--resume", "--quiet"]);
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    // Without --resume an existing run is not touched.
    let refused = bootfly(&["pipeline", "--config", c, "--out", o, "--quiet"]);
    assert_eq!(refused.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("`out`"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_pipeline_configs_exit_64_naming_the_key() {
    let dir = tmp("bad");
    let cases = [
        (
            tiny_toml().replace("[rl.adaptive]\ninterval = 2", "[rl.adaptive]\ninterval = 0"),
            "rl.adaptive.interval",
        ),
        (tiny_toml().replace("[il]\n", "[il]\nbogus_knob = 1\n"), "il.bogus_knob"),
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
    let out = bootfly(&["pipeline", "--obs", "pixels", "--print-config"]);
    assert_eq!(out.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&out.stderr).contains("`obs`"));
    let out = bootfly(&["pipeline", "--track", "nowhere", "--print-config"]);
    assert_eq!(out.status.code(), Some(64));
    let _ = std::fs::remove_dir_all(&dir);
}
