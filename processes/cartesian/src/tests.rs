use super::*;
use approx::assert_relative_eq;

const MS: u64 = 1_000_000;

fn body(seq: u64, t_ns: u64, q: [f64; 3], w: [f64; 3], zmp_x: f64) -> BodyState {
    let m = SagittalModel::new(SagittalParams::thesis());
    let qv = Vector3::from(q);
    let cog = m.cog(&qv);
    let v = m.cog_jacobian(&qv) * Vector3::from(w);
    let mut b = BodyState::zeroed();
    b.header = Header::new(Stage::Fusion, seq, t_ns);
    b.count = 3;
    b.angle_rad[..3].copy_from_slice(&q);
    b.velocity_radps[..3].copy_from_slice(&w);
    b.cog_m = [cog.x, 0.0, cog.y];
    b.cog_vel_mps = [v.x, 0.0, v.y];
    b.zmp_m = [zmp_x, 0.0];
    // A converged observer on an exact model: no bias.
    b.cog_hat_m = [cog.x, 0.0];
    b.cog_vel_hat_mps = [v.x, 0.0];
    b.zmp_hat_m = [zmp_x, 0.0];
    b.trunk_pitch_rad = qv.sum();
    b.trunk_rate_radps = w.iter().sum();
    b
}

fn intent(seq: u64, t_ns: u64, v: [f64; 3]) -> PatientIntent {
    let mut i = PatientIntent::zeroed();
    i.header = Header::new(Stage::Synergy, seq, t_ns);
    i.count = 3;
    i.joint_valid_mask = 0b111;
    i.velocity_radps[..3].copy_from_slice(&v);
    i
}

/// A configuration whose references equal the state of `body(.., q, 0)` at every time.
fn matched(q: [f64; 3]) -> Config {
    let m = SagittalModel::new(SagittalParams::thesis());
    let cog = m.cog(&Vector3::from(q));
    let mut c = Config::default();
    c.exercise.cog_x = Transition::constant(cog.x);
    c.exercise.cog_z = Transition::constant(cog.y);
    c.exercise.trunk = Transition::constant(q.iter().sum());
    c.exercise.knee = Transition::constant(q[1]);
    c
}

/// The joint-velocity references of one outer cycle at posture `q`, at rest, the ZMP under the
/// COG, with the patient intent `theta_p` (rad/s).
fn velocity_reference_at_rest(cfg: &Config, q: [f64; 3], theta_p: [f64; 3]) -> Vector3<f64> {
    let mut c = Cartesian::new(cfg).unwrap();
    let m = SagittalModel::new(SagittalParams::thesis());
    let zmp = m.cog(&Vector3::from(q)).x;
    let i = intent(1, 9 * MS, theta_p);
    let out = c.step(
        &Inputs {
            body: Some(&body(1, 10 * MS, q, [0.0; 3], zmp)),
            intent: Some(&i),
        },
        MonoTime(10 * MS),
    );
    Vector3::from_column_slice(&out.reference.unwrap().velocity_radps[..3])
}

#[test]
fn zero_errors_leave_only_the_feed_forward() {
    // Eqs 2.22–2.24: with the state on its references, u equals the reference rates (0 here).
    let q = [0.1, -0.6, 0.4];
    let mut c = Cartesian::new(&matched(q)).unwrap();
    let m = SagittalModel::new(SagittalParams::thesis());
    let zmp = m.cog(&Vector3::from(q)).x;
    let out = c.step(
        &Inputs {
            body: Some(&body(1, 10 * MS, q, [0.0; 3], zmp)),
            intent: None,
        },
        MonoTime(10 * MS),
    );
    let task = out.task.unwrap();
    for u in task.task_velocity {
        assert!(u.abs() < 1e-12, "{:?}", task.task_velocity);
    }
    let r = out.reference.unwrap();
    assert!(r.velocity_radps[..3].iter().all(|v| v.abs() < 1e-12));
}

