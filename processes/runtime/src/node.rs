//! A stage's node ([`exo_types::topology::Node`]) as a process: its ports opened from the
//! topology table, then its loop (woken by its inputs, or on absolute deadlines).
//!
//! [`Ports`] opens exactly the table's inputs (with the table's buffering) and outputs for the
//! stage and the run's profile, and is the node's [`Io`]: a take or a publish the table does
//! not list is refused and logged, and ends the process at once with [`StageError::Wiring`]
//! (exit status 2). Where the table gives an output a mirror (the 1 kHz pair's topics), each
//! message published on it is handed to a mirror thread that publishes it again on the mirror
//! topic, so that the 1 kHz topic keeps exactly one subscriber. A publish on the stage's cycle topic counts one cycle
//! of the heartbeat (and an overrun when the work took longer than the budget).

use crate::clock::{self, Periodic};
use crate::process::{StageContext, StageError};
use crate::status::StatusReporter;
use crate::topic::{PublisherPort, Qos, SubscriberPort, TopicError};
use crate::{event_loop, signals};
use core::time::Duration;
use exo_types::topology::{Delivery, Io, Msg, MsgKind, Node, Pace, StageSpec, Topic};
use exo_types::{Message, MonoTime, Stage};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;

/// An input of any message type.
trait AnyInput {
    fn take(&self, latest: bool) -> Option<Msg>;
    fn listener(&self) -> &Listener<ipc::Service>;
}

impl<T: Message> AnyInput for SubscriberPort<T> {
    fn take(&self, latest: bool) -> Option<Msg> {
        if latest {
            self.latest().map(T::into_msg)
        } else {
            self.next().map(T::into_msg)
        }
    }
    fn listener(&self) -> &Listener<ipc::Service> {
        SubscriberPort::listener(self)
    }
}

/// An output of any message type.
trait AnyOutput {
    /// Sends `msg` as it is (stamped by the caller).
    fn publish_as_is(&mut self, msg: Msg) -> Result<bool, MsgKind>;
}

impl<T: Message> AnyOutput for PublisherPort<T> {
    fn publish_as_is(&mut self, msg: Msg) -> Result<bool, MsgKind> {
        match T::from_msg(&msg) {
            Some(m) => Ok(PublisherPort::publish_as_is(self, m)),
            None => Err(msg.kind()),
        }
    }
}

