//! `bootfly` — the command-line front end. Thin: parse arguments, load and validate configuration
//! (exit code 64 with the offending key on a bad config, before any work starts), then call into the
//! library crates.

mod cli;
mod commands;
mod config_error;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = cli::Cli::parse();
    match commands::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if let Some(c) = e.downcast_ref::<config_error::ConfigError>() {
                eprintln!("bootfly: {c}");
                return ExitCode::from(config_error::EXIT_CONFIG);
            }
            eprintln!("bootfly: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
