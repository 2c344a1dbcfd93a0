//! `exo`: parse, then hand over to [`exo::run_cli`].
use clap::Parser;

fn main() -> std::process::ExitCode {
    exo::run_cli(exo::cli::Cli::parse())
}
