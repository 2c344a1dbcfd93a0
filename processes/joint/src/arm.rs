//! The upper-limb inner loop (digest 001 profile), under the same safety path as the legs:
//! the mode machine of [`crate::safety`] (Hold / Track / SafeHold / Fault, `Reenable` after a
//! safety hold, a drive trip answered with a hold at the measured pose), the same rejection
//! reasons and counters, and one limiter with a [`LimitReport`].
//!
//! - **Law**: a joint PD with gravity compensation for the 7-DoF arm,
//!   `τ = G(q) + K_P (q_ref + q̇_ref·age − q) + K_D (q̇_ref − q̇)` (the 120 Hz reference carried
//!   forward at its velocity for its age, at most one reference timeout); in `Hold` and
//!   `SafeHold` the same PD toward the held pose with zero velocity.
//! - **Start-up**: `Hold` at the pose measured at the first joint state for `hold_duration_s`,
//!   then `Track` once a reference is fresh and near the arm.
//! - **Reference jump**: a reference whose carried-forward target is farther than
//!   `max_reference_jump_rad` from the measured arm on any joint is refused
//!   ([`Reject::FarFromState`]); while tracking, the arm then holds where it is measured, and
//!   tracks again only after a `Reenable` and a reference near it. A restarted outer loop that
//!   starts elsewhere is thus never followed.
//! - **Limits**: joint position limits of digest 001's tables (4.1 right, 4.3 left) widened by
//!   `limit_margin_rad` (the planner keeps inside the tables; the margin absorbs its refined
//!   edges and the tracking error): the target is clamped into them and a velocity reference
//!   pushing out is zeroed; velocity references clamped to `velocity_limit_radps`; torques to
//!   `torque_limit_nm`. Each joint that a limiter changed is a bit of the report.

use crate::safety::{Action, Conditions, ModeMachine, SafetyCounts};
use crate::{Inputs, LimitReport, Outputs};
use exo_kinematics::arm::wrap;
use exo_redundancy::arm7::{ArmDynamics, JOINTS, Limits, Side};
use exo_types::validate::{JointStateLimits, SeqTracker};
use exo_types::{
    ConfigError, Header, JointCommand, JointMode, JointReference, MonoTime, Reject, Stage,
    StageCounters, Telemetry,
};
use std::f64::consts::TAU;

/// Gains and limits (`[joint.arm]`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmPdConfig {
    /// Proportional gain per joint, N·m/rad.
    pub kp: [f64; JOINTS],
    /// Derivative gain per joint, N·m·s/rad.
    pub kd: [f64; JOINTS],
    /// Torque limit per joint, N·m.
    pub torque_limit_nm: [f64; JOINTS],
    /// Velocity-reference limit per joint, rad/s.
    pub velocity_limit_radps: [f64; JOINTS],
    /// A reference older than this is stale: `Track` enters `SafeHold`, s.
    pub reference_timeout_s: f64,
    /// Start-up hold at the measured pose before tracking, s.
    pub hold_duration_s: f64,
    /// A reference farther than this from the measured arm, on any joint, is refused, rad.
    pub max_reference_jump_rad: f64,
    /// The tables' joint ranges are widened by this on each side, rad.
    pub limit_margin_rad: f64,
    /// Which arm (its joint-limit table); must be `cartesian.arm.side`.
    pub side: Side,
}

impl Default for ArmPdConfig {
    fn default() -> Self {
        Self {
            kp: [400.0, 400.0, 150.0, 250.0, 30.0, 20.0, 20.0],
            kd: [20.0, 20.0, 6.0, 10.0, 1.0, 0.6, 0.6],
            torque_limit_nm: [60.0, 60.0, 30.0, 40.0, 8.0, 6.0, 6.0],
            velocity_limit_radps: [3.0; JOINTS],
            reference_timeout_s: 0.020,
            hold_duration_s: 0.2,
            max_reference_jump_rad: 0.15,
            limit_margin_rad: 5f64.to_radians(),
            side: Side::Right,
        }
    }
}

