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
