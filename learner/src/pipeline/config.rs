//! The pipeline's configuration: method, observation mode, H, the three phases and the final
//! evaluation, with the `quick` and `paper` presets. Derived quantities live here, in one place.

use std::path::PathBuf;

use policy::{ActorConfig, NetConfig};
use serde::{Deserialize, Serialize};
use sim::{EnvConfig, EvalConfig, FilterTuning, RenderConfig, ScriptedPilot, TEACHER_OBS_DIM};

use crate::encoder_pretrain::PretrainConfig;
use crate::error::LearnerError;
use crate::finetune::{FinetuneConfig, RlMethod};
use crate::imitation::{IlMethod, ImitationConfig};
pub use crate::observe::ObsMode;
use crate::ppo::PpoConfig;
use crate::teacher::TeacherConfig;

/// The methods of the paper's Table 1 (plus vanilla fine-tuning).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Behaviour cloning only.
    Bc,
    /// DAgger only.
    Dagger,
    /// BC, then PIRLNav fine-tuning.
    Pirlnav,
    /// DAgger, then plain PPO.
    Vanilla,
    /// PPO on a fresh student for the IL + RL budget.
    Scratch,
    /// DAgger, then Algorithm 1.
    #[default]
    Ours,
}

impl Method {
    pub const ALL: [Method; 6] =
        [Method::Bc, Method::Dagger, Method::Pirlnav, Method::Vanilla, Method::Scratch, Method::Ours];

    pub fn name(self) -> &'static str {
        match self {
            Method::Bc => "bc",
            Method::Dagger => "dagger",
            Method::Pirlnav => "pirlnav",
            Method::Vanilla => "vanilla",
            Method::Scratch => "scratch",
            Method::Ours => "ours",
        }
    }

    pub fn il(self) -> Option<IlMethod> {
        match self {
            Method::Bc | Method::Pirlnav => Some(IlMethod::Bc),
            Method::Dagger | Method::Vanilla | Method::Ours => Some(IlMethod::Dagger),
            Method::Scratch => None,
        }
    }

    pub fn rl(self) -> Option<RlMethod> {
        match self {
            Method::Bc | Method::Dagger => None,
            Method::Pirlnav => Some(RlMethod::Pirlnav),
            Method::Vanilla => Some(RlMethod::Vanilla),
            Method::Scratch => Some(RlMethod::Scratch),
            Method::Ours => Some(RlMethod::Ours),
        }
    }

    /// A teacher is needed exactly when there is an imitation phase.
    pub fn needs_teacher(self) -> bool {
        self.il().is_some()
    }
}

/// Phase I: load a teacher, train one, or use the scripted pilot as the expert.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeacherPhase {
    /// A trained teacher (`policy.bin` of `bootfly train teacher` or another run); skips training.
    pub path: Option<PathBuf>,
    /// Imitate `sim::ScriptedPilot` instead of a learned teacher (no Phase I): slow but safe,
    /// a stand-in while no teacher races well.
    pub pilot: Option<ScriptedPilot>,
    /// Training settings; its `env` and `seed` are replaced by the pipeline's.
    pub train: TeacherConfig,
}

/// The camera of pixel students (`obs = "pixels"` or `"both"`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PixelsConfig {
    /// A frozen encoder artifact (`bootfly pretrain-encoder`). Without one the pipeline pretrains
    /// an encoder with `pretrain` into `<run>/encoder/encoder.bin` first.
    pub encoder: Option<PathBuf>,
    /// The scene the student's camera renders; its resolution must be the encoder's.
    pub render: RenderConfig,
    pub pretrain: PretrainConfig,
}

/// One pipeline run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    pub method: Method,
    pub obs: ObsMode,
    /// H, the student's history length.
    pub history: usize,
    pub seed: u64,
    /// The environment of every phase (`track` names it; `student_obs` and `history` are set per
    /// phase from `obs` and `history`).
    pub env: EnvConfig,
    pub teacher: TeacherPhase,
    /// Renderer and frozen encoder of pixel students (unused with corners).
    pub pixels: PixelsConfig,
    /// The on-board state estimator of `obs = "corners_ekf"` (unused otherwise).
    pub filter: FilterTuning,
    /// An imitation-trained student (`student.bin` / `il/student.bin` of another run) to start RL
    /// from: skips Phase II (and Phase I, unless `teacher.path` or `teacher.pilot` is given for
    /// the table). Lets several fine-tuning methods share one imitation phase.
    pub il_init: Option<PathBuf>,
    /// The student's architecture (its TCN history must be `history`).
    pub student: ActorConfig,
    pub il: ImitationConfig,
    pub rl: FinetuneConfig,
    /// The final evaluation protocol (paper: 100 trials, 10 laps or 3000 steps).
    pub eval: EvalConfig,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self::paper(Method::Ours, "splits")
    }
}

