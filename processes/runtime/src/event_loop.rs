//! The event-driven loop: sleep on the inputs' wake-up (an iceoryx2 WaitSet over their
//! events, or one futex doorbell, by the domain's `[runtime] wake`), never busy-poll.
//!
//! Every wait is bounded by the input deadline and the shutdown poll interval, so a missing
//! input is reported to the stage (it steps with nothing new and degrades by its own rules)
//! and a stop request ends the loop within one poll interval.

use crate::bell::{Bells, Party, Rung};
use crate::clock;
use crate::signals;
use crate::topic::{SubscriberPort, TopicError};
use core::time::Duration;
use exo_types::MonoTime;
use exo_types::runtime::WakeMode;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{CallbackProgression, SignalHandlingMode, WaitSetBuilder, ipc};
use std::sync::Arc;

pub use exo_types::runtime::WaitMode;

static MODE: core::sync::atomic::AtomicU8 = core::sync::atomic::AtomicU8::new(0);

/// Sets how every later [`run`] in this process waits (the runtime calls it from
/// `[runtime] wait` when a stage starts).
pub fn set_mode(m: WaitMode) {
    MODE.store(m as u8, core::sync::atomic::Ordering::Relaxed);
}

fn mode() -> WaitMode {
    if MODE.load(core::sync::atomic::Ordering::Relaxed) == WaitMode::Poll as u8 {
        WaitMode::Poll
    } else {
        WaitMode::Events
    }
}

/// Why the loop woke.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// At least one input's event fired; bit i = listener i.
    Events(u32),
    /// No event within the deadline: an input is missing.
    Deadline,
}

/// What the loop body asks for next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flow {
    /// Keep going.
    Continue,
    /// Stop the loop.
    Stop,
}

/// The loop could not run.
#[derive(Debug, thiserror::Error)]
#[error("event loop: {0}")]
pub struct LoopError(pub String);

/// An input a loop can wait on: its topic's name, its listener (`wake = "socket"`) and the
/// domain's doorbells (`wake = "futex"`).
pub trait Waits {
    /// The topic's name.
    fn topic(&self) -> &str;
    /// Its listener (created on first use).
    fn listener(&self) -> Result<&Listener<ipc::Service>, TopicError>;
    /// The doorbells of its domain.
    fn bells(&self) -> &Arc<Bells>;
}

impl<T: exo_types::Message> Waits for SubscriberPort<T> {
    fn topic(&self) -> &str {
        SubscriberPort::topic(self)
    }
    fn listener(&self) -> Result<&Listener<ipc::Service>, TopicError> {
        SubscriberPort::listener(self)
    }
    fn bells(&self) -> &Arc<Bells> {
        SubscriberPort::bells(self)
    }
}

/// Sleeps until one of `inputs` has news or `until` (absolute) passes; returns the inputs
/// that fired as bits (bit i = input i; a doorbell does not say which input rang it, so
/// with `wake = "futex"` every bit is set), 0 at the deadline or on a signal.
pub type WaitFn<'a> = dyn FnMut(MonoTime) -> Result<u32, LoopError> + 'a;

