//! Where on the track a policy fails, and what its camera sees there. Flies the evaluation
//! protocol's trials and reports, per target gate: attempts, crashes (and their share of the
//! attempts), the share of frames in which all four / none of the target gate's corners are in the
//! image (before detector noise and dropouts), the corners of other gates in view (distractors,
//! the u-sorted list cannot tell them apart), the speed, and the angle between the camera's axis
//! and the gate's centre (the perception reward's δ), and where in the opening the policy passes
//! (distance from the centre where the path crosses the gate plane: mean, 90th percentile, max;
//! the drone's centre must stay within inner/2 − radius = 0.6 m of it on the default gates).
//!
//! ```text
//! cargo run --release -p learner --example gate_approach -- POLICY [track] [trials] [obs]
//! ```
//!
//! A student policy (TCN) is fed frames of `obs` (corners, the default; state, corners-velocity,
//! corners-odometry or corners-imu for the diagnostic students) with its own history; a teacher the
//! state.

use learner::eval::MeanActor;
use learner::{ActorInput, ObsMode, StudentObs};
use policy::burn::tensor::Device;
use policy::{NetConfig, Policy};
use sim::{BatchPolicy, EnvConfig, EvalConfig, Track, VecEnv};

#[derive(Default, Clone)]
struct GateStats {
    frames: u64,
    all_four: u64,
    none: u64,
    distractors: u64,
    speed: f64,
    camera_angle: f64,
    /// distance from the gate's centre at each pass, m
    pass_offsets: Vec<f64>,
}

/// What the last call saw of one env, to find the step that passed a gate.
#[derive(Clone, Copy)]
struct Last {
    gates_passed: u32,
    next_gate: usize,
    position: [f64; 3],
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args.first().ok_or("usage: gate_approach POLICY [track] [trials]")?;
    let name = args.get(1).cloned().unwrap_or_else(|| "splits".into());
    let trials: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(100);
    let mode = match args.get(3).map_or("corners", String::as_str) {
        "corners" => ObsMode::Corners,
        "state" => ObsMode::State,
        "corners-velocity" => ObsMode::CornersVelocity,
        "corners-odometry" => ObsMode::CornersOdometry,
        "corners-imu" => ObsMode::CornersImu,
        other => {
            return Err(format!(
                "obs {other}: one of corners, state, corners-velocity, corners-odometry, corners-imu"
            )
            .into());
        }
    };
    let policy = Policy::from_bytes(&std::fs::read(path)?, &Device::flex())?;
    let mut env = EnvConfig { track: name.clone(), ..EnvConfig::default() };
    let input = match &policy.config().net {
        NetConfig::Tcn { tcn, .. } => {
            env.history = tcn.history;
            env.student_obs = true;
            ActorInput::Student(StudentObs::new(mode, None)?)
        }
        _ => ActorInput::Teacher,
    };
    let track = Track::builtin(&name)?;
    let n_gates = track.gates.len();
    let eval = EvalConfig { trials, ..EvalConfig::default() };
    let mut actor = MeanActor::new(&policy, input);
    let mut stats = vec![GateStats::default(); n_gates];
    let mut last: Vec<Option<Last>> = Vec::new();
    let mut observe = |venv: &VecEnv, actions: &mut [f32]| {
        let sh = venv.shared();
        last.resize(venv.envs().len(), None);
        for ((env, done), seen) in venv.envs().iter().zip(venv.done()).zip(last.iter_mut()) {
            if *done {
                *seen = None;
                continue;
            }
            let s = env.state();
            let passed = env.stats().gates_passed;
            if let Some(l) = seen.filter(|l| passed == l.gates_passed + 1) {
                // the crossing of the gate plane lies between the last position and this one
                let gate = &env.track().gates[l.next_gate];
                let (a, b) = (gate.to_local(&l.position.into()), gate.to_local(&s.position));
                let t = if b.x != a.x { (-a.x / (b.x - a.x)).clamp(0.0, 1.0) } else { 0.0 };
                let cross = a + (b - a) * t;
                stats[l.next_gate].pass_offsets.push(cross.y.hypot(cross.z));
            }
            *seen =
                Some(Last { gates_passed: passed, next_gate: env.next_gate(), position: s.position.into() });
            let r = s.rotation();
            let target = env.next_gate();
            let in_view = |g: usize| {
                env.track().gates[g]
                    .corners()
                    .iter()
                    .filter(|c| sh.camera.project(&s.position, &r, c).is_some())
                    .count()
            };
            let own = in_view(target);
            let st = &mut stats[target];
            st.frames += 1;
            st.all_four += u64::from(own == 4);
            st.none += u64::from(own == 0);
            st.distractors += (0..n_gates).filter(|&g| g != target).map(|g| in_view(g) as u64).sum::<u64>();
            st.speed += s.velocity.norm();
            let to_gate = env.track().gates[target].center - s.position;
            st.camera_angle += sh.camera.axis_world(&r).angle(&to_gate).to_degrees();
        }
        actor.act(venv, actions);
    };
    let report = sim::evaluate(&env, track, &eval, &mut observe)?;
    println!("{path} on {name}: {}", report.summary());
    let records = sim::gate_records(&report, n_gates);
    println!(
        "gate | attempts | crashes (share) | all 4 corners in view | none in view | other corners in view | speed [m/s] | camera axis to gate [deg] | pass offset mean / p90 / max [m]"
    );
    for (g, st) in stats.iter_mut().enumerate() {
        let f = st.frames.max(1) as f64;
        st.pass_offsets.sort_by(f64::total_cmp);
        let n = st.pass_offsets.len();
        let offsets = if n == 0 {
            "-".to_string()
        } else {
            let mean = st.pass_offsets.iter().sum::<f64>() / n as f64;
            format!(
                "{mean:.2} / {:.2} / {:.2}",
                st.pass_offsets[(n * 9 / 10).min(n - 1)],
                st.pass_offsets[n - 1]
            )
        };
        println!(
            "{g} | {} | {} ({:.2}) | {:.0} % | {:.0} % | {:.1} | {:.1} | {:.0} | {offsets}",
            records[g].attempts,
            records[g].crashes,
            records[g].crashes as f64 / records[g].attempts.max(1) as f64,
            100.0 * st.all_four as f64 / f,
            100.0 * st.none as f64 / f,
            st.distractors as f64 / f,
            st.speed / f,
            st.camera_angle / f
        );
    }
    Ok(())
}