/// A mirror of one of the stage's outputs: every message published on it again, on the
/// mirror topic, by a thread of the ordinary scheduler with ports of its own, so that no
/// consumer of the mirror coming or going changes a connection inside the stage's loop (the
/// loop only hands the message over: a bounded lock-free queue; full, it is counted).
struct Mirror {
    of: Topic,
    tx: crossbeam::channel::Sender<Msg>,
    dropped: u64,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Messages a mirror holds between its loop's hand-over and its thread's publish.
const MIRROR_DEPTH: usize = 1024;

impl Mirror {
    fn start(ctx: &StageContext, mirror: Topic, of: Topic) -> Result<Self, StageError> {
        let (tx, rx) = crossbeam::channel::bounded::<Msg>(MIRROR_DEPTH);
        let helper = ctx.helper();
        let poll = ctx.poll();
        let stage = ctx.stage;
        let thread = std::thread::Builder::new()
            .name(format!("{}-mirror", stage.lower()))
            .spawn(move || {
                crate::rt::ordinary_thread();
                let node = match helper.node(&format!("exo-{}-mirror", stage.lower())) {
                    Ok(n) => n,
                    Err(e) => {
                        tracing::error!("mirror of {of:?}: {e}");
                        return;
                    }
                };
                let mut out = match open_output(&node, mirror) {
                    Ok(o) => o,
                    Err(e) => {
                        tracing::error!("mirror of {of:?}: {e}");
                        return;
                    }
                };
                loop {
                    match rx.recv_timeout(poll) {
                        Ok(m) => {
                            let _ = out.publish_as_is(m);
                        }
                        Err(crossbeam::channel::RecvTimeoutError::Timeout) => {
                            if signals::requested() {
                                break;
                            }
                        }
                        Err(crossbeam::channel::RecvTimeoutError::Disconnected) => break,
                    }
                }
            })
            .map_err(|e| StageError::runtime(format!("cannot start the mirror of {of:?}"), e))?;
        Ok(Self {
            of,
            tx,
            dropped: 0,
            thread: Some(thread),
        })
    }
}

impl Drop for Mirror {
    fn drop(&mut self) {
        // Closing the queue ends the thread once it has published what is left.
        let (dead, _) = crossbeam::channel::bounded(1);
        drop(core::mem::replace(&mut self.tx, dead));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

macro_rules! by_kind {
    ($kind:expr, $make:ident) => {
        match $kind {
            MsgKind::RawImu => $make!(exo_types::RawImu),
            MsgKind::RawFootLoad => $make!(exo_types::RawFootLoad),
            MsgKind::RawEmg => $make!(exo_types::RawEmg),
            MsgKind::ImuSample => $make!(exo_types::ImuSample),
            MsgKind::FootLoad => $make!(exo_types::FootLoad),
            MsgKind::EmgFrame => $make!(exo_types::EmgFrame),
            MsgKind::TrackerFrame => $make!(exo_types::TrackerFrame),
            MsgKind::ArmState => $make!(exo_types::ArmState),
            MsgKind::JointState => $make!(exo_types::JointState),
            MsgKind::BodyState => $make!(exo_types::BodyState),
            MsgKind::PatientIntent => $make!(exo_types::PatientIntent),
            MsgKind::JointReference => $make!(exo_types::JointReference),
            MsgKind::TaskState => $make!(exo_types::TaskState),
            MsgKind::JointCommand => $make!(exo_types::JointCommand),
            MsgKind::ControlCommand => $make!(exo_types::ControlCommand),
            MsgKind::TherapistSetting => $make!(exo_types::TherapistSetting),
            MsgKind::ProcessStatus => $make!(exo_types::ProcessStatus),
        }
    };
}

fn qos(d: Delivery) -> Qos {
    match d {
        Delivery::Latest => Qos::Latest,
        Delivery::Queue(n) => Qos::Queue(n),
    }
}

fn open_input(
    node: &iceoryx2::node::Node<ipc::Service>,
    topic: Topic,
    d: Delivery,
) -> Result<Box<dyn AnyInput>, TopicError> {
    macro_rules! sub {
        ($t:ty) => {
            Box::new(SubscriberPort::<$t>::new(node, topic.name(), qos(d))?) as Box<dyn AnyInput>
        };
    }
    Ok(by_kind!(topic.kind(), sub))
}

fn open_output(
    node: &iceoryx2::node::Node<ipc::Service>,
    topic: Topic,
) -> Result<Box<dyn AnyOutput>, TopicError> {
    macro_rules! publ {
        ($t:ty) => {
            Box::new(PublisherPort::<$t>::new(node, topic.name())?) as Box<dyn AnyOutput>
        };
    }
    Ok(by_kind!(topic.kind(), publ))
}

/// The inputs of a stage (read through `&self`, so the loop can wait on their listeners
/// while the node takes from them).
struct InputPorts {
    list: Vec<(Topic, bool, Box<dyn AnyInput>)>,
}

impl InputPorts {
    fn wakers(&self, spec: &StageSpec) -> Vec<&Listener<ipc::Service>> {
        spec.wakers()
            .filter_map(|w| {
                self.list
                    .iter()
                    .find(|(t, _, _)| *t == w.topic)
                    .map(|(_, _, i)| i.listener())
            })
            .collect()
    }
}

/// The outputs of a stage, its heartbeat and its wiring checks.
pub struct OutputPorts {
    stage: Stage,
    list: Vec<(Topic, Box<dyn AnyOutput>)>,
    cycle: Topic,
    count_cycles: bool,
    budget_ns: Option<u64>,
    wake: MonoTime,
    /// The heartbeat.
    pub status: StatusReporter,
    violations: u64,
    logged: Vec<(bool, Topic)>,
    mirrors: Vec<Mirror>,
}

impl OutputPorts {
    fn refuse(&mut self, publish: bool, topic: Topic, what: &str) {
        self.violations += 1;
        if !self.logged.contains(&(publish, topic)) {
            self.logged.push((publish, topic));
            tracing::error!(
                stage = self.stage.lower(),
                "wiring: {what} {topic:?} ({}), which the topology table does not list for this stage",
                topic.name()
            );
        }
    }

    /// Takes and publishes the table refused.
    pub fn violations(&self) -> u64 {
        self.violations
    }

    fn finish(&self) -> Result<(), StageError> {
        if self.violations > 0 {
            return Err(StageError::Wiring(format!(
                "{}: {} takes or publishes outside the topology table (see the log)",
                self.stage.lower(),
                self.violations
            )));
        }
        Ok(())
    }
}

/// A stage's ports, opened from the table.
pub struct Ports {
    inputs: InputPorts,
    /// Its outputs and heartbeat.
    pub out: OutputPorts,
}

/// The node's view of its ports for one tick.
struct Wired<'a> {
    inputs: &'a InputPorts,
    out: &'a mut OutputPorts,
}

impl Ports {
    /// Opens `spec`'s inputs and outputs (but the outputs a helper thread of the process
    /// publishes itself, `helper_outputs`).
    pub fn open(
        ctx: &StageContext,
        spec: &StageSpec,
        helper_outputs: &[Topic],
    ) -> Result<Self, StageError> {
        if let Some(h) = helper_outputs.iter().find(|h| !spec.publishes(**h)) {
            return Err(StageError::Wiring(format!(
                "{}: a helper publishes {h:?}, which the table does not list among its outputs",
                spec.stage.lower()
            )));
        }
        let mut inputs = Vec::with_capacity(spec.inputs.len());
        for i in spec.inputs {
            inputs.push((
                i.topic,
                i.delivery == Delivery::Latest,
                open_input(&ctx.node, i.topic, i.delivery)?,
            ));
        }
        let mut outputs = Vec::with_capacity(spec.outputs.len());
        let mut mirrors = Vec::new();
        for t in spec.outputs.iter().filter(|t| !helper_outputs.contains(t)) {
            match t.mirror_of() {
                Some(of) => mirrors.push(Mirror::start(ctx, *t, of)?),
                None => outputs.push((*t, open_output(&ctx.node, *t)?)),
            }
        }
        Ok(Self {
            inputs: InputPorts { list: inputs },
            out: OutputPorts {
                stage: spec.stage,
                list: outputs,
                cycle: spec.cycle,
                count_cycles: spec.pace == Pace::Triggered,
                budget_ns: None,
                wake: clock::now(),
                status: ctx.status()?,
                violations: 0,
                logged: Vec::new(),
                mirrors,
            },
        })
    }
}

impl Io for Wired<'_> {
    fn take(&mut self, topic: Topic) -> Option<Msg> {
        match self.inputs.list.iter().find(|(t, _, _)| *t == topic) {
            Some((_, latest, i)) => i.take(*latest),
            None => {
                self.out.refuse(false, topic, "takes");
                None
            }
        }
    }