/// Sets up the wait on `inputs` for `party` (the domain's wake mode and this process's
/// [`WaitMode`]) and runs `f` with it: a WaitSet over the inputs' listeners, or the party's
/// doorbell registered for every input's topic. With no inputs, the wait is a sleep.
pub fn waiting<R>(
    inputs: &[&dyn Waits],
    party: Party,
    f: impl FnOnce(&mut WaitFn<'_>) -> Result<R, LoopError>,
) -> Result<R, LoopError> {
    let all = if inputs.len() >= 32 {
        u32::MAX
    } else {
        (1u32 << inputs.len()) - 1
    };
    let polling = mode() == WaitMode::Poll;
    let Some(first) = inputs.first() else {
        return f(&mut |until| {
            clock::sleep_until(until);
            Ok(0)
        });
    };
    if first.bells().mode() == WakeMode::Futex {
        let bell = first
            .bells()
            .doorbell(party)
            .map_err(|e| LoopError(e.to_string()))?;
        for i in inputs {
            bell.listen(i.topic());
        }
        let mut seen = bell.seq();
        return f(&mut |until| {
            if polling {
                loop {
                    if let Some(v) = bell.poll(seen) {
                        seen = v;
                        return Ok(all);
                    }
                    if clock::now() >= until || signals::requested() {
                        return Ok(0);
                    }
                    core::hint::spin_loop();
                }
            }
            match bell.wait_until(seen, until) {
                Rung::Rung(v) => {
                    seen = v;
                    Ok(all)
                }
                Rung::Timeout => Ok(0),
            }
        });
    }
    let listeners = inputs
        .iter()
        .map(|i| i.listener())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| LoopError(e.to_string()))?;
    if polling {
        return f(&mut |until| {
            loop {
                let mut fired = 0u32;
                for (i, l) in listeners.iter().enumerate() {
                    let mut hit = false;
                    let _ = l.try_wait(|_| hit = true);
                    if hit {
                        fired |= 1 << i;
                    }
                }
                if fired != 0 || clock::now() >= until || signals::requested() {
                    return Ok(fired);
                }
                core::hint::spin_loop();
            }
        });
    }
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| LoopError(format!("cannot create the WaitSet: {e:?}")))?;
    let mut guards = Vec::with_capacity(listeners.len());
    for l in &listeners {
        guards.push(
            waitset
                .attach_notification(*l)
                .map_err(|e| LoopError(format!("cannot attach a listener: {e:?}")))?,
        );
    }
    f(&mut |until| {
        let timeout = Duration::from_nanos(until.0.saturating_sub(clock::now().0))
            .max(Duration::from_micros(100));
        let mut fired = 0u32;
        waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    for (i, g) in guards.iter().enumerate() {
                        if id.has_event_from(g) {
                            fired |= 1 << i;
                        }
                    }
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| LoopError(format!("wait failed: {e:?}")))?;
        for (i, l) in listeners.iter().enumerate() {
            if fired & (1 << i) != 0 {
                let _ = l.try_wait(|_| {});
            }
        }
        Ok(fired)
    })
}

/// Runs `body` on every wake-up until a stop signal or `Flow::Stop`. `deadline` is how long
/// the inputs may stay silent before the body is called with [`Wake::Deadline`]; waits are
/// also cut at `poll` to check for signals. `party` names the doorbell it waits on with
/// `wake = "futex"`.
pub fn run(
    inputs: &[&dyn Waits],
    party: Party,
    deadline: Duration,
    poll: Duration,
    mut body: impl FnMut(MonoTime, Wake) -> Flow,
) -> Result<(), LoopError> {
    let step = deadline.min(poll).max(Duration::from_micros(100));
    waiting(inputs, party, |wait| {
        let mut last_event = clock::now();
        while !signals::requested() {
            let start = clock::now();
            let until = MonoTime(
                (last_event.0 + deadline.as_nanos() as u64).min(start.0 + step.as_nanos() as u64),
            );
            let fired = wait(until)?;
            let now = clock::now();
            let Some(wake) = wake_for(fired, now, &mut last_event, deadline) else {
                continue;
            };
            if body(now, wake) == Flow::Stop {
                break;
            }
        }
        Ok(())
    })
}

/// What a wake-up means: events fired, or the inputs' deadline passed since the last event
/// (`None`: neither, keep waiting).
fn wake_for(
    fired: u32,
    now: MonoTime,
    last_event: &mut MonoTime,
    deadline: Duration,
) -> Option<Wake> {
    if fired != 0 {
        *last_event = now;
        Some(Wake::Events(fired))
    } else if now.secs_since(*last_event) >= deadline.as_secs_f64() {
        *last_event = now;
        Some(Wake::Deadline)
    } else {
        None
    }
}
