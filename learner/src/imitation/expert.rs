//! Who labels the imitation data: a trained teacher policy (Phase I) or the simulator's scripted
//! pilot. Both act on the privileged state; the student never sees it.

use policy::Policy;
use sim::{BatchPolicy, ScriptedPilot, VecEnv};

/// The expert the student imitates.
#[derive(Clone, Debug)]
pub enum Expert {
    /// A state-based policy; its mean action is the label.
    Learned(Box<Policy>),
    /// `sim::ScriptedPilot` — slow but safe; lets the IL/RL phases be exercised without a teacher.
    Scripted(ScriptedPilot),
}

impl Expert {
    /// Labels (E × 4) for the current state of every env of `env`.
    ///
    /// # Panics
    /// If a learned expert does not take the privileged state (checked where experts are built).
    pub fn label(&self, env: &VecEnv, out: &mut [f32]) {
        match self {
            Expert::Learned(p) => p
                .mean_actions(env.teacher_obs(), env.num_envs(), out)
                .expect("the expert takes the privileged state"),
            Expert::Scripted(pilot) => pilot.act_batch(env, out),
        }
    }
}

impl BatchPolicy for &Expert {
    fn act(&mut self, env: &VecEnv, actions: &mut [f32]) {
        self.label(env, actions)
    }
}