impl ArmPdConfig {
    /// Checks every field; NaN fails every check.
    pub fn validate(&self) -> Result<(), ConfigError> {
        const S: &str = "joint";
        let positive =
            |f: &'static str, v: &[f64]| match v.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
                Some(x) => Err(ConfigError::new(S, f, *x, "must be finite and > 0")),
                None => Ok(()),
            };
        positive("arm.kp", &self.kp)?;
        positive("arm.torque_limit_nm", &self.torque_limit_nm)?;
        positive("arm.velocity_limit_radps", &self.velocity_limit_radps)?;
        positive("arm.reference_timeout_s", &[self.reference_timeout_s])?;
        positive("arm.max_reference_jump_rad", &[self.max_reference_jump_rad])?;
        if !self.kd.iter().all(|x| x.is_finite() && *x >= 0.0) {
            return Err(ConfigError::new(
                S,
                "arm.kd",
                format!("{:?}", self.kd),
                "must be finite and >= 0",
            ));
        }
        for (f, v) in [
            ("arm.hold_duration_s", self.hold_duration_s),
            ("arm.limit_margin_rad", self.limit_margin_rad),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ConfigError::new(S, f, v, "must be finite and >= 0"));
            }
        }
        Ok(())
    }
}

/// The joint ranges the stage enforces: a table's, widened by a margin, modulo 2π.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmLimits {
    /// `[lower, upper]` per joint, rad (an upper bound may exceed π: read modulo 2π).
    pub range: [[f64; 2]; JOINTS],
}

impl ArmLimits {
    /// The table of `side` widened by `margin` rad each side.
    pub fn new(side: Side, margin: f64) -> Self {
        let t = Limits::of(side);
        Self {
            range: std::array::from_fn(|i| {
                let [lo, hi] = t.range[i];
                [lo - margin, (hi + margin).min(lo - margin + TAU)]
            }),
        }
    }

    /// How far `q` is outside joint `i`'s range: 0 inside, < 0 below the lower bound, > 0
    /// above the upper one (the nearer bound, modulo 2π), rad.
    pub fn excess(&self, i: usize, q: f64) -> f64 {
        let [lo, hi] = self.range[i];
        let v = lo + (q - lo).rem_euclid(TAU);
        if v <= hi {
            0.0
        } else {
            let above = v - hi;
            let below = lo + TAU - v;
            if above <= below { above } else { -below }
        }
    }
}

/// The arm's joint stage.
#[derive(Clone, Debug)]
pub struct ArmJoint {
    cfg: ArmPdConfig,
    model: ArmDynamics,
    limits: ArmLimits,
    state_timeout_s: f64,
    modes: ModeMachine,
    hold_target: [f64; JOINTS],
    state: crate::StateInput,
    reference: Option<JointReference>,
    reference_at: MonoTime,
    reference_seq: SeqTracker,
    seq: u64,
    counters: StageCounters,
    last_limit: LimitReport,
}

impl ArmJoint {
    /// The loop of `cfg` (`cfg.arm` its gains and limits, `cfg.state_timeout_ms`).
    pub fn new(cfg: &crate::Config) -> Result<Self, ConfigError> {
        Self::with_gains(cfg.arm, cfg.state_timeout_ms)
    }

    /// The loop with explicit gains and state timeout (ms).
    pub fn with_gains(gains: ArmPdConfig, state_timeout_ms: f64) -> Result<Self, ConfigError> {
        gains.validate()?;
        if !(state_timeout_ms.is_finite() && state_timeout_ms > 0.0) {
            return Err(ConfigError::new(
                "joint",
                "state_timeout_ms",
                state_timeout_ms,
                "must be finite and > 0",
            ));
        }
        Ok(Self {
            limits: ArmLimits::new(gains.side, gains.limit_margin_rad),
            cfg: gains,
            model: ArmDynamics::default(),
            state: crate::StateInput::new(JointStateLimits {
                joints: JOINTS,
                // The tables' ranges reach 270°.
                max_abs_angle_rad: 2.0 * TAU,
                max_abs_velocity_radps: 30.0,
                clock_tolerance_s: 1e-3,
            }),
            state_timeout_s: state_timeout_ms * 1e-3,
            modes: ModeMachine::default(),
            hold_target: [0.0; JOINTS],
            reference: None,
            reference_at: MonoTime(0),
            reference_seq: SeqTracker::default(),
            seq: 0,
            counters: StageCounters::default(),
            last_limit: LimitReport::default(),
        })
    }

