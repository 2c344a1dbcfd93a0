//! `exo phantom`, `exo calibrate`, `exo track`, `exo fastrak record`: the upper-limb tools
//! (digest 000).

use crate::arm::{self, Tracked};
use crate::cli::{
    CalibrateArgs, CalibrationMethod, Cli, FastrakRecordArgs, IkChoice, PhantomArgs,
    PhantomProtocol, TrackArgs,
};
use anyhow::{Context, bail};
use exo_chain::config::ExoConfig;
use exo_fusion::arm::{CalibrationFile, IkMethod};
use exo_models::kinematics::arm_calibration::{
    self, Calibration, FitOptions, Movement, StepReport,
};
use exo_models::kinematics::fit::SphereResidual;
use exo_plot::{Figure, PALETTE, Panel, Series};
use exo_types::arm_status;
use std::io::Write;
use std::path::Path;

/// `exo phantom`.
pub fn phantom(cli: &Cli, a: &PhantomArgs) -> anyhow::Result<()> {
    let cfg = ExoConfig::load(cli.config.as_deref())?;
    let arm_cfg = &cfg.plant.arm;
    let truth = arm_cfg.truth();
    let rate = arm_cfg.fastrak.rate_hz;
    let records = match a.protocol {
        PhantomProtocol::Calibration => {
            exo_plant::arm::simulate_protocol(&truth, &arm_cfg.noise, rate, a.seed)
        }
        PhantomProtocol::Exercise => {
            if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 3600.0) {
                bail!("--duration {} (must be in (0, 3600] s)", a.duration);
            }
            exo_plant::arm::simulate_exercise(
                &truth,
                &arm_cfg.motion,
                &arm_cfg.noise,
                rate,
                a.duration,
                a.seed,
            )
        }
    };
    arm::write_recording(&a.output, &records)?;
    eprintln!(
        "exo phantom: {} records ({:.1} s at {rate} Hz shared by 2 stations) → {}",
        records.len(),
        records.last().map_or(0.0, |r| r.t_s),
        a.output.display()
    );
    if let Some(t) = &a.truth {
        arm::write_truth(t, &records)?;
        eprintln!("exo phantom: true angles → {}", t.display());
    }
    if let Some(c) = &a.true_calibration {
        let f = CalibrationFile {
            method: "truth".into(),
            source: "exo phantom".into(),
            calibration: truth,
            residuals_m: Vec::new(),
        };
        std::fs::write(c, f.to_text()).with_context(|| format!("{}: cannot write", c.display()))?;
        eprintln!("exo phantom: true calibration → {}", c.display());
    }
    Ok(())
}

fn mm(v: f64) -> f64 {
    v * 1e3
}

fn deg(v: f64) -> f64 {
    v.to_degrees()
}

/// The thesis-style table rows: (group, parameter, unit, value) with lengths in mm and angles
/// in degrees (display only).
fn table_rows(c: &Calibration) -> Vec<(&'static str, &'static str, &'static str, f64)> {
    let p = &c.params;
    let (s1, s2) = (&p.sensor1, &p.sensor2);
    let t = c.t_sw();
    // Antenna relative to S: T_{W,S} (digest 000 §6.5: Trasl is T_{W,S}(1:3,4)).
    let tws = exo_models::kinematics::arm::inverse(&t);
    let (e, _) =
        exo_models::kinematics::arm::zyz_angles(&exo_models::kinematics::arm::rotation(&tws));
    vec![
        ("Subject", "L_b", "mm", mm(p.upper_arm_m)),
        ("", "L_av", "mm", mm(p.forearm_m)),
        ("Placement s1", "d1", "mm", mm(s1.d_m)),
        ("", "r1", "mm", mm(s1.r_m)),
        ("", "alpha1", "°", deg(s1.alpha_rad)),
        ("Euler s1", "phi1", "°", deg(s1.euler_zyz_rad[0])),
        ("", "psi1", "°", deg(s1.euler_zyz_rad[1])),
        ("", "xi1", "°", deg(s1.euler_zyz_rad[2])),
        ("Placement s2", "d2", "mm", mm(s2.d_m)),
        ("", "r2", "mm", mm(s2.r_m)),
        ("", "alpha2", "°", deg(s2.alpha_rad)),
        ("Euler s2", "phi2", "°", deg(s2.euler_zyz_rad[0])),
        ("", "psi2", "°", deg(s2.euler_zyz_rad[1])),
        ("", "xi2", "°", deg(s2.euler_zyz_rad[2])),
        ("Antenna", "Trasl.x", "mm", mm(tws[(0, 3)])),
        ("", "Trasl.y", "mm", mm(tws[(1, 3)])),
        ("", "Trasl.z", "mm", mm(tws[(2, 3)])),
        ("", "Rot.z (ZYZ)", "°", deg(e[0])),
        ("", "Rot.y'", "°", deg(e[1])),
        ("", "Rot.z''", "°", deg(e[2])),
    ]
}

