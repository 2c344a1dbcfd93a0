//! `exo config show|check`.

use crate::cli::{Cli, ConfigCommand};
use exo_chain::config::ExoConfig;

/// Runs the subcommand.
pub fn execute(cli: &Cli, cmd: &ConfigCommand) -> anyhow::Result<super::Outcome> {
    match cmd {
        ConfigCommand::Show => {
            let cfg = ExoConfig::load(cli.config.as_deref())?;
            print!("{}", cfg.to_toml()?);
        }
        ConfigCommand::Check { file } => {
            ExoConfig::load(Some(file))?;
            println!("{}: ok", file.display());
        }
    }
    Ok(super::SUCCESS)
}
