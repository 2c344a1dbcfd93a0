//! The drive side's acceptance of torque commands, one for every profile (the legs' motors
//! and the 7-DoF arm's): what a real drive does on its own, whatever the controller asks.
//!
//! - **Acceptance**: a command with the wrong joint count, a non-finite torque, a torque above
//!   the drive's own limit or an unknown mode is refused and counted by reason
//!   (`COMMAND_REFUSED` in the next states); the drives act on the last command accepted.
//! - **Watchdog**: a command older than the timeout (counted in drive periods, the drive's own
//!   clock) is stale: the drives disable and brake (`COMMAND_TIMEOUT`).
//! - **Trip**: a timeout while enabled latches `TRIPPED`: the drives stay off, whatever later
//!   commands ask, until a fresh `Hold` or `SafeHold` command — the joint stage holding at the
//!   pose it measures — re-enables them. A stage that froze and wakes up still tracking a
//!   trajectory the patient has left never gets torque on from where it stopped.
//! - **Modes**: torque only in `Hold`, `Track` and `SafeHold`; `Fault` and `Inactive` disable
//!   (`FAULT_COMMANDED`, `COMMANDED_OFF`).

use exo_types::{JointCommand, JointMode, MAX_JOINTS, MonoTime, Reject, StageCounters, drive};

/// The accepted command: torques, mode, and the drive period it was taken in.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Accepted {
    torque_nm: [f64; MAX_JOINTS],
    mode: JointMode,
    tick: u64,
}

/// The drives of one limb.
#[derive(Clone, Debug, PartialEq)]
pub struct Drives {
    joints: usize,
    torque_limit_nm: [f64; MAX_JOINTS],
    timeout_ticks: f64,
    command: Option<Accepted>,
    /// Whether the accepted command was fresh at the last period.
    fresh: bool,
    /// The newest command taken: (seq, when), echoed in the joint state.
    taken: (u64, u64),
    refused: bool,
    enabled: bool,
    tripped: bool,
    disable_events: u64,
}

impl Drives {
    /// `joints` drives with per-joint torque limits (N·m) and a watchdog of `timeout_s` at a
    /// period of `period_s`.
    pub fn new(joints: usize, torque_limit_nm: &[f64], timeout_s: f64, period_s: f64) -> Self {
        let mut lim = [0.0; MAX_JOINTS];
        for (l, v) in lim.iter_mut().zip(torque_limit_nm) {
            *l = *v;
        }
        Self {
            joints: joints.min(MAX_JOINTS),
            torque_limit_nm: lim,
            timeout_ticks: timeout_s / period_s,
            command: None,
            fresh: false,
            taken: (0, 0),
            refused: false,
            enabled: false,
            tripped: false,
            disable_events: 0,
        }
    }

    /// Takes a command that arrived in drive period `tick`, or refuses it (counted in
    /// `counters` by reason).
    pub fn take(
        &mut self,
        cmd: &JointCommand,
        tick: u64,
        now: MonoTime,
        counters: &mut StageCounters,
    ) {
        // Refused until shown otherwise (each refusal below returns early).
        self.refused = true;
        let n = self.joints;
        if usize::from(cmd.count) != n {
            counters.reject(Reject::BadCount);
            return;
        }
        let t = &cmd.torque_nm[..n];
        if !t.iter().all(|x| x.is_finite()) {
            counters.reject(Reject::NonFinite);
            return;
        }
        if t.iter()
            .zip(&self.torque_limit_nm)
            .any(|(x, l)| x.abs() > *l)
        {
            counters.reject(Reject::OutOfRange);
            return;
        }
        let Ok(mode) = JointMode::try_from(cmd.mode) else {
            counters.reject(Reject::BadCode);
            return;
        };
        let mut torque_nm = [0.0; MAX_JOINTS];
        torque_nm[..n].copy_from_slice(t);
        self.command = Some(Accepted {
            torque_nm,
            mode,
            tick,
        });
        self.taken = (cmd.header.seq, now.0);
        self.refused = false;
    }

    /// The drives in period `tick`: the torque they apply (zero when off) and whether they are
    /// enabled. Updates the watchdog, the trip latch and the disable count.
    pub fn step(&mut self, tick: u64) -> ([f64; MAX_JOINTS], bool) {
        let (torque, enabled) = self.decide(tick);
        if self.enabled && !enabled {
            self.disable_events += 1;
        }
        self.enabled = enabled;
        (torque, enabled)
    }

    fn decide(&mut self, tick: u64) -> ([f64; MAX_JOINTS], bool) {
        let Some(c) = self.command else {
            return ([0.0; MAX_JOINTS], false);
        };
        let fresh = tick.saturating_sub(c.tick) as f64 <= self.timeout_ticks;
        self.fresh = fresh;
        if self.enabled && !fresh {
            self.tripped = true;
        }
        let holding = matches!(c.mode, JointMode::Hold | JointMode::SafeHold);
        if self.tripped && fresh && holding {
            self.tripped = false;
        }
        let torque_mode = holding || c.mode == JointMode::Track;
        if fresh && torque_mode && !self.tripped {
            (c.torque_nm, true)
        } else {
            ([0.0; MAX_JOINTS], false)
        }
    }

