//! The command line every stage process shares.

use std::path::PathBuf;

/// `exo-<stage> --domain NAME [--config FILE] [-v]`.
#[derive(Clone, Debug, clap::Args)]
pub struct StageArgs {
    /// The run's domain: its services are invisible to other domains.
    #[arg(long, env = "EXO_DOMAIN", default_value = "default")]
    pub domain: String,
    /// The run's configuration file (TOML); defaults apply without it.
    #[arg(long, env = "EXO_CONFIG")]
    pub config: Option<PathBuf>,
    /// More log output (-v debug, -vv trace).
    #[arg(short, long, action = clap::ArgAction::Count)]
    pub verbose: u8,
}

/// The command line of a stand-alone stage binary.
#[derive(Debug, clap::Parser)]
#[command(about = "An exo-pipeline stage process (normally started by `exo run`)")]
struct StageCli {
    #[command(flatten)]
    args: StageArgs,
}

/// Parses a stage binary's command line (exits with usage on error).
pub fn parse() -> StageArgs {
    <StageCli as clap::Parser>::parse().args
}

/// Initialises tracing to stderr (level from `-v` or `RUST_LOG`) and quiets iceoryx2's own
/// logger (`EXO_IOX_LOG=debug|info|warn|error` overrides).
pub fn init_logging(verbose: u8) {
    let default = match verbose {
        0 => "info",
        1 => "debug",
        _ => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
    let level = match std::env::var("EXO_IOX_LOG").as_deref() {
        Ok("trace") => iceoryx2::prelude::LogLevel::Trace,
        Ok("debug") => iceoryx2::prelude::LogLevel::Debug,
        Ok("info") => iceoryx2::prelude::LogLevel::Info,
        Ok("warn") => iceoryx2::prelude::LogLevel::Warn,
        _ => iceoryx2::prelude::LogLevel::Fatal,
    };
    iceoryx2::prelude::set_log_level(level);
}
