//! Loading the run's configuration file: `[runtime]` (the settings every process shares, in
//! [`exo_types::runtime`]) and one stage's section.

pub use exo_types::runtime::{RealTime, RuntimeConfig, WaitMode};
use serde::de::DeserializeOwned;
use std::path::Path;

/// A setup failure: a config file that cannot be read or is wrong (exit status 2).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or a key is unknown or mistyped.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message (with the section it was reading).
        message: String,
    },
    /// A value is out of range.
    #[error("{path}: {source}")]
    Invalid {
        /// The file (`defaults` without one).
        path: String,
        /// The field, its value and what is allowed.
        source: exo_types::ConfigError,
    },
}

fn read_table(path: &Path) -> Result<toml::Table, ConfigError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: name.clone(),
        source,
    })?;
    toml::from_str(&text).map_err(|e| ConfigError::Parse {
        path: name,
        message: e.to_string(),
    })
}

fn section<T: DeserializeOwned + Default>(
    path: &Path,
    table: &mut toml::Table,
    key: &str,
) -> Result<T, ConfigError> {
    match table.remove(key) {
        None => Ok(T::default()),
        Some(v) => v
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Parse {
                path: path.display().to_string(),
                message: format!("[{key}]: {}", e.message()),
            }),
    }
}

/// Reads `[runtime]` from `path` (defaults without a file) and validates it.
pub fn load_runtime(path: Option<&Path>) -> Result<RuntimeConfig, ConfigError> {
    let Some(path) = path else {
        return Ok(RuntimeConfig::default());
    };
    let mut table = read_table(path)?;
    let rt: RuntimeConfig = section(path, &mut table, "runtime")?;
    rt.validate().map_err(|source| ConfigError::Invalid {
        path: path.display().to_string(),
        source,
    })?;
    Ok(rt)
}

/// Reads the `[name]` section of `path` (defaults without a file or section) and validates it
/// with `check` (the section's `Config::validate`).
pub fn load_section<T: DeserializeOwned + Default>(
    path: Option<&Path>,
    name: &str,
    check: impl FnOnce(&T) -> Result<(), exo_types::ConfigError>,
) -> Result<T, ConfigError> {
    let t: T = match path {
        None => T::default(),
        Some(p) => {
            let mut table = read_table(p)?;
            section(p, &mut table, name)?
        }
    };
    check(&t).map_err(|source| ConfigError::Invalid {
        path: path
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "defaults".into()),
        source,
    })?;
    Ok(t)
}
