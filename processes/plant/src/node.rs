//! The plant on the chain (`exo_types::topology`): what it takes and publishes by topic, for
//! its process, the lock-step simulator and the benchmark's transports alike.
//!
//! - Lower limb: [`Plant`] takes the newest torque command each period, publishes the joint
//!   state, and in a second phase (`sensor_offset_ms` later in a process, at once in
//!   lock-step) the IMU, EMG and load-cell samples that are due (IMU first: the sensor chain
//!   has four hops to go; EMG next, synergy's trigger; the loads last, fusion reads them as a
//!   latest value).
//! - Upper limb: [`ArmPlant`], the simulated 7-DoF arm under the joint stage's torques, through
//!   the same drive acceptance as the legs ([`Drives`]: torque limit, watchdog in drive
//!   periods, trip latch): the accepted torques or the brake; one dynamics step; the joint
//!   state.

use crate::Plant;
use crate::arm::Exo7Config;
use crate::drives::Drives;
use exo_kinematics::arm7::{ArmDynamics, JOINTS};
use exo_types::topology::{Io, Node, Topic};
use exo_types::{
    Header, JointCommand, JointState, MonoTime, Stage, StageCounters, Telemetry, flags,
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

/// The 7-DoF arm's newest joint angles, shared with a thread beside the physics loop (the
/// emulated tracker, whose patient arm follows the exoskeleton). The loop never waits for it:
/// a write that finds the lock taken is skipped (the next period writes again).
#[derive(Clone, Debug, Default)]
pub struct SharedPose(std::sync::Arc<std::sync::Mutex<Option<[f64; JOINTS]>>>);

impl SharedPose {
    /// The newest angles, rad.
    pub fn get(&self) -> Option<[f64; JOINTS]> {
        self.0.lock().map_or(None, |g| *g)
    }

    fn offer(&self, q: &[f64; JOINTS]) {
        if let Ok(mut g) = self.0.try_lock() {
            *g = Some(*q);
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
    drives: Drives,
    applied: [f64; JOINTS],
    tick: u64,
    seq: u64,
    counters: StageCounters,
    shared: Option<SharedPose>,
}

impl ArmPlant {
    /// The arm at rest at `cfg.initial_rad`.
    pub fn new(cfg: &Exo7Config) -> Self {
        let period_s = 1.0 / cfg.rate_hz;
        Self {
            model: ArmDynamics::default(),
            cfg: cfg.clone(),
            q: cfg.initial_rad,
            qd: [0.0; JOINTS],
            period_ns: (1e9 * period_s).round() as u64,
            drives: Drives::new(
                JOINTS,
                &cfg.drive_torque_limit_nm,
                cfg.drive_timeout_ms * 1e-3,
                period_s,
            ),
            applied: [0.0; JOINTS],
            tick: 0,
            seq: 0,
            counters: StageCounters::default(),
            shared: None,
        }
    }

    /// The plant offering its angles every period to `pose`.
    pub fn sharing_pose(mut self, pose: SharedPose) -> Self {
        self.shared = Some(pose);
        self
    }

    /// The joint angles, rad.
    pub fn angles(&self) -> [f64; JOINTS] {
        self.q
    }

    /// The torques the drives' motors applied in the last period (zero when off), N·m.
    pub fn applied(&self) -> [f64; JOINTS] {
        self.applied
    }

    /// The drives.
    pub fn drives(&self) -> &Drives {
        &self.drives
    }
}

impl Telemetry for ArmPlant {
    fn counters(&self) -> &StageCounters {
        &self.counters
    }
    fn mode_code(&self) -> u8 {
        u8::from(self.drives.enabled())
    }
}

impl Node for ArmPlant {
    fn period_ns(&self) -> Option<u64> {
        Some(self.period_ns)
    }

    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        if let Some(c) = io.take_as::<JointCommand>(Topic::JointCommand) {
            self.drives.take(&c, self.tick, now, &mut self.counters);
        }
        let (torque, enabled) = self.drives.step(self.tick);
        self.tick += 1;
        // The motors' torque (zero when off); off, the fail-safe brake acts besides.
        self.applied.copy_from_slice(&torque[..JOINTS]);
        let mut tau = self.applied;
        if !enabled {
            for (t, v) in tau.iter_mut().zip(&self.qd) {
                *t -= self.cfg.brake_nms * v;
            }
        }
        let dt = self.period_ns as f64 * 1e-9;
        self.model.step(&mut self.q, &mut self.qd, &tau, dt);
        if let Some(p) = &self.shared {
            p.offer(&self.q);
        }
        self.seq += 1;
        let mut s = JointState::zeroed();
        s.header = Header::new(Stage::Plant, self.seq, now.0);
        s.header.flags |= flags::SIMULATED;
        s.angle_rad[..JOINTS].copy_from_slice(&self.q);
        s.velocity_radps[..JOINTS].copy_from_slice(&self.qd);
        s.torque_nm[..JOINTS].copy_from_slice(&self.applied);
        (s.command_seq, s.command_rx_ns) = self.drives.taken();
        s.drive_flags = self.drives.flags();
        s.count = JOINTS as u8;
        self.counters.outputs += 1;
        io.send(Topic::JointState, s);
    }
}
