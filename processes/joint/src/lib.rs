//! # joint: the 1 kHz inner loop
//!
//! **Job.** Turns the outer loop's joint references into motor torque commands, and is the only
//! stage that writes torque (digest 003 §4).
//!
//! - **Inputs**: [`JointState`] (encoders, 1 kHz, triggers each step), [`JointReference`]
//!   (outer loop, 120 Hz, latest value), [`ControlCommand`] (supervisor: re-enable).
//! - **Output**: [`JointCommand`] every step, carrying the mode code that gates the drives.
//! - **Rate**: one step per joint state, 1 kHz.
//! - **Law**: the thesis's start-up runs position mode `T = kP(θref − θ) + kD(θ̇ref − θ̇)` toward
//!   the start posture for the first second (eq. 2.2), then velocity mode
//!   `T = kP(θ̇ref − θ̇) + kD(θ̈ref − θ̈)` (eq. 2.1), with an optional gravity feed-forward. The
//!   120 Hz velocity reference is first-order-held (linear interpolation over one outer period),
//!   so `θ̈ref` has no spikes (digest 003 §10.2). Both laws are realised with implicit
//!   derivative action through the model's mass matrix (see `JointStage::sampled_pd`): the
//!   thesis's gains are unstable at 1 kHz when realised explicitly.
//! - **Stale inputs**: a reference older than `reference_timeout_ms` in `Track` moves the stage
//!   to `SafeHold` (hold the posture measured at entry); the outer loop is then ignored until a
//!   `Reenable` command arrives *and* references are fresh. A joint state that is invalid or older
//!   than `state_timeout_ms` moves it to `Fault`: zero torque (the drives disable on their own).
//! - **Tripped drives**: a joint state saying the drives tripped (`drive::TRIPPED`, latched by the
//!   drives on a command timeout) moves any torque mode to `SafeHold` at the pose measured now:
//!   that hold re-enables the drives, and tracking waits for a `Reenable`.
//! - **Limits**: one function, [`enforce`], clamps velocity references at the joint-angle limits
//!   and torques at the actuator limit, and reports what it changed.
//!
//! **Gains.** Position mode uses the thesis's k_P = 1000, k_D = 500; velocity mode its k_P =
//! 1000 but k_D = 5 by default. Measured in `exo simulate` (stand-to-sit): with k_D = 500 the
//! acceleration feed-forward `k_D·θ̈ref`, fed by a 120 Hz reference, closes a fast loop through
//! the ZMP feedback of the outer loop (ankle torque moves the CoP at once) and the chain
//! diverges; k_D = 50 still diverges, 20 keeps COG_z within 2.8 cm, 5 within 1.05 cm (the
//! thesis reports about 1 cm).
//!
//! Source: digest 003 §4 (inner PD, k_P = 1000, k_D = 500), §1.3 (start-up), §10.2–10.3.
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

pub mod arm;
pub mod node;
#[cfg(feature = "process")]
pub mod process;
pub mod safety;