    /// What the drives report now: on, or off and why (each cause its own flag).
    pub fn flags(&self) -> u32 {
        let refused = if self.refused {
            drive::COMMAND_REFUSED
        } else {
            0
        };
        if self.enabled {
            return drive::ENABLED | refused;
        }
        let why = match self.command {
            None => 0,
            Some(_) if !self.fresh => drive::COMMAND_TIMEOUT,
            Some(Accepted {
                mode: JointMode::Fault,
                ..
            }) => drive::FAULT_COMMANDED,
            Some(_) if self.tripped => 0,
            Some(_) => drive::COMMANDED_OFF,
        };
        let tripped = if self.tripped { drive::TRIPPED } else { 0 };
        drive::BRAKE | why | tripped | refused
    }

    /// Whether the drives are enabled.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Whether the newest accepted command was fresh at the last step and holds (`Hold` or
    /// `SafeHold`): the joint stage asking for the drives at the pose it measures, the only
    /// command that may re-enable a latched drive side.
    pub fn holding(&self) -> bool {
        self.fresh
            && self
                .command
                .is_some_and(|c| matches!(c.mode, JointMode::Hold | JointMode::SafeHold))
    }

    /// Whether the drives are tripped (latched off).
    pub fn tripped(&self) -> bool {
        self.tripped
    }

    /// Times the drives disabled themselves after having been enabled.
    pub fn disable_events(&self) -> u64 {
        self.disable_events
    }

    /// The newest command taken: its sequence number and when, ns.
    pub fn taken(&self) -> (u64, u64) {
        self.taken
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_types::{Header, Stage};

    fn cmd(seq: u64, mode: JointMode, torque: &[f64]) -> JointCommand {
        let mut c = JointCommand::zeroed();
        c.header = Header::new(Stage::Joint, seq, 0);
        c.count = torque.len() as u8;
        c.mode = mode as u8;
        c.torque_nm[..torque.len()].copy_from_slice(torque);
        c
    }

    #[test]
    fn the_arms_drives_refuse_what_a_drive_would_and_latch_a_trip() {
        // Seven drives with the arm's limits, a 2.5 ms watchdog at 1 kHz.
        let lim = [80.0, 80.0, 40.0, 50.0, 10.0, 8.0, 8.0];
        let mut d = Drives::new(7, &lim, 2.5e-3, 1e-3);
        let mut k = StageCounters::default();
        let ok = [1.0, -2.0, 3.0, -4.0, 5.0, -6.0, 7.0];
        d.take(&cmd(1, JointMode::Track, &ok), 0, MonoTime(0), &mut k);
        let (t, on) = d.step(0);
        assert!(on && t[..7] == ok && d.flags() == drive::ENABLED);
        // Above a drive's own limit, non-finite, three joints, an unknown mode: refused, the
        // last accepted command still acts.
        let mut over = ok;
        over[5] = 8.5;
        d.take(&cmd(2, JointMode::Track, &over), 1, MonoTime(1), &mut k);
        assert_eq!(d.flags(), drive::ENABLED | drive::COMMAND_REFUSED);
        let mut nan = ok;
        nan[0] = f64::NAN;
        d.take(&cmd(3, JointMode::Track, &nan), 1, MonoTime(1), &mut k);
        d.take(&cmd(4, JointMode::Track, &ok[..3]), 1, MonoTime(1), &mut k);
        let mut bad = cmd(5, JointMode::Track, &ok);
        bad.mode = 77;
        d.take(&bad, 1, MonoTime(1), &mut k);
        for r in [
            Reject::OutOfRange,
            Reject::NonFinite,
            Reject::BadCount,
            Reject::BadCode,
        ] {
            assert_eq!(k.rejections[r as usize], 1, "{r:?}");
        }
        assert_eq!(d.step(1).0[..7], ok);
        assert_eq!(d.taken().0, 1);
        // No command for three periods: off, tripped, braking.
        assert!(d.step(2).1);
        assert!(!d.step(3).1);
        // (The newest command, the bad mode, is still the refused one.)
        assert_eq!(
            d.flags(),
            drive::BRAKE | drive::COMMAND_TIMEOUT | drive::TRIPPED | drive::COMMAND_REFUSED
        );
        assert_eq!(d.disable_events(), 1);
        // A fresh tracking command does not re-enable a tripped drive; a hold does.
        d.take(&cmd(6, JointMode::Track, &ok), 4, MonoTime(4), &mut k);
        assert!(!d.step(4).1 && d.tripped());
        assert_eq!(d.flags(), drive::BRAKE | drive::TRIPPED);
        d.take(&cmd(7, JointMode::SafeHold, &ok), 5, MonoTime(5), &mut k);
        assert!(d.step(5).1 && !d.tripped());
        // Fault commanded: off, and said so.
        d.take(&cmd(8, JointMode::Fault, &[0.0; 7]), 6, MonoTime(6), &mut k);
        assert!(!d.step(6).1);
        assert_eq!(d.flags(), drive::BRAKE | drive::FAULT_COMMANDED);
    }
}
