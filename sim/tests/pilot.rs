//! The scripted reference pilot proves the sim → gates → metrics chain: it must fly laps of every
//! builtin track without crashing.

use sim::{EnvConfig, EvalConfig, ScriptedPilot, Track, VecEnv, evaluate};

fn fly(track: &str, trials: usize, max_laps: u32) -> sim::EvalReport {
    let cfg = EnvConfig { track: track.into(), ..EnvConfig::default() };
    let eval = EvalConfig { trials, max_laps, seed: 11, ..EvalConfig::default() };
    let pilot = ScriptedPilot::default();
    evaluate(&cfg, Track::builtin(track).unwrap(), &eval, &mut |v: &VecEnv, a: &mut [f32]| {
        pilot.act_batch(v, a)
    })
    .unwrap()
}

#[test]
fn scripted_pilot_flies_laps_on_every_track() {
    for track in Track::BUILTIN {
        let r = fly(track, 20, 2);
        eprintln!("{track}: {}", r.summary());
        assert!(r.success_rate >= 90.0, "{track}: {}", r.summary());
        assert!(r.mean_laps >= 1.9, "{track}: {}", r.summary());
        assert!(r.mean_gate_error.unwrap() < 0.75, "{track}: {}", r.summary());
    }
}

#[test]
fn recorded_flights_follow_the_trials_without_changing_them() {
    let cfg = EnvConfig { track: "kidney".into(), ..EnvConfig::default() };
    let eval = EvalConfig { trials: 6, max_laps: 1, max_steps: 400, seed: 3, ..EvalConfig::default() };
    let pilot = ScriptedPilot::default();
    let mut act = |v: &VecEnv, a: &mut [f32]| pilot.act_batch(v, a);
    let track = || Track::builtin("kidney").unwrap();
    let plain = evaluate(&cfg, track(), &eval, &mut act).unwrap();
    let (report, flights) = sim::evaluate_recorded(&cfg, track(), &eval, &mut act, 2).unwrap();
    assert_eq!(report, plain);
    assert_eq!(flights.len(), 2);
    for f in &flights {
        let ep = &report.episodes[f.env_index];
        // the start pose, then one per step of the episode
        assert_eq!(f.poses.len(), ep.length as usize + 1, "trial {}", f.env_index);
        assert!((f.dt - 1.0 / 60.0).abs() < 1e-12);
        for (p, q) in &f.poses {
            let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!((n - 1.0).abs() < 1e-9 && p.iter().all(|x| x.is_finite()));
        }
        // consecutive poses are one control step of flight apart (< 30 m/s)
        for w in f.poses.windows(2) {
            let d: f64 = (0..3).map(|k| (w[1].0[k] - w[0].0[k]).powi(2)).sum::<f64>().sqrt();
            assert!(d < 30.0 * f.dt, "jump of {d} m");
        }
    }
    let (_, none) = sim::evaluate_recorded(&cfg, track(), &eval, &mut act, 0).unwrap();
    assert!(none.is_empty());
}

#[test]
fn gate_offset_charges_each_pass_by_its_distance_from_the_centre() {
    let lambda = 7.0;
    let mut cfg = EnvConfig { track: "splits".into(), ..EnvConfig::default() };
    cfg.reward.gate_offset = lambda;
    let eval = EvalConfig { trials: 6, max_laps: 1, seed: 5, ..EvalConfig::default() };
    let pilot = ScriptedPilot::default();
    let r = evaluate(&cfg, Track::builtin("splits").unwrap(), &eval, &mut |v: &VecEnv, a: &mut [f32]| {
        pilot.act_batch(v, a)
    })
    .unwrap();
    let pass_term = sim::RewardTerms::NAMES.iter().position(|n| *n == "pass").unwrap();
    let mut checked = 0;
    for ep in r.episodes.iter().filter(|e| !matches!(e.outcome, sim::Outcome::Crashed(_))) {
        assert!(ep.gate_errors > 0 && ep.gate_error_sum > 0.0);
        let pass = cfg.reward.gate_pass * ep.gate_errors as f64 - lambda * ep.gate_error_sum;
        let got = ep.reward_terms[pass_term];
        assert!((got - pass).abs() < 1e-9, "{got} vs {pass}");
        checked += 1;
    }
    assert!(checked >= 5, "the pilot should fly most of its trials: {}", r.summary());
}