use exo_body::sagittal::{SagittalModel, SagittalParams};
use exo_types::validate::{JointStateLimits, SeqTracker, ValidJointState, validate_joint_state};
use exo_types::{
    ControlCommand, Header, JointCommand, JointMode, JointReference, JointState, LOWER_LIMB_JOINTS,
    MAX_JOINTS, MonoTime, Reject, Stage, StageCounters, Telemetry, drive,
};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Joint-stage configuration (`[joint]` in the run's TOML file).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Nominal loop rate, Hz (the joint-state rate).
    pub rate_hz: f64,
    /// Position-mode proportional gain, N·m/rad (thesis: 1000).
    pub position_kp: f64,
    /// Position-mode derivative gain, N·m·s/rad (thesis: 500).
    pub position_kd: f64,
    /// Velocity-mode proportional gain, N·m·s/rad (thesis: 1000).
    pub velocity_kp: f64,
    /// Velocity-mode derivative gain on the acceleration error, N·m·s²/rad. The thesis uses
    /// 500; here that destabilises the chain (see the crate docs), so the default is 5.
    pub velocity_kd: f64,
    /// Duration of the start-up position mode, s (thesis: 1).
    pub hold_duration_s: f64,
    /// Start posture held in position mode, rad (ankle, knee, hip).
    pub start_posture_rad: [f64; LOWER_LIMB_JOINTS],
    /// Actuator torque limit per motor, N·m (gearbox maximum 500).
    pub torque_limit_nm: f64,
    /// Velocity-reference limit, rad/s.
    pub velocity_limit_radps: f64,
    /// Lower joint-angle limits, rad.
    pub angle_min_rad: [f64; LOWER_LIMB_JOINTS],
    /// Upper joint-angle limits, rad.
    pub angle_max_rad: [f64; LOWER_LIMB_JOINTS],
    /// A reference older than this in `Track` enters `SafeHold`, ms.
    pub reference_timeout_ms: f64,
    /// A joint state older than this enters `Fault`, ms.
    pub state_timeout_ms: f64,
    /// Add the model's gravity torque (per leg) as feed-forward. Off by default, as in the
    /// thesis: with it, the start-up position phase holds the exact upright singularity, from
    /// which the outer loop cannot lower the COG.
    pub gravity_feedforward: bool,
    /// Add the model's gravity torque (per leg) in `SafeHold` whatever `gravity_feedforward`
    /// says (on by default). A safe hold keeps a measured pose that can be a half-squat: eq.
    /// 2.2's P action alone (kP = 1000 N·m/rad per leg) lets it sink until the deflection
    /// carries the weight, ~0.2 rad at the knee, and the ZMP then leaves the feet behind the
    /// heel (−0.17 m against −0.05 m: `chain/tests/simulate.rs`, an emergency stop halfway
    /// down the stand-to-sit). The start-up `Hold` keeps the thesis's law.
    pub safe_hold_gravity_compensation: bool,
    /// The upper-limb loop's gains and limits (`runtime.profile = "upper-limb"`: the 7-DoF
    /// arm's PD with gravity compensation, [`arm`]).
    pub arm: arm::ArmPdConfig,
    /// The body the stage's model is of: `[body]`, one section every stage shares, put here
    /// by the loader (not a key of this section; default: the `per_leg` preset).
    #[serde(skip)]
    pub body: SagittalParams,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            body: SagittalParams::default(),
            rate_hz: 1000.0,
            position_kp: 1000.0,
            position_kd: 500.0,
            velocity_kp: 1000.0,
            velocity_kd: 5.0,
            hold_duration_s: 1.0,
            start_posture_rad: [0.0; 3],
            torque_limit_nm: 500.0,
            velocity_limit_radps: 2.0,
            angle_min_rad: [-0.6, -2.3, -0.4],
            angle_max_rad: [0.7, 0.1, 2.3],
            reference_timeout_ms: 20.0,
            state_timeout_ms: 5.0,
            gravity_feedforward: false,
            safe_hold_gravity_compensation: true,
            arm: arm::ArmPdConfig::default(),
        }
    }
}

pub use exo_types::ConfigError;

const SECTION: &str = "joint";

fn positive(field: &'static str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            SECTION,
            field,
            v,
            "must be finite and > 0",
        ))
    }
}

fn non_negative(field: &'static str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            SECTION,
            field,
            v,
            "must be finite and >= 0",
        ))
    }
}

impl Config {
    /// Checks every field; NaN fails every check.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("rate_hz", self.rate_hz)?;
        positive("position_kp", self.position_kp)?;
        non_negative("position_kd", self.position_kd)?;
        positive("velocity_kp", self.velocity_kp)?;
        non_negative("velocity_kd", self.velocity_kd)?;
        non_negative("hold_duration_s", self.hold_duration_s)?;
        positive("torque_limit_nm", self.torque_limit_nm)?;
        positive("velocity_limit_radps", self.velocity_limit_radps)?;
        positive("reference_timeout_ms", self.reference_timeout_ms)?;
        positive("state_timeout_ms", self.state_timeout_ms)?;
        self.arm.validate()?;
        for j in 0..LOWER_LIMB_JOINTS {
            let (lo, hi, s) = (
                self.angle_min_rad[j],
                self.angle_max_rad[j],
                self.start_posture_rad[j],
            );
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(ConfigError::new(
                    SECTION,
                    "angle_min_rad",
                    format!("{lo} .. {hi}"),
                    "each minimum must be below its maximum",
                ));
            }
            if !(lo..=hi).contains(&s) {
                return Err(ConfigError::new(
                    SECTION,
                    "start_posture_rad",
                    s,
                    "must lie inside the joint-angle limits",
                ));
            }
        }
        Ok(())
    }
}

