//! Is a corner student's error variance or bias? Flies the evaluation protocol with the mean of
//! several students' actions (each a deterministic policy on the same corner history) and, for
//! scale, each student alone on the same starts:
//!
//! ```text
//! cargo run --release -p learner --example student_ensemble -- [--seed S] [--trials N] A.bin B.bin ...
//! ```

use learner::{ActorInput, Observer, StudentObs};
use policy::burn::tensor::Device;
use policy::{NetConfig, Policy};
use sim::{EnvConfig, EvalConfig, EvalReport, Track, VecEnv};

fn fly(students: &[Policy], env: &EnvConfig, track: &Track, eval: &EvalConfig) -> Result<EvalReport, String> {
    let input = ActorInput::Student(StudentObs::corners());
    let mut observer: Option<Observer> = None;
    let mut sum: Vec<f32> = Vec::new();
    let mut one: Vec<f32> = Vec::new();
    let mut act = |venv: &VecEnv, out: &mut [f32]| {
        let obs = match &mut observer {
            Some(o) => {
                o.advance(venv).expect("observer matches the env");
                o
            }
            None => {
                let mut o = Observer::new(&input, venv).expect("corner observer");
                o.begin(venv).expect("observer starts");
                observer.insert(o)
            }
        };
        let n = venv.num_envs();
        sum.clear();
        sum.resize(n * 4, 0.0);
        one.resize(n * 4, 0.0);
        for s in students {
            s.mean_actions(obs.actor_obs(venv), n, &mut one).expect("student shapes match");
            sum.iter_mut().zip(&one).for_each(|(a, b)| *a += b);
        }
        let k = students.len() as f32;
        out.iter_mut().zip(&sum).for_each(|(o, s)| *o = s / k);
    };
    sim::evaluate(&sim::eval_env_config(env, eval), track.clone(), eval, &mut act).map_err(|e| e.to_string())
}

fn line(label: &str, r: &EvalReport, gates: usize) -> String {
    let per_gate: Vec<String> =
        sim::gate_records(r, gates).iter().map(|g| format!("{}/{}", g.crashes, g.attempts)).collect();
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".into());
    format!(
        "{label:<24} SR {:>5.1}%  MGE {}  LT {}  laps {:.2}  return {:>6.1}  crashes by gate {}",
        r.success_rate,
        opt(r.mean_gate_error),
        opt(r.lap_time),
        r.mean_laps,
        r.mean_return,
        per_gate.join(" ")
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let mut eval = EvalConfig::default();
    let mut paths = Vec::new();
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seed" => eval.seed = args.next().ok_or("--seed needs a value")?.parse()?,
            "--trials" => eval.trials = args.next().ok_or("--trials needs a value")?.parse()?,
            p => paths.push(p.to_string()),
        }
    }
    if paths.len() < 2 {
        return Err("give two or more student policies".into());
    }
    let students = paths
        .iter()
        .map(|p| Ok(Policy::from_bytes(&std::fs::read(p)?, &Device::flex())?))
        .collect::<Result<Vec<_>, Box<dyn std::error::Error>>>()?;
    let NetConfig::Tcn { tcn, .. } = &students[0].config().net else {
        return Err("not a TCN student".into());
    };
    let env = EnvConfig { student_obs: true, history: tcn.history, ..EnvConfig::default() };
    let track = Track::builtin(&env.track)?;
    for (p, s) in paths.iter().zip(&students) {
        println!("{}", line(p, &fly(std::slice::from_ref(s), &env, &track, &eval)?, track.gates.len()));
    }
    let label = format!("mean of {}", students.len());
    println!("{}", line(&label, &fly(&students, &env, &track, &eval)?, track.gates.len()));
    Ok(())
}
