//! The arm's joint stage against the simulated 7-DoF arm ([`ArmDynamics`]) in closed loop:
//! the same modes, rejections and limits as the legs'.

use super::*;
use exo_types::{Command, ControlCommand, JointState, drive};

const MS: u64 = 1_000_000;

/// The stage, the arm it drives, and the messages' sequence numbers.
struct Rig {
    stage: ArmJoint,
    model: ArmDynamics,
    q: [f64; JOINTS],
    qd: [f64; JOINTS],
    t_ms: u64,
    seq: u64,
    ref_seq: u64,
    ctl_seq: u64,
    /// Drive flags the next joint states carry.
    flags: u32,
    /// The torques of the last command are applied (else the arm is braked, as by a drive
    /// that is off).
    drives_on: bool,
}

/// A pose inside the right arm's table (4.1), away from every bound.
const START: [f64; JOINTS] = [1.2, 0.6, 0.5, 1.0, 3.0, 1.7, 3.0];

impl Rig {
    fn new(cfg: ArmPdConfig) -> Self {
        Self {
            stage: ArmJoint::with_gains(cfg, 5.0).unwrap(),
            model: ArmDynamics::default(),
            q: START,
            qd: [0.0; JOINTS],
            t_ms: 1000,
            seq: 0,
            ref_seq: 0,
            ctl_seq: 0,
            flags: 0,
            drives_on: true,
        }
    }

    fn now(&self) -> MonoTime {
        MonoTime(self.t_ms * MS)
    }

    fn state(&mut self) -> JointState {
        self.seq += 1;
        let mut s = JointState::zeroed();
        s.header = Header::new(Stage::Plant, self.seq, self.now().0);
        s.header.publish_ns = self.now().0;
        s.count = JOINTS as u8;
        s.angle_rad[..JOINTS].copy_from_slice(&self.q);
        s.velocity_radps[..JOINTS].copy_from_slice(&self.qd);
        s.drive_flags = self.flags;
        s
    }

    fn reference(&mut self, q: &[f64; JOINTS]) -> JointReference {
        self.ref_seq += 1;
        let mut r = JointReference::zeroed();
        r.header = Header::new(Stage::Cartesian, self.ref_seq, self.now().0);
        r.header.publish_ns = self.now().0;
        r.count = JOINTS as u8;
        r.angle_rad[..JOINTS].copy_from_slice(q);
        r
    }

    fn reenable(&mut self) -> ControlCommand {
        self.ctl_seq += 1;
        let mut c = ControlCommand::zeroed();
        c.header = Header::new(Stage::Supervisor, self.ctl_seq, self.now().0);
        c.command = Command::Reenable as u16;
        c
    }

    /// One millisecond: a joint state (unless `state` is false), the inputs given, the arm
    /// moved one step under the command.
    fn step_with(
        &mut self,
        state: bool,
        reference: Option<JointReference>,
        control: Option<ControlCommand>,
    ) -> JointCommand {
        let s = state.then(|| self.state());
        let out = self.stage.step(
            &Inputs {
                state: s.as_ref(),
                reference: reference.as_ref(),
                control: control.as_ref(),
                stop: None,
            },
            self.now(),
        );
        let c = out.command.unwrap();
        let tau: [f64; JOINTS] = if self.drives_on {
            std::array::from_fn(|i| c.torque_nm[i])
        } else {
            std::array::from_fn(|i| -5.0 * self.qd[i])
        };
        self.model.step(&mut self.q, &mut self.qd, &tau, 1e-3);
        self.t_ms += 1;
        c
    }

    /// `ms` milliseconds with a reference to `target` every 8 ms (≈ 120 Hz).
    fn run(&mut self, ms: u64, target: Option<[f64; JOINTS]>) -> JointCommand {
        let mut last = JointCommand::zeroed();
        for k in 0..ms {
            let r = target.filter(|_| k % 8 == 0).map(|t| self.reference(&t));
            last = self.step_with(true, r, None);
        }
        last
    }

    fn mode(&self) -> JointMode {
        self.stage.mode()
    }

    fn rejected(&self, r: Reject) -> u64 {
        self.stage.counters().rejections[r as usize]
    }
}

fn offset(q: &[f64; JOINTS], j: usize, by: f64) -> [f64; JOINTS] {
    let mut o = *q;
    o[j] += by;
    o
}