/// Inputs of one step. `None` means "nothing new this cycle".
#[derive(Clone, Copy, Debug, Default)]
pub struct Inputs<'a> {
    /// A new joint state, if one arrived.
    pub state: Option<&'a JointState>,
    /// A new joint reference, if one arrived.
    pub reference: Option<&'a JointReference>,
    /// A new control command, if one arrived.
    pub control: Option<&'a ControlCommand>,
    /// The newest command on the stop topic (an emergency stop or its release), if one arrived.
    pub stop: Option<&'a ControlCommand>,
}

/// Outputs of one step.
#[derive(Clone, Copy, Debug, Default)]
pub struct Outputs {
    /// The torque command (every step).
    pub command: Option<JointCommand>,
}

/// What [`enforce`] changed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LimitReport {
    /// Bit j: joint j's torque was clamped.
    pub torque_mask: u16,
    /// Bit j: joint j's velocity reference was zeroed at an angle limit or clamped.
    pub velocity_mask: u16,
}

impl LimitReport {
    /// Whether any limiter acted.
    pub fn acted(&self) -> bool {
        self.torque_mask != 0 || self.velocity_mask != 0
    }
}

/// Limits of the joint loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Torque limit per motor, N·m.
    pub torque_nm: f64,
    /// Velocity-reference limit, rad/s.
    pub velocity_radps: f64,
    /// Lower angle limits, rad.
    pub angle_min: Vector3<f64>,
    /// Upper angle limits, rad.
    pub angle_max: Vector3<f64>,
}

/// The one limiter: clamps the velocity reference (magnitude, and toward a violated angle
/// limit) and the torque, in place; NaN torques become 0. Reports what it changed.
pub fn enforce(
    angle: &Vector3<f64>,
    velocity_ref: &mut Vector3<f64>,
    torque: &mut Vector3<f64>,
    lim: &Limits,
) -> LimitReport {
    let mut rep = LimitReport::default();
    for j in 0..3 {
        let v0 = velocity_ref[j];
        let mut v = v0.clamp(-lim.velocity_radps, lim.velocity_radps);
        if (angle[j] >= lim.angle_max[j] && v > 0.0) || (angle[j] <= lim.angle_min[j] && v < 0.0) {
            v = 0.0;
        }
        if !v.is_finite() {
            v = 0.0;
        }
        if v != v0 {
            rep.velocity_mask |= 1 << j;
        }
        velocity_ref[j] = v;
        let t0 = torque[j];
        let t = if t0.is_finite() {
            t0.clamp(-lim.torque_nm, lim.torque_nm)
        } else {
            0.0
        };
        if t != t0 {
            rep.torque_mask |= 1 << j;
        }
        torque[j] = t;
    }
    rep
}

/// First-order hold of the 120 Hz velocity reference: ramps from the previous to the newest
/// value over one outer period, so the acceleration reference is a step, not a spike train.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct ReferenceHold {
    from: Vector3<f64>,
    to: Vector3<f64>,
    start: MonoTime,
    period_s: f64,
    valid: bool,
}

impl ReferenceHold {
    fn reset(&mut self, v: Vector3<f64>, now: MonoTime) {
        *self = Self {
            from: v,
            to: v,
            start: now,
            period_s: 1.0 / 120.0,
            valid: true,
        };
    }