    /// The current mode.
    pub fn mode(&self) -> JointMode {
        self.modes.mode()
    }

    /// Mode transitions so far.
    pub fn transitions(&self) -> u64 {
        self.modes.transitions()
    }

    /// Why it held or faulted, so far.
    pub fn safety_counts(&self) -> SafetyCounts {
        self.modes.counts()
    }

    /// What the limiter changed in the last step.
    pub fn last_limit(&self) -> LimitReport {
        self.last_limit
    }

    /// The enforced joint ranges.
    pub fn limits(&self) -> &ArmLimits {
        &self.limits
    }

    fn measured(&self) -> Option<([f64; JOINTS], [f64; JOINTS])> {
        self.state.last().map(|s| {
            let s = s.get();
            (
                std::array::from_fn(|i| s.angle_rad[i]),
                std::array::from_fn(|i| s.velocity_radps[i]),
            )
        })
    }

    /// The reference's target `age` s after its origin, rad.
    fn carried(r: &JointReference, age: f64) -> [f64; JOINTS] {
        std::array::from_fn(|i| r.angle_rad[i] + r.velocity_radps[i] * age)
    }

    /// Validates a reference; `Err(true)` when refused for its distance from the arm.
    fn check_reference(&mut self, r: &JointReference, now: MonoTime) -> Result<(), bool> {
        if !crate::check_reference(
            r,
            JOINTS,
            2.0 * TAU,
            &mut self.reference_seq,
            now,
            &mut self.counters,
        ) {
            return Err(false);
        }
        let Some((q, _)) = self.measured() else {
            // Nothing to compare with: the mode machine is not tracking yet anyway.
            return Ok(());
        };
        let age = self.age(r, now);
        let target = Self::carried(r, age);
        let far =
            (0..JOINTS).any(|i| wrap(target[i] - q[i]).abs() > self.cfg.max_reference_jump_rad);
        if far {
            self.counters.reject(Reject::FarFromState);
            return Err(true);
        }
        Ok(())
    }

    /// A reference's age at `now`, s, at most one reference timeout (it is not carried
    /// forward beyond the time it stays fresh).
    fn age(&self, r: &JointReference, now: MonoTime) -> f64 {
        now.secs_since(MonoTime(r.header.origin_ns))
            .clamp(0.0, self.cfg.reference_timeout_s)
    }

    /// Step 1 of 3: validate and age the inputs, run the mode machine.
    fn take_inputs(&mut self, inputs: &Inputs<'_>, now: MonoTime) {
        let tripped = self.state.take(inputs.state, now, &mut self.counters);
        let mut jumped = false;
        if let Some(r) = inputs.reference {
            match self.check_reference(r, now) {
                Ok(()) => {
                    self.reference = Some(*r);
                    self.reference_at = now;
                }
                Err(far) => {
                    jumped = far;
                    if far {
                        // The outer loop's newest word is a target elsewhere: an older, near
                        // reference is superseded and must not be tracked either.
                        self.reference = None;
                    }
                }
            }
        }
        if let Some(c) = inputs.control
            && let Err(r) = self.modes.command(c)
        {
            self.counters.reject(r);
        }
        if let Some(c) = inputs.stop
            && let Err(r) = self.modes.stop_command(c)
        {
            self.counters.reject(r);
        }
        let conditions = Conditions {
            state_fresh: self
                .state
                .age_s(now)
                .is_some_and(|a| a <= self.state_timeout_s),
            reference_fresh: self.reference.is_some()
                && now.secs_since(self.reference_at) <= self.cfg.reference_timeout_s,
            tripped,
            reference_jumped: jumped,
            hold_elapsed: now.secs_since(self.modes.since()) >= self.cfg.hold_duration_s,
            hold_requested: self
                .reference
                .is_some_and(|r| r.header.has(exo_types::flags::HOLD)),
        };
        let before = self.modes.counts();
        match self.modes.update(&conditions, now) {
            Action::None | Action::Track => {}
            // The arm has no configured start posture: it holds where it is found.
            Action::HoldStart | Action::HoldMeasured => {
                if let Some((q, _)) = self.measured() {
                    self.hold_target = q;
                }
            }
        }
        let after = self.modes.counts();
        self.counters.stale_inputs += (after.state_stale - before.state_stale)
            + (after.reference_stale - before.reference_stale);
    }