fn max_diff(a: &[f64; JOINTS], b: &[f64; JOINTS]) -> f64 {
    (0..JOINTS)
        .map(|i| wrap(a[i] - b[i]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn it_holds_where_it_starts_then_tracks_a_near_reference_to_its_target() {
    let mut rig = Rig::new(ArmPdConfig::default());
    // No joint state yet: inactive, zero torque.
    let c = rig.step_with(false, None, None);
    assert_eq!(c.mode, JointMode::Inactive as u8);
    assert!(c.torque_nm.iter().all(|t| *t == 0.0));
    // Start-up hold at the measured pose, against gravity, for hold_duration_s (0.2 s).
    let target = offset(&offset(&START, 1, 0.1), 3, 0.1);
    rig.run(150, Some(target));
    assert_eq!(rig.mode(), JointMode::Hold);
    assert!(max_diff(&rig.q, &START) < 1e-3, "{:?}", rig.q);
    rig.run(1500, Some(target));
    assert_eq!(rig.mode(), JointMode::Track);
    assert!(max_diff(&rig.q, &target) < 1e-3, "{:?}", rig.q);
    assert_eq!(rig.stage.counters().total_rejections(), 0);
}

#[test]
fn a_stale_reference_holds_the_measured_pose_until_reenabled() {
    let mut rig = Rig::new(ArmPdConfig::default());
    rig.run(400, Some(START));
    assert_eq!(rig.mode(), JointMode::Track);
    // References stop (the last one 7 ms before this loop): SafeHold once the newest is older
    // than the 20 ms timeout, at the pose measured then.
    let mut held_at = None;
    for k in 0..40 {
        rig.step_with(true, None, None);
        if rig.mode() == JointMode::SafeHold && held_at.is_none() {
            held_at = Some(k + 8);
        }
    }
    let k = held_at.expect("no safe hold");
    assert!(
        (21..=22).contains(&k),
        "safe hold {k} ms after the last reference"
    );
    assert_eq!(rig.stage.safety_counts().reference_stale, 1);
    // Fresh references again: still holding (no re-enable).
    let moved = offset(&START, 0, 0.05);
    rig.run(500, Some(moved));
    assert_eq!(rig.mode(), JointMode::SafeHold);
    assert!(max_diff(&rig.q, &START) < 2e-3);
    let r = rig.reference(&moved);
    let c = rig.reenable();
    rig.step_with(true, Some(r), Some(c));
    assert_eq!(rig.mode(), JointMode::Track);
    rig.run(1000, Some(moved));
    assert!(max_diff(&rig.q, &moved) < 1e-3);
}

#[test]
fn a_reference_far_from_the_arm_is_refused_and_the_arm_holds_until_a_near_one_comes() {
    // Issue 18: a restarted outer loop sending a reference 0.3 rad away from the arm.
    let mut rig = Rig::new(ArmPdConfig::default());
    rig.run(400, Some(START));
    assert_eq!(rig.mode(), JointMode::Track);
    let far = offset(&START, 2, 0.3);
    let r = rig.reference(&far);
    let c = rig.step_with(true, Some(r), None);
    assert_eq!(c.mode, JointMode::SafeHold as u8);
    assert_eq!(rig.rejected(Reject::FarFromState), 1);
    assert_eq!(rig.stage.safety_counts().reference_jumps, 1);
    // Far references and a re-enable: refused, counted, still holding where it was.
    let r = rig.reference(&far);
    let c = rig.reenable();
    rig.step_with(true, Some(r), Some(c));
    rig.run(500, Some(far));
    assert_eq!(rig.mode(), JointMode::SafeHold);
    assert!(rig.rejected(Reject::FarFromState) > 60);
    assert!(max_diff(&rig.q, &START) < 2e-3, "{:?}", rig.q);
    // A reference near the arm: tracked (the re-enable was given).
    let near = offset(&START, 2, 0.05);
    rig.run(800, Some(near));
    assert_eq!(rig.mode(), JointMode::Track);
    assert!(max_diff(&rig.q, &near) < 1e-3);
}

#[test]
fn tripped_drives_and_a_lost_joint_state_are_answered_as_on_the_legs() {
    let mut rig = Rig::new(ArmPdConfig::default());
    rig.run(400, Some(START));
    // The drives trip: they stop applying torque; the stage holds where the arm is measured.
    rig.flags = drive::TRIPPED | drive::BRAKE;
    rig.drives_on = false;
    rig.run(50, Some(START));
    assert_eq!(rig.mode(), JointMode::SafeHold);
    assert_eq!(rig.stage.safety_counts().trips, 1);
    let sagged = rig.q;
    rig.flags = drive::ENABLED;
    rig.drives_on = true;
    rig.run(500, Some(START));
    assert_eq!(rig.mode(), JointMode::SafeHold);
    assert!(max_diff(&rig.q, &sagged) < 2e-3);
    // No joint state for longer than the 5 ms timeout: Fault, zero torque.
    let mut c = JointCommand::zeroed();
    for _ in 0..7 {
        c = rig.step_with(false, None, None);
    }
    assert_eq!(c.mode, JointMode::Fault as u8);
    assert!(c.torque_nm.iter().all(|t| *t == 0.0));
    // Back: a hold at the measured pose, never straight to tracking.
    rig.run(10, Some(rig.q));
    assert_eq!(rig.mode(), JointMode::SafeHold);
    assert_eq!(rig.stage.safety_counts().state_stale, 1);
}

#[test]
fn targets_outside_the_joint_table_are_clamped_and_torques_limited_with_a_report() {
    let cfg = ArmPdConfig::default();
    let mut rig = Rig::new(cfg);
    // q6's table range is 80°..115°: a reference creeping past 115° + 5° stops at the bound.
    let lim = rig.stage.limits().range[5][1];
    assert!((lim - 120f64.to_radians()).abs() < 1e-12);
    rig.q[5] = lim - 0.05;
    rig.run(400, Some(rig.q));
    let mut target = rig.q;
    for _ in 0..15 {
        target[5] += 0.01;
        let t = target;
        rig.run(8, Some(t));
    }
    rig.run(300, Some(target));
    assert_eq!(rig.mode(), JointMode::Track);
    assert!(rig.q[5] < lim + 2e-3, "{} vs {lim}", rig.q[5]);
    assert!(rig.stage.last_limit().velocity_mask & (1 << 5) != 0);
    assert!(rig.stage.counters().limited > 0);
    // A torque limit far below gravity's: every command within it, the joint's bit set.
    let mut low = cfg;
    low.torque_limit_nm[1] = 1.0;
    let mut rig = Rig::new(low);
    for _ in 0..100 {
        let c = rig.run(1, Some(START));
        assert!(c.torque_nm[1].abs() <= 1.0);
    }
    assert!(rig.stage.last_limit().torque_mask & (1 << 1) != 0);
    // The wrapped ranges: q5's 90°..270° holds π; −π is the same angle.
    let l = ArmLimits::new(Side::Right, 0.0);
    assert_eq!(l.excess(4, std::f64::consts::PI), 0.0);
    assert_eq!(l.excess(4, -std::f64::consts::PI), 0.0);
    assert!((l.excess(4, 280f64.to_radians()) - 10f64.to_radians()).abs() < 1e-12);
    assert!((l.excess(4, 80f64.to_radians()) + 10f64.to_radians()).abs() < 1e-12);
}

#[test]
fn bad_inputs_are_refused_by_reason_and_never_reach_the_drives() {
    let mut rig = Rig::new(ArmPdConfig::default());
    rig.run(400, Some(START));
    let mut r = rig.reference(&START);
    r.angle_rad[3] = f64::NAN;
    rig.step_with(true, Some(r), None);
    let mut r = rig.reference(&START);
    r.count = 3;
    rig.step_with(true, Some(r), None);
    let r = rig.reference(&START);
    rig.step_with(true, Some(r), None);
    // The same sequence number again.
    rig.step_with(true, Some(r), None);
    let mut r = rig.reference(&START);
    r.velocity_radps[0] = 50.0;
    rig.step_with(true, Some(r), None);
    let mut c = rig.reenable();
    c.command = 999;
    rig.step_with(true, None, Some(c));
    let mut s = rig.state();
    s.angle_rad[2] = f64::INFINITY;
    rig.stage.step(
        &Inputs {
            state: Some(&s),
            reference: None,
            control: None,
            stop: None,
        },
        rig.now(),
    );
    for (why, n) in [
        (Reject::NonFinite, 2),
        (Reject::BadCount, 1),
        (Reject::Duplicate, 1),
        (Reject::OutOfRange, 1),
        (Reject::BadCode, 1),
    ] {
        assert_eq!(rig.rejected(why), n, "{why:?}");
    }
    // Tracking went on, on the valid inputs.
    rig.run(20, Some(START));
    assert_eq!(rig.mode(), JointMode::Track);
    // A configuration that cannot work is refused with its field.
    let mut bad = ArmPdConfig::default();
    bad.torque_limit_nm[6] = f64::NAN;
    let e = ArmJoint::with_gains(bad, 5.0).unwrap_err();
    assert!(e.to_string().contains("arm.torque_limit_nm"), "{e}");
}
