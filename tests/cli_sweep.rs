//! `bootfly sweep` end to end with a tiny config (seconds): one teacher for the whole sweep, one
//! run directory per IL fraction with its budgets, `sweep.csv` rows and `sweep.svg`; bad flags
//! exit 64 naming the flag.

mod support;

use support::{bootfly, temp_dir, tiny_pipeline_config};

fn tiny_toml() -> String {
    toml::to_string_pretty(&tiny_pipeline_config()).unwrap()
}

#[test]
fn sweep_runs_each_fraction_on_one_teacher_and_writes_csv_and_svg() {
    let dir = temp_dir("cli-sweep-run");
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, tiny_toml()).unwrap();
    let out_dir = dir.join("sweep");
    let (c, o) = (cfg.to_str().unwrap(), out_dir.to_str().unwrap());
    let out = bootfly(&["sweep", "--il-fractions", "0,0.5,1", "--budget", "1k", "--config", c, "--out", o]);
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stdout}\n{stderr}");

    let csv = std::fs::read_to_string(out_dir.join("sweep.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("fraction,il_steps,rl_steps,SR,MGE,LT,deployment_return,wall_s"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let budgets: Vec<(&str, &str, &str)> = rows.iter().map(|r| (r[0], r[1], r[2])).collect();
    assert_eq!(budgets, [("0", "0", "1000"), ("0.5", "500", "500"), ("1", "1000", "0")], "{csv}");
    for r in &rows {
        assert_eq!(r.len(), 8, "{csv}");
        let sr: f64 = r[3].parse().unwrap();
        assert!((0.0..=100.0).contains(&sr), "{csv}");
        assert!(r[6].parse::<f64>().unwrap().is_finite(), "{csv}");
        assert!(r[7].parse::<f64>().is_ok(), "{csv}");
    }

    let svg = std::fs::read_to_string(out_dir.join("sweep.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains("Deployment return") && svg.contains("Success rate"), "{svg}");
    assert_eq!(svg.matches("<polyline").count(), 2, "one curve per panel");

    // One teacher, trained once; every fraction has its own pipeline run with the split method.
    assert!(out_dir.join("teacher/policy.bin").is_file());
    for (f, method) in [("0", "scratch"), ("0.5", "ours"), ("1", "dagger")] {
        let run = out_dir.join(format!("f={f}"));
        assert!(run.join("eval.json").is_file(), "f={f}: no eval.json");
        assert!(!run.join("teacher").exists(), "f={f} trained its own teacher");
        let saved = std::fs::read_to_string(run.join("config.toml")).unwrap();
        assert!(saved.contains(&format!("method = \"{method}\"")), "f={f}: {saved}");
    }

    // A second sweep into the same directory does not overwrite it.
    let again = bootfly(&["sweep", "--il-fractions", "0.5", "--budget", "1k", "--config", c, "--out", o]);
    assert_eq!(again.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&again.stderr).contains("`out`"));
}

#[test]
fn bad_sweep_flags_exit_64_naming_the_flag() {
    let dir = temp_dir("cli-sweep-bad");
    let o = dir.join("out");
    let o = o.to_str().unwrap();
    for (fractions, budget, flag) in [
        ("0,1", "10X", "budget"),
        ("0,1", "0", "budget"),
        ("0,1.5", "10M", "il-fractions"),
        ("a", "1M", "il-fractions"),
    ] {
        let out = bootfly(&["sweep", "--il-fractions", fractions, "--budget", budget, "--out", o]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(64), "{fractions} / {budget}: {stderr}");
        assert!(stderr.contains(&format!("`{flag}`")), "{stderr}");
    }
    assert!(!dir.join("out").exists(), "nothing is written for a bad sweep");
}
