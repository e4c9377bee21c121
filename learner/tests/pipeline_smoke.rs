//! The pipeline end to end with tiny budgets (seconds): a complete run directory for every method
//! of Table 1, same seed → identical metrics, and interrupted-then-resumed runs (in Phase II and
//! Phase III) that match uninterrupted ones line for line.

use std::path::{Path, PathBuf};

use learner::metrics::{MetricsLine, read_metrics};
use learner::pipeline::{Method, PipelineConfig, RunOptions, Stop, run_pipeline};
use policy::burn::tensor::Device;
use policy::{ActorConfig, DeterministicAction, NetConfig};
use sim::EvalConfig;

fn tmp(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("bootfly-pipe-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

/// A student small enough to train in milliseconds, H = 4.
fn tiny_student(h: usize) -> ActorConfig {
    let mut s = ActorConfig::student_corners(h);
    if let NetConfig::Tcn { tcn, hidden, .. } = &mut s.net {
        tcn.channels = 8;
        tcn.embed = 16;
        *hidden = vec![32, 32];
    }
    s
}

fn tiny(method: Method) -> PipelineConfig {
    let mut c = PipelineConfig::quick(method, "splits");
    c.set_history(4);
    c.student = tiny_student(4);
    c.seed = 3;
    let t = &mut c.teacher.train;
    t.num_envs = 8;
    t.rollout_steps = 16;
    t.total_steps = 8 * 16 * 3;
    t.checkpoint_every = 1;
    t.ppo.epochs = 1;
    t.ppo.minibatches = 2;
    c.il.total_steps = 8 * 30;
    c.il.num_envs = 8;
    c.il.rounds = 3;
    c.il.epochs = 2.0;
    c.il.batch_size = 32;
    c.il.log_every = 4;
    c.il.keep_data = false;
    let small_eval = EvalConfig { trials: 3, max_steps: 60, ..EvalConfig::default() };
    c.il.eval = small_eval;
    c.rl.total_steps = 8 * 16 * 7;
    c.rl.num_envs = 8;
    c.rl.rollout_steps = 16;
    c.rl.ppo.epochs = 1;
    c.rl.ppo.minibatches = 2;
    c.rl.adaptive.interval = 2;
    c.rl.eval = small_eval;
    c.rl.select = EvalConfig { trials: 2, max_steps: 60, ..c.rl.select };
    c.rl.eval_every = 2;
    c.rl.checkpoint_every = 2;
    c.eval = EvalConfig { trials: 4, max_steps: 80, ..EvalConfig::default() };
    c
}

fn run(
    cfg: &PipelineConfig,
    dir: &Path,
    resume: bool,
    stop: Option<Stop>,
) -> learner::pipeline::PipelineOutcome {
    run_pipeline(cfg, dir, RunOptions { device: Device::flex(), resume, on_metrics: None, stop }).unwrap()
}

fn load_policy(path: PathBuf) -> policy::Policy {
    policy::Policy::from_bytes(&std::fs::read(path).unwrap(), &Device::flex()).unwrap()
}

fn deterministic(dir: &Path) -> Vec<MetricsLine> {
    read_metrics(&dir.join("metrics.jsonl")).unwrap().iter().map(MetricsLine::deterministic).collect()
}

#[test]
fn every_method_writes_a_complete_run_directory() {
    for method in Method::ALL {
        let dir = tmp(&format!("smoke-{}", method.name()));
        let out = run(&tiny(method), &dir, false, None);
        assert!(out.finished);
        for f in ["config.toml", "metrics.jsonl", "student.bin", "eval.json", "eval.md", "summary.json"] {
            assert!(dir.join(f).is_file(), "{method:?}: {f} missing");
        }
        let table = out.table.unwrap();
        let mut names: Vec<&str> = table.rows.iter().map(|r| r.policy.as_str()).collect();
        if method.rl().is_some() {
            let best = names.pop().unwrap();
            let prefix = format!("{} (best rl eval, update ", method.name());
            assert!(best.starts_with(&prefix), "{method:?}: last row {best}");
        }
        let want: &[&str] = match method {
            Method::Bc => &["teacher", "bc"],
            Method::Dagger => &["teacher", "dagger"],
            Method::Pirlnav => &["teacher", "bc (init)", "pirlnav"],
            Method::Vanilla => &["teacher", "dagger (init)", "vanilla"],
            Method::Ours => &["teacher", "dagger (init)", "ours"],
            Method::Scratch => &["scratch"],
        };
        assert_eq!(names, want, "{method:?}");
        assert!(table.rows.iter().all(|r| r.trials == 4));
        let md = std::fs::read_to_string(dir.join("eval.md")).unwrap();
        assert!(md.contains("| policy | SR % | MGE [m] | LT [s]"), "{md}");
        assert!(md.contains("| laps | ≥ 1 lap % | return |"), "{md}");
        let lines = read_metrics(&dir.join("metrics.jsonl")).unwrap();
        let phases = |p: &str| lines.iter().filter(|l| l.phase == p).count();
        assert_eq!(phases("teacher") > 0, method.needs_teacher(), "{method:?}");
        assert_eq!(phases("il_round"), if method.il().is_some() { 3 } else { 0 }, "{method:?}");
        if method.rl().is_some() {
            assert!(dir.join("rl/checkpoint/finetune.json").is_file() && dir.join("rl/policy.bin").is_file());
            let rl: Vec<&MetricsLine> = lines.iter().filter(|l| l.phase == "rl").collect();
            assert!(rl.iter().any(|l| l.get("losses/value_loss").is_some()), "{method:?}");
            assert!(rl.iter().any(|l| l.get("charts/lr_actor").is_some()), "{method:?}");
            // The kept policy is the phase's highest selection (the earliest of equals), named by
            // the updates behind it: Ours' line k + 1 carries the α evaluation made before update
            // k + 1, the other methods evaluate after the update of their line.
            let updates_done = |l: &MetricsLine| match method {
                Method::Ours => l.iteration.saturating_sub(1),
                _ => l.iteration,
            };
            // Ranked on `rl.select`, run beside every `rl.eval` evaluation on other starts.
            assert_ne!(tiny(method).rl.select.seed, EvalConfig::default().seed);
            let evals: Vec<(u64, f64)> =
                rl.iter().filter_map(|l| Some((updates_done(l), l.get("select/mean_return")?))).collect();
            let n_eval = rl.iter().filter(|l| l.get("eval/mean_return").is_some()).count();
            assert_eq!(evals.len(), n_eval, "{method:?}: a selection for every evaluation");
            assert_eq!(evals[0].0, 0, "{method:?}: the starting policy is a candidate");
            let top = evals.iter().fold(evals[0], |b, e| if e.1 > b.1 { *e } else { b });
            let best: learner::best::BestSoFar =
                serde_json::from_slice(&std::fs::read(dir.join("rl/best.json")).unwrap()).unwrap();
            assert_eq!((best.iteration, best.mean_return), top, "{method:?}: {evals:?}");
            assert!(dir.join("rl/best_policy.bin").is_file());
            let row = table.rows.last().unwrap();
            assert_eq!(row.policy, format!("{} (best rl eval, update {})", method.name(), top.0));
        }
        if method.il().is_some() {
            assert!(
                dir.join("il/student.bin").is_file() && !dir.join("il/data").exists(),
                "data removed at the end"
            );
            assert!(dir.join("plots/il_loss.svg").is_file());
        }
        assert!(dir.join("plots").read_dir().unwrap().count() > 0);
        // An imitation student flies its Gaussian's centre; once PPO has trained its actor (and
        // σ, with the clamp in the loop) it flies its executed mean, as a teacher does.
        let actor_trained =
            lines.iter().any(|l| l.phase == "rl" && l.get("charts/actor_frozen") == Some(0.0));
        match method {
            Method::Bc | Method::Dagger => assert!(!actor_trained),
            Method::Ours | Method::Vanilla | Method::Scratch => assert!(actor_trained, "{method:?}"),
            Method::Pirlnav => {} // its actor ramp's start scales with the budget
        }
        let want_mode =
            if actor_trained { DeterministicAction::ExecutedMean } else { DeterministicAction::Mean };
        assert_eq!(load_policy(dir.join("student.bin")).config().deterministic, want_mode, "{method:?}");
        if method == Method::Ours {
            let rl: Vec<&MetricsLine> = lines.iter().filter(|l| l.phase == "rl").collect();
            assert_eq!(rl[0].iteration, 0, "the r_init evaluation comes first");
            assert!(rl[0].get("charts/r_init").is_some() && rl[0].get("eval/mean_return").is_some());
            // interval 2: updates 1 and 2 keep the actor frozen, 3.. train it
            let frozen: Vec<f64> = rl[1..].iter().map(|l| l.get("charts/actor_frozen").unwrap()).collect();
            assert_eq!(&frozen[..3], &[1.0, 1.0, 0.0], "{frozen:?}");
            assert!(dir.join("plots/rl_alpha.svg").is_file());
        }
        // Refuses to overwrite an existing run without resume.
        let again = run_pipeline(
            &tiny(method),
            &dir,
            RunOptions { device: Device::flex(), resume: false, on_metrics: None, stop: None },
        );
        assert!(matches!(again, Err(learner::LearnerError::Config { key: "out", .. })));
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn the_scripted_pilot_can_be_the_expert() {
    let mut cfg = tiny(Method::Dagger);
    cfg.teacher.pilot = Some(sim::ScriptedPilot::default());
    let dir = tmp("pilot");
    let out = run(&cfg, &dir, false, None);
    let rows = out.table.unwrap().rows;
    assert_eq!(rows[0].policy, "teacher (scripted pilot)");
    // The pilot does not crash within 80 steps; no Phase I ran.
    assert_eq!(rows[0].success_rate, 100.0);
    assert!(!dir.join("teacher").exists());
    assert_eq!(out.summary.teacher_steps, 0);

    // Fine-tuning methods can share that imitation phase: no Phase I or II runs.
    let ours = tmp("il-init");
    let cfg =
        PipelineConfig { method: Method::Ours, il_init: Some(dir.join("student.bin")), ..tiny(Method::Ours) };
    let out = run(&cfg, &ours, false, None);
    let names: Vec<String> = out.table.unwrap().rows.into_iter().map(|r| r.policy).collect();
    assert_eq!(names[..2], ["dagger (init)", "ours"]);
    assert!(names[2].starts_with("ours (best rl eval, update "), "{names:?}");
    assert!(!ours.join("il").exists() && !ours.join("teacher").exists());
    assert_eq!((out.summary.il_steps, out.summary.teacher_steps), (0, 0));
    let bad = PipelineConfig { method: Method::Dagger, ..cfg };
    let r = run_pipeline(
        &bad,
        &tmp("il-init-bad"),
        RunOptions { device: Device::flex(), resume: false, on_metrics: None, stop: None },
    );
    assert!(matches!(r, Err(learner::LearnerError::Config { key: "il_init", .. })));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&ours);
}

#[test]
fn same_seed_same_metrics() {
    let cfg = tiny(Method::Ours);
    let (a, b) = (tmp("det-a"), tmp("det-b"));
    run(&cfg, &a, false, None);
    run(&cfg, &b, false, None);
    let (la, lb) = (deterministic(&a), deterministic(&b));
    assert!(la.len() > 12, "{} lines", la.len());
    assert_eq!(la, lb);
    assert_eq!(std::fs::read(a.join("student.bin")).unwrap(), std::fs::read(b.join("student.bin")).unwrap());
    // A different seed changes the run.
    let c = tmp("det-c");
    run(&PipelineConfig { seed: 4, ..cfg }, &c, false, None);
    assert_ne!(deterministic(&c), la);
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn interrupted_runs_resume_to_the_same_metrics() {
    // α from the training episodes: the return window is part of the checkpointed state.
    let mut cfg = tiny(Method::Ours);
    cfg.rl.adaptive.alpha_source = learner::finetune::AlphaSource::Rollout;
    // Episodes of ≤ 20 steps end inside every α window of 2 × 16 steps.
    cfg.env.max_steps = 20;
    let whole = tmp("resume-whole");
    let whole_summary = run(&cfg, &whole, false, None).summary;
    let want = deterministic(&whole);
    let alphas: Vec<f64> =
        want.iter().filter(|l| l.phase == "rl").filter_map(|l| l.get("charts/alpha")).collect();
    assert!(alphas.len() >= 2 && alphas.iter().any(|a| *a != 1.0), "α was measured and moved: {alphas:?}");

    // Stopped after DAgger round 1, then after RL update 2 (a checkpoint boundary), then finished.
    let cut = tmp("resume-cut");
    assert!(!run(&cfg, &cut, false, Some(Stop::AfterIlRounds(1))).finished);
    assert!(cut.join("il/checkpoint/state.json").is_file() && cut.join("il/data/round-000.bin").is_file());
    assert!(!run(&cfg, &cut, true, Some(Stop::AfterRlIterations(2))).finished);
    assert!(cut.join("rl/checkpoint/finetune.json").is_file());
    // A stale line past the checkpoint (as if the process died after writing it) is dropped.
    let extra = MetricsLine::new("rl", 99, 0);
    let mut text = std::fs::read_to_string(cut.join("metrics.jsonl")).unwrap();
    text += &(serde_json::to_string(&extra).unwrap() + "\n");
    std::fs::write(cut.join("metrics.jsonl"), text).unwrap();
    let done = run(&cfg, &cut, true, None);
    assert!(done.finished);
    assert_eq!(deterministic(&cut), want);
    // The last invocation ran only the rest of RL; the summary still reports every phase.
    let steps = |s: &learner::pipeline::RunSummary| (s.il_steps, s.rl_steps);
    assert_eq!(steps(&done.summary), steps(&whole_summary));
    assert!(done.summary.il_wall_s > 0.0, "{:?}", done.summary);
    let on_disk: learner::pipeline::RunSummary =
        serde_json::from_slice(&std::fs::read(cut.join("summary.json")).unwrap()).unwrap();
    assert_eq!(on_disk, done.summary);
    for f in ["student.bin", "rl/best_policy.bin", "rl/best.json"] {
        assert_eq!(std::fs::read(cut.join(f)).unwrap(), std::fs::read(whole.join(f)).unwrap(), "{f}");
    }

    // Resuming with another config is refused.
    let other = PipelineConfig { seed: 9, ..cfg };
    let r = run_pipeline(
        &other,
        &cut,
        RunOptions { device: Device::flex(), resume: true, on_metrics: None, stop: None },
    );
    assert!(matches!(r, Err(learner::LearnerError::Config { key: "config", .. })));
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&cut);
}

/// DAgger with the auxiliary odometry loss: its loss is logged, and a run interrupted after a
/// round resumes (student, Adam and the auxiliary head) to the uninterrupted run's metrics.
#[test]
fn the_auxiliary_loss_trains_and_resumes() {
    let mut cfg = tiny(Method::Dagger);
    cfg.il.aux_weight = 0.5;
    let whole = tmp("aux-whole");
    run(&cfg, &whole, false, None);
    let want = deterministic(&whole);
    let aux: Vec<f64> = want.iter().filter_map(|l| l.get("losses/aux_odometry_loss")).collect();
    assert!(aux.len() >= 3 && aux.iter().all(|v| v.is_finite() && *v > 0.0), "aux losses {aux:?}");

    let cut = tmp("aux-cut");
    assert!(!run(&cfg, &cut, false, Some(Stop::AfterIlRounds(1))).finished);
    assert!(cut.join("il/checkpoint/aux.bpk").is_file());
    assert!(run(&cfg, &cut, true, None).finished);
    assert_eq!(deterministic(&cut), want);
    assert_eq!(
        std::fs::read(cut.join("student.bin")).unwrap(),
        std::fs::read(whole.join("student.bin")).unwrap()
    );
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&cut);
}

/// An ensemble student (two networks) goes through DAgger and Algorithm 1 as one policy: both
/// phases' files keep both members, fine-tuning moves them, and a run interrupted in each phase
/// resumes to the uninterrupted run's metrics.
#[test]
fn an_ensemble_student_imitates_fine_tunes_and_resumes() {
    let mut cfg = tiny(Method::Ours);
    cfg.student.ensemble = 2;
    let whole = tmp("ensemble-whole");
    assert!(run(&cfg, &whole, false, None).finished);
    let (imitated, tuned) =
        (load_policy(whole.join("il/student.bin")), load_policy(whole.join("rl/policy.bin")));
    assert_eq!((imitated.actor().ensemble_size(), tuned.actor().ensemble_size()), (2, 2));
    assert_eq!(tuned.config().ensemble, 2);
    assert_ne!(imitated.to_bytes().unwrap(), tuned.to_bytes().unwrap(), "PPO moved the ensemble");
    let want = deterministic(&whole);

    let cut = tmp("ensemble-cut");
    assert!(!run(&cfg, &cut, false, Some(Stop::AfterIlRounds(1))).finished);
    assert!(!run(&cfg, &cut, true, Some(Stop::AfterRlIterations(2))).finished);
    assert!(run(&cfg, &cut, true, None).finished);
    assert_eq!(deterministic(&cut), want);
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&cut);
}

/// `il.snapshots`: the students of the last round ends before the final one join the final
/// student as members, written under `il/snapshots/` so that a run interrupted between them
/// resumes to the same student.
#[test]
fn snapshot_members_join_the_final_student_and_survive_a_resume() {
    let mut cfg = tiny(Method::Dagger);
    cfg.il.snapshots = 2;
    let whole = tmp("snapshots-whole");
    assert!(run(&cfg, &whole, false, None).finished);
    let joined = load_policy(whole.join("il/student.bin"));
    assert_eq!(joined.actor().ensemble_size(), 3);
    let (last, snap2) = (
        load_policy(whole.join("il/checkpoint/student.bin")),
        load_policy(whole.join("il/snapshots/round-002.bin")),
    );
    assert!(
        whole.join("il/snapshots/round-001.bin").is_file()
            && !whole.join("il/snapshots/round-000.bin").exists()
    );
    let obs: Vec<f32> = (0..2 * joined.obs_dim()).map(|i| (i % 7) as f32 * 0.1).collect();
    let means = |p: &policy::Policy| {
        let mut out = vec![0.0; 2 * p.action_dim()];
        p.gaussian_means(&obs, 2, &mut out).unwrap();
        out
    };
    assert_ne!(means(&last), means(&snap2), "the last round moved the network");
    assert_ne!(means(&joined), means(&last), "the snapshots take part in the action");

    let cut = tmp("snapshots-cut");
    assert!(!run(&cfg, &cut, false, Some(Stop::AfterIlRounds(2))).finished);
    assert!(run(&cfg, &cut, true, None).finished);
    assert_eq!(
        std::fs::read(cut.join("student.bin")).unwrap(),
        std::fs::read(whole.join("student.bin")).unwrap()
    );
    assert_eq!(deterministic(&cut), deterministic(&whole));
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&cut);
}