#[test]
fn solution_satisfies_the_weighted_least_squares_normal_equations() {
    let q = [0.1, -0.6, 0.4];
    let mut cfg = matched(q);
    cfg.exercise.cog_z = Transition::constant(0.85);
    cfg.sigma_floor = 0.0;
    let mut c = Cartesian::new(&cfg).unwrap();
    let out = c.step(
        &Inputs {
            body: Some(&body(1, 10 * MS, q, [0.0; 3], 0.0)),
            intent: None,
        },
        MonoTime(10 * MS),
    );
    let task = out.task.unwrap();
    let v = Vector3::from_column_slice(&out.reference.unwrap().velocity_radps[..3]);
    let m = SagittalModel::new(SagittalParams::thesis());
    let jc = m.cog_jacobian(&Vector3::from(q));
    let j = Matrix4x3::new(
        jc[(0, 0)],
        jc[(0, 1)],
        jc[(0, 2)],
        jc[(1, 0)],
        jc[(1, 1)],
        jc[(1, 2)],
        1.0,
        1.0,
        1.0,
        0.0,
        0.2,
        0.0,
    );
    let b = Vector4::from(task.task_velocity);
    let residual = j.transpose() * (j * v - b);
    assert!(residual.norm() < 1e-10, "{residual}");
    // COG_z error 0.85 − cog_z < 0: the COG must go down.
    assert!(task.task_velocity[1] < 0.0);
}

#[test]
fn coordination_with_a_square_jacobian_keeps_automatic_tasks_exact() {
    // Digest 003 §8.1 [D]: with β = 1 and square J, the automatic tasks follow u exactly.
    let q = [0.15, -0.7, 0.5];
    let mut cfg = matched(q);
    cfg.exercise.cog_z = Transition::constant(0.86);
    cfg.lambda = 0.0;
    cfg.sigma_floor = 0.0;
    cfg.beta = 1.0;
    cfg.automatic_tasks = [true, true, false];
    cfg.patient_joints = [false, false, true];
    cfg.velocity_limit_radps = 100.0; // this test checks the blend, not the clamp
    cfg.inhibitor.enabled = false; // nor the inhibitor (the ZMP here is near the toe)
    let v = velocity_reference_at_rest(&cfg, q, [0.0, 0.0, 0.3]);
    let m = SagittalModel::new(SagittalParams::thesis());
    let jc = m.cog_jacobian(&Vector3::from(q));
    let j3 = Matrix3::new(
        jc[(0, 0)],
        jc[(0, 1)],
        jc[(0, 2)],
        jc[(1, 0)],
        jc[(1, 1)],
        jc[(1, 2)],
        1.0,
        1.0,
        1.0,
    );
    let task = j3 * v;
    // u for the automatic tasks, recomputed independently from eqs 2.19 and 2.21:
    let cz = m.cog(&Vector3::from(q)).y;
    let u_z = 25.0 * (0.86 - cz);
    assert_relative_eq!(task.x, 0.0, epsilon = 1e-9);
    assert_relative_eq!(task.y, u_z, epsilon = 1e-9);
    // The given-up trunk task follows what the patient's hip motion produces: J R_p θ̇_p.
    assert_relative_eq!(task.z, 0.3, epsilon = 1e-9);
}

#[test]
fn without_correction_on_patient_joints_they_move_exactly_as_the_patient_asks() {
    // automatic_on_patient_joints = false: R_u J N_p v = R_u u_p. The patient's knee and hip get
    // exactly β θ̇_p; the ankle alone makes the COG_x task follow u − F R_p θ̇_p, so the total
    // COG_x velocity is u_x (here 0: the references match the state).
    let q = [0.15, -0.7, 0.5];
    for lambda in [0.0, 0.2] {
        let mut cfg = matched(q);
        cfg.lambda = lambda;
        cfg.sigma_floor = 0.0;
        cfg.beta = 1.0;
        cfg.automatic_tasks = [true, false, false];
        cfg.patient_joints = [false, true, true];
        cfg.automatic_on_patient_joints = false;
        cfg.velocity_limit_radps = 100.0;
        cfg.inhibitor.enabled = false;
        let v = velocity_reference_at_rest(&cfg, q, [0.0, -0.4, 0.25]);
        let m = SagittalModel::new(SagittalParams::thesis());
        assert_relative_eq!(v.y, -0.4, epsilon = 1e-12);
        assert_relative_eq!(v.z, 0.25, epsilon = 1e-12);
        let jc = m.cog_jacobian(&Vector3::from(q));
        let cog_x_rate = jc[(0, 0)] * v.x + jc[(0, 1)] * v.y + jc[(0, 2)] * v.z;
        assert_relative_eq!(cog_x_rate, 0.0, epsilon = 1e-9);
        assert!(v.x.abs() > 1e-3, "the ankle compensates: {v}");
    }
}

