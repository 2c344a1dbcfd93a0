//! The lower limb's drives as the plant emulates them on a CAN bus (`runtime.devices =
//! "emulated"`): one [`EmulatedDrive`] per joint at the node id, encoder, gear and motor of
//! `[drives]`, between the plant's physics and the frames the drives process sends.
//!
//! Each physics period [`EmulatedBus::sample`] gives every drive its joint as the encoder
//! measures it (increments, increments/s), lets it act on its own clock (heartbeat, RPDO
//! deadline, the EMCY of a fault), fires the staged faults that are due, and returns the
//! torque each drive applies at its joint; [`EmulatedBus::handle`] answers the frames from
//! the bus, and [`EmulatedBus::spontaneous`] hands over what the drives sent on their own.
//! Pure: times come in as arguments.

use crate::canopen_drive::EmulatedDrive;
use exo_devices::can::Frame;
use exo_devices::canopen::{NodeId, State402};
use exo_drives::config::JointDrive;
use exo_types::LOWER_LIMB_JOINTS;
use serde::{Deserialize, Serialize};

/// What a staged fault does to its drive.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum DriveFaultKind {
    /// The drive faults (an over-current, EMCY 0x2310): torque off until a fault reset.
    Fault,
    /// The drive falls silent (power lost, cable pulled): no TPDO, heartbeat or torque.
    Silent,
    /// The bus goes off (a short, a controller in bus-off) for `for_s`: no frame crosses it
    /// either way; the drives fault on their RPDO deadline and, the bus back, each sends an
    /// EMCY 0x8140 (recovered from bus-off). `node_id` is not used.
    BusOff,
    /// Garbage on the adapter's serial line for `for_s`: stray bytes before some of the lines
    /// the host reads (each such line, a frame, is lost to it). `node_id` is not used.
    Garbage,
}

/// A fault the emulated bus stages.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DriveFault {
    /// The drive's node id (a bus-off is the whole bus's).
    #[serde(default)]
    pub node_id: u8,
    /// When, s after the plant's first period.
    pub at_s: f64,
    /// What happens.
    pub kind: DriveFaultKind,
    /// How long a bus-off lasts, s (the other kinds last to the end).
    #[serde(default)]
    pub for_s: f64,
}

impl DriveFault {
    fn during(&self, t_s: f64) -> bool {
        t_s >= self.at_s && t_s < self.at_s + self.for_s
    }
}

/// The over-current EMCY code a staged fault reports (CiA 301: 0x23xx, current on the
/// device's output side).
pub const OVERCURRENT: u16 = 0x2310;

/// The emulated drives of the lower limb.
#[derive(Clone, Debug)]
pub struct EmulatedBus {
    drives: Vec<EmulatedDrive>,
    units: Vec<JointDrive>,
    faults: Vec<(DriveFault, bool)>,
    outbox: Vec<Frame>,
    start_ns: Option<u64>,
    frames_in: u64,
    frames_out: u64,
    /// The bus is off now (a staged bus-off).
    off: bool,
    /// Frames lost while it was off.
    frames_lost: u64,
    /// Garbage on the line now (a staged fault).
    garbage: bool,
    garbage_bytes: u64,
    rng: u64,
}

impl EmulatedBus {
    /// Freshly booted drives for `joints` (validated `[drives]`); `faults` staged.
    pub fn new(joints: &[JointDrive], faults: &[DriveFault]) -> Self {
        let mut drives = Vec::new();
        let mut units = Vec::new();
        for j in joints {
            if let Some(n) = NodeId::new(j.node_id) {
                drives.push(EmulatedDrive::new(n));
                units.push(j.clone());
            }
        }
        Self {
            drives,
            units,
            faults: faults.iter().map(|f| (*f, false)).collect(),
            outbox: Vec::new(),
            start_ns: None,
            frames_in: 0,
            frames_out: 0,
            off: false,
            frames_lost: 0,
            garbage: false,
            garbage_bytes: 0,
            rng: 0x9E37_79B9_7F4A_7C15,
        }
    }

