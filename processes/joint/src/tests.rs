use super::*;
use exo_types::Command;

const MS: u64 = 1_000_000;

struct Rig {
    stage: JointStage,
    seq: u64,
    ref_seq: u64,
}

impl Rig {
    fn new(cfg: Config) -> Self {
        Self {
            stage: JointStage::new(&cfg).unwrap(),
            seq: 0,
            ref_seq: 0,
        }
    }

    fn state(&mut self, t_ns: u64, angle: [f64; 3], vel: [f64; 3]) -> JointState {
        self.seq += 1;
        let mut s = JointState::zeroed();
        s.header = Header::new(Stage::Plant, self.seq, t_ns);
        s.header.publish_ns = t_ns;
        s.count = 3;
        s.angle_rad[..3].copy_from_slice(&angle);
        s.velocity_radps[..3].copy_from_slice(&vel);
        s
    }

    fn reference(&mut self, t_ns: u64, vel: [f64; 3]) -> JointReference {
        self.ref_seq += 1;
        let mut r = JointReference::zeroed();
        r.header = Header::new(Stage::Cartesian, self.ref_seq, t_ns);
        r.header.publish_ns = t_ns;
        r.count = 3;
        r.velocity_radps[..3].copy_from_slice(&vel);
        r
    }

    /// Runs 1 kHz steps from `from_ms` to `to_ms` (exclusive), with references every 1/120 s
    /// while `refs` is true. Returns the last command.
    fn run(&mut self, from_ms: u64, to_ms: u64, refs: bool) -> JointCommand {
        let mut last = JointCommand::zeroed();
        for k in from_ms..to_ms {
            let now = k * MS;
            let s = self.state(now, [0.01, -0.02, 0.01], [0.0; 3]);
            // A reference falls in this millisecond if floor(k·120/1000) advanced.
            let r = (refs && (k * 120 / 1000 != (k.max(1) - 1) * 120 / 1000 || k == 0))
                .then(|| self.reference(now, [0.05, -0.1, 0.05]));
            let out = self.stage.step(
                &Inputs {
                    state: Some(&s),
                    reference: r.as_ref(),
                    control: None,
                    stop: None,
                },
                MonoTime(now),
            );
            last = out.command.unwrap();
        }
        last
    }

    /// One step at `now_ms` with `state` and, if given, `reference`; its command.
    fn step_with(
        &mut self,
        now_ms: u64,
        state: &JointState,
        reference: Option<&JointReference>,
    ) -> JointCommand {
        self.stage
            .step(
                &Inputs {
                    state: Some(state),
                    reference,
                    control: None,
                    stop: None,
                },
                MonoTime(now_ms * MS),
            )
            .command
            .unwrap()
    }

    fn control(&mut self, now_ms: u64, cmd: Command) {
        let mut c = ControlCommand::zeroed();
        c.command = cmd as u16;
        let s = self.state(now_ms * MS, [0.01, -0.02, 0.01], [0.0; 3]);
        self.stage.step(
            &Inputs {
                state: Some(&s),
                reference: None,
                control: Some(&c),
                stop: None,
            },
            MonoTime(now_ms * MS),
        );
    }
}

/// The independent expectation of the stage's PD laws: the implicit-damping realisation
/// `(M(q) + 2c·I)⁻¹·M(q)·pd`, with the thesis model's mass matrix (`c` in N·m·s/rad).
fn implicit_pd(q: &Vector3<f64>, c: f64, pd: Vector3<f64>) -> Vector3<f64> {
    let m = SagittalModel::new(SagittalParams::thesis()).mass_matrix(q);
    (m + nalgebra::Matrix3::identity() * (2.0 * c))
        .try_inverse()
        .unwrap()
        * m
        * pd
}

#[test]
fn default_config_is_valid_and_bad_values_name_their_field() {
    assert!(Config::default().validate().is_ok());
    let mut c = Config::default();
    c.rate_hz = 0.0;
    assert_eq!(c.validate().unwrap_err().field, "rate_hz");
    let mut c = Config::default();
    c.torque_limit_nm = f64::NAN;
    assert_eq!(c.validate().unwrap_err().field, "torque_limit_nm");
    let mut c = Config::default();
    c.start_posture_rad = [0.0, 1.0, 0.0];
    assert_eq!(c.validate().unwrap_err().field, "start_posture_rad");
    let e = JointStage::new(&Config {
        reference_timeout_ms: -1.0,
        ..Config::default()
    })
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "joint.reference_timeout_ms = -1 (must be finite and > 0)"
    );
}