/// Prints the parameter table; with a reference, the thesis's Diff. [%] (blank where the
/// reference is 0; angle differences taken modulo 360°). Returns the largest length and angle
/// differences, %, over the 14 subject and sensor parameters.
pub fn print_table(est: &Calibration, reference: Option<&Calibration>) -> (f64, f64) {
    let rows = table_rows(est);
    let refs = reference.map(table_rows);
    let (mut worst_len, mut worst_ang) = (0.0f64, 0.0f64);
    match &refs {
        Some(_) => println!(
            "{:<13} {:<12} {:>12} {:>12} {:>9}",
            "Group", "Param", "Reference", "Estimated", "Diff. [%]"
        ),
        None => println!("{:<13} {:<12} {:>12}", "Group", "Param", "Estimated"),
    }
    for (i, (g, name, unit, v)) in rows.iter().enumerate() {
        let label = format!("{name} [{unit}]");
        match &refs {
            Some(r) => {
                let want = r[i].3;
                let diff = if unit == &"°" {
                    ((v - want + 180.0).rem_euclid(360.0) - 180.0) / want.abs()
                } else {
                    (v - want) / want.abs()
                } * 100.0;
                let d = if want.abs() > 1e-9 {
                    if i < 14 {
                        if unit == &"°" {
                            worst_ang = worst_ang.max(diff.abs());
                        } else {
                            worst_len = worst_len.max(diff.abs());
                        }
                    }
                    format!("{diff:+.2}%")
                } else {
                    String::new()
                };
                println!("{g:<13} {label:<12} {want:>12.2} {v:>12.2} {d:>9}");
            }
            None => println!("{g:<13} {label:<12} {v:>12.2}"),
        }
    }
    (worst_len, worst_ang)
}

fn print_steps(steps: &[StepReport]) {
    println!(
        "\n{:<26} {:>7} {:>10} {:>6}  notes",
        "step", "points", "RMS [mm]", "iter"
    );
    for s in steps {
        let it =
            s.lm.as_ref()
                .map_or(String::from("–"), |r| r.iterations.to_string());
        println!(
            "{:<26} {:>7} {:>10.3} {:>6}  {}",
            s.step,
            s.points,
            s.rms_m * 1e3,
            it,
            s.notes.join("; ")
        );
    }
}

/// `exo calibrate`.
pub fn calibrate(a: &CalibrateArgs) -> anyhow::Result<()> {
    let rows = arm::read_recording(&a.input)?;
    let (rec, unpaired) = arm::pair(&rows, 1, 2, 0.025);
    let counts: Vec<String> = rec
        .counts()
        .iter()
        .map(|(m, n)| format!("{} {n}", m.name()))
        .collect();
    eprintln!(
        "exo calibrate: {} records, sensor pairs per movement: {}{}",
        rows.len(),
        counts.join(", "),
        if unpaired > 0 {
            format!(" ({unpaired} sensor-2 records without a recent sensor-1 record skipped)")
        } else {
            String::new()
        }
    );
    let reference = a
        .reference
        .as_ref()
        .map(|p| CalibrationFile::load(p).map(|f| f.calibration))
        .transpose()?;
    let (cal, residuals, method) = match a.method {
        CalibrationMethod::Analytic => {
            let x = a.antenna_x.context(
                "the analytic method needs --antenna-x (the transmitter's offset along x_S, m)",
            )?;
            let (cal, mismatch) = arm_calibration::calibrate_analytic(&rec, x, 0.010)
                .map_err(|e| anyhow::anyhow!("calibration failed, nothing written: {e}"))?;
            println!(
                "analytic calibration (digest 000 §4.1): eq. 4.24 mismatch {:.1} mm (K = 10 mm)\n",
                mismatch * 1e3
            );
            (
                cal,
                vec![("eq. 4.24 mismatch".to_string(), mismatch)],
                "analytic",
            )
        }
        CalibrationMethod::Fit => {
            let opts = FitOptions {
                sphere_residual: if a.algebraic {
                    SphereResidual::Algebraic
                } else {
                    SphereResidual::Geometric
                },
                upper_arm_start_m: a.upper_arm,
                ..FitOptions::default()
            };
            if let Some(l) = a.upper_arm
                && !(l.is_finite() && (0.1..=0.6).contains(&l))
            {
                bail!("--upper-arm {l} m is not a plausible upper-arm length (0.1 to 0.6 m)");
            }
            let r = arm_calibration::calibrate_fit(&rec, &opts)
                .map_err(|e| anyhow::anyhow!("calibration failed, nothing written: {e}"))?;
            println!("curve-fitting calibration (digest 000 §4.2)\n");
            print_steps(&r.steps);
            println!();
            let res = r
                .steps
                .iter()
                .map(|s| (s.step.to_string(), s.rms_m))
                .collect();
            (r.calibration, res, "fit")
        }
    };
    let (wl, wa) = print_table(&cal, reference.as_ref());
    if reference.is_some() {
        println!(
            "\nlargest difference: lengths {wl:.2} %, angles {wa:.2} % (thesis phantom: 1.13 %, 5.76 %)"
        );
    }
    let file = CalibrationFile {
        method: method.into(),
        source: a.input.display().to_string(),
        calibration: cal,
        residuals_m: residuals,
    };
    std::fs::write(&a.output, file.to_text())
        .with_context(|| format!("{}: cannot write", a.output.display()))?;
    eprintln!("exo calibrate: calibration → {}", a.output.display());
    Ok(())
}