    /// While a staged garbage fault lasts, stray bytes after what the adapter is about to
    /// write (so the next line the host reads starts with them), about one call in 64 (a
    /// line in some thousand lost: a noisy line, not a dead one, which loses the heartbeats
    /// and trips the drives as it should); returns the bytes added so far.
    pub fn noise(&mut self, out: &mut Vec<u8>) -> u64 {
        if self.garbage {
            let mut next = || {
                self.rng ^= self.rng << 13;
                self.rng ^= self.rng >> 7;
                self.rng ^= self.rng << 17;
                self.rng
            };
            if next().is_multiple_of(64) {
                let n = 1 + (next() % 6) as usize;
                for _ in 0..n {
                    // Printable junk and the odd BEL, never a CR: it joins the next line.
                    let b = match next() % 16 {
                        0 => 0x07,
                        x => b"#!x?Zt0T9r$%&*~"[x as usize - 1],
                    };
                    out.push(b);
                }
                self.garbage_bytes += n as u64;
            }
        }
        self.garbage_bytes
    }

    /// Whether the bus is off now (a staged bus-off) and the frames lost while it was.
    pub fn bus_off(&self) -> (bool, u64) {
        (self.off, self.frames_lost)
    }

    /// A frame from the bus at `now_ns`; every drive's answer to `out`.
    pub fn handle(&mut self, f: &Frame, now_ns: u64, out: &mut dyn FnMut(Frame)) {
        if self.off {
            self.frames_lost += 1;
            return;
        }
        self.frames_in += 1;
        let mut n = 0;
        for d in &mut self.drives {
            d.handle(f, now_ns, &mut |back| {
                n += 1;
                out(back);
            });
        }
        self.frames_out += n;
    }

    /// What the drives sent on their own since the last call (heartbeats, EMCYs).
    pub fn spontaneous(&mut self, out: &mut dyn FnMut(Frame)) {
        if self.off {
            self.frames_lost += self.outbox.len() as u64;
            self.outbox.clear();
            return;
        }
        self.frames_out += self.outbox.len() as u64;
        for f in self.outbox.drain(..) {
            out(f);
        }
    }

    /// One physics period at `now_ns`: the measured joints in (rad, rad/s; ankle, knee, hip),
    /// the torque each drive applies at its joint out (N·m, per leg), and whether every
    /// drive is in operation enabled ([`EmulatedBus::measure`], then [`EmulatedBus::torques`]).
    pub fn sample(
        &mut self,
        angle_rad: &[f64; LOWER_LIMB_JOINTS],
        velocity_radps: &[f64; LOWER_LIMB_JOINTS],
        now_ns: u64,
    ) -> ([f64; LOWER_LIMB_JOINTS], bool) {
        self.measure(angle_rad, velocity_radps);
        self.torques(now_ns)
    }

    /// Every drive's encoder at the measured joints (rad, rad/s; ankle, knee, hip).
    pub fn measure(
        &mut self,
        angle_rad: &[f64; LOWER_LIMB_JOINTS],
        velocity_radps: &[f64; LOWER_LIMB_JOINTS],
    ) {
        for (j, (d, u)) in self.drives.iter_mut().zip(&self.units).enumerate() {
            if let (Some(q), Some(w)) = (angle_rad.get(j), velocity_radps.get(j)) {
                d.set_measured(u.counts(*q), u.counts_per_s(*w));
            }
        }
    }

    /// The drives at `now_ns`: the staged faults that are due fire, each drive acts on its own
    /// clock (heartbeat, RPDO deadline, EMCY), and the torque each applies at its joint comes
    /// out (N·m, per leg), with whether every drive is in operation enabled.
    pub fn torques(&mut self, now_ns: u64) -> ([f64; LOWER_LIMB_JOINTS], bool) {
        let start = *self.start_ns.get_or_insert(now_ns);
        let t_s = now_ns.saturating_sub(start) as f64 * 1e-9;
        let off = self
            .faults
            .iter()
            .any(|(f, _)| f.kind == DriveFaultKind::BusOff && f.during(t_s));
        if self.off && !off {
            for d in &mut self.drives {
                d.report(exo_devices::canopen::emcy_code::BUS_OFF_RECOVERED);
            }
        }
        self.off = off;
        self.garbage = self
            .faults
            .iter()
            .any(|(f, _)| f.kind == DriveFaultKind::Garbage && f.during(t_s));
        for (f, fired) in &mut self.faults {
            if *fired
                || t_s < f.at_s
                || matches!(f.kind, DriveFaultKind::BusOff | DriveFaultKind::Garbage)
            {
                continue;
            }
            *fired = true;
            if let Some(d) = self.drives.iter_mut().find(|d| d.node().get() == f.node_id) {
                match f.kind {
                    DriveFaultKind::Fault => d.fault(OVERCURRENT),
                    DriveFaultKind::Silent => d.silence(),
                    DriveFaultKind::BusOff | DriveFaultKind::Garbage => {}
                }
            }
        }
        let mut torque = [0.0; LOWER_LIMB_JOINTS];
        let mut all = !self.drives.is_empty();
        let outbox = &mut self.outbox;
        for (j, (d, u)) in self.drives.iter_mut().zip(&self.units).enumerate() {
            d.poll(now_ns, &mut |f| outbox.push(f));
            // The motor's torque through the gear, in the joint's convention.
            let sign = if u.direction < 0 { -1.0 } else { 1.0 };
            if let Some(t) = torque.get_mut(j) {
                *t = sign * d.torque_nm() * u.gear_ratio;
            }
            all &= d.state() == State402::OperationEnabled;
        }
        (torque, all)
    }