#[test]
fn tutoring_ignores_the_patient_and_stale_intent_counts_as_none() {
    let q = [0.1, -0.6, 0.4];
    let m = SagittalModel::new(SagittalParams::thesis());
    let zmp = m.cog(&Vector3::from(q)).x;
    let mut c = Cartesian::new(&matched(q)).unwrap();
    let i = intent(1, 9 * MS, [0.5, 0.5, 0.5]);
    let out = c.step(
        &Inputs {
            body: Some(&body(1, 10 * MS, q, [0.0; 3], zmp)),
            intent: Some(&i),
        },
        MonoTime(10 * MS),
    );
    assert!(
        out.reference.unwrap().velocity_radps[..3]
            .iter()
            .all(|v| v.abs() < 1e-12)
    );

    let mut cfg = matched(q);
    cfg.beta = 1.0;
    cfg.patient_joints = [true, true, true];
    let mut c = Cartesian::new(&cfg).unwrap();
    c.step(
        &Inputs {
            body: None,
            intent: Some(&intent(1, 0, [0.5, 0.0, 0.0])),
        },
        MonoTime(0),
    );
    let out = c.step(
        &Inputs {
            body: Some(&body(1, 200 * MS, q, [0.0; 3], zmp)),
            intent: None,
        },
        MonoTime(200 * MS),
    );
    assert!(
        out.reference.unwrap().velocity_radps[..3]
            .iter()
            .all(|v| v.abs() < 1e-12)
    );
    assert_eq!(c.counters().stale_inputs, 1);
}

#[test]
fn stale_or_bad_body_states_produce_no_reference() {
    let mut c = Cartesian::new(&Config::default()).unwrap();
    let q = [0.0; 3];
    assert!(
        c.step(
            &Inputs {
                body: Some(&body(1, 0, q, [0.0; 3], 0.0)),
                intent: None
            },
            MonoTime(100 * MS)
        )
        .reference
        .is_none()
    );
    assert_eq!(c.counters().stale_inputs, 1);
    let mut nan = body(2, 100 * MS, q, [0.0; 3], 0.0);
    nan.zmp_m[0] = f64::NAN;
    let mut low = body(3, 100 * MS, q, [0.0; 3], 0.0);
    low.cog_m[2] = 0.05;
    let mut count = body(4, 100 * MS, q, [0.0; 3], 0.0);
    count.count = 7;
    for b in [nan, low, count] {
        assert!(
            c.step(
                &Inputs {
                    body: Some(&b),
                    intent: None
                },
                MonoTime(100 * MS)
            )
            .reference
            .is_none()
        );
    }
    let r = c.counters().rejections;
    assert_eq!(
        (
            r[Reject::NonFinite as usize],
            r[Reject::OutOfRange as usize],
            r[Reject::BadCount as usize]
        ),
        (1, 1, 1)
    );
}

#[test]
fn upright_start_is_singular_and_the_solver_damps_it() {
    let mut c = Cartesian::new(&Config::default()).unwrap();
    let out = c.step(
        &Inputs {
            body: Some(&body(1, 0, [0.0; 3], [0.0; 3], 0.0)),
            intent: None,
        },
        MonoTime(0),
    );
    let task = out.task.unwrap();
    let r = out.reference.unwrap();
    assert!(
        r.velocity_radps[..3]
            .iter()
            .all(|v| v.is_finite() && v.abs() <= 2.0)
    );
    // With λ = 0.2 the knee row lifts the rank: σ_min is small but non-zero.
    assert!(
        task.min_singular_value > 0.0 && task.min_singular_value < 0.25,
        "{}",
        task.min_singular_value
    );
}

#[test]
fn the_knee_row_targets_u_knee_by_eq_2_34_and_u_knee_over_lambda_by_the_listings() {
    // Upright, every Cartesian task on its reference, the knee set at −90°: the COG_z row is
    // zero, so the COG_x, trunk and knee rows fix the solution exactly, and the knee row alone
    // sets the knee: λ v_k = λ u_k (eq. 2.34) or λ v_k = u_k (eqs 2.36/2.38, the listings).
    let mut c = matched([0.0; 3]);
    c.exercise.knee = Transition::constant(-90f64.to_radians());
    c.sigma_floor = 0.0;
    let u_k = c.gains.kp4 * -90f64.to_radians();
    let v = velocity_reference_at_rest(&c, [0.0; 3], [0.0; 3]);
    assert_relative_eq!(v.y, u_k, epsilon = 1e-12);
    c.knee_row = KneeRow::Listing;
    let v = velocity_reference_at_rest(&c, [0.0; 3], [0.0; 3]);
    assert_relative_eq!(v.y, u_k / c.lambda, epsilon = 1e-12);
    // Either way the trunk and COG_x rows hold: trunk rate 0, COG_x rate 0.
    let j = SagittalModel::new(SagittalParams::thesis()).cog_jacobian(&Vector3::zeros());
    assert_relative_eq!(v.sum(), 0.0, epsilon = 1e-12);
    assert_relative_eq!((j * v).x, 0.0, epsilon = 1e-12);
}