#[test]
fn starts_inactive_holds_position_for_one_second_then_tracks() {
    let mut rig = Rig::new(Config::default());
    let cmd = rig.run(0, 1, true);
    assert_eq!(cmd.mode, JointMode::Hold as u8);
    let cmd = rig.run(1, 999, true);
    assert_eq!(cmd.mode, JointMode::Hold as u8);
    // Position mode toward the start posture 0 from q = (0.01, −0.02, 0.01), at rest: the
    // implicit-damping PD (M + 2·kD·dt·I)⁻¹·M·kP·(0 − q), with kP = 1000, kD = 500, dt = 1 ms.
    let q = Vector3::new(0.01, -0.02, 0.01);
    let expected = implicit_pd(&q, 500.0 * 1e-3, -q * 1000.0);
    for j in 0..3 {
        assert!(
            (cmd.torque_nm[j] - expected[j]).abs() < 1e-9,
            "joint {j}: {} vs {}",
            cmd.torque_nm[j],
            expected[j]
        );
    }
    // The mass matrix is positive definite, so the torque does work toward the target.
    let t = Vector3::new(cmd.torque_nm[0], cmd.torque_nm[1], cmd.torque_nm[2]);
    assert!(t.dot(&(-q)) > 0.0);
    let cmd = rig.run(999, 1001, true);
    assert_eq!(cmd.mode, JointMode::Track as u8);
    assert_eq!(rig.stage.mode(), JointMode::Track);
}

#[test]
fn track_mode_torque_is_the_velocity_law_with_the_acceleration_eliminated() {
    let mut rig = Rig::new(Config::default());
    // 1.5 s of a constant reference (0.05, −0.1, 0.05) rad/s at rest: the ramp has settled,
    // so θ̈ref = 0 and eq. 2.1 with θ̈ eliminated is T = (M + 2c·I)⁻¹·M·kP·(θ̇ref − θ̇),
    // c = kD + kP·dt = 5 + 1000·0.001 = 6 N·m·s/rad.
    let cmd = rig.run(0, 1500, true);
    assert_eq!(cmd.mode, JointMode::Track as u8);
    let q = Vector3::new(0.01, -0.02, 0.01);
    let v_ref = Vector3::new(0.05, -0.1, 0.05);
    let expected = implicit_pd(&q, 6.0, v_ref * 1000.0);
    for j in 0..3 {
        assert!(
            (cmd.torque_nm[j] - expected[j]).abs() < 1e-9,
            "joint {j}: {} vs {}",
            cmd.torque_nm[j],
            expected[j]
        );
    }
    assert_eq!(cmd.limited_mask, 0, "nothing near a limit was clamped");
}

#[test]
fn no_joint_state_means_no_torque() {
    let mut st = JointStage::new(&Config::default()).unwrap();
    let out = st.step(&Inputs::default(), MonoTime(5 * MS));
    let cmd = out.command.unwrap();
    assert_eq!(cmd.mode, JointMode::Inactive as u8);
    assert!(cmd.torque_nm.iter().all(|t| *t == 0.0));
}

#[test]
fn stale_reference_enters_safe_hold_within_three_periods() {
    let mut rig = Rig::new(Config::default());
    rig.run(0, 1500, true);
    assert_eq!(rig.stage.mode(), JointMode::Track);
    // References stop at 1500 ms (the outer loop died). Three outer periods = 25 ms.
    let mut entered = None;
    for k in 1500..1600 {
        let c = rig.run(k, k + 1, false);
        if c.mode == JointMode::SafeHold as u8 {
            entered = Some(k);
            break;
        }
    }
    let k = entered.expect("never entered SafeHold");
    assert!(k - 1500 <= 25, "SafeHold after {} ms", k - 1500);
}

#[test]
fn safe_hold_ignores_fresh_references_until_an_explicit_reenable() {
    let mut rig = Rig::new(Config::default());
    rig.run(0, 1500, true);
    rig.run(1500, 1600, false);
    assert_eq!(rig.stage.mode(), JointMode::SafeHold);
    let c = rig.run(1600, 2000, true);
    assert_eq!(
        c.mode,
        JointMode::SafeHold as u8,
        "resumed without re-enable"
    );
    rig.control(2000, Command::Reenable);
    let c = rig.run(2001, 2010, true);
    assert_eq!(c.mode, JointMode::Track as u8);
}

