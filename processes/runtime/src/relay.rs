//! The off-loop ports of the 1 kHz pair's processes.
//!
//! iceoryx2 updates a port's connections inside the call that uses it: a publisher's send (and
//! a notifier's notify) first connects to subscribers that came and drops the ones that went,
//! a subscriber's receive maps a new publisher's segment. A stage of the 1 kHz pair (one that
//! publishes or reads a critical topic, [`Topic::critical`]) therefore touches only its
//! critical topics' ports in its loop, whose other end is the other half of the pair and never
//! changes. Every other port of the process lives on a relay thread with an iceoryx2 node of
//! its own:
//!
//! - [`OutRelay`]: the loop hands each message over a bounded lock-free queue (full: counted
//!   and logged, never waited for); the thread publishes it, stamped when it leaves (or, for a
//!   mirror, as the original was stamped).
//! - [`InRelay`]: the thread waits on the inputs' events (an iceoryx2 WaitSet), receives, and
//!   forwards into a queue per input that the loop drains without a system call; the newest
//!   messages win when a queue is full, as in a subscriber buffer with safe overflow.
//!
//! The relay threads run below the loop: at `[runtime.realtime] relay_priority` (capped one
//! under the stage's own) when the stage got SCHED_FIFO, on the ordinary scheduler otherwise.
//! A stage of the pair wakes only on critical topics (the table checks it), so a relayed input
//! is never a waking one.

use crate::bell::Party;
use crate::event_loop::{self, Waits};
use crate::node::{AnyInput, AnyOutput, LoopInput, open_input, open_output};
use crate::process::{StageContext, StageError};
use crate::{clock, rt};
use core::time::Duration;
use crossbeam::channel::{self, Receiver, Sender, TryRecvError, TrySendError};
use exo_types::Stage;
use exo_types::topology::{Delivery, Input, Msg, StageSpec, Topic};
use iceoryx2::prelude::ipc;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Whether `spec` is a stage of the 1 kHz pair (it publishes or reads a critical topic).
pub fn is_pair(spec: &StageSpec) -> bool {
    spec.outputs.iter().any(|t| t.critical()) || spec.inputs.iter().any(|i| i.topic.critical())
}

/// Messages an output relay holds between the loop's hand-over and its publish (two seconds
/// of the 1 kHz joint-state mirror).
pub const OUT_DEPTH: usize = 2048;

/// How often a relay thread looks at its stop flag while nothing arrives.
const STOP_POLL: Duration = Duration::from_millis(10);

/// The SCHED_FIFO priority the stage's relay threads get (`None`: the ordinary scheduler).
fn relay_priority(ctx: &StageContext) -> Option<i32> {
    if ctx.rt.applied & exo_types::rt::SCHED_FIFO == 0 {
        return None;
    }
    let own = *ctx.runtime.realtime.fifo_priority.get(ctx.stage.lower())?;
    (own > 1).then(|| ctx.runtime.realtime.relay_priority.clamp(1, own - 1))
}

/// Starts a relay thread that first opens its ports with `open` (reporting the result before
/// `start` returns, so nothing is published or missed before the loop's first tick), then runs
/// `serve` on them.
fn spawn<P: 'static>(
    ctx: &StageContext,
    role: &'static str,
    open: impl FnOnce(&iceoryx2::node::Node<ipc::Service>) -> Result<P, StageError> + Send + 'static,
    serve: impl FnOnce(P) + Send + 'static,
) -> Result<std::thread::JoinHandle<()>, StageError> {
    let helper = ctx.helper();
    let stage = ctx.stage;
    let prio = relay_priority(ctx);
    let (ready_tx, ready_rx) = channel::bounded::<Result<(), StageError>>(1);
    let thread = std::thread::Builder::new()
        .name(format!("{}-{role}", stage.lower()))
        .spawn(move || {
            rt::helper_thread(prio);
            let opened = helper
                .node(&format!("exo-{}-{role}", stage.lower()))
                .and_then(|node| Ok((open(&node)?, node)));
            match opened {
                Ok((ports, _node)) => {
                    let _ = ready_tx.send(Ok(()));
                    serve(ports);
                    // `_node` lives until the ports are dropped.
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            }
        })
        .map_err(|e| StageError::runtime(format!("cannot start the {role} thread"), e))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(thread),
        Ok(Err(e)) => {
            let _ = thread.join();
            Err(e)
        }
        Err(e) => {
            let _ = thread.join();
            Err(StageError::runtime(
                format!("the {role} thread of {} ended while opening", stage.lower()),
                e,
            ))
        }
    }
}

