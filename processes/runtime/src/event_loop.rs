//! The event-driven loop: sleep on the inputs' events (an iceoryx2 WaitSet), never busy-poll.
//!
//! Every wait is bounded by the input deadline and the shutdown poll interval, so a missing
//! input is reported to the stage (it steps with nothing new and degrades by its own rules)
//! and a stop request ends the loop within one poll interval.

use crate::clock;
use crate::signals;
use core::time::Duration;
use exo_types::MonoTime;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{CallbackProgression, SignalHandlingMode, WaitSetBuilder, ipc};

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

/// Runs `body` on every wake-up until a stop signal or `Flow::Stop`. `deadline` is how long
/// the inputs may stay silent before the body is called with [`Wake::Deadline`]; waits are
/// also cut at `poll` to check for signals.
pub fn run(
    listeners: &[&Listener<ipc::Service>],
    deadline: Duration,
    poll: Duration,
    mut body: impl FnMut(MonoTime, Wake) -> Flow,
) -> Result<(), LoopError> {
    if mode() == WaitMode::Poll {
        return run_polling(listeners, deadline, body);
    }
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| LoopError(format!("cannot create the WaitSet: {e:?}")))?;
    let mut guards = Vec::with_capacity(listeners.len());
    for l in listeners {
        guards.push(
            waitset
                .attach_notification(*l)
                .map_err(|e| LoopError(format!("cannot attach a listener: {e:?}")))?,
        );
    }
    let timeout = deadline.min(poll).max(Duration::from_micros(100));
    let mut last_event = clock::now();
    while !signals::requested() {
        let mut fired = 0u32;
        let res = waitset.wait_and_process_once_with_timeout(
            |id| {
                for (i, g) in guards.iter().enumerate() {
                    if id.has_event_from(g) {
                        fired |= 1 << i;
                    }
                }
                CallbackProgression::Continue
            },
            timeout,
        );
        if let Err(e) = res {
            return Err(LoopError(format!("wait failed: {e:?}")));
        }
        for (i, l) in listeners.iter().enumerate() {
            if fired & (1 << i) != 0 {
                let _ = l.try_wait(|_| {});
            }
        }
        let now = clock::now();
        let Some(wake) = wake_for(fired, now, &mut last_event, deadline) else {
            continue;
        };
        if body(now, wake) == Flow::Stop {
            break;
        }
    }
    Ok(())
}

/// [`run`] without sleeping: check every listener, call the body on an event or the deadline,
/// spin otherwise.
fn run_polling(
    listeners: &[&Listener<ipc::Service>],
    deadline: Duration,
    mut body: impl FnMut(MonoTime, Wake) -> Flow,
) -> Result<(), LoopError> {
    let mut last_event = clock::now();
    while !signals::requested() {
        let mut fired = 0u32;
        for (i, l) in listeners.iter().enumerate() {
            let mut hit = false;
            let _ = l.try_wait(|_| hit = true);
            if hit {
                fired |= 1 << i;
            }
        }
        let now = clock::now();
        let Some(wake) = wake_for(fired, now, &mut last_event, deadline) else {
            core::hint::spin_loop();
            continue;
        };
        if body(now, wake) == Flow::Stop {
            break;
        }
    }
    Ok(())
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