fn set_student_history(student: &mut ActorConfig, h: usize) {
    if let NetConfig::Tcn { tcn, .. } = &mut student.net {
        tcn.history = h;
    }
}

impl PipelineConfig {
    /// The paper's budgets: 5M IL + 5M RL samples (RL from scratch gets all 10M), H = 32,
    /// evaluation with 100 trials of 10 laps / 3000 steps. Teacher: phase I's defaults; imitation:
    /// [`ImitationConfig::paper_schedule`].
    pub fn paper(method: Method, track: &str) -> Self {
        let env = EnvConfig { track: track.to_string(), ..EnvConfig::default() };
        let mut cfg = Self {
            method,
            obs: ObsMode::Corners,
            history: 32,
            seed: 1,
            env,
            teacher: TeacherPhase::default(),
            pixels: PixelsConfig::default(),
            filter: FilterTuning::default(),
            il_init: None,
            student: ActorConfig::student_corners(32),
            il: ImitationConfig::paper_schedule(),
            rl: FinetuneConfig::default(),
            eval: EvalConfig::default(),
        };
        cfg.il.method = method.il().unwrap_or_default();
        cfg
    }

    /// Minutes on 2 cores: a short teacher, 200k IL + 200k RL samples, small evaluations. For
    /// checking the chain end to end, not for the paper's numbers.
    pub fn quick(method: Method, track: &str) -> Self {
        let mut cfg = Self::paper(method, track);
        let t = &mut cfg.teacher.train;
        t.total_steps = 1_000_000;
        t.num_envs = 64;
        t.rollout_steps = 128;
        t.checkpoint_every = 20;
        t.eval = EvalConfig { trials: 0, ..EvalConfig::default() };
        // Four short rounds: the library's plain schedule (β halving, one decay) suits them.
        cfg.il = ImitationConfig { method: cfg.il.method, ..ImitationConfig::default() };
        cfg.il.total_steps = 200_000;
        cfg.il.num_envs = 32;
        cfg.il.rounds = 4;
        cfg.il.epochs = 2.0;
        cfg.il.norm_samples = 20_000;
        cfg.il.eval = EvalConfig { trials: 8, max_steps: 600, ..EvalConfig::default() };
        cfg.rl.total_steps = 200_000;
        cfg.rl.num_envs = 32;
        cfg.rl.rollout_steps = 128;
        cfg.rl.ppo = PpoConfig { epochs: 3, minibatches: 4, ..PpoConfig::default() };
        cfg.rl.adaptive.interval = 5;
        cfg.rl.eval = EvalConfig { trials: 8, max_steps: 600, ..EvalConfig::default() };
        cfg.rl.select = EvalConfig { trials: 16, max_steps: 600, ..cfg.rl.select };
        cfg.rl.eval_every = 5;
        cfg.rl.checkpoint_every = 10;
        cfg.eval = EvalConfig { trials: 20, max_steps: 1500, ..EvalConfig::default() };
        cfg
    }

    /// A preset by name (`quick`, `paper`).
    pub fn preset(name: &str, method: Method, track: &str) -> Result<Self, LearnerError> {
        match name {
            "quick" => Ok(Self::quick(method, track)),
            "paper" => Ok(Self::paper(method, track)),
            other => Err(LearnerError::Config {
                key: "preset",
                reason: format!("unknown preset `{other}` (quick, paper)"),
            }),
        }
    }

    /// Changes what the student sees, and its TCN streams to match: corners (32 floats a frame),
    /// the encoder's embedding (`pixels.pretrain.embed` wide; a given encoder artifact is checked
    /// against it when loaded), or both, each through its own TCN stream. A TCN still in one of
    /// the default layouts takes the new input's (embeddings alone, with or without their change:
    /// no per-frame first layer, see [`policy::TcnConfig::with_default_layout`]); a layout set by
    /// hand is kept.
    pub fn set_obs(&mut self, mode: ObsMode) {
        self.obs = mode;
        let want = self.student_streams();
        if let NetConfig::Tcn { tcn, .. } = &mut self.student.net {
            tcn.streams = want;
            let defaults = [tcn.with_default_layout(false), tcn.with_default_layout(true)];
            if defaults.iter().any(|d| tcn.same_layout(d)) {
                *tcn = tcn.with_default_layout(matches!(mode, ObsMode::Pixels | ObsMode::PixelsDelta));
            }
        }
    }