/// One message for the output relay: the topic, the message, whether to stamp its publish
/// time when it leaves (false for a mirror: it carries its original's stamps).
type Handed = (Topic, Msg, bool);

/// The outputs of a 1 kHz-pair stage that are not its critical topics, published off its
/// loop.
pub struct OutRelay {
    stage: Stage,
    topics: Vec<Topic>,
    tx: Option<Sender<Handed>>,
    dropped: u64,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl OutRelay {
    /// Opens `topics` on a relay thread.
    pub(crate) fn start(ctx: &StageContext, topics: &[Topic]) -> Result<Self, StageError> {
        let (tx, rx) = channel::bounded::<Handed>(OUT_DEPTH);
        let list = topics.to_vec();
        let open = move |node: &iceoryx2::node::Node<ipc::Service>| {
            list.iter()
                .map(|t| Ok((*t, open_output(node, *t)?)))
                .collect::<Result<Vec<_>, StageError>>()
        };
        let serve = move |mut ports: Vec<(Topic, Box<dyn AnyOutput>)>| {
            // Ends when the loop's side closes the queue, after publishing what is left.
            while let Ok((topic, mut msg, stamp)) = rx.recv() {
                let woken = clock::now().0;
                if let Some((_, p)) = ports.iter_mut().find(|(t, _)| *t == topic) {
                    if stamp {
                        // Woken = when the hand-over reached this thread, so a trace shows
                        // the relay's own delay; nothing to drain.
                        let h = msg.header_mut();
                        h.stamp_publish(clock::now().0);
                        h.stamp_cycle(woken, woken, p.last_send_ns());
                    }
                    let _ = p.publish_as_is(msg);
                }
            }
        };
        let thread = spawn(ctx, "relay-out", open, serve)?;
        Ok(Self {
            stage: ctx.stage,
            topics: topics.to_vec(),
            tx: Some(tx),
            dropped: 0,
            thread: Some(thread),
        })
    }

    /// Whether it publishes `topic`.
    pub fn relays(&self, topic: Topic) -> bool {
        self.topics.contains(&topic)
    }

    /// Hands `msg` over for `topic` (`stamp`: stamp its publish time when it leaves). Never
    /// waits: a full queue drops it, counted and logged.
    pub fn hand(&mut self, topic: Topic, msg: Msg, stamp: bool) {
        let Some(tx) = &self.tx else { return };
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) =
            tx.try_send((topic, msg, stamp))
        {
            self.dropped += 1;
            if self.dropped.is_power_of_two() {
                tracing::warn!(
                    stage = self.stage.lower(),
                    dropped = self.dropped,
                    "the output relay is behind: {topic:?} dropped"
                );
            }
        }
    }

