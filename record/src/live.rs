//! A running domain seen from outside (`exo topics`, `exo echo`): the same subscribers as the
//! recorder's, which never wait on an event, drained on absolute deadlines.

use crate::layout::Layout;
use crate::recorder::{DRAIN_PERIOD_NS, RecordError, channels_of};
use exo_runtime::domain::Domain;
use exo_runtime::node::{AnyTap, open_tap};
use exo_runtime::topic::{MAX_BUFFER, Qos};
use exo_runtime::{clock, signals};
use exo_types::MonoTime;
use exo_types::topology::{MsgKind, Profile};

/// One topic of a domain as `exo topics` lists it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TopicInfo {
    /// The topic (service) name.
    pub topic: String,
    /// Its message type.
    pub kind: &'static str,
    /// The type's versioned name (what iceoryx2 matches).
    pub type_name: &'static str,
    /// Bytes per message.
    pub bytes: usize,
    /// Messages seen in the window.
    pub messages: u64,
    /// Their rate, Hz (0: no publisher, or none in the window).
    pub rate_hz: f64,
}

fn open(
    domain: &str,
) -> Result<
    (
        Domain,
        iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    ),
    RecordError,
> {
    let ipc = |e: &dyn std::fmt::Display| RecordError::Ipc(e.to_string());
    let d = Domain::new(domain).map_err(|e| ipc(&e))?;
    let node = d.node("exo-live").map_err(|e| ipc(&e))?;
    Ok((d, node))
}

/// Every topic of the profile (the 1 kHz pair's own through their mirrors) and each stage's
/// status service, with the rate measured over `seconds`.
pub fn topics(
    domain: &str,
    profile: Profile,
    devices: exo_types::runtime::Devices,
    seconds: f64,
) -> Result<Vec<TopicInfo>, RecordError> {
    signals::install();
    let (d, node) = open(domain)?;
    let chans = channels_of(profile, devices);
    let taps: Vec<Box<dyn AnyTap>> = chans
        .iter()
        .map(|(n, k)| open_tap(&node, n, *k, Qos::Queue(MAX_BUFFER)))
        .collect::<Result<_, _>>()
        .map_err(|e| RecordError::Ipc(e.to_string()))?;
    let mut counts = vec![0u64; chans.len()];
    // Ports just opened see only what is published from now on.
    let start = clock::now();
    let until = start.plus_secs(seconds);
    let mut next = start;
    while clock::now() < until && !signals::requested() {
        next = MonoTime(next.0 + DRAIN_PERIOD_NS);
        clock::sleep_until(next);
        for (i, t) in taps.iter().enumerate() {
            counts[i] += t.drain_msgs(&mut |_| {}) as u64;
        }
    }
    let window = clock::now().secs_since(start).max(1e-9);
    drop(taps);
    drop(node);
    // Nobody else in the domain: what this client created there would stay in /dev/shm.
    d.remove_leftovers_if_unused();
    Ok(chans
        .into_iter()
        .zip(counts)
        .map(|((topic, kind), n)| TopicInfo {
            topic,
            kind: kind.name(),
            type_name: kind.type_name(),
            bytes: kind.size(),
            messages: n,
            rate_hz: n as f64 / window,
        })
        .collect())
}

/// Calls `f` with every message of `topic` as JSON, as it arrives, until `count` messages (if
/// given), a signal, or `f` returns false.
pub fn echo(
    domain: &str,
    profile: Profile,
    devices: exo_types::runtime::Devices,
    topic: &str,
    count: Option<u64>,
    mut f: impl FnMut(serde_json::Value) -> bool,
) -> Result<u64, RecordError> {
    let chans = channels_of(profile, devices);
    let Some((_, kind)) = chans.iter().find(|(n, _)| n == topic) else {
        return Err(RecordError::Usage(format!(
            "no topic {topic} in the {} profile (exo topics lists them: {})",
            profile.name(),
            chans
                .iter()
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    };
    let kind: MsgKind = *kind;
    signals::install();
    let (d, node) = open(domain)?;
    let tap = open_tap(&node, topic, kind, Qos::Queue(MAX_BUFFER))
        .map_err(|e| RecordError::Ipc(e.to_string()))?;
    let layout = Layout::of(kind).map_err(|e| RecordError::Usage(e.to_string()))?;
    let mut n = 0u64;
    let mut next = clock::now();
    let mut go = true;
    while go && !signals::requested() && count.is_none_or(|c| n < c) {
        next = MonoTime(next.0 + DRAIN_PERIOD_NS);
        clock::sleep_until(next);
        tap.drain_msgs(&mut |m| {
            if !go || count.is_some_and(|c| n >= c) {
                return;
            }
            if let Some(v) = layout.decode(m.as_bytes()) {
                n += 1;
                go = f(v);
            }
        });
    }
    drop(tap);
    drop(node);
    d.remove_leftovers_if_unused();
    Ok(n)
}

/// Every topic of a domain's profile, open for a live view (`exo top`).
pub struct Watch {
    domain: Domain,
    taps: Vec<(String, Box<dyn AnyTap>)>,
    // Dropped after the taps (their ports belong to it).
    node: Option<iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>>,
}

impl Watch {
    /// Opens the subscribers of the chain with its drive side on `devices`.
    pub fn open(
        domain: &str,
        profile: Profile,
        devices: exo_types::runtime::Devices,
    ) -> Result<Watch, RecordError> {
        let (d, node) = open(domain)?;
        let taps = channels_of(profile, devices)
            .into_iter()
            .map(|(n, k)| open_tap(&node, &n, k, Qos::Queue(MAX_BUFFER)).map(|t| (n, t)))
            .collect::<Result<_, _>>()
            .map_err(|e| RecordError::Ipc(e.to_string()))?;
        Ok(Watch {
            domain: d,
            taps,
            node: Some(node),
        })
    }

    /// Feeds everything that arrived since the last call to `top`.
    pub fn drain(&self, top: &mut crate::top::Top) {
        let now = clock::now().0;
        for (name, tap) in &self.taps {
            tap.drain_msgs(&mut |m| top.feed(name, &m, now));
        }
    }
}

impl Drop for Watch {
    fn drop(&mut self) {
        self.taps.clear();
        self.node.take();
        self.domain.remove_leftovers_if_unused();
    }
}
