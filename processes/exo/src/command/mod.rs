//! One module per subcommand (the offline tools share one): each adapter maps its arguments
//! onto a library's options, runs it and prints the result. Every adapter has the same
//! signature, `fn(&Cli, &Args) -> anyhow::Result<Outcome>`; a failure's exit status comes from
//! the error's kind ([`exit_status`]), never from which subcommand failed.

pub mod bench;
pub mod config;
pub mod console;
pub mod offline;
pub mod operator;
pub mod record;
pub mod run;
pub mod simulate;
pub mod stage;
pub mod top;

use exo_runtime::process::exit;

/// The exit status of a command that did not fail (0, or 1 when a stage failed and was not
/// recovered, or 130 for a second Ctrl-C).
pub type Outcome = u8;

/// Success.
pub const SUCCESS: Outcome = exit::OK;

/// The exit status a failure means, from the kind of its first typed error: configuration,
/// usage and bad input 2; IPC and permission setup 3; anything else 1.
pub fn exit_status(e: &anyhow::Error) -> u8 {
    for cause in e.chain() {
        if cause.is::<UsageError>()
            || cause.is::<exo_tools::ToolError>()
            || cause.is::<exo_chain::LoadError>()
            || cause.is::<exo_types::ConfigError>()
            || cause.is::<exo_runtime::config::ConfigError>()
        {
            return exit::CONFIG;
        }
        if cause.is::<exo_runtime::topic::TopicError>()
            || cause.is::<exo_runtime::domain::DomainError>()
            || cause.is::<exo_supervisor::inject::InjectError>()
        {
            return exit::IPC;
        }
        if let Some(r) = cause.downcast_ref::<exo_record::recorder::RecordError>() {
            return match r {
                exo_record::recorder::RecordError::Ipc(_) => exit::IPC,
                exo_record::recorder::RecordError::Usage(_) => exit::CONFIG,
                exo_record::recorder::RecordError::File(_) => exit::CONFIG,
            };
        }
        if let Some(r) = cause.downcast_ref::<exo_record::replay::ReplayError>() {
            use exo_record::replay::ReplayError as E;
            return match r {
                E::Ipc(_) => exit::IPC,
                E::File(_) | E::Encode { .. } | E::Usage(_) => exit::CONFIG,
            };
        }
        if cause.is::<exo_record::file::FileError>() {
            return exit::CONFIG;
        }
        if let Some(s) = cause.downcast_ref::<exo_supervisor::SupervisorError>() {
            use exo_supervisor::SupervisorError as E;
            return match s {
                E::Config(_) => exit::CONFIG,
                E::Domain(_) | E::Topic(_) => exit::IPC,
                E::Launch(_) | E::Io { .. } => exit::STAGE_FAILED,
            };
        }
        if let Some(c) = cause.downcast_ref::<exo_console::ConsoleError>() {
            use exo_console::ConsoleError as E;
            return match c {
                E::Access(_) | E::Invalid(_) => exit::CONFIG,
                E::Ipc(_) | E::Bind { .. } => exit::IPC,
                E::Io { .. } => exit::STAGE_FAILED,
            };
        }
        if let Some(s) = cause.downcast_ref::<exo_runtime::StageError>() {
            return s.code();
        }
    }
    exit::STAGE_FAILED
}

/// A command line that cannot run as given (exit status 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// `Err(UsageError(...))` as an `anyhow::Error`.
pub fn usage(msg: impl Into<String>) -> anyhow::Error {
    UsageError(msg.into()).into()
}