#[test]
fn config_checks_beta_and_mixed_control_consistency() {
    let mut c = Config::default();
    c.beta = 1.5;
    assert_eq!(c.validate().unwrap_err().field, "beta");
    let mut c = Config::default();
    c.beta = 0.5;
    assert_eq!(c.validate().unwrap_err().field, "patient_joints");
    let mut c = Config::default();
    c.exercise.cog_z.end_s = -1.0;
    assert_eq!(c.validate().unwrap_err().field, "exercise.cog_z");
    let mut c = Config::default();
    c.gains.kp2 = f64::NAN;
    assert!(
        c.validate()
            .unwrap_err()
            .to_string()
            .starts_with("cartesian.gains.kp2 = NaN")
    );
}

#[test]
fn score_reports_errors_and_time_outside_the_polygon() {
    let mut s = ExerciseScore::new(SupportBox::THESIS, 1.0, 2.0);
    for k in 0..=240 {
        let mut t = TaskState::zeroed();
        t.exercise_time_s = k as f64 / 120.0;
        t.cog_ref_m = [0.0, 0.9];
        t.cog_est_m = [0.0, if k < 120 { 0.95 } else { 0.89 }];
        t.zmp_est_x_m = if (150..162).contains(&k) { 0.2 } else { 0.0 };
        t.automatic_mask = 0b111;
        s.add(&t);
    }
    let r = s.summary();
    // A COG_z the patient drives (R_u bit 1 clear) has no error to score.
    let mut patient = ExerciseScore::new(SupportBox::THESIS, 1.0, 2.0);
    let mut t = TaskState::zeroed();
    t.cog_ref_m = [0.0, 0.9];
    t.cog_est_m = [0.0, 0.5];
    t.automatic_mask = 0b101;
    patient.add(&t);
    assert_eq!(patient.summary().cog_z_max_error_m, 0.0);
    assert_eq!(patient.summary().automatic_tasks, [true, false, true]);
    assert!(r.completed);
    assert_relative_eq!(r.cog_z_max_error_m, 0.05, epsilon = 1e-12);
    assert_relative_eq!(r.cog_z_max_error_after_settle_m, 0.01, epsilon = 1e-12);
    assert!(!r.zmp_inside_polygon);
    assert_relative_eq!(r.time_outside_polygon_s, 12.0 / 120.0, epsilon = 1e-9);
    assert_relative_eq!(r.zmp_max_x_m, 0.2);
}

#[test]
fn the_inhibitor_stops_the_patient_when_the_zmp_reaches_the_toe() {
    // Same coordination set-up, patient hip at 0.3 rad/s: with the ZMP in the middle of the
    // foot the trunk follows the patient; at the toe the patient's motion is inhibited.
    let q = [0.05, -0.3, 0.2];
    let trunk_rate = |zmp: f64| {
        let mut cfg = matched(q);
        cfg.lambda = 0.0;
        cfg.sigma_floor = 0.0;
        cfg.beta = 1.0;
        cfg.automatic_tasks = [true, true, false];
        cfg.patient_joints = [false, false, true];
        let mut c = Cartesian::new(&cfg).unwrap();
        let i = intent(1, 9 * MS, [0.0, 0.0, 0.3]);
        let out = c.step(
            &Inputs {
                body: Some(&body(1, 10 * MS, q, [0.0; 3], zmp)),
                intent: Some(&i),
            },
            MonoTime(10 * MS),
        );
        let task = out.task.unwrap();
        let v = out.reference.unwrap().velocity_radps;
        (v[0] + v[1] + v[2], task.inhibition)
    };
    let (free, s_free) = trunk_rate(0.05);
    assert_eq!(s_free, 0.0);
    assert_relative_eq!(free, 0.3, epsilon = 1e-6);
    let (stopped, s_stop) = trunk_rate(0.16);
    assert_eq!(s_stop, 1.0);
    assert!(stopped.abs() < 1e-6, "{stopped}");
}