/// `exo track`.
pub fn track(cli: &Cli, a: &TrackArgs) -> anyhow::Result<()> {
    let cfg = ExoConfig::load(cli.config.as_deref())?;
    let cal = CalibrationFile::load(&a.calibration)?;
    let rows = arm::read_recording(&a.input)?;
    let mut tcfg = cfg.fusion.arm.clone();
    tcfg.calibration = a.calibration.display().to_string();
    tcfg.method = match a.ik {
        IkChoice::Orientation => IkMethod::Orientation,
        IkChoice::Position => IkMethod::Position,
    };
    let tracked = arm::track(&rows, &cal.calibration, &tcfg)?;
    if tracked.is_empty() {
        bail!(
            "{}: no sample had both sensors (stations {} and {})",
            a.input.display(),
            tcfg.sensor1_station,
            tcfg.sensor2_station
        );
    }
    arm::write_angles(&a.output, &tracked)?;
    let stale = tracked
        .iter()
        .filter(|t| t.state.status & arm_status::STALE != 0)
        .count();
    let singular = tracked
        .iter()
        .filter(|t| t.state.status & arm_status::SHOULDER_SINGULAR != 0)
        .count();
    let span = tracked.last().map_or(0.0, |t| t.time_s) - tracked[0].time_s;
    eprintln!(
        "exo track: {} estimates over {span:.1} s ({:.1} Hz), {stale} stale, {singular} shoulder-singular → {}",
        tracked.len(),
        if span > 0.0 {
            (tracked.len() - 1) as f64 / span
        } else {
            0.0
        },
        a.output.display()
    );
    if let Some(t) = &a.truth {
        let truth = arm::read_angles(t)?;
        let (rms, max, n) = arm::errors(&tracked, &truth);
        println!("joint-angle error over {n} estimates [deg]:");
        println!("{:<8} {:>8} {:>8}", "joint", "RMS", "max");
        for k in 0..5 {
            println!(
                "theta{:<3} {:>8.3} {:>8.3}",
                k + 1,
                rms[k].to_degrees(),
                max[k].to_degrees()
            );
        }
    }
    let plot = a
        .plot
        .clone()
        .unwrap_or_else(|| a.output.with_extension("png"));
    plot_angles(&tracked, &plot)?;
    eprintln!("exo track: plot → {}", plot.display());
    Ok(())
}

/// The five joint angles against time, one panel each (the thesis GUI's DOF-versus-time plot).
pub fn plot_angles(tracked: &[Tracked], path: &Path) -> anyhow::Result<()> {
    let names = [
        "THETA1 ROTATION ABOUT THE VERTICAL",
        "THETA2 AB/ADDUCTION",
        "THETA3 UPPER-ARM ROTATION",
        "THETA4 ELBOW FLEXION",
        "THETA5 FOREARM PRONO-SUPINATION",
    ];
    let panels = (0..5)
        .map(|k| Panel {
            title: format!("{} [DEG]", names[k]),
            series: vec![Series {
                label: "TRACKED".into(),
                points: tracked
                    .iter()
                    .map(|t| {
                        let v = if t.state.status & arm_status::STALE != 0 {
                            f64::NAN
                        } else {
                            t.state.angle_rad[k].to_degrees()
                        };
                        (t.time_s, v)
                    })
                    .collect(),
                color: PALETTE[k % PALETTE.len()],
                dashed: false,
            }],
            guides: vec![],
        })
        .collect();
    Figure {
        panels,
        x_label: "TIME [S]".into(),
    }
    .save(path)?;
    Ok(())
}

