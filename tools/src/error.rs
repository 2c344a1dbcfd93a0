//! What an offline tool can fail with. Every kind is a usage or input error (exit status 2)
//! except [`ToolError::Io`] on an output and [`ToolError::Device`], which the command line
//! reports the same way: the message says what, where and what to do.

use std::path::{Path, PathBuf};

/// Why a tool stopped.
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    /// Bad input: an option, a file's content (the message names the file, the line, the
    /// column or the option).
    #[error("{0}")]
    Input(String),
    /// A file that cannot be opened, read, created or written.
    #[error("{}: {what}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The error.
        source: std::io::Error,
    },
    /// A configuration or scenario that does not load.
    #[error(transparent)]
    Load(#[from] exo_chain::LoadError),
    /// A configuration value a stage refuses.
    #[error(transparent)]
    Config(#[from] exo_types::ConfigError),
    /// A synergy model file that does not load or fit.
    #[error(transparent)]
    Model(#[from] exo_synergy::model::ModelError),
    /// A CSV file that is not CSV.
    #[error("CSV: {0}")]
    Csv(#[from] csv::Error),
    /// A sit-to-stand analysis that cannot run on the recording.
    #[error(transparent)]
    Sts(#[from] exo_analysis::sts::StsError),
    /// A calibration file that does not load.
    #[error(transparent)]
    Calibration(#[from] exo_fusion::arm::CalibrationFileError),
    /// A factorisation that cannot run on the data.
    #[error(transparent)]
    Nmf(#[from] exo_learning::nmf::NmfError),
    /// Training that cannot run on the data.
    #[error(transparent)]
    Train(#[from] exo_synergy::train::TrainError),
    /// A device that does not answer as its protocol says (a real FASTRAK on a serial port).
    #[error("{0}")]
    Device(String),
}

impl ToolError {
    /// An I/O error on `path` while doing `what`.
    pub fn io(path: &Path, what: &'static str, source: std::io::Error) -> Self {
        ToolError::Io {
            path: path.to_path_buf(),
            what,
            source,
        }
    }
}

impl From<std::io::Error> for ToolError {
    fn from(source: std::io::Error) -> Self {
        ToolError::Io {
            path: PathBuf::from("(output)"),
            what: "cannot write",
            source,
        }
    }
}

/// `return Err(ToolError::Input(format!(...)))`.
#[macro_export]
macro_rules! bail {
    ($($t:tt)*) => {
        return Err($crate::ToolError::Input(format!($($t)*)))
    };
}

/// `ToolError::Input(format!(...))`.
#[macro_export]
macro_rules! input {
    ($($t:tt)*) => {
        $crate::ToolError::Input(format!($($t)*))
    };
}

/// A tool's result.
pub type Result<T, E = ToolError> = core::result::Result<T, E>;

/// Names where a failure happened, as the message of an input error: `file:line: what`.
pub trait Context<T> {
    /// The error (or the missing value) as an input error, prefixed with `f()`.
    fn with_context<F: FnOnce() -> String>(self, f: F) -> Result<T>;
}

impl<T, E: core::fmt::Display> Context<T> for core::result::Result<T, E> {
    fn with_context<F: FnOnce() -> String>(self, f: F) -> Result<T> {
        self.map_err(|e| ToolError::Input(format!("{}: {e}", f())))
    }
}

impl<T> Context<T> for Option<T> {
    fn with_context<F: FnOnce() -> String>(self, f: F) -> Result<T> {
        self.ok_or_else(|| ToolError::Input(f()))
    }
}
