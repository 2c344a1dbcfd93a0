//! The recorder process (`exo record`, and what `exo run --record` starts): subscribes to every
//! topic of a domain's profile and every stage's status service, and writes what arrives into
//! a recording ([`crate::file`]).
//!
//! Off the chain's hot path: the recorder is a process of its own at normal priority; its
//! subscribers never wait on a topic's event, so no publisher rings anything for it; it drains
//! every subscriber (buffers of [`MAX_BUFFER`] messages) every [`DRAIN_PERIOD_NS`] on absolute
//! deadlines, and hands the messages to a writer thread through a bounded queue, so a slow disk
//! stalls only the writer. What a full queue refuses is counted as `dropped`; what a full
//! subscriber buffer overwrote shows as `lost` (the header sequences); both go into the file's
//! metadata and the outcome. The 1 kHz pair's own topics have exactly one subscriber (the
//! other end of the pair): the recorder reads their mirrors (`drive/joint_state_copy`,
//! `joint/command_copy`), which carry every message with its header untouched.
//!
//! SIGINT or SIGTERM (or the duration) ends it: a last drain, then the file's summary section.

use crate::file::{ChannelCounts, FileError, Writer};
use exo_runtime::domain::Domain;
use exo_runtime::node::{AnyTap, open_tap};
use exo_runtime::topic::{MAX_BUFFER, Qos};
use exo_runtime::{clock, signals};
use exo_types::topology::{self, Msg, MsgKind, Profile, Topic};
use exo_types::{MonoTime, topics};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// How often every subscriber is drained, ns (a 1 kHz topic fills 5 of its 128 slots).
pub const DRAIN_PERIOD_NS: u64 = 5_000_000;
/// Messages the writer thread may fall behind by before the recorder drops.
pub const QUEUE_MESSAGES: usize = 8192;

/// What to record.
#[derive(Clone, Debug)]
pub struct RecordOptions {
    /// The domain.
    pub domain: String,
    /// The profile whose topics are recorded.
    pub profile: Profile,
    /// The chain's devices (which table's topics and stages are recorded).
    pub devices: exo_types::runtime::Devices,
    /// The file.
    pub output: PathBuf,
    /// Stop after this long, s (default: until SIGINT/SIGTERM).
    pub duration_s: Option<f64>,
    /// Created (empty) once every subscriber is open: what `exo run --record` waits for
    /// before it starts the stages.
    pub ready_file: Option<PathBuf>,
    /// The run's effective configuration (TOML), kept in the file's metadata as `config`:
    /// what `exo replay` starts the replayed stages with.
    pub config_toml: Option<String>,
}

/// What a recording ended with.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RecordOutcome {
    /// The file.
    pub file: String,
    /// Per topic: messages written, lost, dropped, publisher restarts.
    pub channels: BTreeMap<String, ChannelCounts>,
    /// Recording time, s.
    pub seconds: f64,
    /// The recorder's CPU time over its recording time, percent of one core.
    pub cpu_percent: f64,
}

/// Recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The domain or a subscriber could not be opened.
    #[error("{0}")]
    Ipc(String),
    /// A request that cannot be served as given (an unknown topic).
    #[error("{0}")]
    Usage(String),
    /// The file.
    #[error(transparent)]
    File(#[from] FileError),
}

/// The channels of a profile: every topic the table lists but the 1 kHz pair's own, then each
/// stage's status service.
pub fn channels(profile: Profile) -> Vec<(String, MsgKind)> {
    channels_of(profile, exo_types::runtime::Devices::Simulated)
}

/// [`channels`] of the chain with its drive side on `devices` (the drives process's heartbeat
/// instead of nothing when on a CAN bus).
pub fn channels_of(
    profile: Profile,
    devices: exo_types::runtime::Devices,
) -> Vec<(String, MsgKind)> {
    let spec = topology::chain_of(profile, devices);
    let mut topics: Vec<Topic> = spec.topics().filter(|t| !t.critical()).collect();
    topics.sort();
    topics.dedup();
    let mut out: Vec<(String, MsgKind)> = topics
        .iter()
        .map(|t| (t.name().to_string(), t.kind()))
        .collect();
    for s in spec.stages {
        out.push((topics::status(s.stage), MsgKind::ProcessStatus));
    }
    out
}