    /// Steps 2 and 3: the law of the mode, limited; the command.
    fn compute(&mut self, now: MonoTime) -> JointCommand {
        let mut rep = LimitReport::default();
        let mut tau = [0.0; JOINTS];
        let mode = self.modes.mode();
        if let (Some((q, qd)), true) = (
            self.measured(),
            matches!(
                mode,
                JointMode::Hold | JointMode::Track | JointMode::SafeHold
            ),
        ) {
            let (mut target, mut vel) = match (mode, &self.reference) {
                (JointMode::Track, Some(r)) => {
                    let age = self.age(r, now);
                    (
                        Self::carried(r, age),
                        std::array::from_fn(|i| r.velocity_radps[i]),
                    )
                }
                _ => (self.hold_target, [0.0; JOINTS]),
            };
            let g = self.model.gravity(&q);
            for i in 0..JOINTS {
                let lim = self.cfg.velocity_limit_radps[i];
                let v = vel[i].clamp(-lim, lim);
                if v != vel[i] {
                    rep.velocity_mask |= 1 << i;
                }
                vel[i] = v;
                // Position limits: the target into the range, no velocity pushing out of it.
                let over = self.limits.excess(i, target[i]);
                if over != 0.0 {
                    target[i] -= over;
                    rep.velocity_mask |= 1 << i;
                }
                let out = self.limits.excess(i, q[i]);
                if (out > 0.0 && vel[i] > 0.0) || (out < 0.0 && vel[i] < 0.0) {
                    vel[i] = 0.0;
                    rep.velocity_mask |= 1 << i;
                }
                let e = wrap(target[i] - q[i]);
                let t = g[i] + self.cfg.kp[i] * e + self.cfg.kd[i] * (vel[i] - qd[i]);
                let tl = self.cfg.torque_limit_nm[i];
                let t_lim = if t.is_finite() { t.clamp(-tl, tl) } else { 0.0 };
                if t_lim != t {
                    rep.torque_mask |= 1 << i;
                }
                tau[i] = t_lim;
            }
        }
        if rep.acted() {
            self.counters.limited += 1;
        }
        self.last_limit = rep;
        self.seq += 1;
        let mut c = JointCommand::zeroed();
        c.header = match self.state.last() {
            Some(s) => Header::derived(&s.get().header, Stage::Joint, self.seq),
            None => Header::new(Stage::Joint, self.seq, now.0),
        };
        c.count = JOINTS as u8;
        c.mode = mode as u8;
        if self.modes.stopped() {
            c.header.flags |= exo_types::flags::STOPPED;
        }
        c.torque_nm[..JOINTS].copy_from_slice(&tau);
        c.limited_mask = rep.torque_mask | rep.velocity_mask;
        if let Some(r) = &self.reference {
            c.reference_seq = r.header.seq;
            c.reference_origin_ns = r.header.origin_ns;
            c.reference_publish_ns = r.header.publish_ns;
        }
        self.counters.outputs += 1;
        c
    }

    /// One cycle: take inputs, run the mode machine, compute, limit and emit. Infallible and
    /// allocation-free; a command every cycle (zero torque outside the torque modes).
    pub fn step(&mut self, inputs: &Inputs<'_>, now: MonoTime) -> Outputs {
        self.take_inputs(inputs, now);
        Outputs {
            command: Some(self.compute(now)),
        }
    }
}

impl Telemetry for ArmJoint {
    fn counters(&self) -> &StageCounters {
        &self.counters
    }
    fn mode_code(&self) -> u8 {
        self.modes.mode() as u8
    }
}

#[cfg(test)]
mod tests;
