//! # exo-bench: the latency harness and the transports it compares
//!
//! - [`hops`]: every hop of the chain from the header stamps that travel with the messages
//!   ([`hops::HopRecorder`]: pure bookkeeping).
//! - [`transport`]: the chain's nodes over crossbeam channels (threads) and Unix-domain sockets
//!   (processes), routed by the topology table like the processes and the simulator.
//! - [`threads`]: the chain as threads of one process.
//! - [`faults`]: `exo bench --faults N`: the 1 kHz pair's figures with the other stages killed
//!   and restarted again and again, against a quiet run.
//! - [`harness`]: `exo bench` itself: the multi-process chain (through `exo-supervisor`) or the
//!   other transports for a given time, the raw hop of each transport in the same run, CPU
//!   hogs, CPU per process; the table, `bench.json` and the plots; `--compare`.
//!
//! The criterion micro-benchmarks of each stage's step are in `benches/`, the per-cycle cost
//! table in the `exo-step-bench` binary.
#![deny(missing_docs)]

pub mod faults;
pub mod harness;
pub mod hops;
pub mod threads;
pub mod transport;

use std::path::PathBuf;

/// Why a benchmark could not run (a stage that failed during it is an exit status, not an
/// error).
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// An option or the configuration is refused (exit status 2).
    #[error("{0}")]
    Usage(String),
    /// The configuration does not load (exit status 2).
    #[error(transparent)]
    Load(#[from] exo_chain::LoadError),
    /// A stage refuses its configuration (exit status 2).
    #[error(transparent)]
    Config(#[from] exo_types::ConfigError),
    /// The supervised run could not start.
    #[error(transparent)]
    Supervisor(#[from] exo_supervisor::SupervisorError),
    /// A process could not be started.
    #[error(transparent)]
    Process(#[from] exo_runtime::children::ProcessError),
    /// The domain could not be set up (exit status 3).
    #[error(transparent)]
    Domain(#[from] exo_runtime::domain::DomainError),
    /// A topic could not be opened (exit status 3).
    #[error(transparent)]
    Topic(#[from] exo_runtime::topic::TopicError),
    /// A wait failed.
    #[error(transparent)]
    Loop(#[from] exo_runtime::event_loop::LoopError),
    /// The runtime's configuration does not load (exit status 2).
    #[error(transparent)]
    RuntimeConfig(#[from] exo_runtime::config::ConfigError),
    /// A file, a socket or a thread.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        source: std::io::Error,
    },
    /// The benchmark's own processes misbehaved at start.
    #[error("{0}")]
    Setup(String),
    /// A result could not be rendered.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

impl From<std::io::Error> for BenchError {
    fn from(source: std::io::Error) -> Self {
        BenchError::Io {
            what: "I/O".into(),
            source,
        }
    }
}

/// `Err(BenchError::Io { what, source })` from an I/O result.
pub(crate) trait IoContext<T> {
    fn io(self, what: impl FnOnce() -> String) -> Result<T, BenchError>;
}

impl<T> IoContext<T> for std::io::Result<T> {
    fn io(self, what: impl FnOnce() -> String) -> Result<T, BenchError> {
        self.map_err(|source| BenchError::Io {
            what: what(),
            source,
        })
    }
}

/// The transport `exo bench` measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Transport {
    /// Six processes, iceoryx2 zero-copy shared memory.
    Iceoryx2,
    /// Six processes, Unix-domain datagram sockets (a copy per message, a kernel wake-up).
    Uds,
    /// Six threads, crossbeam channels.
    Threads,
}

/// Who runs the benchmark: the `exo` executable its processes run in, the domain, the
/// configuration file (`--config`), the log level passed on.
#[derive(Clone, Debug)]
pub struct Context {
    /// The `exo` executable.
    pub exe: PathBuf,
    /// The domain (default: `bench<pid>`).
    pub domain: Option<String>,
    /// The configuration file.
    pub config: Option<PathBuf>,
    /// `-v` for the processes.
    pub verbose: u8,
}

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchArgs {
    /// Measured seconds (after 1 s of warm-up).
    pub seconds: f64,
    /// A CPU hog on every core during the measurement.
    pub load: bool,
    /// The scenario the chain runs (default: the configuration's exercise).
    pub scenario: Option<String>,
    /// Rate of the raw-hop pings, Hz.
    pub raw_hz: f64,
    /// How the stages talk.
    pub transport: Transport,
    /// Every transport in turn, side by side.
    pub compare: bool,
    /// Where bench.json and the plots go.
    pub out: PathBuf,
    /// JSON instead of the table on standard output.
    pub json: bool,
    /// Kills of each stage outside the 1 kHz pair in a second run ([`faults`]).
    pub faults: Option<u32>,
    /// Seed of the kills' order and moments.
    pub seed: u64,
    /// Record every topic of the measured run into this MCAP file (`exo run --record`), to
    /// measure what recording costs the chain.
    pub record: Option<PathBuf>,
    /// The drive side, over the configuration's `runtime.devices` (`emulated`: the drives
    /// process over SLCAN to the plant's emulated drives; iceoryx2 transport only).
    pub devices: Option<exo_types::runtime::Devices>,
    /// Serve the therapist's page during the measured run (`exo run --console`) with one page
    /// streaming from it (a WebSocket client in this process): what the console costs the
    /// chain (iceoryx2 transport only; compare with a run without).
    pub console: bool,
}