    /// Messages dropped because the relay was behind.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

impl Drop for OutRelay {
    fn drop(&mut self) {
        drop(self.tx.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A relayed input as the loop sees it: the queue the relay thread fills.
struct Relayed {
    rx: Receiver<Msg>,
}

impl AnyInput for Relayed {
    fn take(&self, latest: bool) -> Option<Msg> {
        if !latest {
            return self.rx.try_recv().ok();
        }
        let mut last = None;
        while let Ok(m) = self.rx.try_recv() {
            last = Some(m);
        }
        last
    }

    fn waits(&self) -> Option<&dyn Waits> {
        None
    }
}

/// The inputs of a 1 kHz-pair stage that are not its critical topics, received off its loop.
pub struct InRelay {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// One relayed input's queue on the relay thread: both ends (the receiving end to drop the
/// oldest when full).
struct Sink {
    topic: Topic,
    tx: Sender<Msg>,
    rx: Receiver<Msg>,
    overwritten: u64,
}

impl Sink {
    fn push(&mut self, stage: Stage, msg: Msg) {
        let mut m = msg;
        loop {
            match self.tx.try_send(m) {
                Ok(()) => return,
                Err(TrySendError::Full(back)) => {
                    // The newest wins: drop the oldest the loop has not taken yet.
                    match self.rx.try_recv() {
                        Ok(_) | Err(TryRecvError::Empty) => {}
                        Err(TryRecvError::Disconnected) => return,
                    }
                    self.overwritten += 1;
                    if self.overwritten.is_power_of_two() && self.tx.capacity() != Some(1) {
                        tracing::warn!(
                            stage = stage.lower(),
                            overwritten = self.overwritten,
                            "{:?}: the loop is behind its relayed input; oldest dropped",
                            self.topic
                        );
                    }
                    m = back;
                }
                Err(TrySendError::Disconnected(_)) => return,
            }
        }
    }
}

impl InRelay {
    /// Subscribes to `inputs` on a relay thread; returns it with the loop's end of each input.
    pub(crate) fn start(
        ctx: &StageContext,
        inputs: &[Input],
    ) -> Result<(Self, Vec<LoopInput>), StageError> {
        if let Some(w) = inputs.iter().find(|i| i.wakes) {
            return Err(StageError::Wiring(format!(
                "{}: {:?} wakes a stage of the 1 kHz pair, which wakes only on its critical topics",
                ctx.stage.lower(),
                w.topic
            )));
        }
        let mut loop_side: Vec<LoopInput> = Vec::new();
        let mut thread_side = Vec::new();
        for i in inputs {
            let (tx, rx) = channel::bounded::<Msg>(i.delivery.depth().max(1));
            loop_side.push((
                i.topic,
                i.delivery == Delivery::Latest,
                Box::new(Relayed { rx: rx.clone() }),
            ));
            thread_side.push((i.topic, i.delivery, tx, rx));
        }
        let stop = Arc::new(AtomicBool::new(false));
        let stop_t = Arc::clone(&stop);
        let stage = ctx.stage;
        let open = move |node: &iceoryx2::node::Node<ipc::Service>| {
            thread_side
                .into_iter()
                .map(|(topic, d, tx, rx)| {
                    Ok((
                        open_input(node, topic, d)?,
                        Sink {
                            topic,
                            tx,
                            rx,
                            overwritten: 0,
                        },
                    ))
                })
                .collect::<Result<Vec<_>, StageError>>()
        };
        let serve = move |pairs: Vec<(Box<dyn AnyInput>, Sink)>| {
            let (ports, mut sinks): (Vec<_>, Vec<_>) = pairs.into_iter().unzip();
            if let Err(e) = forward(stage, &ports, &mut sinks, &stop_t) {
                tracing::error!(stage = stage.lower(), "input relay: {e}");
            }
        };
        let thread = spawn(ctx, "relay-in", open, serve)?;
        Ok((
            Self {
                stop,
                thread: Some(thread),
            },
            loop_side,
        ))
    }
}

/// The input relay's loop: wait on every input's wake-up (its own doorbell with `wake =
/// "futex"`), move what arrived into its queue.
fn forward(
    stage: Stage,
    ports: &[Box<dyn AnyInput>],
    sinks: &mut [Sink],
    stop: &AtomicBool,
) -> Result<(), String> {
    let inputs: Vec<&dyn Waits> = ports.iter().filter_map(|p| p.waits()).collect();
    event_loop::waiting(&inputs, Party::Relay(stage), |wait| {
        while !stop.load(Ordering::Relaxed) {
            wait(clock::now().plus_secs(STOP_POLL.as_secs_f64()))?;
            for (p, sink) in ports.iter().zip(sinks.iter_mut()) {
                // Everything buffered, oldest first (the subscriber's own buffer is the table's).
                while let Some(m) = p.take(false) {
                    sink.push(stage, m);
                }
            }
        }
        Ok(())
    })
    .map_err(|e| e.to_string())
}

impl Drop for InRelay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
