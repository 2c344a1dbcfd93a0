//! `[runtime]`: the settings every process shares, and loading one stage's section.

use serde::{Deserialize, Serialize};
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::path::Path;

/// Real-time settings, applied when permitted and reported when not; never required.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RealTime {
    /// SCHED_FIFO priority per stage (1..=99); a stage not named runs SCHED_OTHER.
    pub fifo_priority: BTreeMap<String, i32>,
    /// Lock all memory (mlockall) in every process.
    pub mlockall: bool,
    /// CPU list per stage (e.g. `joint = [1]`); a stage not named may run anywhere.
    pub cpus: BTreeMap<String, Vec<usize>>,
}

/// Runtime configuration (`[runtime]` in the run's TOML file).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeConfig {
    /// Heartbeat (ProcessStatus) rate, Hz.
    pub heartbeat_hz: f64,
    /// A stage whose heartbeat is older than this is reported frozen, ms.
    pub heartbeat_timeout_ms: f64,
    /// How many times the supervisor restarts a crashed stage (never the joint stage).
    pub max_restarts: u32,
    /// Poll interval for signals while a process waits, ms (every wait is bounded by it).
    pub shutdown_poll_ms: f64,
    /// Real-time settings.
    pub realtime: RealTime,
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        Self {
            heartbeat_hz: 10.0,
            heartbeat_timeout_ms: 500.0,
            max_restarts: 3,
            shutdown_poll_ms: 50.0,
            realtime: RealTime::default(),
        }
    }
}

/// A setup failure: a config file that cannot be read or is wrong.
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
        /// The parser's message.
        message: String,
    },
    /// A value is out of range.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong, naming the field.
        message: String,
    },
}

impl RuntimeConfig {
    /// Checks every field; NaN fails.
    pub fn validate(&self) -> Result<(), String> {
        let checks = [
            (self.heartbeat_hz, "heartbeat_hz"),
            (self.heartbeat_timeout_ms, "heartbeat_timeout_ms"),
            (self.shutdown_poll_ms, "shutdown_poll_ms"),
        ];
        for (v, f) in checks {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("runtime.{f} = {v} (must be finite and > 0)"));
            }
        }
        if self.shutdown_poll_ms > 100.0 {
            return Err(format!(
                "runtime.shutdown_poll_ms = {} (must be <= 100: signals end a process within 100 ms)",
                self.shutdown_poll_ms
            ));
        }
        for (stage, p) in &self.realtime.fifo_priority {
            if !(1..=99).contains(p) {
                return Err(format!("runtime.realtime.fifo_priority.{stage} = {p} (must be in 1..=99)"));
            }
        }
        Ok(())
    }
}

/// Reads `path` (or nothing: all defaults) and returns its `[runtime]` and `[section]`
/// tables, deserialised and validated by `check`.
pub fn load_section<T: DeserializeOwned + Default>(
    path: Option<&Path>,
    section: &str,
    check: impl FnOnce(&T) -> Result<(), String>,
) -> Result<(RuntimeConfig, T), ConfigError> {
    let Some(path) = path else {
        return Ok((RuntimeConfig::default(), T::default()));
    };
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: name.clone(),
        source,
    })?;
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| ConfigError::Parse {
        path: name.clone(),
        message: e.to_string(),
    })?;
    let take = |table: &mut toml::Table, key: &str| table.remove(key).unwrap_or(toml::Value::Table(Default::default()));
    let rt: RuntimeConfig = take(&mut table, "runtime").try_into().map_err(|e: toml::de::Error| ConfigError::Parse {
        path: name.clone(),
        message: format!("[runtime]: {e}"),
    })?;
    rt.validate().map_err(|message| ConfigError::Invalid { path: name.clone(), message })?;
    let t: T = take(&mut table, section).try_into().map_err(|e: toml::de::Error| ConfigError::Parse {
        path: name.clone(),
        message: format!("[{section}]: {e}"),
    })?;
    check(&t).map_err(|message| ConfigError::Invalid { path: name, message })?;
    Ok((rt, t))
}
