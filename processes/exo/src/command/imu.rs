//! `exo imu fuse`.

use crate::cli::{Format, ImuFuseArgs};
use crate::imu::{FilterKind, fuse, orientation_error, parse_column_map, read_recording};
use anyhow::Context;
use exo_models::attitude::quat_to_euler_zyx;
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
    let mut last_pct = 0;
    let progress = |k: usize| {
        let pct = k * 100 / n;
        if pct >= last_pct + 10 {
            last_pct = pct - pct % 10;
            eprint!("\rfusing {}: {pct:3} %", args.input.display());
        }
    };
    let (est, skipped) = fuse(&rec, args.filter, args.beta, args.zeta, progress);
    eprintln!("\rfusing {}: done ({n} samples)", args.input.display());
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