    fn push(&mut self, v: Vector3<f64>, now: MonoTime) {
        if !self.valid {
            self.reset(v, now);
            return;
        }
        let (current, _) = self.sample(now);
        let dt = now.secs_since(self.start);
        // Keep the ramp length near the observed reference period, within sane bounds.
        if (0.002..=0.05).contains(&dt) {
            self.period_s = 0.8 * self.period_s + 0.2 * dt;
        }
        self.from = current;
        self.to = v;
        self.start = now;
    }

    /// Velocity and acceleration reference at `now`.
    fn sample(&self, now: MonoTime) -> (Vector3<f64>, Vector3<f64>) {
        let t = now.secs_since(self.start);
        if t >= self.period_s || self.period_s <= 0.0 {
            return (self.to, Vector3::zeros());
        }
        let r = (t / self.period_s).max(0.0);
        let slope = (self.to - self.from) / self.period_s;
        (self.from + (self.to - self.from) * r, slope)
    }
}

/// The newest valid joint state, kept as both joint stages keep it: each arriving state
/// checked for its sequence (a gap counted, the state still used; a duplicate or a step back
/// refused), then for its values and times; a refusal counted by reason.
#[derive(Clone, Debug)]
pub(crate) struct StateInput {
    limits: JointStateLimits,
    seq: SeqTracker,
    last: Option<ValidJointState>,
    at: MonoTime,
}

impl StateInput {
    pub(crate) fn new(limits: JointStateLimits) -> Self {
        Self {
            limits,
            seq: SeqTracker::default(),
            last: None,
            at: MonoTime(0),
        }
    }

    /// Takes what arrived (if anything); returns whether a valid new state says the drives
    /// tripped.
    pub(crate) fn take(
        &mut self,
        s: Option<&JointState>,
        now: MonoTime,
        counters: &mut StageCounters,
    ) -> bool {
        let Some(s) = s else {
            return false;
        };
        match self.seq.check(&s.header) {
            Err(r) => counters.reject(r),
            Ok(check) => {
                if matches!(check, exo_types::validate::SeqCheck::Gap(_)) {
                    counters.reject(Reject::SeqGap);
                }
                match validate_joint_state(s, &self.limits, now) {
                    Ok(v) => {
                        self.last = Some(v);
                        self.at = now;
                        return s.drive_flags & drive::TRIPPED != 0;
                    }
                    Err(r) => counters.reject(r),
                }
            }
        }
        false
    }

    /// The newest valid state.
    pub(crate) fn last(&self) -> Option<ValidJointState> {
        self.last
    }

    /// Seconds since the newest valid state arrived (`None`: none yet).
    pub(crate) fn age_s(&self, now: MonoTime) -> Option<f64> {
        self.last.map(|_| now.secs_since(self.at))
    }
}

/// A joint reference checked as both joint stages check it: `joints` angles and velocities,
/// its sequence (a gap counted, the reference still used), every value finite, velocities
/// within 20 rad/s and angles within `max_abs_angle_rad`, no time from the future. A refusal
/// is counted by reason; returns whether the reference may be used.
pub(crate) fn check_reference(
    r: &JointReference,
    joints: usize,
    max_abs_angle_rad: f64,
    seq: &mut SeqTracker,
    now: MonoTime,
    counters: &mut StageCounters,
) -> bool {
    if usize::from(r.count) != joints {
        counters.reject(Reject::BadCount);
        return false;
    }
    match seq.check(&r.header) {
        Err(e) => {
            counters.reject(e);
            return false;
        }
        Ok(exo_types::validate::SeqCheck::Gap(_)) => counters.reject(Reject::SeqGap),
        Ok(_) => {}
    }
    let (a, v) = (&r.angle_rad[..joints], &r.velocity_radps[..joints]);
    if !a.iter().chain(v).all(|x| x.is_finite()) {
        counters.reject(Reject::NonFinite);
        return false;
    }
    if v.iter().any(|x| x.abs() > 20.0) || a.iter().any(|x| x.abs() > max_abs_angle_rad) {
        counters.reject(Reject::OutOfRange);
        return false;
    }
    if let Err(e) = exo_types::validate::check_times(&r.header, now, 1e-3) {
        counters.reject(e);
        return false;
    }
    true
}

