//! One module per subcommand.

pub mod actor;
pub mod coordinator;
pub mod ensemble;
mod env_setup;
mod eval;
pub mod learner;
pub mod pipeline;
pub mod pretrain_encoder;
mod render;
mod service_setup;
pub mod status;
pub mod sweep;
pub mod train;
mod train_teacher;

use crate::cli::{Cli, Command};

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Eval(a) => eval::run(a),
        Command::Ensemble(a) => ensemble::run(a),
        Command::Render(a) => render::run(a),
        Command::PretrainEncoder(a) => pretrain_encoder::run(a),
        Command::Learner(a) => learner::run(a),
        Command::Actor(a) => actor::run(a),
        Command::Coordinator(a) => coordinator::run(a),
        Command::Status(a) => status::run(a),
        Command::Train(a) => train::run(a),
        Command::Pipeline(a) => pipeline::run(a),
        Command::Sweep(a) => sweep::run(a),
    }
}