    fn publish(&mut self, topic: Topic, mut msg: Msg) {
        let o = &mut *self.out;
        let Some((_, port)) = o.list.iter_mut().find(|(t, _)| *t == topic) else {
            o.refuse(true, topic, "publishes");
            return;
        };
        msg.header_mut().stamp_publish(clock::now().0);
        if port.publish_as_is(msg).is_err() {
            o.refuse(true, topic, "publishes a message of another type on");
            return;
        }
        // The mirror gets the message as published, off this loop.
        if let Some(m) = o.mirrors.iter_mut().find(|m| m.of == topic)
            && m.tx.try_send(msg).is_err()
        {
            m.dropped += 1;
            if m.dropped.is_power_of_two() {
                tracing::warn!(
                    stage = o.stage.lower(),
                    dropped = m.dropped,
                    "the mirror of {topic:?} is behind: copies dropped"
                );
            }
        }
        if o.count_cycles && topic == o.cycle {
            let done = clock::now();
            let work = done.0.saturating_sub(o.wake.0);
            o.status.cycle(o.wake, work);
            if o.budget_ns.is_some_and(|b| work > b) {
                o.status.overrun();
            }
        }
    }

    fn note(&mut self, what: core::fmt::Arguments<'_>) {
        tracing::info!(stage = self.out.stage.lower(), "{what}");
    }
}

fn check_pace(spec: &StageSpec, node: &dyn Node, want: Pace) -> Result<(), StageError> {
    let node_pace = if node.period_ns().is_some() {
        Pace::Periodic
    } else {
        Pace::Triggered
    };
    if spec.pace != want || node_pace != want {
        return Err(StageError::Wiring(format!(
            "{} is {:?} in the topology table; its node is {node_pace:?}",
            spec.stage.lower(),
            spec.pace,
        )));
    }
    Ok(())
}

/// How a triggered node's loop waits.
#[derive(Clone, Copy, Debug)]
pub struct Triggered {
    /// How long the waking inputs may stay silent before the node is stepped with nothing new.
    pub deadline: Duration,
    /// Work longer than this up to a cycle's publish is an overrun.
    pub budget_ns: Option<u64>,
}

/// Runs a triggered node until a stop signal: each wake-up (a waking input's event, or the
/// deadline) is one [`Node::tick`], then a heartbeat; `after` sees the node after each tick
/// (for what the process logs).
pub fn run_triggered<N: Node>(
    ctx: &StageContext,
    node: &mut N,
    how: Triggered,
    mut after: impl FnMut(&mut N),
) -> Result<(), StageError> {
    let spec = ctx.spec()?;
    check_pace(spec, node, Pace::Triggered)?;
    let Ports { inputs, mut out } = Ports::open(ctx, spec, &[])?;
    out.budget_ns = how.budget_ns;
    let listeners = inputs.wakers(spec);
    event_loop::run(&listeners, how.deadline, ctx.poll(), |now, _| {
        out.wake = now;
        node.tick(
            &mut Wired {
                inputs: &inputs,
                out: &mut out,
            },
            now,
        );
        after(node);
        out.status.tick(clock::now(), node);
        // A stage whose code disagrees with the table stops at once.
        if out.violations > 0 {
            event_loop::Flow::Stop
        } else {
            event_loop::Flow::Continue
        }
    })
    .map_err(|e| StageError::runtime("the event loop", e))?;
    out.status.finish(clock::now(), node);
    out.finish()
}

/// How a periodic node's loop keeps time.
#[derive(Clone, Copy, Debug)]
pub struct Periodically {
    /// The node's second phase this long after each deadline, ns (0: at once).
    pub deferred_offset_ns: u64,
    /// The first deadline one period after the start (else at the start).
    pub first_after_a_period: bool,
    /// Periods the loop may catch up after falling behind before it skips.
    pub max_catch_up: u64,
    /// Outputs a helper thread of the process publishes (the node's own are opened here).
    pub helper_outputs: &'static [Topic],
}

/// Runs a periodic node until a stop signal, on absolute deadlines at its period: one
/// [`Node::tick`] per deadline, its second phase `deferred_offset_ns` after the deadline when
/// one is due; one heartbeat cycle per period (the work, not the wait for the second phase).
pub fn run_periodic<N: Node>(
    ctx: &StageContext,
    node: &mut N,
    how: Periodically,
) -> Result<(), StageError> {
    let spec = ctx.spec()?;
    check_pace(spec, node, Pace::Periodic)?;
    let Ports { inputs, mut out } = Ports::open(ctx, spec, how.helper_outputs)?;
    let period_ns = node.period_ns().unwrap_or(1_000_000);
    let start = clock::now();
    let first = if how.first_after_a_period {
        MonoTime(start.0 + period_ns)
    } else {
        start
    };
    let mut periodic = Periodic::new(first, period_ns, period_ns / 4);
    while !signals::requested() {
        if !clock::sleep_until(periodic.next_deadline()) {
            continue; // interrupted by a signal: the loop condition decides
        }
        let now = clock::now();
        let deadline = periodic.woke(now);
        out.wake = now;
        node.tick(
            &mut Wired {
                inputs: &inputs,
                out: &mut out,
            },
            now,
        );
        let mut idle_ns = 0;
        if node.deferred_due() {
            if how.deferred_offset_ns > 0 {
                let t = clock::now();
                clock::sleep_until(MonoTime(deadline.0 + how.deferred_offset_ns));
                idle_ns = clock::now().0.saturating_sub(t.0);
            }
            node.tick_deferred(
                &mut Wired {
                    inputs: &inputs,
                    out: &mut out,
                },
                clock::now(),
            );
        }
        let done = clock::now();
        out.status
            .cycle(now, done.0.saturating_sub(now.0).saturating_sub(idle_ns));
        periodic.done(done, how.max_catch_up);
        out.status
            .set_periodic(periodic.late_wakeups, periodic.overruns);
        out.status.tick(done, node);
        if out.violations > 0 {
            break;
        }
    }
    out.status.finish(clock::now(), node);
    out.finish()
}