/// The joint stage.
#[derive(Clone, Debug)]
pub struct JointStage {
    cfg: Config,
    lim: Limits,
    model: SagittalModel,
    modes: safety::ModeMachine,
    hold_target: Vector3<f64>,
    state: StateInput,
    reference: Option<JointReference>,
    reference_at: MonoTime,
    reference_seq: SeqTracker,
    hold: ReferenceHold,
    seq: u64,
    counters: StageCounters,
    last_limit: LimitReport,
}

impl JointStage {
    /// Builds the stage; every allocation happens here.
    pub fn new(cfg: &Config) -> Result<Self, ConfigError> {
        cfg.validate()?;
        Ok(Self {
            lim: Limits {
                torque_nm: cfg.torque_limit_nm,
                velocity_radps: cfg.velocity_limit_radps,
                angle_min: Vector3::from(cfg.angle_min_rad),
                angle_max: Vector3::from(cfg.angle_max_rad),
            },
            model: SagittalModel::new(cfg.body),
            modes: safety::ModeMachine::default(),
            hold_target: Vector3::from(cfg.start_posture_rad),
            state: StateInput::new(JointStateLimits {
                joints: LOWER_LIMB_JOINTS,
                max_abs_angle_rad: 3.5,
                max_abs_velocity_radps: 30.0,
                clock_tolerance_s: 1e-3,
            }),
            reference: None,
            reference_at: MonoTime(0),
            reference_seq: SeqTracker::default(),
            hold: ReferenceHold::default(),
            seq: 0,
            counters: StageCounters::default(),
            last_limit: LimitReport::default(),
            cfg: cfg.clone(),
        })
    }

    /// Current mode.
    pub fn mode(&self) -> JointMode {
        self.modes.mode()
    }

    /// Number of mode transitions so far.
    pub fn transitions(&self) -> u64 {
        self.modes.transitions()
    }

    /// Why the stage held or faulted, so far.
    pub fn safety_counts(&self) -> safety::SafetyCounts {
        self.modes.counts()
    }

    /// What the limiter did in the last step.
    pub fn last_limit(&self) -> LimitReport {
        self.last_limit
    }