#[test]
fn choi_conditions_and_infeasible_references_are_checked() {
    // ω_n = √(9.81/0.8) = 3.502 at the lowest COG of stand-to-sit: kp1 must exceed it.
    let mut c = Config::default();
    c.gains.kp1 = 3.4;
    let e = c.validate().unwrap_err();
    assert_eq!(e.field, "gains.kp1");
    assert!(e.expected.contains("3.502"), "{e}");
    // ω_n = √(9.81/0.907) = 3.289 at the highest: kz1 must stay below it.
    let mut c = Config::default();
    c.gains.kz1 = 3.3;
    let e = c.validate().unwrap_err();
    assert_eq!(e.field, "gains.kz1");
    assert!(e.expected.contains("3.289"), "{e}");
    // A2's COG_x transition: the reference ZMP itself leaves the polygon (digest 003 §6.4).
    let mut c = Config::default();
    c.gains.kp1 = 8.0;
    c.exercise.cog_x = Transition::arctan(0.0, 0.15, 3.0, 12.0);
    let stage = Cartesian::new(&c).unwrap();
    let f = stage.feasibility();
    assert!(!f.feasible());
    assert!(f.zmp_max_m > 0.15 && f.zmp_min_m < -0.05, "{f:?}");
    c.refuse_infeasible = true;
    assert_eq!(Cartesian::new(&c).err().unwrap().field, "exercise");
    // A 0.12 m arctan move still leaves (0.8 × 0.143 m of deviation); as a minimum-jerk over
    // 3–12 s it asks for at most 0.12·5.77/81·0.907/9.81 m ≈ 0.8 mm.
    c.exercise.cog_x.to = 0.12;
    assert!(Cartesian::new(&c).is_err());
    c.exercise.cog_x.shape = TransitionShape::Smooth;
    let stage = Cartesian::new(&c).unwrap();
    assert!(stage.feasibility().feasible(), "{}", stage.feasibility());
    // A step is unbounded.
    c.refuse_infeasible = false;
    c.exercise.cog_x.shape = TransitionShape::Step;
    assert!(Cartesian::new(&c).unwrap().feasibility().impulsive);
}

#[test]
fn references_above_the_reachable_cog_are_flagged_only_when_they_are_the_whole_pose() {
    // A1's references (digest 003 §6.2 in this model's frame): trunk 0 → 60° and COG_z
    // 0.907 → 0.8 m with COG_x at 0. With the trunk at 60° the straight-legged body holds its
    // COG at most at (c₀ + √((b₁+b₂)² − (b₃ sin 60°)²) + b₃ cos 60°)/M = 0.735 m; the worst
    // sample is at the end, where the arctan trunk is still at 59.6° (0.737 m).
    let mut c = Config::default();
    c.gains.kp1 = 12.0;
    c.gains.kz1 = 0.5;
    c.exercise.trunk = Transition::arctan(0.0, 60f64.to_radians(), 6.0, 13.0);
    let stage = Cartesian::new(&c).unwrap();
    let f = stage.feasibility();
    assert!(!f.feasible(), "{f}");
    assert!(
        f.first_exit_s.is_none(),
        "the ZMP reference itself stays inside: {f:?}"
    );
    let u = f.reach.unwrap();
    assert!((u.highest_m.unwrap() - 0.737).abs() < 0.003, "{u:?}");
    assert!(
        u.asked_m > 0.8 && u.first_s > 9.0 && u.first_s < 10.0,
        "{u:?}"
    );
    assert!(f.to_string().contains("at most 0.73"), "{f}");
    c.refuse_infeasible = true;
    let e = Cartesian::new(&c).err().unwrap();
    assert_eq!(e.field, "exercise");
    assert!(e.to_string().contains("out of reach"), "{e}");
    // The trunk given up to the patient: its reference is no longer asked for.
    c.refuse_infeasible = false;
    c.automatic_tasks = [true, true, false];
    c.patient_joints = [false, false, true];
    c.beta = 1.0;
    assert!(Cartesian::new(&c).unwrap().feasibility().reach.is_none());
    // Stand-to-sit (trunk upright) is within reach all the way down.
    assert!(
        Cartesian::new(&Config::default())
            .unwrap()
            .feasibility()
            .feasible()
    );
}

