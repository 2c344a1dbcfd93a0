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
    let mut c = Cartesian::new(&cfg).unwrap();
    let m = SagittalModel::new(SagittalParams::thesis());
    let zmp = m.cog(&Vector3::from(q)).x;
    let i = intent(1, 9 * MS, [0.0, 0.0, 0.3]);
    let out = c.step(
        &Inputs {
            body: Some(&body(1, 10 * MS, q, [0.0; 3], zmp)),
            intent: Some(&i),
        },
        MonoTime(10 * MS),
    );
    let v = Vector3::from_column_slice(&out.reference.unwrap().velocity_radps[..3]);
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
        s.add(&t);
    }
    let r = s.summary();
    assert!(r.completed);
    assert_relative_eq!(r.cog_z_max_error_m, 0.05, epsilon = 1e-12);
    assert_relative_eq!(r.cog_z_max_error_after_settle_m, 0.01, epsilon = 1e-12);
    assert!(!r.zmp_inside_polygon);
    assert_relative_eq!(r.time_outside_polygon_s, 12.0 / 120.0, epsilon = 1e-9);
    assert_relative_eq!(r.zmp_max_x_m, 0.2);
}