    /// The TCN streams the student needs for `obs`.
    pub fn student_streams(&self) -> Vec<usize> {
        let (corners, embed) = (self.env.corner_dim(), self.pixels.pretrain.embed);
        match self.obs {
            ObsMode::Corners => vec![corners],
            ObsMode::Pixels => vec![embed],
            ObsMode::PixelsDelta => vec![2 * embed],
            ObsMode::Both => vec![corners, embed],
            ObsMode::State => vec![sim::TEACHER_OBS_DIM],
            ObsMode::CornersDelta => vec![2 * corners],
            m @ (ObsMode::CornersAction
            | ObsMode::CornersVelocity
            | ObsMode::CornersOdometry
            | ObsMode::CornersImu
            | ObsMode::CornersEkf) => {
                vec![corners + m.appended_len()]
            }
        }
    }

    /// Changes H everywhere it appears (the student's TCN and the envs).
    pub fn set_history(&mut self, h: usize) {
        self.history = h;
        set_student_history(&mut self.student, h);
    }

    /// Makes the derived fields agree with the primary ones: the IL method follows `method`, the
    /// teacher trains on this env and seed. Called before validation and before writing the
    /// resolved config.
    pub fn resolve(&mut self) {
        if let Some(m) = self.method.il() {
            self.il.method = m;
        }
        self.teacher.train.env = self.env.clone();
        self.teacher.train.env.student_obs = false;
        self.teacher.train.seed = self.seed;
    }

    pub fn validate(&self) -> Result<(), LearnerError> {
        let bad = |key, reason: String| Err(LearnerError::Config { key, reason });
        if self.history == 0 {
            return bad("history", "must be ≥ 1".into());
        }
        self.env.validate()?;
        if let Some(field) = self.filter.invalid_field() {
            return bad("filter", format!("filter.{field} must be finite and ≥ 0"));
        }
        if self.filter.fill_missing && self.env.camera.order != sim::CornerOrder::U {
            return bad(
                "filter.fill_missing",
                "fills the u-sorted corner frame: needs camera.order \"u\"".into(),
            );
        }
        if self.env.imu_noise.is_on() && !self.obs.reads_imu() {
            return bad(
                "env.imu_noise",
                format!("{:?} frames carry no attitude or body rates for it to corrupt", self.obs),
            );
        }
        if self.env.obs_noise.is_on() {
            // Teacher labels and the asymmetric critic need the true privileged state.
            return bad(
                "env.obs_noise",
                "student phases need the true state: use teacher.train.obs_noise".into(),
            );
        }
        let streams = self.student_streams();
        let want = self.history * streams.iter().sum::<usize>();
        if self.student.obs_dim() != want {
            return bad(
                "student",
                format!(
                    "the student takes {} inputs, H × {:?} frame is {want}",
                    self.student.obs_dim(),
                    self.obs
                ),
            );
        }
        if let NetConfig::Tcn { tcn, .. } = &self.student.net
            && tcn.streams != streams
        {
            return bad(
                "student.net.tcn.streams",
                format!("{:?} for {:?} frames, need {streams:?}", tcn.streams, self.obs),
            );
        }
        if self.student.ensemble == 0 {
            return bad("student.ensemble", "must be ≥ 1".into());
        }
        crate::imitation::aux_target::check_ensemble(self.student.ensemble, self.il.aux_weight)?;
        self.student.validate()?;
        if self.obs.uses_pixels() {
            if self.pixels.encoder.is_none() {
                self.pixels.pretrain.validate(&self.pixels.render)?;
            }
            self.pixels
                .render
                .validate()
                .map_err(|e| LearnerError::Config { key: "pixels.render", reason: e.to_string() })?;
        }
        if self.teacher.path.is_some() && self.teacher.pilot.is_some() {
            return bad("teacher.pilot", "give either a teacher path or the scripted pilot".into());
        }
        if self.il_init.is_some() && (self.method.il().is_none() || self.method.rl().is_none()) {
            return bad("il_init", format!("`{}` has no imitation phase followed by RL", self.method.name()));
        }
        if self.trains_teacher() {
            self.teacher.train.validate()?;
            if self.teacher.train.actor.obs_dim() != TEACHER_OBS_DIM {
                return bad("teacher.train.actor", "the teacher sees the privileged state".into());
            }
        }
        if self.method.il().is_some() && self.il_init.is_none() {
            self.il.validate()?;
        }
        if let Some(method) = self.method.rl() {
            self.rl.validate()?;
            if method == RlMethod::Ours {
                self.rl.adaptive.check_rollout_window(self.rl.rollout_steps, self.env.max_steps)?;
            }
        }
        if self.eval.trials == 0 {
            return bad("eval.trials", "the final evaluation needs ≥ 1 trial".into());
        }
        Ok(())
    }

