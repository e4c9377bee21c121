//! Smoke-scale runs of the teacher entry point on the real simulator (seconds), checkpoint
//! round-trips and resume.

use std::path::PathBuf;

use learner::teacher::{TeacherConfig, TrainOptions, train};
use learner::{ActorInput, LearnerError, PpoLearner, RolloutBatch, RolloutSource, VecEnvSource};
use policy::burn::tensor::Device;
use sim::{EvalConfig, VecEnv};

fn tmp(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("bootfly-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

fn tiny() -> TeacherConfig {
    let mut cfg = TeacherConfig {
        num_envs: 8,
        rollout_steps: 16,
        total_steps: 8 * 16 * 4,
        checkpoint_every: 2,
        eval: EvalConfig { trials: 4, max_steps: 120, ..EvalConfig::default() },
        ..TeacherConfig::default()
    };
    cfg.ppo.epochs = 2;
    cfg.ppo.minibatches = 2;
    cfg
}

#[test]
fn smoke_run_writes_a_complete_run_directory_and_resumes() {
    let dir = tmp("teacher-smoke");
    let cfg = tiny();
    let mut seen = Vec::new();
    let mut cb = |r: &learner::teacher::IterationReport| seen.push((r.iteration, r.env_steps));
    let out = train(
        &cfg,
        TrainOptions {
            out_dir: Some(&dir),
            resume: None,
            device: Device::flex(),
            on_iteration: Some(&mut cb),
        },
    )
    .unwrap();
    // One warm-up rollout for the normaliser, then 3 updates reach the budget of 4 batches.
    assert_eq!(out.env_steps, cfg.total_steps);
    assert_eq!(out.iterations, 3);
    assert_eq!(seen.len(), 3);
    assert_eq!(out.learner.version(), 3);
    for f in ["config.toml", "metrics.jsonl", "policy.bin", "eval.json"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    for f in [
        "policy.bin",
        "critic.bin",
        "critic_norm.bin",
        "optim_actor.bpk",
        "optim_critic.bpk",
        "learner.json",
        "train.json",
    ] {
        assert!(dir.join("checkpoint").join(f).is_file(), "checkpoint/{f} missing");
    }
    let lines = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
    assert_eq!(lines.lines().count(), 3);
    let eval = out.final_eval.expect("final eval");
    assert_eq!(eval.trials, 4);
    // The saved config is the resolved one and parses back.
    let back: TeacherConfig =
        toml::from_str(&std::fs::read_to_string(dir.join("config.toml")).unwrap()).unwrap();
    assert_eq!(back, cfg);

    // Resume with a larger budget: counters continue, nothing restarts.
    let more = TeacherConfig { total_steps: cfg.total_steps + 2 * 8 * 16, ..cfg.clone() };
    let resumed = train(
        &more,
        TrainOptions {
            out_dir: Some(&dir),
            resume: Some(&dir.join("checkpoint")),
            device: Device::flex(),
            on_iteration: None,
        },
    )
    .unwrap();
    assert_eq!(resumed.iterations, 5);
    assert_eq!(resumed.learner.version(), 5);
    assert_eq!(resumed.env_steps, more.total_steps);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Save → load must give a learner that trains identically to the original.
#[test]
fn checkpoint_round_trip_continues_identically() {
    let device = Device::flex();
    let cfg = tiny();
    let venv = VecEnv::new(&cfg.env, cfg.num_envs, 5).unwrap();
    let mut src = VecEnvSource::new(venv, cfg.rollout_steps, ActorInput::Teacher, 5).unwrap();
    let spec = src.spec();
    let mut batch =
        RolloutBatch::with_capacity(spec.t_len, spec.n_envs, spec.actor_obs_dim, spec.critic_obs_dim, 4);
    let mut a =
        PpoLearner::new(cfg.ppo.clone(), cfg.actor.clone(), cfg.critic.clone(), cfg.num_envs, 5, &device)
            .unwrap();
    for _ in 0..2 {
        src.set_policy(&a.policy().unwrap(), a.version()).unwrap();
        src.next_rollout(&mut batch).unwrap();
        a.update(&batch).unwrap();
    }
    let dir = tmp("ckpt-roundtrip");
    a.save(&dir).unwrap();
    let mut b = PpoLearner::load(&dir, &device).unwrap();
    assert_eq!(b.version(), a.version());
    assert_eq!(b.hyper, a.hyper);
    src.set_policy(&a.policy().unwrap(), a.version()).unwrap();
    src.next_rollout(&mut batch).unwrap();
    let sa = a.update(&batch).unwrap();
    let sb = b.update(&batch).unwrap();
    assert_eq!(sa, sb, "same state → same update");
    let obs = batch.actor_obs[..spec.actor_obs_dim * 4].to_vec();
    let (mut x, mut y) = (vec![0.0; 16], vec![0.0; 16]);
    a.policy().unwrap().mean_actions(&obs, 4, &mut x).unwrap();
    b.policy().unwrap().mean_actions(&obs, 4, &mut y).unwrap();
    assert_eq!(x, y);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_batches_are_rejected_before_training() {
    let device = Device::flex();
    let cfg = tiny();
    let mut l =
        PpoLearner::new(cfg.ppo.clone(), cfg.actor.clone(), cfg.critic.clone(), 2, 1, &device).unwrap();
    let mut b = RolloutBatch::with_capacity(1, 2, 34, 34, 4);
    b.t_len = 1;
    b.n_envs = 2;
    b.actor_obs = vec![0.0; 68];
    b.critic_obs = vec![0.0; 68];
    b.actions = vec![0.0; 8];
    b.logp = vec![0.0; 2];
    b.rewards = vec![0.0; 2];
    b.terminated = vec![false; 2];
    b.truncated = vec![false; 2];
    b.last_critic_obs = vec![0.0; 68];
    assert!(l.update(&b).is_ok());
    let mut nan = b.clone();
    nan.rewards[1] = f32::NAN;
    assert!(l.update(&nan).is_err());
    let mut short = b.clone();
    short.actions.pop();
    assert!(l.update(&short).is_err());
    let mut stray = b.clone();
    stray.final_index.push(0);
    stray.final_critic_obs = vec![0.0; 34];
    assert!(l.update(&stray).is_err(), "final obs for a step that was not truncated");
    assert_eq!(l.version(), 1, "rejected batches do not advance the version");
}

/// With periodic evaluation the run keeps the best-evaluated policy beside the final one, and a
/// resumed run only replaces it with a better one.
#[test]
fn periodic_evaluation_keeps_the_best_policy_so_far() {
    let dir = tmp("teacher-best");
    let cfg = TeacherConfig { eval_every: 1, ..tiny() };
    let mut evals = Vec::new();
    let mut cb = |r: &learner::teacher::IterationReport| {
        let e = r.eval.as_ref().expect("evaluated every iteration");
        evals.push((r.iteration, e.success_rate, e.mean_return));
    };
    let opts = TrainOptions { out_dir: Some(&dir), resume: None, device: Device::flex(), on_iteration: None };
    train(&cfg, TrainOptions { on_iteration: Some(&mut cb), ..opts }).unwrap();
    let read_best = || -> learner::best::BestSoFar {
        serde_json::from_slice(&std::fs::read(dir.join("best.json")).unwrap()).unwrap()
    };
    let best = read_best();
    let top = evals.iter().fold(evals[0], |a, &b| if b.2 > a.2 { b } else { a });
    assert_eq!((best.iteration, best.success_rate, best.mean_return), top);
    // The kept weights are the ones that scored it: evaluation is deterministic.
    let bytes = std::fs::read(dir.join("best_policy.bin")).unwrap();
    let kept = policy::Policy::from_bytes(&bytes, &Device::flex()).unwrap();
    let track = cfg.env.resolve_track().unwrap();
    let again = learner::evaluate_policy(&kept, ActorInput::Teacher, &cfg.env, track, &cfg.eval).unwrap();
    assert_eq!(again.mean_return, best.mean_return, "best_policy.bin is not the best-evaluated policy");

    let more = TeacherConfig { total_steps: cfg.total_steps + 2 * 8 * 16, ..cfg.clone() };
    let mut later = Vec::new();
    let mut cb = |r: &learner::teacher::IterationReport| {
        let e = r.eval.as_ref().unwrap();
        later.push((r.iteration, e.success_rate, e.mean_return));
    };
    let resume = dir.join("checkpoint");
    let opts = TrainOptions {
        out_dir: Some(&dir),
        resume: Some(&resume),
        device: Device::flex(),
        on_iteration: None,
    };
    train(&more, TrainOptions { on_iteration: Some(&mut cb), ..opts }).unwrap();
    let after = read_best();
    let top = later.iter().fold(top, |a, &b| if b.2 > a.2 { b } else { a });
    assert_eq!((after.iteration, after.success_rate, after.mean_return), top);

    // A best written after the last checkpoint (kill between the two) is not overwritten by a
    // worse evaluation of the resumed run.
    let newer =
        learner::best::BestSoFar { iteration: 999, env_steps: 0, success_rate: 0.0, mean_return: 1e9 };
    std::fs::write(dir.join("best.json"), serde_json::to_vec(&newer).unwrap()).unwrap();
    let again = TeacherConfig { total_steps: more.total_steps + 8 * 16, ..cfg.clone() };
    let opts = TrainOptions {
        out_dir: Some(&dir),
        resume: Some(&resume),
        device: Device::flex(),
        on_iteration: None,
    };
    let out = train(&again, opts).unwrap();
    assert_eq!(read_best(), newer);
    assert_eq!(out.best, Some(newer));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `sees_last_action = false` trains a teacher blind to the four last-action inputs: the saved
/// policy carries the blind list and its actions do not depend on those inputs.
#[test]
fn a_teacher_blind_to_its_last_action() {
    let cfg = TeacherConfig { sees_last_action: false, ..tiny() };
    let out =
        train(&cfg, TrainOptions { out_dir: None, resume: None, device: Device::flex(), on_iteration: None })
            .unwrap();
    let p = out.learner.policy().unwrap();
    assert_eq!(p.config().blind_inputs, vec![30, 31, 32, 33]);
    let mut venv = VecEnv::new(&cfg.env, 4, 5).unwrap();
    venv.step(&[0.3f32; 16]);
    let obs = venv.teacher_obs().to_vec();
    let mut other = obs.clone();
    other.chunks_exact_mut(34).for_each(|r| r[30..34].fill(-0.5));
    let (mut a, mut b) = (vec![0.0; 16], vec![0.0; 16]);
    p.mean_actions(&obs, 4, &mut a).unwrap();
    p.mean_actions(&other, 4, &mut b).unwrap();
    assert_eq!(a, b);
    assert!(TeacherConfig::default().actor_config().blind_inputs.is_empty(), "the default sees it");
}

/// `init_policy` starts a new run from a teacher's actor and normaliser with a fresh critic;
/// during `critic_warmup` iterations the actor's weights do not move, after it they do. A policy
/// of the wrong input size is refused by key.
#[test]
fn a_teacher_fine_tuned_from_a_policy_warms_its_critic_up_first() {
    let dir = tmp("teacher-init");
    std::fs::create_dir_all(&dir).unwrap();
    let opts = || TrainOptions { out_dir: None, resume: None, device: Device::flex(), on_iteration: None };
    let first = train(&tiny(), opts()).unwrap();
    let init_path = dir.join("init.bin");
    std::fs::write(&init_path, first.policy.to_bytes().unwrap()).unwrap();
    let init = first.policy;

    let mut venv = VecEnv::new(&tiny().env, 4, 9).unwrap();
    venv.step(&[0.2f32; 16]);
    let obs = venv.teacher_obs().to_vec();
    // The actor's weights alone, read through the init's normaliser (which both runs update).
    let actions_of = |p: &policy::Policy| {
        let same_norm =
            policy::Policy::from_parts(p.config().clone(), p.actor().clone(), init.obs_norm().clone())
                .unwrap();
        let mut a = vec![0.0; 16];
        same_norm.mean_actions(&obs, 4, &mut a).unwrap();
        a
    };
    let frozen_cfg =
        TeacherConfig { init_policy: Some(init_path.clone()), critic_warmup: 10, seed: 5, ..tiny() };
    let frozen = train(&frozen_cfg, opts()).unwrap();
    assert_eq!(frozen.iterations, 3);
    assert_eq!(actions_of(&frozen.policy), actions_of(&init), "the actor trained during the warm-up");
    assert!(frozen.learner.policy().unwrap().obs_norm().count() > init.obs_norm().count());

    let moving = train(&TeacherConfig { critic_warmup: 1, ..frozen_cfg.clone() }, opts()).unwrap();
    assert_ne!(actions_of(&moving.policy), actions_of(&init), "after the warm-up the actor trains");

    let student = policy::Policy::new(&policy::ActorConfig::teacher(12), 1, &Device::flex()).unwrap();
    let wrong = dir.join("student.bin");
    std::fs::write(&wrong, student.to_bytes().unwrap()).unwrap();
    let Err(err) = train(&TeacherConfig { init_policy: Some(wrong), ..frozen_cfg.clone() }, opts()) else {
        panic!("a 12-input policy became a teacher's init");
    };
    assert!(matches!(err, LearnerError::Config { key: "init_policy", .. }), "{err}");
    let missing = dir.join("no-such-teacher.bin");
    let Err(err) = train(&TeacherConfig { init_policy: Some(missing), ..frozen_cfg }, opts()) else {
        panic!("a missing init policy was not refused");
    };
    assert!(
        matches!(err, LearnerError::Config { key: "init_policy", .. }),
        "a config error (exit 64): {err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
