//! `[runtime]`: the settings every process shares, and loading one stage's section.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Real-time settings, applied when permitted and reported when not; never required.
///
/// By default every stage asks for SCHED_FIFO: the 1 kHz pair (joint stage and plant/drive
/// side) at 60, the 120 Hz sensor chain (acquisition, fusion, synergy, cartesian) at 50, so a
/// 1 kHz cycle preempts the sensor chain and nothing that is not real-time preempts either.
/// On the two-core development VM, without it for the pair, a stage restart or the chain's
/// start-up stalled the joint loop past the drives' 2.5 ms command timeout in about one run in
/// five (the fault tests caught it); for the sensor chain it cut sensor → reference p99 from
/// 253–265 µs to 207–240 µs and p99.9 from 0.4–1.05 ms to 0.35–0.44 ms (4 runs each, `exo
/// bench --seconds 20..30`), and under `--load` p99 from 1.1 ms to 0.15 ms. Every stage is
/// event-driven and uses under 1 % of a core, so its priority starves nothing; with `[runtime]
/// wait = "poll"` it would (a spinning SCHED_FIFO process leaves a core only the kernel's
/// real-time throttling share), which [`RuntimeConfig::validate`] refuses. An empty
/// `[runtime.realtime.fifo_priority]` turns it all off.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RealTime {
    /// SCHED_FIFO priority per stage (1..=99); a stage not named runs SCHED_OTHER.
    pub fifo_priority: BTreeMap<String, i32>,
    /// Lock all memory (mlockall) in every process.
    pub mlockall: bool,
    /// CPU list per stage (e.g. `joint = [1]`); a stage not named may run anywhere.
    pub cpus: BTreeMap<String, Vec<usize>>,
}

impl Default for RealTime {
    fn default() -> Self {
        Self {
            fifo_priority: [
                ("joint", 60),
                ("plant", 60),
                ("acquisition", 50),
                ("fusion", 50),
                ("synergy", 50),
                ("cartesian", 50),
            ]
            .into_iter()
            .map(|(s, p)| (s.to_string(), p))
            .collect(),
            mlockall: false,
            cpus: BTreeMap::new(),
        }
    }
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
    /// How the event-driven stages wait for input: `events` (an iceoryx2 WaitSet, the
    /// default) or `poll` (spin on the listeners; for `exo bench`'s comparison only: on a
    /// machine with fewer cores than processes it starves the others).
    pub wait: crate::event_loop::WaitMode,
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
            wait: crate::event_loop::WaitMode::Events,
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
                return Err(format!(
                    "runtime.realtime.fifo_priority.{stage} = {p} (must be in 1..=99)"
                ));
            }
        }
        if self.wait == crate::event_loop::WaitMode::Poll {
            // Every stage but the plant (periodic, it sleeps) spins when polling.
            let spinning: Vec<&str> = self
                .realtime
                .fifo_priority
                .keys()
                .map(String::as_str)
                .filter(|s| *s != "plant")
                .collect();
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            if !spinning.is_empty() && spinning.len() >= cores {
                return Err(format!(
                    "runtime.wait = \"poll\" with SCHED_FIFO for {} polling stages ({}) on {cores} \
                     cores: each would spin on a core of its own and leave the rest only the \
                     kernel's real-time throttling share; use a machine with more than {} cores \
                     or remove their runtime.realtime.fifo_priority entries",
                    spinning.len(),
                    spinning.join(", "),
                    spinning.len()
                ));
            }
        }
        Ok(())
    }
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
    rt.validate().map_err(|message| ConfigError::Invalid {
        path: path.display().to_string(),
        message,
    })?;
    Ok(rt)
}

/// Reads the `[name]` section of `path` (defaults without a file or section) and validates it
/// with `check`, whose message names the field.
pub fn load_section<T: DeserializeOwned + Default>(
    path: Option<&Path>,
    name: &str,
    check: impl FnOnce(&T) -> Result<(), String>,
) -> Result<T, ConfigError> {
    let t: T = match path {
        None => T::default(),
        Some(p) => {
            let mut table = read_table(p)?;
            section(p, &mut table, name)?
        }
    };
    check(&t).map_err(|message| ConfigError::Invalid {
        path: path
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "defaults".into()),
        message,
    })?;
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::event_loop::WaitMode;

    #[test]
    fn polling_with_more_real_time_spinners_than_cores_is_refused_by_name() {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let mut c = RuntimeConfig::default();
        assert!(c.validate().is_ok(), "the defaults are valid");
        c.wait = WaitMode::Poll;
        // One SCHED_FIFO spinner per core, plus the plant (it sleeps, so it does not count).
        c.realtime.fifo_priority = (0..cores)
            .map(|i| (format!("stage{i}"), 50))
            .chain([("plant".to_string(), 60)])
            .collect();
        let e = c.validate().unwrap_err();
        assert!(
            e.contains("runtime.wait = \"poll\"") && e.contains("stage0"),
            "{e}"
        );
        assert!(e.contains(&format!("{cores} polling stages")), "{e}");
        // One fewer spinner than cores is allowed, and so is polling without SCHED_FIFO.
        c.realtime.fifo_priority.remove("stage0");
        assert!(c.validate().is_ok());
        c.realtime.fifo_priority.clear();
        assert!(c.validate().is_ok());
        // Event wake-up with every stage at SCHED_FIFO is the default and fine.
        c.wait = WaitMode::Events;
        c.realtime = RealTime::default();
        assert!(c.validate().is_ok());
    }
}
