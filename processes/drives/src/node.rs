//! The drives on the chain (`exo_types::topology`): each period, the newest joint command to
//! the [`Master`], the cycle's frames over the [`Link`] (RPDOs, SYNC), the drives' answers
//! gathered for the reply window, and the joint state they reported.

use crate::master::{Link, LinkError, Master};
use exo_devices::can::Frame;
use exo_types::topology::{Io, Node, Topic};
use exo_types::{JointCommand, MonoTime, StageCounters, Telemetry};

/// The drives stage over a link.
pub struct DrivesNode<L: Link> {
    master: Master,
    link: L,
    frames: Vec<Frame>,
    link_errors: u64,
    last_error: Option<String>,
    trips_noted: u64,
    re_enables_noted: u64,
    counters: StageCounters,
}

impl<L: Link> DrivesNode<L> {
    /// The stage with `master` (after [`crate::master::start_up`]) on `link`.
    pub fn new(master: Master, link: L) -> Self {
        Self {
            master,
            link,
            frames: Vec::with_capacity(8),
            link_errors: 0,
            last_error: None,
            trips_noted: 0,
            re_enables_noted: 0,
            counters: StageCounters::default(),
        }
    }

    /// The master.
    pub fn master(&self) -> &Master {
        &self.master
    }

    /// The link.
    pub fn link(&self) -> &L {
        &self.link
    }

    /// The link, to send on it outside a cycle (the process's last words to the drives).
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// Link failures so far and the newest one.
    pub fn link_errors(&self) -> (u64, Option<&str>) {
        (self.link_errors, self.last_error.as_deref())
    }
}

impl<L: Link> Telemetry for DrivesNode<L> {
    fn counters(&self) -> &StageCounters {
        &self.counters
    }
    fn mode_code(&self) -> u8 {
        u8::from(self.master.enabled())
    }
}

impl<L: Link> Node for DrivesNode<L> {
    fn period_ns(&self) -> Option<u64> {
        Some(self.master.period_ns())
    }

    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        if let Some(c) = io.take_as::<JointCommand>(Topic::JointCommand) {
            self.master.command(&c, now);
        }
        self.frames.clear();
        let frames = &mut self.frames;
        self.master.cycle(now.0, &mut |f| frames.push(f));
        let master = &mut self.master;
        let r = self
            .link
            .exchange(&self.frames, master.reply_window(), &mut |f| {
                master.receive(f, now.0);
                master.replies_complete()
            });
        if let Err(e) = r {
            self.link_errors += 1;
            if self.last_error.is_none() || matches!(e, LinkError::Refused(_)) {
                self.last_error = Some(e.to_string());
            }
        }
        if !self.master.replies_complete() {
            self.master.late_reply();
        }
        self.master.after_replies(now.0);
        let k = self.master.counters();
        if k.trips != self.trips_noted {
            self.trips_noted = k.trips;
            if let Some(t) = self.master.latched() {
                io.note(format_args!(
                    "every drive off: drive {} {} ({:?})",
                    t.node,
                    t.why,
                    self.master.states()
                ));
            }
        }
        if k.re_enables != self.re_enables_noted {
            self.re_enables_noted = k.re_enables;
            io.note(format_args!(
                "the joint stage holds and every drive is heard: fault reset and enable"
            ));
        }
        let s = self.master.joint_state(now);
        io.send(Topic::JointState, s);
        // The master's counts, and the adapter's lines that were no frame (garbage on the
        // line) as bad codes.
        self.counters = *self.master.stage_counters();
        if let Some(x) = self
            .counters
            .rejections
            .get_mut(exo_types::Reject::BadCode as usize)
        {
            *x += self.link.bad_lines();
        }
    }
}
