//! Heartbeats: each process publishes its [`ProcessStatus`] at the heartbeat rate and once
//! more, marked `exiting`, before it ends.

use crate::topic::PublisherPort;
use exo_types::{Header, MonoTime, ProcessStatus, Stage, Telemetry, topics};
use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;

/// Cycle bookkeeping and the heartbeat publisher of one process.
pub struct StatusReporter {
    stage: Stage,
    port: PublisherPort<ProcessStatus>,
    period_ns: u64,
    next_ns: u64,
    status: ProcessStatus,
    seq: u64,
}

impl StatusReporter {
    /// A reporter for `stage` publishing on `status/<stage>` at `heartbeat_hz`.
    pub fn new(
        node: &Node<ipc::Service>,
        stage: Stage,
        heartbeat_hz: f64,
        rt_applied: u16,
    ) -> Result<Self, crate::topic::TopicError> {
        let port = PublisherPort::new(node, &topics::status(stage))?;
        let mut status = ProcessStatus::zeroed();
        status.pid = std::process::id();
        status.rt_applied = rt_applied;
        Ok(Self {
            stage,
            port,
            period_ns: (1e9 / heartbeat_hz) as u64,
            next_ns: 0,
            status,
            seq: 0,
        })
    }

    /// Records one cycle that produced output at `now`, with its work time.
    pub fn cycle(&mut self, now: MonoTime, work_ns: u64) {
        let s = &mut self.status;
        if s.cycles == 0 {
            s.first_cycle_ns = now.0;
        }
        s.cycles += 1;
        s.last_cycle_ns = now.0;
        s.max_work_ns = s.max_work_ns.max(work_ns);
    }

    /// Records an overrun (work past its budget or deadline).
    pub fn overrun(&mut self) {
        self.status.overruns += 1;
    }

    /// Sets the periodic loop's late wake-ups and overruns.
    pub fn set_periodic(&mut self, late: u64, overruns: u64) {
        self.status.late_wakeups = late;
        self.status.overruns = overruns;
    }

    /// Publishes a heartbeat if one is due.
    pub fn tick(&mut self, now: MonoTime, t: &dyn Telemetry) {
        if now.0 >= self.next_ns {
            self.next_ns = now.0 + self.period_ns;
            self.publish(now, t, false);
        }
    }

    /// Publishes the final status (call right before the process exits).
    pub fn finish(&mut self, now: MonoTime, t: &dyn Telemetry) {
        self.publish(now, t, true);
    }

    fn publish(&mut self, now: MonoTime, t: &dyn Telemetry, exiting: bool) {
        let c = t.counters();
        self.seq += 1;
        self.status.header = Header::new(self.stage, self.seq, now.0);
        self.status.rejections = c.rejections;
        self.status.stale_inputs = c.stale_inputs;
        self.status.limited = c.limited;
        self.status.mode = t.mode_code();
        self.status.exiting = u8::from(exiting);
        let s = self.status;
        self.port.publish(s, now);
    }
}
