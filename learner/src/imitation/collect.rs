//! Collecting imitation data: per env and per step the teacher acts with probability β and the
//! student otherwise; the stored label is *always* the teacher's action at the visited state.
//!
//! β = 1 is behaviour cloning (teacher rollouts); DAgger rounds lower it. Both policies act with
//! their mean (deterministic) action. The student's input window is rebuilt from the dataset
//! itself (only the newest frame of each env is observed: corners, or the frozen encoder's
//! embedding of the rendered view), which is the same code path that builds training minibatches.

use policy::Policy;
use sim::{EnvConfig, EpisodeStats, Rng, TEACHER_OBS_DIM, Track, VecEnv};

use crate::error::LearnerError;
use crate::imitation::aux_target;
use crate::imitation::dataset::{EpisodeRecorder, FrameDataset};
use crate::imitation::expert::Expert;
use crate::imitation::mixer::{Mixer, RollIn};
use crate::observe::{ActorInput, Observer, StudentObs};

/// What one collection pass did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CollectOutput {
    pub data: FrameDataset,
    /// Per stored sample: whether the teacher's action was executed.
    pub teacher_acted: Vec<bool>,
    /// Per stored sample, the executed action (only when asked for; tests replay with it).
    pub executed: Vec<f32>,
    /// Episodes that finished during the pass (behaviour = the β-mixture).
    pub episodes: Vec<EpisodeStats>,
}

impl CollectOutput {
    pub fn teacher_fraction(&self) -> f64 {
        let n = self.teacher_acted.len().max(1) as f64;
        self.teacher_acted.iter().filter(|t| **t).count() as f64 / n
    }
}

/// One pass of `steps_per_env` steps on `num_envs` fresh environments seeded with `env_seed`.
pub struct CollectSpec<'a> {
    /// Must have `student_obs = true`; `history` is the student's H.
    pub env: &'a EnvConfig,
    /// What a student frame is (corners, pixels or both).
    pub obs: &'a StudentObs,
    pub track: &'a Track,
    pub num_envs: usize,
    pub steps_per_env: usize,
    pub env_seed: u64,
    pub beta: f64,
    /// The teacher's roll-in at the start of episodes (off: the β-mixture from the first step).
    pub rollin: RollIn,
    pub record_executed: bool,
    /// Append the auxiliary odometry targets to every label ([`aux_target::write_labels`]).
    pub aux_labels: bool,
}

