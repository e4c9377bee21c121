//! Argument definitions.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

#[derive(Parser, Debug)]
#[command(
    name = "bootfly",
    version,
    about = "Teach drones to race from vision: RL bootstrapped with imitation"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Evaluate a pilot with the paper's protocol and print SR / MGE / LT.
    Eval(EvalArgs),
    /// Join trained policies (e.g. an imitation run's `il/snapshots/`) into one ensemble policy.
    Ensemble(crate::commands::ensemble::EnsembleArgs),
    /// Fly the scripted pilot and write the camera's rendered frames as PNG files.
    Render(RenderArgs),
    /// Pretrain the compact image encoder on rendered frames and write the frozen artifact.
    PretrainEncoder(crate::commands::pretrain_encoder::PretrainEncoderArgs),
    /// Serve the learner (PPO on batches from remote actors) for a run config.
    Learner(crate::commands::learner::LearnerArgs),
    /// Run a stateless rollout worker for a coordinator.
    Actor(crate::commands::actor::ActorArgs),
    /// Serve the coordinator (plan, budgets, actors, evaluations, status, MCAP log).
    Coordinator(crate::commands::coordinator::CoordinatorArgs),
    /// Print a run's status (phase, samples/budget, policy version, evaluation, actors).
    Status(crate::commands::status::StatusArgs),
    /// Start the coordinator, the learner and N actor processes on loopback and train.
    Train(crate::commands::train::TrainArgs),
    /// Teacher → imitation (BC / DAgger) → RL (ours, PIRLNav, vanilla, scratch) in one process,
    /// into a run directory with metrics, checkpoints, an evaluation table and SVG curves.
    Pipeline(crate::commands::pipeline::PipelineArgs),
    /// Split one student budget between imitation and RL at several fractions (paper Fig. 5,
    /// right): one pipeline run per fraction, then sweep.csv and sweep.svg.
    Sweep(crate::commands::sweep::SweepArgs),
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum PilotKind {
    /// the geometric reference pilot on the privileged state
    Scripted,
}

/// `policy::DeterministicAction` on the command line.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeterministicArg {
    /// the Gaussian's centre (the tanh network output)
    Mean,
    /// the mean of the clamped action the simulator executes under the policy's own noise
    ExecutedMean,
}

impl From<DeterministicArg> for policy::DeterministicAction {
    fn from(a: DeterministicArg) -> Self {
        match a {
            DeterministicArg::Mean => policy::DeterministicAction::Mean,
            DeterministicArg::ExecutedMean => policy::DeterministicAction::ExecutedMean,
        }
    }
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimMode {
    /// the training model (linear drag)
    Nominal,
    /// nominal plus BEM-inspired aerodynamic terms
    Realistic,
}

/// Options shared by every command that builds environments.
#[derive(Args, Debug, Clone)]
pub struct EnvArgs {
    /// builtin track (splits, figure8, kidney) or a path to a track TOML file [default: splits;
    /// with `eval --run`, the run's]
    #[arg(long)]
    pub track: Option<String>,
    /// environment config TOML (sim::EnvConfig); flags below override it
    #[arg(long)]
    pub env_config: Option<PathBuf>,
    #[arg(long, value_enum)]
    pub mode: Option<SimMode>,
    /// vehicle TOML (sim::VehicleParams; none is shipped: the default is the Kingfisher)
    #[arg(long)]
    pub vehicle: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    #[arg(long, value_enum, default_value = "scripted")]
    pub pilot: PilotKind,
    /// a trained policy (`policy.bin`, `student.bin`) to fly instead of the pilot: a teacher on
    /// the privileged state, or a student over its H frames of `--obs`
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// a `bootfly pipeline` run directory: fly its student (`student.bin` unless `--policy`) with
    /// the observation, filter and environment of its `config.toml` (`--track`, `--mode` and
    /// `--vehicle` still apply; a run on a track file flies the track its config carries) and,
    /// for pixels, its encoder — instead of retyping them as flags
    #[arg(long, conflicts_with_all = ["pilot", "obs", "env_config", "filter_position", "filter_fill", "filter_no_gyro"])]
    pub run: Option<PathBuf>,
    /// what a student policy sees (H comes from the policy)
    #[arg(long, value_enum, default_value = "corners")]
    pub obs: crate::commands::pipeline::ObsArg,
    /// the frozen encoder artifact a pixel student was trained with
    #[arg(long)]
    pub encoder: Option<PathBuf>,
    /// fly the policy's deterministic action as this instead of as its file says (teachers
    /// written before 2026-12-17 say `mean`)
    #[arg(long, value_enum)]
    pub deterministic: Option<DeterministicArg>,
    #[command(flatten)]
    pub env: EnvArgs,
    /// number of trials (the paper uses 100)
    #[arg(long, default_value_t = 100)]
    pub trials: usize,
    #[arg(long, default_value_t = 10)]
    pub max_laps: u32,
    #[arg(long, default_value_t = 3000)]
    pub max_steps: u32,
    #[arg(long, default_value_t = 1_000_003)]
    pub seed: u64,
    /// evaluate on each of these seeds (`--trials` each) and pool the trials, e.g. `7,11,12,13,14`
    /// for the five-seed evaluations of docs/results.md; one summary line per seed
    #[arg(long, value_delimiter = ',', num_args = 1.., conflicts_with = "seed")]
    pub seeds: Vec<u64>,
    /// probability that a perception frame is blanked
    #[arg(long, default_value_t = 0.0)]
    pub blackout: f64,
    /// probability per step of a position jump
    #[arg(long, default_value_t = 0.0)]
    pub jump_prob: f64,
    /// size of a position jump, m
    #[arg(long, default_value_t = 0.5)]
    pub jump_size: f64,
    /// fly vehicles and gates randomised per episode (`env.randomization` switched on with its
    /// ranges: mass, thrust map, drag, gate size), which a filter's nominal model does not know
    #[arg(long)]
    pub randomize: bool,
    /// the `--obs corners-ekf` filter's position process noise, m per step (`filter.position` of
    /// a pipeline config; 0 unless given)
    #[arg(long)]
    pub filter_position: Option<f64>,
    /// the `--obs corners-ekf` filter fills the corner frame with the corners it expected and
    /// nobody detected (`filter.fill_missing` of a pipeline config; a student trained with it
    /// needs it)
    #[arg(long)]
    pub filter_fill: bool,
    /// the `--obs corners-ekf` filter predicts the body rates with the vehicle model instead of
    /// reading the gyro (`filter.rates = "model"` of a pipeline config)
    #[arg(long)]
    pub filter_no_gyro: bool,
    /// also write the report as JSON here (with `--seeds`, the pooled report)
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    #[command(flatten)]
    pub env: EnvArgs,
    /// render config TOML (sim::RenderConfig: resolution, colours)
    #[arg(long)]
    pub render_config: Option<PathBuf>,
    /// directory for the PNG frames (created)
    #[arg(long)]
    pub out: PathBuf,
    /// control steps to fly with the scripted pilot
    #[arg(long, default_value_t = 600)]
    pub steps: u32,
    /// write every n-th step
    #[arg(long, default_value_t = 10)]
    pub every: u32,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}