#[test]
fn safe_hold_holds_the_posture_measured_at_entry() {
    let mut rig = Rig::new(Config::default());
    rig.run(0, 1500, true);
    rig.run(1500, 1600, false);
    // Displace the joints from the hold posture: the torque must push back.
    let s = rig.state(1600 * MS, [0.11, -0.02, 0.01], [0.0; 3]);
    let cmd = rig.step_with(1600, &s, None);
    let q = Vector3::new(0.11, -0.02, 0.01);
    // A safe hold adds the model's gravity torque, half per leg (the feed-forward of the
    // other modes is off by default).
    let gravity = SagittalModel::new(Config::default().body).gravity_torque(&q) * 0.5;
    let pd = Vector3::new(-1000.0 * 0.1, 0.0, 0.0);
    // Independent expectation: the implicit-damping PD with c = kD·dt.
    let expected = implicit_pd(&q, 500.0 * 1e-3, pd);
    for j in 0..3 {
        let p = cmd.torque_nm[j] - gravity[j];
        assert!((p - expected[j]).abs() < 1e-6, "{p} vs {}", expected[j]);
    }
    // It pushes the ankle back toward the hold posture.
    assert!(cmd.torque_nm[0] - gravity.x < 0.0);
}

#[test]
fn stale_joint_state_faults_to_zero_torque_and_returns_only_to_safe_hold() {
    let mut rig = Rig::new(Config::default());
    rig.run(0, 1500, true);
    let out = rig.stage.step(&Inputs::default(), MonoTime(1510 * MS));
    let cmd = out.command.unwrap();
    assert_eq!(cmd.mode, JointMode::Fault as u8);
    assert!(cmd.torque_nm.iter().all(|t| *t == 0.0));
    let c = rig.run(1511, 1520, true);
    assert_eq!(c.mode, JointMode::SafeHold as u8);
}

#[test]
fn every_bad_input_is_rejected_and_counted_by_reason() {
    let mut rig = Rig::new(Config::default());
    rig.run(0, 10, true);
    let now = MonoTime(10 * MS);
    let mut s = rig.state(10 * MS, [0.0; 3], [0.0; 3]);
    s.angle_rad[0] = f64::NAN;
    let mut r = rig.reference(10 * MS, [0.0; 3]);
    r.count = 9;
    let mut c = ControlCommand::zeroed();
    c.command = 999;
    rig.stage.step(
        &Inputs {
            state: Some(&s),
            reference: Some(&r),
            control: Some(&c),
            stop: None,
        },
        now,
    );
    let mut dup = rig.state(10 * MS, [0.0; 3], [0.0; 3]);
    dup.header.seq = 2;
    let mut far = rig.reference(10 * MS, [50.0, 0.0, 0.0]);
    far.header.seq = rig.ref_seq;
    rig.stage.step(
        &Inputs {
            state: Some(&dup),
            reference: Some(&far),
            control: None,
            stop: None,
        },
        now,
    );
    let mut future = rig.state(900 * MS, [0.0; 3], [0.0; 3]);
    future.header.publish_ns = 900 * MS;
    rig.stage.step(
        &Inputs {
            state: Some(&future),
            ..Inputs::default()
        },
        now,
    );
    let c = rig.stage.counters();
    assert_eq!(c.rejections[Reject::NonFinite as usize], 1);
    assert_eq!(c.rejections[Reject::BadCount as usize], 1);
    assert_eq!(c.rejections[Reject::BadCode as usize], 1);
    assert_eq!(c.rejections[Reject::Duplicate as usize], 1);
    assert_eq!(c.rejections[Reject::OutOfRange as usize], 1);
    assert_eq!(c.rejections[Reject::FromFuture as usize], 1);
}

#[test]
fn torque_never_exceeds_the_limit_whatever_the_input() {
    let mut cfg = Config::default();
    cfg.torque_limit_nm = 120.0;
    let mut rig = Rig::new(cfg);
    rig.run(0, 1100, true);
    let mut clamped = 0u64;
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x % 20_000) as f64 / 1000.0 - 10.0
    };
    for k in 1100..3000u64 {
        let s = rig.state(
            k * MS,
            [next() * 0.3, next() * 0.3, next() * 0.3],
            [next(), next(), next()],
        );
        let r = rig.reference(k * MS, [next(), next(), next()]);
        let cmd = rig
            .stage
            .step(
                &Inputs {
                    state: Some(&s),
                    reference: Some(&r),
                    control: None,
                    stop: None,
                },
                MonoTime(k * MS),
            )
            .command
            .unwrap();
        for (j, t) in cmd.torque_nm[..3].iter().enumerate() {
            assert!(t.is_finite() && t.abs() <= 120.0, "{t}");
            // A torque at the limit was clamped (random inputs never land on it exactly), and
            // a clamp is reported in the command's limited mask.
            if t.abs() == 120.0 {
                assert_ne!(
                    cmd.limited_mask & (1 << j),
                    0,
                    "clamp on joint {j} unreported"
                );
                clamped += 1;
            }
        }
    }
    assert!(clamped > 0, "the random inputs never reached the limit");
    assert!(rig.stage.counters().limited >= clamped / 3);
}

