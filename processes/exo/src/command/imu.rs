//! `exo imu fuse`.

use crate::cli::{Format, ImuFuseArgs};
use crate::imu::{FilterKind, fuse, orientation_error, parse_column_map, read_recording};
use anyhow::Context;
use exo_models::orientation::attitude::quat_to_euler_zyx;
use std::io::Write;

/// Runs the subcommand.
pub fn execute(args: &ImuFuseArgs) -> anyhow::Result<()> {
    if !(args.beta.is_finite() && args.beta >= 0.0 && args.zeta.is_finite() && args.zeta >= 0.0) {
        anyhow::bail!(
            "--beta {} / --zeta {}: must be finite and >= 0",
            args.beta,
            args.zeta
        );
    }
    let map = parse_column_map(&args.columns)?;
    let rec = read_recording(&args.input, &map)?;
    let n = rec.t.len();
    let progress = crate::imu::progress_bar(format!("fusing {}", args.input.display()), n);
    let (est, skipped) = fuse(&rec, args.filter, args.beta, args.zeta, progress);
    eprintln!(
        "\rfusing {}: done ({n} samples){:25}",
        args.input.display(),
        ""
    );
    let score = orientation_error(&rec, &est);
    let mut best = None;
    if args.search_beta && args.filter == FilterKind::Madgwick && score.is_some() {
        for i in 1..=30 {
            let b = f64::from(i) * 0.01;
            let (e, _) = fuse(&rec, FilterKind::Madgwick, b, args.zeta, |_| {});
            if let Some(s) = orientation_error(&rec, &e) {
                let better =
                    best.as_ref()
                        .is_none_or(|(_, bs): &(f64, crate::imu::OrientationError)| {
                            s.total_rmse_deg < bs.total_rmse_deg
                        });
                if better {
                    best = Some((b, s));
                }
            }
        }
    }
    if let Some(path) = &args.output {
        let f = std::fs::File::create(path)
            .with_context(|| format!("{}: cannot create", path.display()))?;
        let mut w = std::io::BufWriter::new(f);
        writeln!(
            w,
            "t_s,quat_w,quat_x,quat_y,quat_z,phi_rad,theta_rad,psi_rad"
        )?;
        for (t, q) in rec.t.iter().zip(&est) {
            let e = quat_to_euler_zyx(q);
            writeln!(
                w,
                "{t},{},{},{},{},{},{},{}",
                q.w, q.i, q.j, q.k, e.phi, e.theta, e.psi
            )?;
        }
    }
    if let Some(path) = &args.plot {
        write_plot(path, &rec, &est)?;
    }
    match args.format {
        Format::Json => {
            let j = serde_json::json!({
                "input": args.input.display().to_string(),
                "samples": n,
                "filter": format!("{:?}", args.filter).to_lowercase(),
                "beta": args.beta,
                "zeta": args.zeta,
                "magnetometer": rec.mag.is_some(),
                "skipped_corrections": skipped,
                "error": score,
                "best_beta": best.map(|(b, s)| serde_json::json!({"beta": b, "error": s})),
            });
            println!("{}", serde_json::to_string_pretty(&j)?);
        }
        Format::Table => {
            println!(
                "{}: {n} samples, {:?} (β = {}, ζ = {}), magnetometer: {}, skipped corrections: {skipped}",
                args.input.display(),
                args.filter,
                args.beta,
                args.zeta,
                if rec.mag.is_some() { "yes" } else { "no" }
            );
            match score {
                Some(s) => println!(
                    "RMSE over {} scored samples: total {:.2}°, heading {:.2}°, inclination {:.2}°",
                    s.samples, s.total_rmse_deg, s.heading_rmse_deg, s.inclination_rmse_deg
                ),
                None => println!("no ground truth in the file: no error reported"),
            }
            if let Some((b, s)) = best {
                println!(
                    "best β on the grid 0.01..0.30: {b:.2} → total {:.2}°, heading {:.2}°, inclination {:.2}°",
                    s.total_rmse_deg, s.heading_rmse_deg, s.inclination_rmse_deg
                );
            }
        }
    }
    Ok(())
}

/// Roll, pitch and yaw (Z-Y-X, degrees) of the estimate against the truth, one panel each.
fn write_plot(
    path: &std::path::Path,
    rec: &crate::imu::Recording,
    est: &[nalgebra::UnitQuaternion<f64>],
) -> anyhow::Result<()> {
    use exo_plot::{Figure, PALETTE, Panel, Series};
    let deg = 180.0 / std::f64::consts::PI;
    let step = (rec.t.len() / 4000).max(1);
    let angles = |q: &nalgebra::UnitQuaternion<f64>| {
        let e = quat_to_euler_zyx(q);
        [e.phi * deg, e.theta * deg, e.psi * deg]
    };
    let mut panels = Vec::new();
    for (i, name) in ["ROLL PHI", "PITCH THETA", "YAW PSI"].iter().enumerate() {
        let mut series = Vec::new();
        if let Some(truth) = &rec.truth {
            series.push(Series {
                label: "TRUTH".into(),
                points: rec
                    .t
                    .iter()
                    .zip(truth)
                    .step_by(step)
                    .map(|(t, q)| (*t, q.map_or(f64::NAN, |q| angles(&q)[i])))
                    .collect(),
                color: PALETTE[0],
                dashed: true,
            });
        }
        series.push(Series {
            label: "ESTIMATE".into(),
            points: rec
                .t
                .iter()
                .zip(est)
                .step_by(step)
                .map(|(t, q)| (*t, angles(q)[i]))
                .collect(),
            color: PALETTE[1],
            dashed: false,
        });
        panels.push(Panel {
            title: format!("{name} [DEG], SENSOR TO ENU, Z-Y-X"),
            series,
            guides: vec![],
        });
    }
    let fig = Figure {
        panels,
        x_label: "TIME [S]".into(),
    };
    fig.save(path)?;
    Ok(())
}
