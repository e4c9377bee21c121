//! Where a student goes wrong: fly a saved student alone from the start and print, every few
//! steps, its action next to the teacher's label at the same state, and the drone's position.
//!
//! ```text
//! cargo run --release -p learner --example student_trace -- student.bin teacher.bin [track] [steps] [history]
//! ```

use learner::StudentObs;
use learner::imitation::{CollectSpec, Expert, collect};
use policy::Policy;
use policy::burn::tensor::Device;
use sim::{EnvConfig, Rng, Track, VecEnv};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let d = Device::flex();
    let student = Policy::from_bytes(&std::fs::read(&args[0])?, &d)?;
    let teacher = Policy::from_bytes(&std::fs::read(&args[1])?, &d)?;
    let name = args.get(2).cloned().unwrap_or_else(|| "splits".into());
    let steps: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(90);
    let h: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(32);
    let env = EnvConfig { student_obs: true, history: h, track: name.clone(), ..EnvConfig::default() };
    let track = Track::builtin(&name)?;
    // β = 0: the student flies alone; labels are the teacher's at the visited states.
    let spec = CollectSpec {
        env: &env,
        obs: &StudentObs::corners(),
        track: &track,
        num_envs: 1,
        steps_per_env: steps,
        env_seed: 5,
        beta: 0.0,
        rollin: learner::imitation::RollIn::default(),
        record_executed: true,
        aux_labels: false,
    };
    let out = collect(&spec, &Expert::Learned(Box::new(teacher.clone())), Some(&student), &mut Rng::new(1))?;
    let mut replay = VecEnv::with_track(&env, track, 1, 5)?;
    for t in 0..out.data.len() {
        let s = replay.envs()[0].state();
        let a = &out.executed[t * 4..t * 4 + 4];
        if t % 4 == 0 {
            println!(
                "t {t:3} pos [{:5.2} {:5.2} {:5.2}] vel [{:5.2} {:5.2} {:5.2}] | student {:5.2?} teacher {:5.2?}",
                s.position.x,
                s.position.y,
                s.position.z,
                s.velocity.x,
                s.velocity.y,
                s.velocity.z,
                a,
                out.data.label(t)
            );
        }
        replay.step(a);
        if replay.done()[0] {
            println!("ended at step {} after {} gates", t + 1, replay.envs()[0].stats().gates_passed);
            break;
        }
    }
    for e in &out.episodes {
        println!("episode: {:?} length {} gates {}", e.outcome, e.length, e.gates_passed);
    }
    Ok(())
}