    /// Step 1 of 3: validate and age the inputs, run the mode machine.
    fn take_inputs(&mut self, inputs: &Inputs<'_>, now: MonoTime) {
        let drives_tripped = self.state.take(inputs.state, now, &mut self.counters);
        if let Some(r) = inputs.reference
            && let Some(v) = self.check_reference(r, now)
        {
            self.reference = Some(*r);
            self.reference_at = now;
            if self.modes.mode() == JointMode::Track {
                self.hold.push(v, now);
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

        let state_fresh = self
            .state
            .age_s(now)
            .is_some_and(|a| a * 1e3 <= self.cfg.state_timeout_ms);
        let ref_fresh = self.reference.is_some()
            && now.secs_since(self.reference_at) * 1e3 <= self.cfg.reference_timeout_ms;
        let conditions = safety::Conditions {
            state_fresh,
            reference_fresh: ref_fresh,
            // The drives tripped (a command timeout, latched): whatever this stage was doing,
            // its torque is not being applied and the joints have moved on their own.
            tripped: drives_tripped,
            // The legs track velocity references (eq. 2.1): their angles are not a target
            // the joints jump to, so no reference is refused for its distance.
            reference_jumped: false,
            hold_elapsed: now.secs_since(self.modes.since()) >= self.cfg.hold_duration_s,
            hold_requested: ref_fresh
                && self
                    .reference
                    .is_some_and(|r| r.header.has(exo_types::flags::HOLD)),
        };
        let before = self.modes.counts();
        match self.modes.update(&conditions, now) {
            safety::Action::None => {}
            safety::Action::HoldStart => {
                self.hold_target = Vector3::from(self.cfg.start_posture_rad)
            }
            safety::Action::HoldMeasured => self.hold_target = self.measured_angle(),
            safety::Action::Track => self.start_tracking(now),
        }
        let after = self.modes.counts();
        self.counters.stale_inputs += (after.state_stale - before.state_stale)
            + (after.reference_stale - before.reference_stale);
    }

    fn start_tracking(&mut self, now: MonoTime) {
        let v = self.reference_velocity().unwrap_or_else(Vector3::zeros);
        self.hold.reset(v, now);
    }

    fn check_reference(&mut self, r: &JointReference, now: MonoTime) -> Option<Vector3<f64>> {
        // The legs' angles are not a target (velocity mode): no bound on them.
        check_reference(
            r,
            LOWER_LIMB_JOINTS,
            f64::INFINITY,
            &mut self.reference_seq,
            now,
            &mut self.counters,
        )
        .then(|| {
            Vector3::new(
                r.velocity_radps[0],
                r.velocity_radps[1],
                r.velocity_radps[2],
            )
        })
    }

    fn reference_velocity(&self) -> Option<Vector3<f64>> {
        self.reference.map(|r| {
            Vector3::new(
                r.velocity_radps[0],
                r.velocity_radps[1],
                r.velocity_radps[2],
            )
        })
    }

    fn measured_angle(&self) -> Vector3<f64> {
        self.state
            .last()
            .map(|s| Vector3::from_fn(|i, _| s.angles().get(i).copied().unwrap_or(0.0)))
            .unwrap_or_else(Vector3::zeros)
    }

    fn measured_velocity(&self) -> Vector3<f64> {
        self.state
            .last()
            .map(|s| Vector3::from_fn(|i, _| s.velocities().get(i).copied().unwrap_or(0.0)))
            .unwrap_or_else(Vector3::zeros)
    }

    /// Step 2 of 3: the control law of the current mode (per-leg motor torque, N·m).
    fn compute(&mut self, now: MonoTime) -> (Vector3<f64>, Vector3<f64>) {
        let q = self.measured_angle();
        let w = self.measured_velocity();
        let compensate = self.cfg.gravity_feedforward
            || (self.cfg.safe_hold_gravity_compensation
                && self.modes.mode() == JointMode::SafeHold);
        let gravity = if compensate {
            // The lumped joint carries both legs' motors: half the gravity torque per motor.
            self.model.gravity_torque(&q) * 0.5
        } else {
            Vector3::zeros()
        };
        match self.modes.mode() {
            JointMode::Inactive | JointMode::Fault => (Vector3::zeros(), Vector3::zeros()),
            JointMode::Hold | JointMode::SafeHold => {
                // Eq. 2.2, realised with implicit damping (see `sampled_pd`): dt = one period.
                let pd = (self.hold_target - q) * self.cfg.position_kp - w * self.cfg.position_kd;
                let dt = 1.0 / self.cfg.rate_hz;
                (
                    self.sampled_pd(&q, pd, self.cfg.position_kd * dt) + gravity,
                    Vector3::zeros(),
                )
            }
            JointMode::Track => {
                let (v_ref, a_ref) = self.hold.sample(now);
                let mut v_ref = v_ref;
                let mut scratch = Vector3::zeros();
                let rep = enforce(&q, &mut v_ref, &mut scratch, &self.lim);
                let a_ref = Vector3::from_fn(|i, _| {
                    if rep.velocity_mask & (1 << i) != 0 {
                        0.0
                    } else {
                        a_ref[i]
                    }
                });
                self.last_limit.velocity_mask = rep.velocity_mask;
                // Eq. 2.1, T = kP(θ̇ref − θ̇) + kD(θ̈ref − θ̈), with θ̈ eliminated through the model
                // (the algebraic loop the thesis's continuous-time simulation solves implicitly).
                let pd = (v_ref - w) * self.cfg.velocity_kp + a_ref * self.cfg.velocity_kd;
                let dt = 1.0 / self.cfg.rate_hz;
                let c = self.cfg.velocity_kd + self.cfg.velocity_kp * dt;
                (self.sampled_pd(&q, pd, c) + gravity, v_ref)
            }
        }
    }

    /// The per-leg PD torque `pd`, realised so that its derivative action is implicit:
    /// `T = (M + 2c·I)⁻¹ M · pd`, where `M` is the lumped joint-space mass matrix (both legs,
    /// hence the factor 2 on the per-leg gain `c`).
    ///
    /// - Position mode (eq. 2.2), `c = kD·dt`: the damping acts on the velocity at the end of the
    ///   period (backward Euler, the "stable PD" of Tan, Liu & Turk 2011). Explicit damping of
    ///   kD = 500 N·m·s/rad per leg at 1 kHz is unstable here: the upright chain's smallest
    ///   joint-space inertia is 0.29 kg·m², so `2·kD·dt/I_min` ≈ 3.5 > 2.
    /// - Velocity mode (eq. 2.1), `c = kD + kP·dt`: substituting `θ̈ = M⁻¹(T − h)` into
    ///   `T = kP e + kD(θ̈ref − θ̈)` gives `(M + kD)θ̈ = kP e + kD θ̈ref`, so no measured
    ///   acceleration is needed (a filtered differentiator's delay is unstable for kD ≫ I); the
    ///   `kP·dt` part makes the velocity feedback implicit too, for the same reason as above.
    ///
    /// With `c = 0` it is the plain PD; if the solve fails (never, for valid parameters) the
    /// plain PD is returned and the limiter still bounds it.
    fn sampled_pd(&self, q: &Vector3<f64>, pd: Vector3<f64>, c: f64) -> Vector3<f64> {
        let m = self.model.mass_matrix(q);
        let a = m + nalgebra::Matrix3::identity() * (2.0 * c);
        match a.cholesky() {
            Some(ch) => ch.solve(&(m * pd)),
            None => pd,
        }
    }

    /// Step 3 of 3: limit the torque and emit the command.
    fn limit_and_emit(&mut self, torque: Vector3<f64>, now: MonoTime) -> JointCommand {
        let q = self.measured_angle();
        let mut t = torque;
        let mut v = Vector3::zeros();
        let rep = enforce(&q, &mut v, &mut t, &self.lim);
        let limited = LimitReport {
            torque_mask: rep.torque_mask,
            velocity_mask: self.last_limit.velocity_mask,
        };
        if limited.acted() {
            self.counters.limited += 1;
        }
        self.last_limit = limited;
        let mut cmd = JointCommand::zeroed();
        self.seq += 1;
        cmd.header = match self.state.last() {
            Some(s) => Header::derived(&s.get().header, Stage::Joint, self.seq),
            None => Header::new(Stage::Joint, self.seq, now.0),
        };
        cmd.count = LOWER_LIMB_JOINTS as u8;
        cmd.mode = self.modes.mode() as u8;
        if self.modes.stopped() {
            cmd.header.flags |= exo_types::flags::STOPPED;
        }
        if let Some(r) = &self.reference {
            cmd.reference_seq = r.header.seq;
            cmd.reference_origin_ns = r.header.origin_ns;
            cmd.reference_publish_ns = r.header.publish_ns;
        }
        cmd.limited_mask = limited.torque_mask | limited.velocity_mask;
        if matches!(
            self.modes.mode(),
            JointMode::Hold | JointMode::Track | JointMode::SafeHold
        ) {
            cmd.torque_nm[..3].copy_from_slice(t.as_slice());
        }
        self.counters.outputs += 1;
        cmd
    }

    /// One cycle: take inputs, compute, limit and emit. Infallible and allocation-free.
    pub fn step(&mut self, inputs: &Inputs<'_>, now: MonoTime) -> Outputs {
        self.last_limit = LimitReport::default();
        self.take_inputs(inputs, now);
        let (torque, _v) = self.compute(now);
        Outputs {
            command: Some(self.limit_and_emit(torque, now)),
        }
    }
}

impl Telemetry for JointStage {
    fn counters(&self) -> &StageCounters {
        &self.counters
    }
    fn mode_code(&self) -> u8 {
        self.modes.mode() as u8
    }
}

const _: () = assert!(LOWER_LIMB_JOINTS <= MAX_JOINTS);

#[cfg(test)]
mod tests;