/// The movement names, for help texts.
pub fn movement_names() -> String {
    Movement::ALL.map(Movement::name).join(", ")
}

/// `exo fastrak record`: the driver's reader loop, every accepted record appended as a row.
pub fn record(cli: &Cli, a: &FastrakRecordArgs) -> anyhow::Result<()> {
    use exo_acquisition::serial::{TrackerStats, read_loop};
    use exo_types::LinkState;
    let cfg = ExoConfig::load(cli.config.as_deref())?;
    let movement = match &a.movement {
        Some(m) => Some(
            Movement::from_name(m)
                .with_context(|| format!("--movement {m:?}: one of {}", movement_names()))?,
        ),
        None => None,
    };
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 3600.0) {
        bail!("--duration {} (must be in (0, 3600] s)", a.duration);
    }
    let mut fcfg = cfg.acquisition.fastrak.clone();
    let port = match &a.port {
        Some(p) => p.clone(),
        None if !fcfg.port.is_empty() => std::path::PathBuf::from(&fcfg.port),
        None => bail!("no port: give --port or set acquisition.fastrak.port"),
    };
    fcfg.port = port.display().to_string();
    fcfg.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    // Times continue after an existing recording's last row.
    let t_offset = if a.append && a.output.exists() {
        arm::read_recording(&a.output)?
            .last()
            .map_or(0.0, |r| r.time_s + 1.0)
    } else {
        0.0
    };
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(a.append)
        .write(true)
        .truncate(!a.append)
        .open(&a.output)
        .with_context(|| format!("{}: cannot open", a.output.display()))?;
    let mut w = std::io::BufWriter::new(file);
    if t_offset == 0.0 {
        writeln!(w, "{}", arm::RECORDING_COLUMNS.join(","))?;
    }
    let stats = std::sync::Mutex::new(TrackerStats::default());
    let start = exo_runtime::clock::now();
    let mut first_ns: Option<u64> = None;
    let mut rows = 0u64;
    let mut last_progress = 0u64;
    let mut io_error: Option<std::io::Error> = None;
    exo_runtime::signals::install();
    read_loop(
        &fcfg,
        &port,
        &|| {
            exo_runtime::signals::requested()
                || exo_runtime::clock::now().secs_since(start) >= a.duration
        },
        &stats,
        &mut |f| {
            if f.link != LinkState::Up as u8 {
                return;
            }
            let slot = usize::from(f.newest).min(3);
            let at = f.arrival_ns[slot];
            let t0 = *first_ns.get_or_insert(at);
            let p = f.position_m[slot];
            let q = f.orientation_wxyz[slot];
            let r = writeln!(
                w,
                "{:.6},{},{},{:.7},{:.7},{:.7},{:.9},{:.9},{:.9},{:.9}",
                t_offset + at.saturating_sub(t0) as f64 * 1e-9,
                movement.map_or("", Movement::name),
                f.station_id[slot],
                p[0],
                p[1],
                p[2],
                q[0],
                q[1],
                q[2],
                q[3]
            );
            if let Err(e) = r {
                io_error.get_or_insert(e);
            }
            rows += 1;
            let s = exo_runtime::clock::now().secs_since(start) as u64;
            if s > last_progress {
                last_progress = s;
                eprint!(
                    "\rexo fastrak record: {s} s / {:.0} s, {rows} records",
                    a.duration
                );
            }
        },
    )?;
    eprintln!();
    if let Some(e) = io_error {
        return Err(e).with_context(|| format!("{}: write failed", a.output.display()));
    }
    w.flush()?;
    let s = *stats
        .lock()
        .map_err(|_| anyhow::anyhow!("statistics lock poisoned"))?;
    let c = s.counters;
    println!(
        "{rows} records → {} ({} skipped bytes, {} malformed, {} implausible, {} continuity jumps, {} device errors, {} link losses)",
        a.output.display(),
        c.skipped_bytes,
        c.malformed,
        c.implausible,
        s.jumps,
        c.device_errors,
        s.link_losses
    );
    if rows == 0 {
        bail!(
            "no records from {} in {} s: is the tracker on and at {} baud?",
            port.display(),
            a.duration,
            fcfg.baud
        );
    }
    Ok(())
}
