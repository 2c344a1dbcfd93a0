//! # exo-supervisor: the chain's processes, and the tools that talk to a running chain
//!
//! - [`run()`]: `exo run`. The stages of the run's profile are launched from the topology table
//!   ([`exo_types::topology`]), watched (heartbeats, crashes, freezes, stalls), restarted where
//!   the table allows (never the joint stage), stopped in the table's order and summarised;
//!   [`launch`] is the part every profile shares, and a monitor per profile records what that
//!   profile is for (the lower limb's exercise, safety transitions and latencies, and the
//!   re-enable of the joint loop after a recovery; the upper limb's tracking against the truth
//!   and its reaching exercise).
//! - [`summary`]: what a run prints and writes as `summary.json`.
//! - [`set`]: `exo set`, a therapist's settings to a running chain.
//! - [`inject`]: `exo inject`, faults injected into a running chain (tests, demonstrations).
//!
//! It depends on `exo-runtime` (IPC), `exo-chain` (the configuration and the report files),
//! `exo-plot` and the stage libraries (their message-level helpers); never on the offline
//! tools.
#![deny(missing_docs)]

pub mod inject;
pub mod launch;
mod lower;
pub mod run;
mod safety;
pub mod set;
pub mod summary;
mod upper;

pub use run::{RunOptions, RunOutcome, run};
pub use summary::RunSummary;

use exo_types::{
    JointCommand, JointReference, JointState, MonoTime, PatientIntent, Stage, TaskState,
};

/// Why the supervisor could not run the chain.
#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    /// The configuration or the command line is refused (exit status 2).
    #[error("{0}")]
    Config(String),
    /// The domain or a topic could not be set up (exit status 3).
    #[error(transparent)]
    Domain(#[from] exo_runtime::domain::DomainError),
    /// A topic could not be opened (exit status 3).
    #[error(transparent)]
    Topic(#[from] exo_runtime::topic::TopicError),
    /// A stage process could not be started (exit status 1).
    #[error(transparent)]
    Launch(#[from] exo_runtime::children::ProcessError),
    /// A file of the run could not be written (exit status 1).
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        source: std::io::Error,
    },
}

/// What a caller of [`run()`] sees of a run besides its summary (the benchmark measures hops
/// from these): the messages the lower limb's monitor drains, and the stage processes' pids
/// when the chain is up and when it stops.
pub trait RunObserver {
    /// A joint reference.
    fn reference(&mut self, _r: &JointReference) {}
    /// A torque command.
    fn command(&mut self, _c: &JointCommand) {}
    /// A joint state (the drive side's view).
    fn state(&mut self, _s: &JointState) {}
    /// A patient intent.
    fn intent(&mut self, _i: &PatientIntent) {}
    /// A task state.
    fn task(&mut self, _t: &TaskState) {}
    /// Every stage is up: their pids.
    fn chain_up(&mut self, _pids: &[(Stage, u32)]) {}
    /// The run is about to stop the stages: their pids.
    fn stopping(&mut self, _pids: &[(Stage, u32)]) {}
}

/// A [`RunObserver`] that looks at nothing.
pub struct Quiet;
impl RunObserver for Quiet {}

/// What a profile's supervisor records.
trait Monitor {
    /// The chain is up: run time starts.
    fn chain_up(&mut self, t0: MonoTime);
    /// Whether the chain counts as up once every stage has reported (`waited_s` since the
    /// start).
    fn ready(&self, _waited_s: f64) -> bool {
        true
    }
    /// Takes what arrived (`counting`: the chain is up).
    fn drain(&mut self, now: MonoTime, counting: bool, obs: &mut dyn RunObserver);
    /// A stage was restarted.
    fn restarted(&mut self, _stage: Stage, _now: MonoTime) {}
    /// After the children were handled: what the profile does about the chain's state;
    /// returns whether the chain is back to normal (the faults so far are recovered).
    fn after(&mut self, now: MonoTime, sup: &launch::Supervisor) -> bool;
    /// The profile's part of the summary; writes its report files into `report`.
    fn finish(
        self: Box<Self>,
        cfg: &exo_chain::config::ExoConfig,
        report: Option<&std::path::Path>,
    ) -> std::io::Result<summary::LimbSummary>;
}
