//! `exo run --profile upper-limb`: the upper-limb tracking chain as three processes.
//!
//! - **plant**: the arm performs `[plant.arm.motion]`; the emulated FASTRAK answers the driver's
//!   commands and writes its records to a pseudo-terminal (linked in the domain folder) at the
//!   device's rate and line speed; the true angles of every record go to `sim/arm_truth`.
//! - **acquisition**: the FASTRAK driver opens that pseudo-terminal like a serial port, sends
//!   the start-up sequence and publishes a tracker frame per record.
//! - **fusion**: the arm tracker with the calibration publishes the five joint angles.
//!
//! The supervisor compares every estimate with the truth of its newest record's sample and
//! reports the tracker rate, the joint-angle errors and the latencies. Without `--calibration`
//! it first calibrates (curve fitting) on a simulated protocol of the same phantom, so the run
//! shows the whole path: calibration, driver, tracking.

use super::run::{StageSlot, Supervisor, describe, process_summary};
use crate::cli::{Cli, Format, RunArgs};
use crate::summary::{Latency, ProcessSummary};
use anyhow::Context;
use exo_chain::config::ExoConfig;
use exo_fusion::arm::CalibrationFile;
use exo_models::kinematics::arm_calibration::{self, CalibrationRecording, FitOptions};
use exo_plot::{Figure, PALETTE, Panel, Series};
use exo_runtime::clock;
use exo_runtime::domain::Domain;
use exo_runtime::process::exit;
use exo_runtime::signals;
use exo_runtime::topic::{Qos, SubscriberPort};
use exo_types::{
    ArmState, LinkState, MonoTime, ProcessStatus, Stage, TrackerFrame, arm_status, topics,
};
use serde::Serialize;
use std::collections::VecDeque;
use std::io::Write;

/// In stop order: the outer loop first, the joint loop and the plant last.
const STAGES: [Stage; 5] = [
    Stage::Cartesian,
    Stage::Fusion,
    Stage::Acquisition,
    Stage::Joint,
    Stage::Plant,
];

/// Per-joint error against the simulated truth.
#[derive(Clone, Debug, Serialize)]
pub struct JointError {
    /// Joint name.
    pub joint: String,
    /// RMS error, degrees.
    pub rms_deg: f64,
    /// Largest error, degrees.
    pub max_deg: f64,
}

/// The upper-limb run's summary.
#[derive(Clone, Debug, Serialize)]
pub struct ArmRunSummary {
    /// The domain.
    pub domain: String,
    /// Run time from the chain being up, s.
    pub run_s: f64,
    /// Why it stopped.
    pub stop_reason: String,
    /// Exit status.
    pub exit_code: u8,
    /// The calibration used.
    pub calibration: String,
    /// Tracker records received per second, all stations (the FASTRAK's 120 Hz).
    pub tracker_rate_hz: f64,
    /// Records per second per station.
    pub station_rate_hz: Vec<(u8, f64)>,
    /// Arm estimates per second.
    pub arm_rate_hz: f64,
    /// Estimates compared with the truth.
    pub compared: usize,
    /// Estimates flagged stale.
    pub stale: u64,
    /// Estimates flagged shoulder-singular.
    pub singular: u64,
    /// Link-down frames seen.
    pub link_down_frames: u64,
    /// Error against the simulated truth, per joint.
    pub errors: Vec<JointError>,
    /// Latencies.
    pub latency: Vec<Latency>,
    /// The processes.
    pub processes: Vec<ProcessSummary>,
    /// Faults (a stage that ended on its own), and whether it was restarted.
    pub faults: Vec<String>,
    /// Stages restarted.
    pub restarts: u32,
    /// The reaching exercise (digest 001): the 7-DoF arm driven by cartesian and joint.
    pub reach: ReachSummary,
}

/// The reaching exercise as the supervisor saw it: the simulated arm against its references.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ReachSummary {
    /// References compared (outside the second after a plant restart).
    pub compared: usize,
    /// Largest wrist distance from the reference's hand pose, m.
    pub hand_error_max_m: f64,
    /// RMS wrist distance, m.
    pub hand_error_rms_m: f64,
    /// The arm's swivel against the reference's (the human-like choice), RMS, degrees.
    pub swivel_rms_deg: f64,
    /// Largest swivel difference, degrees.
    pub swivel_max_deg: f64,
    /// The reference's swivel angle over the run, degrees (min, max).
    pub swivel_range_deg: [f64; 2],
    /// References flagged holding (a refused pose on the way).
    pub holding: u64,
    /// Joint states with the drives off after they were first on.
    pub drive_off_states: u64,
    /// Largest applied torque, N·m.
    pub peak_torque_nm: f64,
}

