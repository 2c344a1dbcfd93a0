//! The frame of every stage process: arguments, logging, signals, configuration, the domain's
//! node, real-time settings and exit codes. The stage's own wiring is the body it passes in.

use crate::args::{StageArgs, init_logging};
use crate::config::{ConfigError, RuntimeConfig, load_runtime, load_section};
use crate::domain::Domain;
use crate::rt::{RtReport, apply};
use crate::signals;
use crate::status::StatusReporter;
use crate::topic::{PublisherPort, TopicError};
use core::time::Duration;
use exo_types::topology::{self, Profile, StageSpec, Topic};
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
    Invalid(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// The stage's ports or its code disagree with the topology table, or the stage is not
    /// part of the run's profile (exit 2).
    #[error("wiring: {0}")]
    Wiring(String),
    /// IPC setup failed (exit 3).
    #[error(transparent)]
    Topic(#[from] TopicError),
    /// Domain or node setup failed (exit 3).
    #[error(transparent)]
    Domain(#[from] crate::domain::DomainError),
    /// A failure while running (exit 1): what was being done, and why.
    #[error("{what}: {source}")]
    Runtime {
        /// What was being done.
        what: String,
        /// The error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl StageError {
    /// A failure while running, keeping the error's type.
    pub fn runtime(
        what: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        StageError::Runtime {
            what: what.into(),
            source: Box::new(source),
        }
    }

    /// A stage constructor's refusal, keeping its type.
    pub fn invalid(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        StageError::Invalid(Box::new(e))
    }

    /// The exit status this failure means.
    pub fn code(&self) -> u8 {
        match self {
            StageError::Config(_) | StageError::Invalid(_) | StageError::Wiring(_) => exit::CONFIG,
            StageError::Topic(_) | StageError::Domain(_) => exit::IPC,
            StageError::Runtime { .. } => exit::STAGE_FAILED,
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

    /// Another section of the run's configuration, one that several stages share (`[body]`),
    /// validated.
    pub fn shared_section<T: DeserializeOwned + Default>(
        &self,
        name: &str,
        check: impl FnOnce(&T) -> Result<(), exo_types::ConfigError>,
    ) -> Result<T, StageError> {
        Ok(load_section(self.args.config.as_deref(), name, check)?)
    }

    /// The run's profile.
    pub fn profile(&self) -> Profile {
        self.runtime.profile
    }

    /// This stage's entry in the topology table for the run's profile.
    pub fn spec(&self) -> Result<&'static StageSpec, StageError> {
        topology::chain_of(self.runtime.profile, self.runtime.devices)
            .stage(self.stage)
            .ok_or_else(|| {
                StageError::Wiring(format!(
                    "{} is not a stage of the {} profile",
                    self.stage.lower(),
                    self.runtime.profile.name()
                ))
            })
    }

    /// A publisher on `topic`, which the table must list among this stage's outputs.
    pub fn output<T: Message>(&self, topic: Topic) -> Result<PublisherPort<T>, StageError> {
        check_output::<T>(self.spec()?, topic)?;
        Ok(PublisherPort::new(&self.node, topic.name())?)
    }

    /// What a helper thread of this process needs to open its own ports (iceoryx2's ports
    /// stay in the thread that made them).
    pub fn helper(&self) -> Helper {
        Helper {
            domain: self.domain.name().to_string(),
            stage: self.stage,
            profile: self.runtime.profile,
            devices: self.runtime.devices,
        }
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

fn check_output<T: Message>(spec: &StageSpec, topic: Topic) -> Result<(), StageError> {
    if !spec.publishes(topic) {
        return Err(StageError::Wiring(format!(
            "{} publishes {topic:?} ({}), which the topology table does not list among its outputs",
            spec.stage.lower(),
            topic.name()
        )));
    }
    if T::KIND != topic.kind() {
        return Err(StageError::Wiring(format!(
            "{topic:?} carries {}, not {}",
            topic.kind().name(),
            T::KIND.name()
        )));
    }
    Ok(())
}

/// A helper thread's handle on its stage's domain and table entry.
#[derive(Clone, Debug)]
pub struct Helper {
    domain: String,
    stage: Stage,
    profile: Profile,
    devices: exo_types::runtime::Devices,
}

impl Helper {
    /// The thread's own node in the run's domain.
    pub fn node(&self, name: &str) -> Result<Node<ipc::Service>, StageError> {
        Ok(Domain::new(&self.domain)?.node(name)?)
    }

    /// The run's domain.
    pub fn domain(&self) -> Result<Domain, StageError> {
        Ok(Domain::new(&self.domain)?)
    }

    /// A publisher on `topic` for the thread, which the table must list among the stage's
    /// outputs.
    pub fn output<T: Message>(
        &self,
        node: &Node<ipc::Service>,
        topic: Topic,
    ) -> Result<PublisherPort<T>, StageError> {
        let spec = topology::chain_of(self.profile, self.devices)
            .stage(self.stage)
            .ok_or_else(|| {
                StageError::Wiring(format!(
                    "{} is not a stage of the {} profile",
                    self.stage.lower(),
                    self.profile.name()
                ))
            })?;
        check_output::<T>(spec, topic)?;
        Ok(PublisherPort::new(node, topic.name())?)
    }

    /// A device reader's thread, named `name`: its own node (`exo-<stage>-<name>`) and a
    /// publisher on `topic`, then `read` with a sink that publishes each message it is handed,
    /// stamped now, until `read` returns (a stop signal); a failure is logged.
    pub fn spawn_publishing<T, E>(
        self,
        name: &'static str,
        topic: Topic,
        read: impl FnOnce(&mut dyn FnMut(T)) -> Result<(), E> + Send + 'static,
    ) -> std::io::Result<std::thread::JoinHandle<()>>
    where
        T: Message + 'static,
        E: std::fmt::Display,
    {
        std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                let node = format!("exo-{}-{name}", self.stage.lower());
                let publisher = self
                    .node(&node)
                    .and_then(|n| self.output::<T>(&n, topic).map(|p| (n, p)));
                let (_node, mut publisher) = match publisher {
                    Ok(p) => p,
                    Err(e) => return tracing::error!("{name} reader: {e}"),
                };
                if let Err(e) = read(&mut |m| {
                    publisher.publish(m, crate::clock::now());
                }) {
                    tracing::error!("{name} reader stopped: {e}");
                }
            })
    }
}

/// Runs a stage process: sets everything up, runs `body`, maps errors to exit codes.
pub fn run_stage(
    stage: Stage,
    args: StageArgs,
    body: impl FnOnce(&StageContext) -> Result<(), StageError>,
) -> u8 {
    init_logging(args.verbose);
    // `exo-joint` rather than `exo` in /proc/PID/comm: what `top` shows, and how the bench and
    // the tests find a stage without reading its command line (see `children::stage_child`).
    crate::children::set_process_name(&crate::children::stage_process_name(stage));
    if !signals::install() {
        tracing::warn!("could not install the SIGINT/SIGTERM handler");
    }
    let result = (|| -> Result<(), StageError> {
        let runtime = load_runtime(args.config.as_deref())?;
        crate::event_loop::set_mode(runtime.wait);
        let domain = Domain::new(&args.domain)?;
        domain.set_wake(runtime.wake)?;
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