#[test]
fn therapist_settings_apply_whole_or_not_at_all() {
    let q = [0.0; 3];
    let m = SagittalModel::new(SagittalParams::thesis());
    let zmp = m.cog(&Vector3::from(q)).x;
    let mut c = Cartesian::new(&Config::default()).unwrap();
    c.step(
        &Inputs {
            body: Some(&body(1, 10 * MS, q, [0.0; 3], zmp)),
            intent: None,
        },
        MonoTime(10 * MS),
    );
    let before = c.config().clone();
    // β outside [0, 1]: refused, nothing changes.
    let e = c
        .apply_setting(&encode_setting(Some(1.5), None, None, 1, 10 * MS))
        .unwrap_err();
    assert_eq!(e.refusal, exo_types::setting::Refusal::BetaOutOfRange);
    assert_eq!(c.config(), &before);
    // β with roles that leave COG_z to nobody: refused whole (β is not applied either).
    let e = c
        .apply_setting(&encode_setting(
            Some(0.5),
            Some(([true, false, true], [false, false, true])),
            None,
            2,
            10 * MS,
        ))
        .unwrap_err();
    assert_eq!(e.refusal, exo_types::setting::Refusal::InconsistentRoles);
    assert_eq!(c.config(), &before);
    // A consistent one applies and is echoed.
    c.apply_setting(&encode_setting(
        Some(0.5),
        Some(([true, true, false], [false, false, true])),
        None,
        3,
        10 * MS,
    ))
    .unwrap();
    assert_eq!(c.config().beta, 0.5);
    assert_eq!(c.config().patient_joints, [false, false, true]);
    let out = c.step(
        &Inputs {
            body: Some(&body(2, 20 * MS, q, [0.0; 3], zmp)),
            intent: None,
        },
        MonoTime(20 * MS),
    );
    let t = out.task.unwrap();
    assert_eq!((t.settings_seq, t.beta, t.patient_mask), (3, 0.5, 0b100));
    assert_eq!(t.settings_refused_seq, 0);
    // An exercise that starts sitting while the patient stands: refused, and echoed.
    let mut sit = Exercise::stand_to_sit();
    sit.cog_z = Transition::constant(0.8);
    let g = before.gains;
    let e = c
        .apply_setting(&encode_setting(
            None,
            None,
            Some((&sit, &g, 0.2)),
            4,
            20 * MS,
        ))
        .unwrap_err();
    assert_eq!(e.refusal, exo_types::setting::Refusal::FarFromPosture);
    assert!(e.to_string().contains("COG_z starts at 0.800"), "{e}");
    let out = c.step(
        &Inputs {
            body: Some(&body(3, 30 * MS, q, [0.0; 3], zmp)),
            intent: None,
        },
        MonoTime(30 * MS),
    );
    let t = out.task.unwrap();
    assert_eq!((t.settings_refused_seq, t.settings_refusal), (4, 5));
    // A reachable exercise restarts the exercise clock.
    let ex = Exercise::stand_to_sit();
    c.apply_setting(&encode_setting(
        None,
        None,
        Some((&ex, &g, 0.2)),
        5,
        30 * MS,
    ))
    .unwrap();
    let out = c.step(
        &Inputs {
            body: Some(&body(4, 40 * MS, q, [0.0; 3], zmp)),
            intent: None,
        },
        MonoTime(40 * MS),
    );
    assert_eq!(out.task.unwrap().exercise_time_s, 0.0);
    // A stand-to-sit-to-stand exercise (return legs) travels whole and applies.
    let mut cycle = Exercise::stand_to_sit();
    cycle.cog_z = Transition {
        back_start_s: Some(7.0),
        back_end_s: Some(10.0),
        ..Transition::arctan(0.907, 0.75, 1.0, 4.0)
    };
    c.apply_setting(&encode_setting(
        None,
        None,
        Some((&cycle, &g, 0.2)),
        6,
        40 * MS,
    ))
    .unwrap();
    assert_eq!(c.config().exercise, cycle);
    // A return leg that overlaps the first: refused as an invalid exercise.
    cycle.cog_z.back_start_s = Some(3.0);
    let e = c
        .apply_setting(&encode_setting(
            None,
            None,
            Some((&cycle, &g, 0.2)),
            7,
            40 * MS,
        ))
        .unwrap_err();
    assert_eq!(e.refusal, exo_types::setting::Refusal::InvalidExercise);
    assert!(e.to_string().contains("back_start_s"), "{e}");
    // Half a return window is an error too.
    let mut half = Config::default();
    half.exercise.cog_z.back_start_s = Some(7.0);
    assert_eq!(half.validate().unwrap_err().field, "exercise.cog_z");
}