impl ArmRunSummary {
    fn print(&self) {
        println!(
            "exo run --profile upper-limb: domain {}, {:.1} s, stopped: {}",
            self.domain, self.run_s, self.stop_reason
        );
        println!("calibration: {}", self.calibration);
        let st: Vec<String> = self
            .station_rate_hz
            .iter()
            .map(|(s, r)| format!("station {s} {r:.1} Hz"))
            .collect();
        println!(
            "tracker: {:.1} records/s ({}); arm angles {:.1} Hz; {} stale, {} shoulder-singular, {} link-down frames",
            self.tracker_rate_hz,
            st.join(", "),
            self.arm_rate_hz,
            self.stale,
            self.singular,
            self.link_down_frames
        );
        println!(
            "joint-angle error against the simulated truth ({} estimates):",
            self.compared
        );
        println!("{:<34} {:>8} {:>8}", "joint", "RMS °", "max °");
        for e in &self.errors {
            println!("{:<34} {:>8.3} {:>8.3}", e.joint, e.rms_deg, e.max_deg);
        }
        for l in &self.latency {
            println!(
                "latency {}: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; {:.2} % within {:.0} µs ({} samples)",
                l.hop,
                l.p50_us,
                l.p99_us,
                l.max_us,
                l.within_budget_percent,
                l.budget_us,
                l.samples
            );
        }
        println!(
            "{:<12} {:>8} {:>9} {:>9} {:>6} {:>7} {:>6} {:>7} {:>9}",
            "process",
            "cycles",
            "rate Hz",
            "nominal",
            "late",
            "misses",
            "stale",
            "reject",
            "max µs"
        );
        for p in &self.processes {
            println!(
                "{:<12} {:>8} {:>9.2} {:>9.1} {:>6} {:>7} {:>6} {:>7} {:>9.0}",
                p.stage,
                p.cycles,
                p.rate_hz,
                p.nominal_hz,
                p.late_wakeups,
                p.deadline_misses,
                p.stale_inputs,
                p.rejections.values().sum::<u64>(),
                p.max_work_us
            );
        }
        let r = &self.reach;
        println!(
            "reaching (7-DoF arm): wrist error max {:.2} mm, RMS {:.2} mm over {} references; swivel against the human-like choice RMS {:.2}°, max {:.2}° (φ {:.1}° … {:.1}°); {} holding; {} states with the drives off; peak torque {:.1} N·m",
            r.hand_error_max_m * 1e3,
            r.hand_error_rms_m * 1e3,
            r.compared,
            r.swivel_rms_deg,
            r.swivel_max_deg,
            r.swivel_range_deg[0],
            r.swivel_range_deg[1],
            r.holding,
            r.drive_off_states,
            r.peak_torque_nm
        );
        for f in &self.faults {
            println!("fault: {f}");
        }
    }
}

const JOINT_NAMES: [&str; 5] = [
    "theta1 rotation about the vertical",
    "theta2 ab/adduction",
    "theta3 upper-arm rotation",
    "theta4 elbow flexion",
    "theta5 forearm prono-supination",
];