    /// Whether Phase I trains a teacher (none is given and imitation needs one).
    pub fn trains_teacher(&self) -> bool {
        self.method.needs_teacher()
            && self.il_init.is_none()
            && self.teacher.path.is_none()
            && self.teacher.pilot.is_none()
    }

    /// Whether a teacher (trained, loaded or scripted) takes part: imitation needs one, and a
    /// given one is evaluated for the table.
    pub fn has_teacher(&self) -> bool {
        self.method.needs_teacher()
            && (self.il_init.is_none() || self.teacher.path.is_some() || self.teacher.pilot.is_some())
    }

    /// The student's environment (corner history of length H).
    pub fn student_env(&self) -> EnvConfig {
        EnvConfig { student_obs: true, history: self.history, ..self.env.clone() }
    }

    /// The RL phase's settings: RL from scratch trains on the whole IL + RL budget.
    pub fn rl_phase(&self) -> FinetuneConfig {
        let mut rl = self.rl.clone();
        if self.method == Method::Scratch {
            rl.total_steps += self.il.total_steps;
        }
        rl
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use policy::TcnConfig;

    #[test]
    fn the_tcn_layout_follows_the_input_unless_set_by_hand() {
        let tcn = |c: &PipelineConfig| match &c.student.net {
            NetConfig::Tcn { tcn, .. } => tcn.clone(),
            other => panic!("{other:?}"),
        };
        let mut c = PipelineConfig::paper(Method::Dagger, "splits");
        assert!(tcn(&c).same_layout(&TcnConfig::corners(32)), "corners: a per-frame first layer");
        c.set_obs(ObsMode::Pixels);
        assert!(tcn(&c).same_layout(&TcnConfig::paper_strided(32)), "embeddings: all kernel 3");
        assert_eq!(tcn(&c).streams, [128]);
        c.set_obs(ObsMode::Both);
        assert!(tcn(&c).same_layout(&TcnConfig::corners(32)));
        if let NetConfig::Tcn { tcn, .. } = &mut c.student.net {
            (tcn.dilations, tcn.strides, tcn.kernels) = (vec![1, 2, 4], vec![1, 1, 1], Vec::new());
        }
        c.set_obs(ObsMode::Pixels);
        assert_eq!((tcn(&c).dilations, tcn(&c).strides), (vec![1, 2, 4], vec![1, 1, 1]), "kept");
    }

    #[test]
    fn methods_map_to_phases_and_presets_validate() {
        assert_eq!(Method::Pirlnav.il(), Some(IlMethod::Bc));
        assert_eq!(Method::Ours.il(), Some(IlMethod::Dagger));
        assert_eq!(Method::Dagger.rl(), None);
        assert!(!Method::Scratch.needs_teacher());
        for m in Method::ALL {
            for preset in ["quick", "paper"] {
                let mut c = PipelineConfig::preset(preset, m, "splits").unwrap();
                c.resolve();
                c.validate().unwrap_or_else(|e| panic!("{preset}/{m:?}: {e}"));
                let text = toml::to_string_pretty(&c).unwrap();
                let back: PipelineConfig = toml::from_str(&text).unwrap();
                assert_eq!(back, c, "{preset}/{m:?} round-trips through TOML");
            }
        }
        let mut c = PipelineConfig::quick(Method::Scratch, "splits");
        assert_eq!(c.rl_phase().total_steps, c.il.total_steps + c.rl.total_steps);
        c.set_history(8);
        assert!(c.validate().is_ok());
        c.history = 16;
        assert!(matches!(c.validate(), Err(LearnerError::Config { key: "student", .. })));
        c.set_history(16);
        c.obs = ObsMode::Pixels;
        assert!(matches!(c.validate(), Err(LearnerError::Config { key: "student", .. })));
        c.set_obs(ObsMode::Both);
        assert!(c.validate().is_ok());
        assert_eq!(c.student.obs_dim(), 16 * (32 + 128));
        assert!(PipelineConfig::preset("huge", Method::Ours, "splits").is_err());
        // The on-board filter's tuning is a table of stds and bounds: none may be negative.
        let mut c = PipelineConfig::preset("paper", Method::Ours, "splits").unwrap();
        c.filter.position = -0.1;
        match c.validate() {
            Err(LearnerError::Config { key: "filter", reason }) => {
                assert!(reason.contains("filter.position"))
            }
            other => panic!("{other:?}"),
        }
        let parsed: PipelineConfig = toml::from_str("[filter]\nposition = 0.03\n").unwrap();
        assert_eq!(parsed.filter, FilterTuning { position: 0.03, ..FilterTuning::default() });
        assert!(toml::from_str::<PipelineConfig>("[filter]\nposition_noise = 0.03\n").is_err());
        let parsed: PipelineConfig =
            toml::from_str("[filter]\nrates = \"model\"\nrate_noise = 0.02\n").unwrap();
        let no_gyro =
            FilterTuning { rates: sim::RateSource::Model, rate_noise: 0.02, ..FilterTuning::default() };
        assert_eq!(parsed.filter, no_gyro);
        assert!(toml::from_str::<PipelineConfig>("[filter]\nrates = \"imu\"\n").is_err());
        let parsed: PipelineConfig = toml::from_str("[filter.aero.realistic]\nrotor_drag = 1e-5\n").unwrap();
        let coeffs = sim::AeroCoeffs { rotor_drag: 1e-5, ..sim::AeroCoeffs::default() };
        assert_eq!(parsed.filter.aero, sim::AeroModel::Realistic(coeffs));
        c.filter = FilterTuning { rate_noise: f64::NAN, ..FilterTuning::default() };
        assert!(matches!(c.validate(), Err(LearnerError::Config { key: "filter", .. })));
        // α from training episodes needs windows that full-length episodes can end in.
        let mut c = PipelineConfig::preset("paper", Method::Ours, "splits").unwrap();
        c.rl.adaptive.alpha_source = crate::finetune::AlphaSource::Rollout;
        assert!(matches!(c.validate(), Err(LearnerError::Config { key: "rl.adaptive.alpha_source", .. })));
        c.rl.adaptive.interval = 24;
        assert!(c.validate().is_ok());
        // Observation error is for the teacher's own training, never the student phases' env.
        let noise = sim::ObsNoise { position: 0.1, ..sim::ObsNoise::default() };
        let mut c = PipelineConfig::quick(Method::Dagger, "splits");
        c.teacher.train.obs_noise = noise;
        assert!(c.validate().is_ok());
        c.env.obs_noise = noise;
        assert!(matches!(c.validate(), Err(LearnerError::Config { key: "env.obs_noise", .. })));
        // IMU noise needs a frame that reads the IMU.
        let mut c = PipelineConfig::quick(Method::Dagger, "splits");
        c.env.imu_noise = sim::ImuNoise { gyro: 0.02, ..sim::ImuNoise::default() };
        assert!(matches!(c.validate(), Err(LearnerError::Config { key: "env.imu_noise", .. })));
        c.set_obs(ObsMode::CornersImu);
        assert!(c.validate().is_ok());
        c.env.imu_noise.gyro = f64::NAN;
        assert!(matches!(c.validate(), Err(LearnerError::Sim(e)) if e.key() == Some("env.imu_noise.gyro")));
        // An ensemble student trains without the auxiliary loss (it reads one embedding).
        let mut c = PipelineConfig::quick(Method::Dagger, "splits");
        c.student.ensemble = 3;
        assert!(c.validate().is_ok());
        c.il.aux_weight = 0.5;
        assert!(matches!(c.validate(), Err(LearnerError::Config { key: "il.aux_weight", .. })));
        c.student.ensemble = 0;
        assert!(matches!(c.validate(), Err(LearnerError::Config { key: "student.ensemble", .. })));
    }
}
