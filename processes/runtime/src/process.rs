//! The frame of every stage process: arguments, logging, signals, configuration, the domain's
//! node, real-time settings and exit codes. The stage's own wiring is the body it passes in.

use crate::args::{StageArgs, init_logging};
use crate::config::{ConfigError, RuntimeConfig, load_runtime, load_section};
use crate::domain::Domain;
use crate::rt::{RtReport, apply};
use crate::signals;
use crate::status::StatusReporter;
use crate::topic::{PublisherPort, Qos, SubscriberPort, TopicError};
use core::time::Duration;
use exo_types::{Message, Stage};
use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use serde::de::DeserializeOwned;

/// Exit codes, shared by every process and `exo` (documented in the README).
pub mod exit {
    /// Success.
    pub const OK: u8 = 0;
    /// A stage failed and was not recovered (or the process failed at run time).
    pub const STAGE_FAILED: u8 = 1;
    /// Usage or configuration error.
    pub const CONFIG: u8 = 2;
    /// IPC or permission setup failed.
    pub const IPC: u8 = 3;
    /// A second Ctrl-C: aborted.
    pub const ABORTED: u8 = 130;
}

/// Why a stage process stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// A configuration error (exit 2).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A stage constructor refused its configuration (exit 2).
    #[error("{0}")]
    Invalid(String),
    /// IPC setup failed (exit 3).
    #[error(transparent)]
    Topic(#[from] TopicError),
    /// Domain or node setup failed (exit 3).
    #[error(transparent)]
    Domain(#[from] crate::domain::DomainError),
    /// A failure while running (exit 1).
    #[error("{0}")]
    Runtime(String),
}

impl StageError {
    /// The exit status this failure means.
    pub fn code(&self) -> u8 {
        match self {
            StageError::Config(_) | StageError::Invalid(_) => exit::CONFIG,
            StageError::Topic(_) | StageError::Domain(_) => exit::IPC,
            StageError::Runtime(_) => exit::STAGE_FAILED,
        }
    }
}

/// What a stage's body gets: its node, its configuration and the runtime's settings.
pub struct StageContext {
    /// The stage.
    pub stage: Stage,
    /// The run's domain.
    pub domain: Domain,
    /// The process's iceoryx2 node.
    pub node: Node<ipc::Service>,
    /// `[runtime]`.
    pub runtime: RuntimeConfig,
    /// What the real-time settings did.
    pub rt: RtReport,
    args: StageArgs,
}

impl StageContext {
    /// The stage's configuration section, validated.
    pub fn section<T: DeserializeOwned + Default>(
        &self,
        check: impl FnOnce(&T) -> Result<(), exo_types::ConfigError>,
    ) -> Result<T, StageError> {
        Ok(load_section(
            self.args.config.as_deref(),
            self.stage.lower(),
            check,
        )?)
    }

    /// A publisher on `topic`.
    pub fn publisher<T: Message>(&self, topic: &str) -> Result<PublisherPort<T>, StageError> {
        Ok(PublisherPort::new(&self.node, topic)?)
    }

    /// A subscriber on `topic`.
    pub fn subscriber<T: Message>(
        &self,
        topic: &str,
        qos: Qos,
    ) -> Result<SubscriberPort<T>, StageError> {
        Ok(SubscriberPort::new(&self.node, topic, qos)?)
    }

    /// The heartbeat reporter.
    pub fn status(&self) -> Result<StatusReporter, StageError> {
        Ok(StatusReporter::new(
            &self.node,
            self.stage,
            self.runtime.heartbeat_hz,
            self.rt.applied,
        )?)
    }

    /// The bound on every wait, so signals are seen in time.
    pub fn poll(&self) -> Duration {
        Duration::from_secs_f64(self.runtime.shutdown_poll_ms * 1e-3)
    }
}

/// Runs a stage process: sets everything up, runs `body`, maps errors to exit codes.
pub fn run_stage(
    stage: Stage,
    args: StageArgs,
    body: impl FnOnce(&StageContext) -> Result<(), StageError>,
) -> u8 {
    init_logging(args.verbose);
    if !signals::install() {
        tracing::warn!("could not install the SIGINT/SIGTERM handler");
    }
    let result = (|| -> Result<(), StageError> {
        let runtime = load_runtime(args.config.as_deref())?;
        crate::event_loop::set_mode(runtime.wait);
        let domain = Domain::new(&args.domain)?;
        let node = domain.node(&format!("exo-{}", stage.lower()))?;
        let rt = apply(&runtime.realtime, stage.lower());
        for r in &rt.refused {
            tracing::warn!(stage = stage.lower(), "real-time setting not applied: {r}");
        }
        let ctx = StageContext {
            stage,
            domain,
            node,
            runtime,
            rt,
            args: args.clone(),
        };
        tracing::info!(stage = stage.lower(), domain = %ctx.domain.name(), pid = std::process::id(), "started");
        body(&ctx)
    })();
    match result {
        Ok(()) => {
            tracing::info!(stage = stage.lower(), "stopped");
            exit::OK
        }
        Err(e) => {
            eprintln!("error: exo-{}: {e}", stage.lower());
            e.code()
        }
    }
}
