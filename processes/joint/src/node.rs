//! The joint stage on the chain (`exo_types::topology`): what it takes and publishes by topic,
//! for its process, the lock-step simulator and the benchmark's transports alike.
//!
//! - Lower limb: [`JointStage`] takes the newest joint state (its trigger), the newest joint
//!   reference and the supervisor's commands addressed to it; publishes a torque command.
//! - Upper limb: [`ArmJoint`], the 7-DoF arm's PD ([`ArmPd`]) behind a freshness gate: a joint
//!   state that is not new or older than `state_timeout_ms` gets no command (the drives time
//!   out and brake).

use crate::JointStage;
use crate::arm::{ArmPd, ArmPdConfig};
use exo_kinematics::arm7::{ArmDynamics, JOINTS};
use exo_types::topology::{Io, Node, Topic};
use exo_types::{
    ControlCommand, Header, JointCommand, JointMode, JointReference, JointState, MonoTime, Stage,
    StageCounters, Telemetry,
};

impl Node for JointStage {
    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        let state = io.take_as::<JointState>(Topic::JointState);
        let reference = io.take_as::<JointReference>(Topic::JointReference);
        let mut control = None;
        while let Some(c) = io.take_as::<ControlCommand>(Topic::Control) {
            if c.target == 0 || c.target == Stage::Joint as u16 {
                control = Some(c);
            }
        }
        let out = self.step(
            &crate::Inputs {
                state: state.as_ref(),
                reference: reference.as_ref(),
                control: control.as_ref(),
            },
            now,
        );
        if let Some(c) = out.command {
            io.send(Topic::JointCommand, c);
        }
    }
}

/// The upper-limb inner loop as a node: per fresh seven-joint state, the arm PD on the newest
/// reference (carried forward at its velocity from its origin time).
#[derive(Clone, Debug)]
pub struct ArmJoint {
    pd: ArmPd,
    counters: StageCounters,
    mode: JointMode,
    seq: u64,
    last_state_seq: u64,
    newest_ref: Option<JointReference>,
    state_timeout_ns: u64,
}

impl ArmJoint {
    /// The loop with `cfg`'s gains and `state_timeout_ms`.
    pub fn new(cfg: &crate::Config) -> Self {
        Self::with_gains(cfg.arm, cfg.state_timeout_ms)
    }

    /// The loop with explicit gains and state timeout (ms).
    pub fn with_gains(gains: ArmPdConfig, state_timeout_ms: f64) -> Self {
        Self {
            pd: ArmPd::new(gains, ArmDynamics::default()),
            counters: StageCounters::default(),
            mode: JointMode::Inactive,
            seq: 0,
            last_state_seq: 0,
            newest_ref: None,
            state_timeout_ns: (state_timeout_ms * 1e6) as u64,
        }
    }

    /// The PD (its counters: cycles limited, references gone stale).
    pub fn pd(&self) -> &ArmPd {
        &self.pd
    }

    /// The mode of the last command.
    pub fn mode(&self) -> JointMode {
        self.mode
    }
}

impl Telemetry for ArmJoint {
    fn counters(&self) -> &StageCounters {
        &self.counters
    }
    fn mode_code(&self) -> u8 {
        self.mode as u8
    }
}

impl Node for ArmJoint {
    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        // Only what arrived since the last tick: keep the newest reference.
        if let Some(n) = io
            .take_as::<JointReference>(Topic::JointReference)
            .filter(|r| usize::from(r.count) == JOINTS)
        {
            self.newest_ref = Some(n);
        }
        let Some(s) = io.take_as::<JointState>(Topic::JointState) else {
            return;
        };
        let fresh = s.header.seq != self.last_state_seq
            && now.0.saturating_sub(s.header.origin_ns) <= self.state_timeout_ns;
        if !fresh || usize::from(s.count) != JOINTS {
            // No fresh 7-joint state: no command (the drives time out and brake).
            self.counters.stale_inputs += 1;
            self.mode = JointMode::Fault;
            return;
        }
        self.last_state_seq = s.header.seq;
        let q: [f64; JOINTS] = core::array::from_fn(|i| s.angle_rad[i]);
        let qd: [f64; JOINTS] = core::array::from_fn(|i| s.velocity_radps[i]);
        let r = self.newest_ref;
        let (a, v, age) = match &r {
            Some(r) => (
                core::array::from_fn(|i| r.angle_rad[i]),
                core::array::from_fn(|i| r.velocity_radps[i]),
                now.secs_since(MonoTime(r.header.origin_ns)),
            ),
            None => ([0.0; JOINTS], [0.0; JOINTS], f64::INFINITY),
        };
        let tau = self.pd.step(&q, &qd, Some((&a, &v, age)));
        self.seq += 1;
        let mut c = JointCommand::zeroed();
        c.header = Header::derived(&s.header, Stage::Joint, self.seq);
        c.torque_nm[..JOINTS].copy_from_slice(&tau);
        c.count = JOINTS as u8;
        if let Some(r) = &r {
            c.reference_seq = r.header.seq;
            c.reference_origin_ns = r.header.origin_ns;
            c.reference_publish_ns = r.header.publish_ns;
        }
        self.mode = if self.pd.holding() {
            JointMode::SafeHold
        } else {
            JointMode::Track
        };
        c.mode = self.mode as u8;
        self.counters.outputs += 1;
        self.counters.limited = self.pd.limited;
        io.send(Topic::JointCommand, c);
    }
}