/// Records until a signal or the duration; returns the counts.
pub fn record(opts: &RecordOptions) -> Result<RecordOutcome, RecordError> {
    signals::install();
    let ipc = |e: &dyn std::fmt::Display| RecordError::Ipc(e.to_string());
    let domain = Domain::new(&opts.domain).map_err(|e| ipc(&e))?;
    let node = domain.node("exo-record").map_err(|e| ipc(&e))?;
    let chans = channels_of(opts.profile, opts.devices);
    let taps: Vec<Box<dyn AnyTap>> = chans
        .iter()
        .map(|(name, kind)| open_tap(&node, name, *kind, Qos::Queue(MAX_BUFFER)))
        .collect::<Result<_, _>>()
        .map_err(|e| ipc(&e))?;
    let wall = clock::wall_ns();
    let start = clock::now();
    let mut meta = BTreeMap::new();
    meta.insert("domain".to_string(), opts.domain.clone());
    meta.insert("profile".to_string(), opts.profile.name().to_string());
    meta.insert("start_unix_ns".to_string(), wall.to_string());
    meta.insert("start_monotonic_ns".to_string(), start.0.to_string());
    if let Some(c) = &opts.config_toml {
        meta.insert("config".to_string(), c.clone());
    }
    let mut writer = Writer::create(&opts.output, &chans, meta)?;

    let (tx, rx) = crossbeam::channel::bounded::<(usize, Msg)>(QUEUE_MESSAGES);
    let writing = std::thread::Builder::new()
        .name("exo-record-writer".into())
        .spawn(move || -> Result<Writer, FileError> {
            for (ch, msg) in rx {
                writer.write(ch, &msg)?;
            }
            Ok(writer)
        })
        .map_err(|e| RecordError::Ipc(format!("cannot start the writer thread: {e}")))?;
    if let Some(ready) = &opts.ready_file {
        std::fs::write(ready, b"").map_err(|e| FileError::Io {
            path: ready.display().to_string(),
            source: e,
        })?;
    }
    let until = opts.duration_s.map(|d| start.plus_secs(d));
    let mut dropped = vec![0u64; chans.len()];
    let mut next = start;
    let mut writer_gone = false;
    let drain = |dropped: &mut Vec<u64>, writer_gone: &mut bool| {
        for (i, tap) in taps.iter().enumerate() {
            tap.drain_msgs(&mut |m| match tx.try_send((i, m)) {
                Ok(()) => {}
                Err(crossbeam::channel::TrySendError::Full(_)) => dropped[i] += 1,
                Err(crossbeam::channel::TrySendError::Disconnected(_)) => {
                    dropped[i] += 1;
                    *writer_gone = true;
                }
            });
        }
    };
    loop {
        next = MonoTime(next.0 + DRAIN_PERIOD_NS);
        clock::sleep_until(next);
        drain(&mut dropped, &mut writer_gone);
        if signals::requested() || writer_gone || until.is_some_and(|u| clock::now() >= u) {
            break;
        }
    }
    // What arrived while stopping.
    drain(&mut dropped, &mut writer_gone);
    drop(tx);
    let seconds = clock::now().secs_since(start);
    let mut writer = writing
        .join()
        .map_err(|_| RecordError::Ipc("the writer thread panicked".into()))??;
    for (i, n) in dropped.iter().enumerate() {
        writer.dropped(i, *n);
    }
    let cpu = exo_runtime::children::cpu_seconds(std::process::id()).unwrap_or(f64::NAN);
    let mut extra = BTreeMap::new();
    extra.insert("seconds".to_string(), format!("{seconds:.3}"));
    let channels = writer.finish(extra)?;
    drop(taps);
    drop(node);
    // Nobody else in the domain (the chain stopped first): what the recorder created there
    // would stay in /dev/shm.
    domain.remove_leftovers_if_unused();
    Ok(RecordOutcome {
        file: opts.output.display().to_string(),
        channels,
        seconds,
        cpu_percent: if seconds > 0.0 {
            cpu / seconds * 100.0
        } else {
            0.0
        },
    })
}