/// Runs the upper-limb chain; returns the exit status.
pub fn run(cli: &Cli, args: &RunArgs) -> anyhow::Result<u8> {
    if args.model.is_some() {
        eprintln!("error: --model is for the lower-limb chain (the synergy stage)");
        return Ok(exit::CONFIG);
    }
    let loaded = match &args.scenario {
        Some(name) => exo_chain::scenario::text(name).and_then(|(o, t)| ExoConfig::parse(&t, &o)),
        None => ExoConfig::load(cli.config.as_deref()),
    };
    let mut cfg = match loaded {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e:#}");
            return Ok(exit::CONFIG);
        }
    };
    let duration = args.duration.unwrap_or(10.0);
    if !(duration.is_finite() && duration > 0.0) {
        eprintln!("error: --duration {duration} (must be > 0 seconds)");
        return Ok(exit::CONFIG);
    }
    signals::install();
    let domain_name = cli
        .domain
        .clone()
        .unwrap_or_else(|| format!("arm{}", std::process::id()));
    let domain = Domain::new(&domain_name)?;
    domain.remove_leftovers();
    std::fs::create_dir_all(domain.root()).context("cannot create the domain folder")?;

    // The calibration fusion loads.
    let (cal_path, cal_text) = match &args.calibration {
        Some(p) => match CalibrationFile::load(p) {
            Ok(f) => (
                std::fs::canonicalize(p).unwrap_or_else(|_| p.clone()),
                format!("{} ({}, from {})", p.display(), f.method, f.source),
            ),
            Err(e) => {
                eprintln!("error: --calibration: {e}");
                return Ok(exit::CONFIG);
            }
        },
        None => {
            let truth = cfg.plant.arm.truth();
            let seed = cfg.plant.arm.fastrak.seed.wrapping_add(1);
            let records = exo_plant::arm::simulate_protocol(
                &truth,
                &cfg.plant.arm.noise,
                cfg.plant.arm.fastrak.rate_hz,
                seed,
            );
            let (rec, _) = CalibrationRecording::pair(
                records
                    .iter()
                    .map(|r| (r.t_s, r.movement, r.station, r.pose)),
                1,
                2,
                0.025,
            );
            let fit = match arm_calibration::calibrate_fit(&rec, &FitOptions::default()) {
                Ok(f) => f,
                Err(e) => {
                    eprintln!("error: the pre-run calibration failed: {e}");
                    return Ok(exit::CONFIG);
                }
            };
            println!("calibration of a simulated protocol of the phantom (curve fitting):");
            let mut table = String::new();
            let (wl, wa) =
                exo_tools::arm::calibration_table(&mut table, &fit.calibration, Some(&truth));
            print!("{table}");
            println!("largest difference: lengths {wl:.2} %, angles {wa:.2} %\n");
            let p = domain.root().join("calibration.json");
            let file = CalibrationFile {
                method: "fit".into(),
                source: format!("simulated protocol, seed {seed}"),
                calibration: fit.calibration,
                residuals_m: fit
                    .steps
                    .iter()
                    .map(|s| (s.step.to_string(), s.rms_m))
                    .collect(),
            };
            std::fs::write(&p, file.to_text())
                .with_context(|| format!("{}: cannot write", p.display()))?;
            (
                p,
                format!(
                    "curve fitting of a simulated protocol (lengths within {wl:.2} %, angles {wa:.2} %)"
                ),
            )
        }
    };
    // The reaching chain: checked before anything starts; the arm starts at its first pose.
    let arm7 = exo_models::kinematics::arm7::Arm7::default();
    let q0 = match exo_cartesian::arm::ArmTask::new(arm7, &cfg.cartesian.arm) {
        Ok(mut t) => t.step(0.0, 0.0).angle_rad,
        Err(e) => {
            eprintln!("error: cartesian.arm: {e}");
            return Ok(exit::CONFIG);
        }
    };
    cfg.plant.arm.exo7.initial_rad = q0;
    cfg.runtime.profile = exo_types::topology::Profile::UpperLimb;
    if cfg.acquisition.fastrak.port.is_empty() {
        cfg.acquisition.fastrak.port = cfg.plant.arm.fastrak.link.clone();
    }
    cfg.fusion.arm.calibration = cal_path.display().to_string();
    let config_path = domain.root().join("upper_limb.toml");
    std::fs::write(&config_path, cfg.to_toml()?).context("cannot write the run's configuration")?;
    eprintln!(
        "exo run: domain {domain_name}, upper-limb profile, configuration {}",
        config_path.display()
    );

    let node = domain.node("exo-supervisor")?;
    let status_subs: Vec<SubscriberPort<ProcessStatus>> = STAGES
        .iter()
        .map(|st| SubscriberPort::new(&node, &topics::status(*st), Qos::Queue(32)))
        .collect::<Result<_, _>>()?;
    let arms = SubscriberPort::<ArmState>::new(&node, topics::ARM, Qos::Queue(256))?;
    let truths = SubscriberPort::<ArmState>::new(&node, topics::ARM_TRUTH, Qos::Queue(256))?;
    let frames = SubscriberPort::<TrackerFrame>::new(&node, topics::TRACKER, Qos::Queue(256))?;
    let joint_states =
        SubscriberPort::<exo_types::JointState>::new(&node, topics::JOINT_STATE, Qos::Queue(512))?;
    let references = SubscriberPort::<exo_types::JointReference>::new(
        &node,
        topics::JOINT_REFERENCE,
        Qos::Queue(64),
    )?;
    let mut sup = Supervisor {
        exe: std::env::current_exe().context("cannot locate the exo executable")?,
        domain: domain_name.clone(),
        config: Some(config_path),
        verbose: cli.verbose,
        slots: STAGES.iter().map(|s| StageSlot::new(*s)).collect(),
        faults: Vec::new(),
        t0: clock::now(),
    };
    for i in 0..sup.slots.len() {
        sup.spawn(i, clock::now())?;
    }

    let mut truth: VecDeque<ArmState> = VecDeque::with_capacity(1024);
    let mut states: VecDeque<(u64, [f64; 7])> = VecDeque::with_capacity(2048);
    let mut reach = ReachSummary {
        swivel_range_deg: [f64::INFINITY, f64::NEG_INFINITY],
        ..ReachSummary::default()
    };
    let (mut reach_sq, mut swivel_sq, mut swivel_n) = (0.0, 0.0, 0usize);
    let mut drives_seen_on = false;
    let mut settle_until = MonoTime(0);
    let mut plant_restart = MonoTime(0);
    let side = cfg.cartesian.arm.side;
    let mut sq = [0.0; 5];
    let mut max = [0.0f64; 5];
    let mut compared = 0usize;
    let (mut stale, mut singular, mut downs) = (0u64, 0u64, 0u64);
    let mut arm_times: Vec<u64> = Vec::new();
    let mut up_frames: Vec<(u8, u64)> = Vec::new();
    let mut record_to_angles = crate::bench::new_histogram();
    let mut sample_to_angles = crate::bench::new_histogram();
    let mut rows: Vec<(f64, [f64; 5], [f64; 5], u8)> = Vec::new();
    let mut chain_up: Option<MonoTime> = None;
    let startup = clock::now().plus_secs(10.0);
    let mut faults = Vec::new();
    let mut restarts = 0u32;
    let stop_reason;
    let mut failed = false;
    let mut next = clock::now();
    loop {
        next = MonoTime(next.0 + 20_000_000);
        clock::sleep_until(next);
        let now = clock::now();
        if signals::requested() {
            stop_reason = "interrupted (Ctrl-C or SIGTERM)".into();
            break;
        }
        for (i, sub) in status_subs.iter().enumerate() {
            sub.drain(|s| {
                let slot = &mut sup.slots[i];
                slot.status.insert(s.pid, *s);
                if slot.running.as_ref().is_some_and(|r| r.pid == s.pid) {
                    slot.status_seen_at = Some(now);
                }
            });
        }
        // A stage that ends on its own is restarted (up to runtime.max_restarts): the driver
        // reopens the emulator's new pseudo-terminal, fusion goes on from the next records.
        for i in 0..sup.slots.len() {
            let slot = &mut sup.slots[i];
            if let Some(r) = slot.running.as_mut()
                && let Ok(Some(st)) = r.child.try_wait()
            {
                let what = format!(
                    "{} (pid {}) {} at {:.2} s",
                    slot.stage.lower(),
                    r.pid,
                    describe(st),
                    now.secs_since(sup.t0)
                );
                eprintln!("exo run: {what}");
                slot.running = None;
                if restarts < cfg.runtime.max_restarts {
                    restarts += 1;
                    // A restarted plant's arm starts over from its first pose: nothing is
                    // compared until it is back and has had a second to settle (from its first
                    // joint state); another stage: a second from now.
                    settle_until = if slot.stage == Stage::Plant {
                        plant_restart = now;
                        MonoTime(u64::MAX)
                    } else {
                        now.plus_secs(1.0)
                    };
                    faults.push(format!("{what}; restarted"));
                    sup.spawn(i, now)?;
                } else {
                    faults.push(what);
                    failed = true;
                }
            }
        }
        if failed {
            stop_reason = format!("a stage ended: {}", faults.join("; "));
            break;
        }
        truths.drain(|m| {
            if truth.len() == truth.capacity() {
                truth.pop_front();
            }
            truth.push_back(*m);
        });
        let counting = chain_up.is_some();
        frames.drain(|f| {
            if !counting {
                return;
            }
            if f.link == LinkState::Up as u8 {
                let slot = usize::from(f.newest).min(3);
                up_frames.push((f.station_id[slot], f.header.origin_ns));
            } else {
                downs += 1;
            }
        });
        arms.drain(|a| {
            if !counting {
                return;
            }
            arm_times.push(a.header.publish_ns);
            if a.status & arm_status::STALE != 0 {
                stale += 1;
                return;
            }
            if a.status & arm_status::SHOULDER_SINGULAR != 0 {
                singular += 1;
            }
            let _ = record_to_angles.record(a.header.publish_ns.saturating_sub(a.header.origin_ns));
            // The truth of the newest record's sample: the last sample before it arrived.
            let k = truth.partition_point(|t| t.header.origin_ns <= a.header.origin_ns);
            let Some(t) = k.checked_sub(1).and_then(|k| truth.get(k)) else {
                return;
            };
            let _ = sample_to_angles.record(a.header.publish_ns.saturating_sub(t.header.origin_ns));
            let mut est = [0.0; 5];
            let mut tru = [0.0; 5];
            for j in 0..5 {
                est[j] = a.angle_rad[j];
                tru[j] = t.angle_rad[j];
                let e = exo_models::kinematics::arm::wrap(est[j] - tru[j]);
                sq[j] += e * e;
                max[j] = max[j].max(e.abs());
            }
            compared += 1;
            rows.push((
                MonoTime(a.header.origin_ns).secs_since(sup.t0),
                est,
                tru,
                a.status,
            ));
        });
        joint_states.drain(|j| {
            if usize::from(j.count) != 7 {
                return;
            }
            if settle_until == MonoTime(u64::MAX) && j.header.origin_ns > plant_restart.0 {
                settle_until = now.plus_secs(1.0);
            }
            if j.drive_flags & exo_types::drive::ENABLED != 0 {
                drives_seen_on = true;
            } else if counting && drives_seen_on {
                reach.drive_off_states += 1;
            }
            if counting {
                reach.peak_torque_nm = j.torque_nm[..7]
                    .iter()
                    .fold(reach.peak_torque_nm, |m, t| m.max(t.abs()));
            }
            if states.len() == states.capacity() {
                states.pop_front();
            }
            states.push_back((j.header.origin_ns, std::array::from_fn(|i| j.angle_rad[i])));
        });
        references.drain(|r| {
            if !counting || usize::from(r.count) != 7 || now < settle_until {
                return;
            }
            if r.header.has(exo_types::flags::DEGRADED) {
                reach.holding += 1;
                return;
            }
            // The arm's state at the reference's instant (the newest sample not after it).
            let k = states.partition_point(|(t, _)| *t <= r.header.origin_ns);
            let Some((_, q)) = k.checked_sub(1).and_then(|k| states.get(k)) else {
                return;
            };
            let qr: [f64; 7] = std::array::from_fn(|i| r.angle_rad[i]);
            let (wa, _) = exo_cartesian::arm::hand_of(&arm7, side, q);
            let (wr, _) = exo_cartesian::arm::hand_of(&arm7, side, &qr);
            let e = (wa - wr).norm();
            reach.compared += 1;
            reach_sq += e * e;
            reach.hand_error_max_m = reach.hand_error_max_m.max(e);
            if let (Some(pa), Some(pr)) = (
                exo_cartesian::arm::swivel_of(&arm7, side, q),
                exo_cartesian::arm::swivel_of(&arm7, side, &qr),
            ) {
                let d = exo_models::kinematics::arm::wrap(pa - pr)
                    .abs()
                    .to_degrees();
                swivel_sq += d * d;
                swivel_n += 1;
                reach.swivel_max_deg = reach.swivel_max_deg.max(d);
                let pd = pr.to_degrees();
                reach.swivel_range_deg = [
                    reach.swivel_range_deg[0].min(pd),
                    reach.swivel_range_deg[1].max(pd),
                ];
            }
        });
        match chain_up {
            None => {
                if sup.slots.iter().all(|s| s.status_seen_at.is_some()) && !arm_times.is_empty()
                    || (sup.slots.iter().all(|s| s.status_seen_at.is_some())
                        && now.secs_since(sup.t0) > 1.0)
                {
                    chain_up = Some(now);
                    sup.t0 = now;
                } else if now > startup {
                    stop_reason = "the chain did not come up within 10 s".into();
                    failed = true;
                    break;
                }
            }
            Some(up) if now.secs_since(up) >= duration => {
                stop_reason = format!("--duration {duration} s reached");
                break;
            }
            _ => {}
        }
    }
    let run_s = chain_up.map_or(0.0, |up| clock::now().secs_since(up));
    sup.stop_and_collect(&STAGES, &status_subs);
    let processes: Vec<ProcessSummary> =
        sup.slots.iter().map(|s| process_summary(&cfg, s)).collect();
    drop((status_subs, arms, truths, frames, joint_states, references));
    if reach.compared > 0 {
        reach.hand_error_rms_m = (reach_sq / reach.compared as f64).sqrt();
    }
    if swivel_n > 0 {
        reach.swivel_rms_deg = (swivel_sq / swivel_n as f64).sqrt();
    } else {
        reach.swivel_range_deg = [f64::NAN; 2];
    }
    drop(node);
    domain.remove_leftovers();

    let rate = |times: &[u64]| -> f64 {
        match (times.first(), times.last()) {
            (Some(a), Some(b)) if b > a => (times.len() - 1) as f64 / ((b - a) as f64 * 1e-9),
            _ => 0.0,
        }
    };
    let mut all: Vec<u64> = up_frames.iter().map(|(_, t)| *t).collect();
    all.sort_unstable();
    let mut station_rate_hz = Vec::new();
    for st in 1..=4u8 {
        let t: Vec<u64> = up_frames
            .iter()
            .filter(|(s, _)| *s == st)
            .map(|(_, t)| *t)
            .collect();
        if !t.is_empty() {
            station_rate_hz.push((st, rate(&t)));
        }
    }
    let errors = (0..5)
        .map(|j| JointError {
            joint: JOINT_NAMES[j].into(),
            rms_deg: if compared > 0 {
                (sq[j] / compared as f64).sqrt().to_degrees()
            } else {
                f64::NAN
            },
            max_deg: max[j].to_degrees(),
        })
        .collect();
    let period_us = 1e6 / cfg.plant.arm.fastrak.rate_hz;
    let summary = ArmRunSummary {
        domain: domain_name,
        run_s,
        stop_reason,
        exit_code: if failed { exit::STAGE_FAILED } else { exit::OK },
        calibration: cal_text,
        tracker_rate_hz: rate(&all),
        station_rate_hz,
        arm_rate_hz: rate(&arm_times),
        compared,
        stale,
        singular,
        link_down_frames: downs,
        errors,
        latency: vec![
            Latency::from_histogram("record arrival -> arm angles", &record_to_angles, period_us),
            Latency::from_histogram(
                "sensor sample -> arm angles (device latency and line included)",
                &sample_to_angles,
                period_us,
            ),
        ],
        processes,
        faults,
        restarts,
        reach,
    };
    match args.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&summary)?),
        Format::Table => summary.print(),
    }
    if let Some(dir) = &args.report {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
        std::fs::write(
            dir.join("summary.json"),
            serde_json::to_string_pretty(&summary)?,
        )?;
        std::fs::write(dir.join("config.toml"), cfg.to_toml()?)?;
        let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join("angles.csv"))?);
        writeln!(
            w,
            "time_s,theta1_rad,theta2_rad,theta3_rad,theta4_rad,theta5_rad,true1_rad,true2_rad,true3_rad,true4_rad,true5_rad,singular"
        )?;
        for (t, e, q, st) in &rows {
            writeln!(
                w,
                "{t:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{}",
                e[0],
                e[1],
                e[2],
                e[3],
                e[4],
                q[0],
                q[1],
                q[2],
                q[3],
                q[4],
                u8::from(st & arm_status::SHOULDER_SINGULAR != 0)
            )?;
        }
        w.flush()?;
        let panels = (0..5)
            .map(|j| Panel {
                title: format!("{} [DEG]", JOINT_NAMES[j].to_uppercase()),
                series: vec![
                    Series {
                        label: "TRACKED".into(),
                        points: rows.iter().map(|r| (r.0, r.1[j].to_degrees())).collect(),
                        color: PALETTE[0],
                        dashed: false,
                    },
                    Series {
                        label: "TRUTH".into(),
                        points: rows.iter().map(|r| (r.0, r.2[j].to_degrees())).collect(),
                        color: PALETTE[1],
                        dashed: true,
                    },
                ],
                guides: vec![],
            })
            .collect();
        Figure {
            panels,
            x_label: "TIME [S]".into(),
        }
        .save(&dir.join("angles.png"))?;
    }
    Ok(summary.exit_code)
}