#[test]
fn limiter_stops_motion_past_an_angle_limit_but_allows_motion_back() {
    let lim = Limits {
        torque_nm: 100.0,
        velocity_radps: 1.0,
        angle_min: Vector3::new(-1.0, -1.0, -1.0),
        angle_max: Vector3::new(1.0, 1.0, 1.0),
    };
    let mut v = Vector3::new(0.5, -0.5, 3.0);
    let mut t = Vector3::new(150.0, f64::NAN, -20.0);
    let rep = enforce(&Vector3::new(1.2, 1.2, 0.0), &mut v, &mut t, &lim);
    assert_eq!(v, Vector3::new(0.0, -0.5, 1.0));
    assert_eq!(t, Vector3::new(100.0, 0.0, -20.0));
    assert_eq!(rep.velocity_mask, 0b101);
    assert_eq!(rep.torque_mask, 0b011);
}

#[test]
fn reference_hold_ramps_over_one_outer_period() {
    let mut h = ReferenceHold::default();
    h.reset(Vector3::zeros(), MonoTime(0));
    let p = 1.0 / 120.0;
    h.push(Vector3::new(1.0, 0.0, 0.0), MonoTime((p * 1e9) as u64));
    let (v, a) = h.sample(MonoTime((1.5 * p * 1e9) as u64));
    assert!((v.x - 0.5).abs() < 0.05, "{v}");
    assert!((a.x - 120.0).abs() < 15.0, "{a}");
    let (v, a) = h.sample(MonoTime((3.0 * p * 1e9) as u64));
    assert_eq!((v.x, a.x), (1.0, 0.0));
}

#[test]
fn tripped_drives_make_tracking_hold_at_the_pose_measured_then_wait_for_reenable() {
    let mut rig = Rig::new(Config::default());
    let c = rig.run(0, 1500, true);
    assert_eq!(c.mode, JointMode::Track as u8);
    // The drives tripped while this stage was away; the joints sagged to a new pose.
    let sagged = [0.2, -0.1, 0.05];
    let mut s = rig.state(1500 * MS, sagged, [0.0; 3]);
    s.drive_flags = drive::BRAKE | drive::TRIPPED;
    let r = rig.reference(1500 * MS, [0.05, -0.1, 0.05]);
    let cmd = rig.step_with(1500, &s, Some(&r));
    assert_eq!(cmd.mode, JointMode::SafeHold as u8);
    // Held where measured: at that pose and at rest the PD asks for nothing, the torque is
    // the model's gravity at the sagged pose, half per leg ...
    let g = SagittalModel::new(Config::default().body).gravity_torque(&Vector3::from(sagged)) * 0.5;
    for j in 0..3 {
        assert!((cmd.torque_nm[j] - g[j]).abs() < 1e-9, "{cmd:?} vs {g:?}");
    }
    // ... and away from it, it pulls back toward the sagged pose, not the one tracked before.
    let s = rig.state(1501 * MS, [0.25, -0.1, 0.05], [0.0; 3]);
    let cmd = rig.step_with(1501, &s, None);
    assert_eq!(cmd.mode, JointMode::SafeHold as u8);
    let g = SagittalModel::new(Config::default().body)
        .gravity_torque(&Vector3::new(0.25, -0.1, 0.05))
        * 0.5;
    assert!(cmd.torque_nm[0] - g[0] < -1.0, "{cmd:?}");
    // Fresh references alone do not resume tracking; a re-enable does.
    let c = rig.run(1502, 1600, true);
    assert_eq!(c.mode, JointMode::SafeHold as u8);
    rig.control(1600, Command::Reenable);
    let c = rig.run(1601, 1610, true);
    assert_eq!(c.mode, JointMode::Track as u8);
}
