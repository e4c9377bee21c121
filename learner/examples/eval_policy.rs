//! Evaluate a saved teacher policy (`policy.bin`) with the paper's protocol (DESIGN §7):
//!
//! ```text
//! cargo run --release -p learner --example eval_policy -- --policy runs/t/policy.bin \
//!     [--track splits] [--trials 100] [--realistic]
//! ```

use learner::{ActorInput, evaluate_policy};
use policy::Policy;
use policy::burn::tensor::Device;
use sim::{AeroModel, EnvConfig, EvalConfig, Track};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let (mut path, mut track, mut trials, mut realistic) = (None, "splits".to_string(), 100, false);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--policy" => path = args.next(),
            "--track" => track = args.next().ok_or("--track needs a value")?,
            "--trials" => trials = args.next().ok_or("--trials needs a value")?.parse()?,
            "--realistic" => realistic = true,
            other => return Err(format!("unknown option {other}").into()),
        }
    }
    let path = path.ok_or("--policy is required")?;
    let policy = Policy::from_bytes(&std::fs::read(&path)?, &Device::flex())?;
    let mut env = EnvConfig { track: track.clone(), ..EnvConfig::default() };
    if realistic {
        env.aero = AeroModel::Realistic(Default::default());
    }
    let eval = EvalConfig { trials, ..EvalConfig::default() };
    let report = evaluate_policy(&policy, ActorInput::Teacher, &env, Track::builtin(&track)?, &eval)?;
    println!("{track}: {}", report.summary());
    Ok(())
}
