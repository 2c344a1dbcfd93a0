//! The Madgwick filter against the `ahrs` package's per-sample updates (the 2010 paper's
//! equations) on seeded synthetic data (`tests/data/madgwick_reference.py`).
use exo_orientation::madgwick::Madgwick;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde_json::Value;

fn vec3(v: &Value) -> Vector3<f64> {
    let a: Vec<f64> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    Vector3::new(a[0], a[1], a[2])
}

fn quat(v: &Value) -> UnitQuaternion<f64> {
    let a: Vec<f64> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    UnitQuaternion::new_normalize(Quaternion::new(a[0], a[1], a[2], a[3]))
}

#[test]
fn imu_and_marg_updates_match_ahrs_sample_by_sample() {
    let d: Value = serde_json::from_str(include_str!("data/madgwick_reference.json")).unwrap();
    let dt = d["dt_s"].as_f64().unwrap();
    let gyr = d["gyro_radps"].as_array().unwrap();
    let acc = d["accel"].as_array().unwrap();
    let mag = d["mag"].as_array().unwrap();
    for case in d["cases"].as_array().unwrap() {
        let mode = case["mode"].as_str().unwrap();
        let gain = case["gain"].as_f64().unwrap();
        let mut f = Madgwick::new(gain, 0.0, 1.0).with_orientation(quat(&case["q0"]));
        let expected = case["quaternions"].as_array().unwrap();
        let mut worst: f64 = 0.0;
        for (k, want) in expected.iter().enumerate() {
            let i = k + 1;
            let (g, a) = (vec3(&gyr[i]), vec3(&acc[i]));
            if mode == "imu" {
                f.update_imu(&g, &a, dt);
            } else {
                f.update_marg(&g, &a, &vec3(&mag[i]), dt);
            }
            let w = quat(want);
            // Compare components (q and −q are the same rotation; both sides stay continuous).
            let diff = (f.orientation().coords - w.coords)
                .norm()
                .min((f.orientation().coords + w.coords).norm());
            worst = worst.max(diff);
        }
        assert!(
            worst < 1e-10,
            "{mode} β={gain}: worst component difference {worst:e}"
        );
    }
}