    /// Each drive's node id and CiA 402 state.
    pub fn states(&self) -> Vec<(u8, State402)> {
        self.drives
            .iter()
            .map(|d| (d.node().get(), d.state()))
            .collect()
    }

    /// Frames taken from the bus and frames the drives sent.
    pub fn frames(&self) -> (u64, u64) {
        (self.frames_in, self.frames_out)
    }
}

#[cfg(test)]
mod tests {
    //! The drives process's master (`exo_drives::master`) against the emulated drives, frame
    //! by frame over an in-memory bus: both ends of the protocol, each written from the
    //! profile, meeting in the middle.
    use super::*;
    use exo_drives::Config;
    use exo_drives::master::{DeviceFault, Link, LinkError, Master, start_up};
    use exo_types::{Header, JointCommand, JointMode, MonoTime, Stage, drive};
    use std::time::Duration;

    const MS: u64 = 1_000_000;

    /// The bus in memory: every frame sent is handled at once, every answer (and what the
    /// drives sent on their own) is delivered before the exchange returns.
    struct Memory<'a> {
        bus: &'a mut EmulatedBus,
        now: u64,
        /// Frames sent, for the tests that look at them.
        sent: Vec<Frame>,
        /// When set, nothing reaches the drives (the master's side of the cable cut).
        cut: bool,
    }

    impl Link for Memory<'_> {
        fn exchange(
            &mut self,
            out: &[Frame],
            _wait: Duration,
            on: &mut dyn FnMut(&Frame) -> bool,
        ) -> Result<(), LinkError> {
            let mut back = Vec::new();
            if !self.cut {
                for f in out {
                    self.sent.push(*f);
                    self.bus.handle(f, self.now, &mut |b| back.push(b));
                }
            }
            self.bus.spontaneous(&mut |b| back.push(b));
            // Everything arrived at once: all of it is taken, whatever `on` says.
            for b in &back {
                on(b);
            }
            Ok(())
        }
    }

    fn command(seq: u64, mode: JointMode, torque: [f64; 3]) -> JointCommand {
        let mut c = JointCommand::zeroed();
        c.header = Header::new(Stage::Joint, seq, 0);
        c.count = 3;
        c.mode = mode as u8;
        c.torque_nm[..3].copy_from_slice(&torque);
        c
    }

    /// One 1 ms period: the physics samples the bus at `q`, the master runs a cycle with
    /// `cmd` (if any) and takes the answers.
    struct Rig {
        bus: EmulatedBus,
        master: Master,
        now: u64,
        q: [f64; 3],
        applied: [f64; 3],
        seq: u64,
        cut: bool,
    }

    impl Rig {
        fn new(faults: &[DriveFault]) -> Self {
            let cfg = Config::default();
            let mut bus = EmulatedBus::new(&cfg.joints, faults);
            let report = start_up(
                &cfg,
                &mut Memory {
                    bus: &mut bus,
                    now: 0,
                    sent: Vec::new(),
                    cut: false,
                },
            )
            .unwrap();
            // A type check, 27 configuration writes and a mode read-back per drive.
            assert_eq!((report.drives, report.sdo_requests), (3, 3 * 29));
            let mut master = Master::new(&cfg);
            master.operational(0);
            Self {
                bus,
                master,
                now: 0,
                q: [0.1, -0.4, 0.3],
                applied: [0.0; 3],
                seq: 0,
                cut: false,
            }
        }

        fn period(&mut self, cmd: Option<(JointMode, [f64; 3])>) {
            self.now += MS;
            (self.applied, _) = self.bus.sample(&self.q, &[0.5, -0.25, 0.0], self.now);
            if let Some((mode, t)) = cmd {
                self.seq += 1;
                self.master
                    .command(&command(self.seq, mode, t), MonoTime(self.now));
            }
            let mut frames = Vec::new();
            self.master.cycle(self.now, &mut |f| frames.push(f));
            let master = &mut self.master;
            let now = self.now;
            Memory {
                bus: &mut self.bus,
                now,
                sent: Vec::new(),
                cut: self.cut,
            }
            .exchange(&frames, Duration::ZERO, &mut |f| {
                master.receive(f, now);
                master.replies_complete()
            })
            .unwrap();
            self.master.after_replies(now);
        }
    }

    const TORQUE: [f64; 3] = [30.0, -45.0, 60.0];

    #[test]
    fn start_up_then_a_holding_joint_stage_enables_every_drive_and_its_torque_arrives_in_si() {
        let mut r = Rig::new(&[]);
        for _ in 0..8 {
            r.period(Some((JointMode::Hold, TORQUE)));
        }
        assert!(r.master.enabled(), "{:?}", r.master.states());
        for (got, want) in r.applied.iter().zip(TORQUE) {
            // One per mille of 3 N·m through 100:1 is 0.3 N·m at the joint.
            assert!((got - want).abs() <= 0.15 + 1e-9, "{got} vs {want}");
        }
        let s = r.master.joint_state(MonoTime(r.now));
        assert_eq!(s.drive_flags & drive::ENABLED, drive::ENABLED);
        let units = &Config::default().joints;
        for j in 0..3 {
            let lsb = 1.0 / units[j].counts_per_rad();
            assert!((s.angle_rad[j] - r.q[j]).abs() <= lsb, "joint {j}");
            assert!(
                (s.torque_nm[j] - TORQUE[j]).abs() <= 0.15 + 1e-9,
                "joint {j}"
            );
        }
        assert!((s.velocity_radps[1] + 0.25).abs() <= 1.0 / units[1].counts_per_rad());
        assert_eq!(r.master.counters().late_replies, 0);
        assert!(
            r.master.counters().heartbeats > 0,
            "10 ms heartbeats in 8 ms of cycles"
        );
    }

    #[test]
    fn a_drive_fault_turns_every_drive_off_until_the_joint_stage_holds_again() {
        let fault = DriveFault {
            node_id: 2,
            at_s: 0.010,
            kind: DriveFaultKind::Fault,
            for_s: 0.0,
        };
        let mut r = Rig::new(&[fault]);
        let mut off_at = None;
        for k in 0..30 {
            r.period(Some((JointMode::Track, TORQUE)));
            if r.now >= 10 * MS && off_at.is_none() && r.applied.iter().all(|t| *t == 0.0) {
                off_at = Some(k);
            }
        }
        let trip = r.master.latched().expect("latched");
        assert_eq!(trip.node, 2);
        // The TPDO says Fault, or the EMCY does: either is a fault of drive 2.
        assert!(
            matches!(
                trip.why,
                DeviceFault::Fault | DeviceFault::Emcy(OVERCURRENT)
            ),
            "{trip:?}"
        );
        // Every drive torque-free within 5 ms of the fault (here: the fault's own period
        // for drive 2, the next cycles' quick stop for the others).
        let off_ms = off_at.expect("torque off") as u64 + 1 - 10;
        assert!(off_ms <= 5, "{off_ms} ms");
        let s = r.master.joint_state(MonoTime(r.now));
        assert_eq!(
            s.drive_flags & (drive::DEVICE_FAULT | drive::ENABLED),
            drive::DEVICE_FAULT
        );
        // Tracking commands keep it off; a hold at the measured pose resets and re-enables.
        r.period(Some((JointMode::Track, TORQUE)));
        assert!(r.applied.iter().all(|t| *t == 0.0));
        for _ in 0..10 {
            r.period(Some((JointMode::Hold, TORQUE)));
        }
        assert!(r.master.latched().is_none());
        assert!(r.master.enabled(), "{:?}", r.master.states());
        assert!((r.applied[1] - TORQUE[1]).abs() <= 0.15 + 1e-9);
        assert_eq!(r.master.counters().re_enables, 1);
    }

    #[test]
    fn a_silent_drive_is_lost_within_the_pdo_timeout_and_every_drive_goes_off() {
        let silent = DriveFault {
            node_id: 3,
            at_s: 0.020,
            kind: DriveFaultKind::Silent,
            for_s: 0.0,
        };
        let mut r = Rig::new(&[silent]);
        let mut lost_at = None;
        for _ in 0..40 {
            r.period(Some((JointMode::Track, TORQUE)));
            if lost_at.is_none()
                && let Some(t) = r.master.latched()
            {
                assert_eq!((t.node, t.why), (3, DeviceFault::PdoLost));
                lost_at = Some(r.now);
            }
        }
        let lost = lost_at.expect("lost") - 20 * MS;
        // pdo_timeout_ms 4: the fifth period without its TPDO.
        assert!(lost <= 6 * MS, "{} ms", lost / MS);
        assert!(r.applied.iter().all(|t| *t == 0.0), "{:?}", r.applied);
        // It stays lost: holding does not re-enable a drive that is not heard.
        for _ in 0..5 {
            r.period(Some((JointMode::Hold, TORQUE)));
        }
        assert!(r.master.latched().is_some());
    }

    #[test]
    fn a_bus_off_trips_every_drive_and_a_hold_brings_them_back_once_the_bus_is() {
        let off = DriveFault {
            node_id: 0,
            at_s: 0.020,
            kind: DriveFaultKind::BusOff,
            for_s: 0.030,
        };
        let mut r = Rig::new(&[off]);
        let mut lost_at = None;
        for _ in 0..45 {
            r.period(Some((JointMode::Track, TORQUE)));
            if lost_at.is_none()
                && let Some(t) = r.master.latched()
            {
                // Nothing heard from any drive: the first one counted lost trips it.
                assert_eq!(t.why, DeviceFault::PdoLost, "{t:?}");
                lost_at = Some(r.now);
            }
        }
        let lost = lost_at.expect("lost") - 20 * MS;
        assert!(lost <= 6 * MS, "{} ms", lost / MS);
        assert!(r.bus.bus_off().1 > 0, "frames lost while off");
        // Off the bus, the drives faulted on their RPDO deadline (4 ms) on their own: no
        // torque from any of them, whatever the master sent.
        assert!(r.applied.iter().all(|t| *t == 0.0), "{:?}", r.applied);
        assert!(
            r.bus.states().iter().all(|(_, s)| *s == State402::Fault),
            "{:?}",
            r.bus.states()
        );
        // The bus is back (from 50 ms): a hold at the measured pose resets and re-enables.
        for _ in 0..15 {
            r.period(Some((JointMode::Hold, TORQUE)));
        }
        assert!(!r.bus.bus_off().0);
        assert!(r.master.latched().is_none(), "{:?}", r.master.latched());
        assert!(r.master.enabled(), "{:?}", r.master.states());
        assert!((r.applied[2] - TORQUE[2]).abs() <= 0.15 + 1e-9);
    }

    #[test]
    fn a_silent_joint_stage_trips_the_drives_and_only_a_hold_re_enables_them() {
        let mut r = Rig::new(&[]);
        for _ in 0..8 {
            r.period(Some((JointMode::Track, TORQUE)));
        }
        assert!(r.master.enabled());
        let mut off = None;
        for k in 1..=8 {
            r.period(None);
            if off.is_none() && r.applied.iter().all(|t| *t == 0.0) {
                off = Some(k);
            }
        }
        // 2.5 ms command timeout: the guard trips at the third silent cycle, the quick stop
        // lands with that cycle's RPDO, the physics sees it a period later.
        let off = off.expect("off");
        assert!(off <= 5, "off after {off} ms");
        let s = r.master.joint_state(MonoTime(r.now));
        assert_eq!(s.drive_flags & drive::TRIPPED, drive::TRIPPED);
        // A waking joint stage that still tracks gets no torque; a hold does.
        for _ in 0..5 {
            r.period(Some((JointMode::Track, TORQUE)));
        }
        assert!(r.applied.iter().all(|t| *t == 0.0));
        for _ in 0..8 {
            r.period(Some((JointMode::Hold, TORQUE)));
        }
        assert!(r.master.enabled());
    }

    #[test]
    fn drives_whose_master_falls_silent_fault_by_their_own_rpdo_deadline() {
        let mut r = Rig::new(&[]);
        for _ in 0..8 {
            r.period(Some((JointMode::Track, TORQUE)));
        }
        assert!(r.applied.iter().all(|t| *t != 0.0));
        // The drives process dies: nothing reaches the drives any more.
        r.cut = true;
        let mut off = None;
        for k in 1..=10 {
            r.period(Some((JointMode::Track, TORQUE)));
            if off.is_none() && r.applied.iter().all(|t| *t == 0.0) {
                off = Some(k);
            }
        }
        // rpdo_deadline_ms 4: off in the period after the deadline passed.
        assert!(off.expect("off") <= 6, "{off:?}");
        assert!(
            r.bus.states().iter().all(|(_, s)| *s == State402::Fault),
            "{:?}",
            r.bus.states()
        );
    }
}
