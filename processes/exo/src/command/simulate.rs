//! `exo simulate`: the chain in lock-step, one process, virtual clock.

use crate::cli::{Cli, Format, SimulateArgs};
use anyhow::Context;
use exo_chain::report::{write_csv, write_plots};
use exo_chain::sim::simulate;

/// Runs the subcommand.
pub fn execute(cli: &Cli, args: &SimulateArgs) -> anyhow::Result<super::Outcome> {
    let mut cfg =
        exo_chain::scenario::load_either(args.scenario.as_deref(), cli.config.as_deref())?;
    if !args.set.is_empty() {
        cfg = cfg.with_overrides(&args.set)?;
    }
    if let Some(seed) = args.seed {
        cfg.plant.noise.seed = seed;
    }
    if let Some(m) = &args.model {
        cfg.synergy.model = m.display().to_string();
    }
    let r = simulate(&cfg, args.duration)?;
    let json = serde_json::json!({
        "mode": "simulate",
        "ticks": r.ticks,
        "simulated_s": r.ticks as f64 / cfg.plant.rate_hz,
        "peak_torque_nm": r.peak_torque_nm,
        "final_joint_mode": r.final_mode.name(),
        "exercise": r.score,
        "reference_feasibility": {
            "feasible": r.feasibility.feasible(),
            "zmp_min_m": r.feasibility.zmp_min_m,
            "zmp_max_m": r.feasibility.zmp_max_m,
            "first_exit_s": r.feasibility.first_exit_s,
            "time_outside_s": r.feasibility.time_outside_s,
            "impulsive": r.feasibility.impulsive,
            "unreachable": r.feasibility.reach.map(|u| serde_json::json!({
                "first_s": u.first_s,
                "time_s": u.time_s,
                "worst_s": u.worst_s,
                "asked_cog_z_m": u.asked_m,
                "highest_cog_z_m": u.highest_m,
                "trunk_ref_rad": u.trunk_rad,
                "cog_x_ref_m": u.cog_x_m,
            })),
        },
        "stages": r.stages.iter().map(|s| serde_json::json!({
            "stage": s.stage.lower(),
            "outputs": s.counters.outputs,
            "rejections": s.counters.total_rejections(),
            "stale_inputs": s.counters.stale_inputs,
            "limited": s.counters.limited,
        })).collect::<Vec<_>>(),
    });
    if let Some(dir) = &args.report {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
        let f = std::fs::File::create(dir.join("signals.csv")).context("signals.csv")?;
        write_csv(std::io::BufWriter::new(f), &r.rows)?;
        let f = std::fs::File::create(dir.join("imu.csv")).context("imu.csv")?;
        exo_chain::sim::write_imu_csv(std::io::BufWriter::new(f), &r.imu)?;
        std::fs::write(
            dir.join("summary.json"),
            serde_json::to_string_pretty(&json)?,
        )?;
        std::fs::write(dir.join("config.toml"), cfg.to_toml()?)?;
        write_plots(dir, &r.rows, cfg.cartesian.support_x_m).context("plots")?;
    }
    match args.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&json)?),
        Format::Table => {
            println!(
                "simulated {:.1} s in lock-step; peak torque {:.1} N·m; joint mode at end {}",
                r.ticks as f64 / cfg.plant.rate_hz,
                r.peak_torque_nm,
                r.final_mode.name()
            );
            print!(
                "{}",
                exo_chain::report::score_text(&r.score, cfg.cartesian.exercise.duration_s)
            );
            let f = &r.feasibility;
            if f.feasible() {
                println!("  reference: {f}");
            } else {
                println!("  WARNING reference: {f}");
            }
            if let Some(dir) = &args.report {
                println!(
                    "wrote {}/{{signals.csv, imu.csv, summary.json, config.toml, exercise.png, joints.png}}",
                    dir.display()
                );
            }
        }
    }
    Ok(super::SUCCESS)
}
