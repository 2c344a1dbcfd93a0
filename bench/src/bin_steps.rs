//! Per-cycle cost of the two controller steps, as hdrhistogram percentiles.
//!
//! How to run: `cargo run --release -p exo-bench` (prints one table; takes a few seconds).
//! The joint step runs at 1 kHz against a 1 ms budget, the cartesian step at 120 Hz against
//! 8.33 ms; both are timed on synthetic but valid inputs that keep them in tracking mode.
#![allow(clippy::disallowed_methods)] // a benchmark reads the clock

use exo_body::sagittal::{SagittalModel, SagittalParams};
use exo_cartesian::{Cartesian, Config as CartesianConfig};
use exo_joint::{Config as JointConfig, JointStage};
use exo_types::{BodyState, Header, JointReference, JointState, MonoTime, Stage};
use hdrhistogram::Histogram;
use std::time::Instant;

fn report(name: &str, h: &Histogram<u64>, budget_ns: f64) {
    println!(
        "{name:<16} {:>8} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>10.4}",
        h.len(),
        h.value_at_quantile(0.5) as f64 / 1e3,
        h.value_at_quantile(0.99) as f64 / 1e3,
        h.value_at_quantile(0.999) as f64 / 1e3,
        h.max() as f64 / 1e3,
        h.max() as f64 / budget_ns * 100.0,
    );
}

fn main() {
    let mut joint = JointStage::new(&JointConfig::default()).expect("default joint config");
    let mut s = JointState::zeroed();
    s.count = 3;
    let mut r = JointReference::zeroed();
    r.count = 3;
    let mut h = Histogram::<u64>::new_with_bounds(1, 10_000_000, 3).expect("histogram bounds");
    for k in 0..200_000u64 {
        let t = 1_000_000_000 + k * 1_000_000;
        s.header = Header::new(Stage::Plant, k + 1, t);
        s.angle_rad[..3].copy_from_slice(&[0.1, -0.4, 0.3]);
        r.header = Header::new(Stage::Cartesian, k / 8 + 1, t);
        r.velocity_radps[..3].copy_from_slice(&[0.01 * ((k % 7) as f64), -0.02, 0.01]);
        let reference = (k % 8 == 0).then_some(&r);
        let inputs = exo_joint::Inputs {
            state: Some(&s),
            reference,
            control: None,
            stop: None,
        };
        let t0 = Instant::now();
        let out = joint.step(&inputs, MonoTime(t));
        let dt = t0.elapsed().as_nanos() as u64;
        std::hint::black_box(out);
        if k >= 2000 {
            let _ = h.record(dt.max(1));
        }
    }
    println!(
        "{:<16} {:>8} {:>9} {:>9} {:>9} {:>9} {:>10}",
        "step", "samples", "p50 µs", "p99 µs", "p99.9 µs", "max µs", "max/budget %"
    );
    report("joint (1 kHz)", &h, 1e6);

    let mut cart = Cartesian::new(&CartesianConfig::default()).expect("default cartesian config");
    let model = SagittalModel::new(SagittalParams::thesis());
    let mut h = Histogram::<u64>::new_with_bounds(1, 10_000_000, 3).expect("histogram bounds");
    for k in 0..50_000u64 {
        let t = 1_000_000_000 + k * 8_333_333;
        let q = nalgebra::Vector3::new(0.1 + 1e-6 * (k % 100) as f64, -0.4, 0.3);
        let cog = model.cog(&q);
        let mut b = BodyState::zeroed();
        b.header = Header::new(Stage::Fusion, k + 1, t);
        b.count = 3;
        b.angle_rad[..3].copy_from_slice(q.as_slice());
        b.cog_m = [cog.x, 0.0, cog.y];
        b.trunk_pitch_rad = q.sum();
        let inputs = exo_cartesian::Inputs {
            body: Some(&b),
            intent: None,
        };
        let t0 = Instant::now();
        let out = cart.step(&inputs, MonoTime(t));
        let dt = t0.elapsed().as_nanos() as u64;
        std::hint::black_box(out);
        if k >= 500 {
            let _ = h.record(dt.max(1));
        }
    }
    report("cartesian (120 Hz)", &h, 8.333e6);
}
