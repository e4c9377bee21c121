//! One module per subcommand.

mod env_setup;
mod eval;
mod render;

use crate::cli::{Cli, Command};

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Eval(a) => eval::run(a),
        Command::Render(a) => render::run(a),
    }
}