/// Rolls out the β-mixture of `teacher` (on the privileged state) and `student` (on the corner
/// history; may be `None` only when `beta == 1`). `rng` decides who acts, one draw per env per step.
pub fn collect(
    spec: &CollectSpec<'_>,
    teacher: &Expert,
    student: Option<&Policy>,
    rng: &mut Rng,
) -> Result<CollectOutput, LearnerError> {
    let env = spec.env;
    if let Expert::Learned(t) = teacher
        && t.obs_dim() != TEACHER_OBS_DIM
    {
        return Err(LearnerError::Config {
            key: "teacher",
            reason: "the expert must take the privileged state".into(),
        });
    }
    if !env.student_obs {
        return Err(LearnerError::Config {
            key: "env.student_obs",
            reason: "imitation needs corner frames".into(),
        });
    }
    if env.obs_noise.is_on() {
        return Err(LearnerError::Config {
            key: "env.obs_noise",
            reason:
                "labels are the teacher's action at the true state; observation noise is for teacher training"
                    .into(),
        });
    }
    if student.is_none() && spec.beta < 1.0 {
        return Err(LearnerError::Config { key: "il.beta", reason: "β < 1 needs a student to act".into() });
    }
    if let Some(s) = student
        && s.obs_dim() != spec.obs.window_dim(env)
    {
        return Err(LearnerError::Config {
            key: "il.history",
            reason: format!(
                "student takes {} inputs, env history gives {}",
                s.obs_dim(),
                spec.obs.window_dim(env)
            ),
        });
    }
    let n = spec.num_envs;
    let mut venv = VecEnv::with_track(env, spec.track.clone(), n, spec.env_seed)?.frames_only();
    let mut observer = Observer::new(&ActorInput::Student(spec.obs.clone()), &venv)?;
    observer.begin(&venv)?;
    let total = n * spec.steps_per_env;
    let label_dim = aux_target::label_dim(spec.aux_labels);
    let mut data = FrameDataset::new(observer.frame_dim(), label_dim, observer.pad());
    data.reserve(total);
    let mut out = CollectOutput {
        teacher_acted: Vec::with_capacity(total),
        executed: Vec::with_capacity(if spec.record_executed { total * 4 } else { 0 }),
        ..CollectOutput::default()
    };
    let mut rec = EpisodeRecorder::new(n);
    let (mut labels, mut student_act, mut actions) =
        (vec![0.0f32; n * 4], vec![0.0f32; n * 4], vec![0.0f32; n * 4]);
    let mut wide_labels = vec![0.0f32; if spec.aux_labels { n * label_dim } else { 0 }];
    let mut windows = Vec::with_capacity(n * spec.obs.window_dim(env));
    let mut acted = vec![false; n];
    let mut mixer = Mixer::new(n, spec.beta, spec.rollin, spec.env_seed);
    for _ in 0..spec.steps_per_env {
        teacher.label(&venv, &mut labels);
        let stored = if spec.aux_labels {
            aux_target::write_labels(&labels, venv.teacher_obs(), &mut wide_labels);
            &wide_labels
        } else {
            &labels
        };
        let idx = rec.record(&mut data, observer.frames(&venv), stored);
        mixer.choose(rng, &mut acted);
        if let Some(s) = student
            && acted.iter().any(|t| !t)
        {
            data.gather_windows(idx, env.history, &mut windows);
            s.mean_actions(&windows, n, &mut student_act)?;
        }
        for (e, &t) in acted.iter().enumerate() {
            let src = if t { &labels } else { &student_act };
            actions[e * 4..(e + 1) * 4].copy_from_slice(&src[e * 4..(e + 1) * 4]);
        }
        out.teacher_acted.extend_from_slice(&acted);
        if spec.record_executed {
            out.executed.extend_from_slice(&actions);
        }
        venv.step(&actions);
        observer.advance(&venv)?;
        rec.end_step(venv.terminated(), venv.truncated());
        mixer.end_step(venv.terminated(), venv.truncated());
        venv.drain_episodes_into(&mut out.episodes);
    }
    out.data = data;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use policy::burn::tensor::Device;
    use policy::{ActorConfig, NetConfig};
    use sim::TEACHER_OBS_DIM;

    fn policies(h: usize) -> (Policy, Policy) {
        let d = Device::flex();
        let mut t_cfg = ActorConfig::teacher(TEACHER_OBS_DIM);
        t_cfg.normalize_obs = false;
        let mut s_cfg = ActorConfig::student_corners(h);
        if let NetConfig::Tcn { tcn, hidden, .. } = &mut s_cfg.net {
            tcn.channels = 8;
            tcn.embed = 16;
            *hidden = vec![32];
        }
        (Policy::new(&t_cfg, 1, &d).unwrap(), Policy::new(&s_cfg, 2, &d).unwrap())
    }

    /// β-mixing is a per-env-per-step coin with the right bias, and every label is the teacher's
    /// action at the state actually visited — checked by replaying the executed actions.
    #[test]
    fn beta_mixing_statistics_and_teacher_labels() {
        let h = 4;
        let env = EnvConfig { student_obs: true, history: h, max_steps: 50, ..EnvConfig::default() };
        let track = Track::builtin("splits").unwrap();
        let (teacher, student) = policies(h);
        let (n, steps, beta) = (16, 100, 0.3);
        let obs = StudentObs::corners();
        let spec = CollectSpec {
            env: &env,
            obs: &obs,
            track: &track,
            num_envs: n,
            steps_per_env: steps,
            env_seed: 9,
            beta,
            rollin: RollIn::default(),
            record_executed: true,
            aux_labels: false,
        };
        let expert = Expert::Learned(Box::new(teacher.clone()));
        let out = collect(&spec, &expert, Some(&student), &mut Rng::new(4)).unwrap();
        assert_eq!(out.data.len(), n * steps);
        // Binomial(1600, 0.3): σ ≈ 0.0115; 4σ bounds.
        let frac = out.teacher_fraction();
        assert!((frac - beta).abs() < 0.046, "teacher fraction {frac}");
        // Per env the fraction is also near β (the coin is not per step for all envs at once).
        let per_env: Vec<f64> = (0..n)
            .map(|e| (0..steps).filter(|t| out.teacher_acted[t * n + e]).count() as f64 / steps as f64)
            .collect();
        assert!(per_env.iter().any(|f| (f - per_env[0]).abs() > 1e-9), "envs share one coin: {per_env:?}");

        let mut replay = VecEnv::with_track(&env, track.clone(), n, 9).unwrap();
        let mut want = vec![0.0f32; n * 4];
        let (mut student_differs, mut teacher_same) = (0, 0);
        for t in 0..steps {
            teacher.mean_actions(replay.teacher_obs(), n, &mut want).unwrap();
            for e in 0..n {
                let i = t * n + e;
                assert_eq!(out.data.label(i), &want[e * 4..(e + 1) * 4], "label of sample {i}");
                let exec = &out.executed[i * 4..(i + 1) * 4];
                if out.teacher_acted[i] {
                    teacher_same += (exec == out.data.label(i)) as usize;
                } else {
                    student_differs += (exec != out.data.label(i)) as usize;
                }
            }
            replay.step(&out.executed[t * n * 4..(t + 1) * n * 4]);
        }
        let n_teacher = out.teacher_acted.iter().filter(|x| **x).count();
        assert_eq!(teacher_same, n_teacher, "the teacher's action is executed when it acts");
        assert_eq!(student_differs, n * steps - n_teacher, "the student's own action otherwise");

        // β = 1 needs no student and never lets it act.
        let bc = collect(&CollectSpec { beta: 1.0, ..spec }, &expert, None, &mut Rng::new(4)).unwrap();
        assert_eq!(bc.teacher_fraction(), 1.0);
        assert!(collect(&CollectSpec { beta: 0.5, ..spec }, &expert, None, &mut Rng::new(4)).is_err());
        // A one-step roll-in on every episode with β = 0: the teacher acts on each env's first
        // step and on the first step after each episode ended, and never otherwise.
        let rollin = RollIn { prob: 1.0, max_steps: 1 };
        let ri =
            collect(&CollectSpec { beta: 0.0, rollin, ..spec }, &expert, Some(&student), &mut Rng::new(4))
                .unwrap();
        let teacher_steps = ri.teacher_acted.iter().filter(|t| **t).count();
        assert!(ri.teacher_acted[..n].iter().all(|t| *t), "every env's first step is rolled in");
        assert!(!ri.episodes.is_empty(), "episodes of 50 steps end in 100");
        assert!((n..=n + ri.episodes.len()).contains(&teacher_steps), "{teacher_steps} teacher steps");
        // The scripted pilot labels too; with β = 1 its rollouts are its own flights.
        let pilot = Expert::Scripted(sim::ScriptedPilot::default());
        let sp = collect(
            &CollectSpec { beta: 1.0, record_executed: true, ..spec },
            &pilot,
            None,
            &mut Rng::new(4),
        )
        .unwrap();
        let mut replay = VecEnv::with_track(&env, track.clone(), n, 9).unwrap();
        let mut want = vec![0.0f32; n * 4];
        for t in 0..steps {
            pilot.label(&replay, &mut want);
            assert_eq!(sp.data.label(t * n), &want[..4]);
            replay.step(&sp.executed[t * n * 4..(t + 1) * n * 4]);
        }
    }
}
