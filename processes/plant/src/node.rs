//! The plant on the chain (`exo_types::topology`): what it takes and publishes by topic, for
//! its process, the lock-step simulator and the benchmark's transports alike.
//!
//! - Lower limb: [`Plant`] takes the newest torque command each period, publishes the joint
//!   state, and in a second phase (`sensor_offset_ms` later in a process, at once in
//!   lock-step) the IMU, EMG and load-cell samples that are due (IMU first: the sensor chain
//!   has four hops to go; EMG next, synergy's trigger; the loads last, fusion reads them as a
//!   latest value).
//! - Upper limb: [`ArmPlant`], the simulated 7-DoF arm under the joint stage's torques: each
//!   period the newest command if its drives accept it (fresh, `Track` or `SafeHold`, seven
//!   finite torques), else zero torque and the brake; one dynamics step; the joint state.

use crate::Plant;
use crate::arm::Exo7Config;
use exo_kinematics::arm7::{ArmDynamics, JOINTS};
use exo_types::topology::{Io, Node, Topic};
use exo_types::{
    Header, JointCommand, JointMode, JointState, MonoTime, Stage, StageCounters, Telemetry, drive,
    flags,
};

impl Node for Plant {
    fn period_ns(&self) -> Option<u64> {
        Some(self.period_ns())
    }

    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        let command = io.take_as::<JointCommand>(Topic::JointCommand);
        let out = self.step_deferred(
            &crate::Inputs {
                command: command.as_ref(),
            },
            now,
        );
        if let Some(s) = out.joint_state {
            io.send(Topic::JointState, s);
        }
    }

    fn deferred_due(&self) -> bool {
        self.sensors_due()
    }

    fn tick_deferred(&mut self, io: &mut dyn Io, now: MonoTime) {
        let s = self.sensors(now);
        if let Some(m) = s.imu {
            io.send(Topic::RawImu, m);
        }
        if let Some(m) = s.emg {
            io.send(Topic::RawEmg, m);
        }
        if let Some(m) = s.foot {
            io.send(Topic::RawFoot, m);
        }
    }
}

/// The simulated 7-DoF arm with its drives, as a periodic node.
#[derive(Clone, Debug)]
pub struct ArmPlant {
    model: ArmDynamics,
    cfg: Exo7Config,
    q: [f64; JOINTS],
    qd: [f64; JOINTS],
    period_ns: u64,
    newest: Option<(JointCommand, MonoTime)>,
    refused: bool,
    seq: u64,
    counters: StageCounters,
}

impl ArmPlant {
    /// The arm at rest at `cfg.initial_rad`.
    pub fn new(cfg: &Exo7Config) -> Self {
        Self {
            model: ArmDynamics::default(),
            cfg: cfg.clone(),
            q: cfg.initial_rad,
            qd: [0.0; JOINTS],
            period_ns: (1e9 / cfg.rate_hz).round() as u64,
            newest: None,
            refused: false,
            seq: 0,
            counters: StageCounters::default(),
        }
    }

    /// The joint angles, rad.
    pub fn angles(&self) -> [f64; JOINTS] {
        self.q
    }
}

impl Telemetry for ArmPlant {
    fn counters(&self) -> &StageCounters {
        &self.counters
    }
}

impl Node for ArmPlant {
    fn period_ns(&self) -> Option<u64> {
        Some(self.period_ns)
    }

    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        if let Some(c) = io.take_as::<JointCommand>(Topic::JointCommand)
            && self
                .newest
                .is_none_or(|(n, _)| n.header.seq != c.header.seq)
        {
            // A command the drives cannot take is refused; they act on the last one accepted.
            let valid = usize::from(c.count) == JOINTS
                && JointMode::try_from(c.mode).is_ok()
                && c.torque_nm[..JOINTS].iter().all(|t| t.is_finite());
            self.refused = !valid;
            if valid {
                self.newest = Some((c, now));
            }
        }
        let timeout_ns = (self.cfg.drive_timeout_ms * 1e6) as u64;
        let refused = if self.refused {
            drive::COMMAND_REFUSED
        } else {
            0
        };
        let mut drive_flags = refused;
        let mut applied = [0.0; JOINTS];
        let mode = |c: &JointCommand| JointMode::try_from(c.mode).ok();
        match self.newest {
            Some((c, rx))
                if now.0.saturating_sub(rx.0) <= timeout_ns
                    && matches!(mode(&c), Some(JointMode::Track | JointMode::SafeHold)) =>
            {
                applied.copy_from_slice(&c.torque_nm[..JOINTS]);
                drive_flags |= drive::ENABLED;
            }
            newest => {
                drive_flags |= drive::BRAKE
                    | match newest {
                        None => 0,
                        Some((_, rx)) if now.0.saturating_sub(rx.0) > timeout_ns => {
                            drive::COMMAND_TIMEOUT
                        }
                        Some((c, _)) if mode(&c) == Some(JointMode::Fault) => {
                            drive::FAULT_COMMANDED
                        }
                        Some(_) => drive::COMMANDED_OFF,
                    };
                for (a, v) in applied.iter_mut().zip(&self.qd) {
                    *a = -self.cfg.brake_nms * v;
                }
            }
        }
        let dt = self.period_ns as f64 * 1e-9;
        self.model.step(&mut self.q, &mut self.qd, &applied, dt);
        self.seq += 1;
        let mut s = JointState::zeroed();
        s.header = Header::new(Stage::Plant, self.seq, now.0);
        s.header.flags |= flags::SIMULATED;
        s.angle_rad[..JOINTS].copy_from_slice(&self.q);
        s.velocity_radps[..JOINTS].copy_from_slice(&self.qd);
        s.torque_nm[..JOINTS].copy_from_slice(&applied);
        if let Some((c, rx)) = self.newest {
            s.command_seq = c.header.seq;
            s.command_rx_ns = rx.0;
        }
        s.drive_flags = drive_flags;
        s.count = JOINTS as u8;
        self.counters.outputs += 1;
        io.send(Topic::JointState, s);
    }
}
