//! What a run or a simulation writes: the signal CSV and the summary.

use exo_cartesian::ScoreSummary;
use exo_plot::{Figure, PALETTE, Panel, Series};
use exo_types::{JointCommand, JointReference, TaskState};
use std::io::Write;
use std::path::Path;

/// One row of `signals.csv`: one outer-loop cycle. Units in the column names.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignalRow {
    /// Values in [`SignalRow::COLUMNS`] order.
    pub values: [f64; 27],
}

impl SignalRow {
    /// Column names, with units (SI; angles in rad).
    pub const COLUMNS: [&'static str; 27] = [
        "t_s",
        "cog_x_ref_m",
        "cog_x_m",
        "cog_z_ref_m",
        "cog_z_m",
        "zmp_x_ref_m",
        "zmp_x_m",
        "cop_x_m",
        "zmp_bias_x_m",
        "trunk_ref_rad",
        "trunk_rad",
        "knee_set_rad",
        "ankle_rad",
        "knee_rad",
        "hip_rad",
        "ankle_vel_radps",
        "knee_vel_radps",
        "hip_vel_radps",
        "ankle_vel_ref_radps",
        "knee_vel_ref_radps",
        "hip_vel_ref_radps",
        "ankle_torque_nm",
        "knee_torque_nm",
        "hip_torque_nm",
        "joint_mode",
        "condition_number",
        "inhibition",
    ];

    /// A row from a task state, the newest reference and command, and the joint angles and
    /// velocities (measured in a run, true in a simulation).
    pub fn new(
        task: &TaskState,
        reference: Option<&JointReference>,
        command: Option<&JointCommand>,
        angle: [f64; 3],
        velocity: [f64; 3],
    ) -> Self {
        let r = reference.map(|r| r.velocity_radps).unwrap_or_default();
        let c = command.map(|c| c.torque_nm).unwrap_or_default();
        let mode = command.map(|c| f64::from(c.mode)).unwrap_or(0.0);
        Self {
            values: [
                task.exercise_time_s,
                task.cog_ref_m[0],
                task.cog_est_m[0],
                task.cog_ref_m[1],
                task.cog_est_m[1],
                task.zmp_ref_x_m,
                task.zmp_est_x_m,
                task.cop_x_m,
                task.zmp_bias_x_m,
                task.trunk_ref_rad,
                task.trunk_est_rad,
                task.knee_set_rad,
                angle[0],
                angle[1],
                angle[2],
                velocity[0],
                velocity[1],
                velocity[2],
                r[0],
                r[1],
                r[2],
                c[0],
                c[1],
                c[2],
                mode,
                task.condition_number,
                task.inhibition,
            ],
        }
    }

    /// Value of a named column.
    pub fn get(&self, column: &str) -> Option<f64> {
        Self::COLUMNS
            .iter()
            .position(|c| *c == column)
            .and_then(|i| self.values.get(i).copied())
    }
}

/// Writes rows as CSV (shortest round-trip float formatting, so equal runs give equal bytes).
pub fn write_csv(mut w: impl Write, rows: &[SignalRow]) -> std::io::Result<()> {
    writeln!(w, "{}", SignalRow::COLUMNS.join(","))?;
    for r in rows {
        let mut first = true;
        for v in r.values {
            if !first {
                w.write_all(b",")?;
            }
            first = false;
            write!(w, "{v}")?;
        }
        w.write_all(b"\n")?;
    }
    Ok(())
}

/// The columns of `rows` named, as (t, value) points; `scale` converts units for the plot.
fn column(rows: &[SignalRow], name: &str, scale: f64) -> Vec<(f64, f64)> {
    rows.iter()
        .map(|r| {
            (
                r.get("t_s").unwrap_or(f64::NAN),
                r.get(name).unwrap_or(f64::NAN) * scale,
            )
        })
        .collect()
}

fn series(rows: &[SignalRow], name: &str, label: &str, scale: f64, k: usize) -> Series {
    Series {
        label: label.into(),
        points: column(rows, name, scale),
        color: PALETTE[k % PALETTE.len()],
        dashed: k == 0,
    }
}

/// The thesis-style figures of an exercise: `exercise.png` (COG_x and COG_z against their
/// references, ZMP_x with the support polygon's edges, trunk angle) and `joints.png` (each
/// joint's velocity against its reference).
pub fn write_plots(dir: &Path, rows: &[SignalRow], support_x_m: [f64; 2]) -> std::io::Result<()> {
    let deg = 180.0 / std::f64::consts::PI;
    let exercise = Figure {
        panels: vec![
            Panel {
                title: "COG_X [M]".into(),
                series: vec![
                    series(rows, "cog_x_ref_m", "REFERENCE", 1.0, 0),
                    series(rows, "cog_x_m", "ESTIMATE", 1.0, 1),
                ],
                guides: vec![],
            },
            Panel {
                title: "COG_Z [M]".into(),
                series: vec![
                    series(rows, "cog_z_ref_m", "REFERENCE", 1.0, 0),
                    series(rows, "cog_z_m", "ESTIMATE", 1.0, 1),
                ],
                guides: vec![],
            },
            Panel {
                title: "ZMP_X [M], SUPPORT POLYGON DASHED GREY".into(),
                series: vec![
                    series(rows, "zmp_x_ref_m", "REFERENCE (LIPM)", 1.0, 0),
                    series(rows, "zmp_x_m", "ESTIMATE", 1.0, 1),
                    series(rows, "cop_x_m", "CENTRE OF PRESSURE", 1.0, 2),
                ],
                guides: support_x_m.to_vec(),
            },
            Panel {
                title: "TRUNK PITCH [DEG]".into(),
                series: vec![
                    series(rows, "trunk_ref_rad", "REFERENCE", deg, 0),
                    series(rows, "trunk_rad", "ESTIMATE", deg, 1),
                ],
                guides: vec![],
            },
        ],
        x_label: "EXERCISE TIME [S]".into(),
    };
    let joints = Figure {
        panels: ["ankle", "knee", "hip"]
            .iter()
            .map(|j| Panel {
                title: format!("{} VELOCITY [RAD/S]", j.to_uppercase()),
                series: vec![
                    series(rows, &format!("{j}_vel_ref_radps"), "REFERENCE", 1.0, 0),
                    series(rows, &format!("{j}_vel_radps"), "ACTUAL", 1.0, 1),
                ],
                guides: vec![],
            })
            .collect(),
        x_label: "EXERCISE TIME [S]".into(),
    };
    for (name, fig) in [("exercise.png", exercise), ("joints.png", joints)] {
        fig.save(&dir.join(name))?;
    }
    Ok(())
}

/// The exercise outcome as text (what `exo simulate` and `exo run` print).
pub fn score_text(s: &ScoreSummary, duration_s: f64) -> String {
    use core::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "exercise: {:.1} of {:.1} s{}",
        s.exercise_time_s,
        duration_s,
        if s.completed {
            ", completed"
        } else {
            ", not completed"
        }
    );
    let patient = "n/a (patient-driven)";
    let cog_z = if s.automatic_tasks[1] {
        format!(
            "{:.1} mm (after start-up {:.1} mm, RMS {:.1} mm)",
            s.cog_z_max_error_m * 1e3,
            s.cog_z_max_error_after_settle_m * 1e3,
            s.cog_z_rms_error_m * 1e3
        )
    } else {
        patient.to_string()
    };
    let cog_x = if s.automatic_tasks[0] {
        format!("{:.1} mm", s.cog_x_max_error_m * 1e3)
    } else {
        patient.to_string()
    };
    let trunk = if s.automatic_tasks[2] {
        format!("{:.2}°", s.trunk_max_error_rad.to_degrees())
    } else {
        patient.to_string()
    };
    let _ = writeln!(out, "  COG_z max error {cog_z}");
    let _ = writeln!(out, "  COG_x max error {cog_x}, trunk max error {trunk}");
    let _ = writeln!(
        out,
        "  trunk in [{:.1}°, {:.1}°]; max inhibition {:.2}",
        s.trunk_min_rad.to_degrees(),
        s.trunk_max_rad.to_degrees(),
        s.max_inhibition
    );
    let _ = writeln!(
        out,
        "  ZMP x in [{:.3}, {:.3}] m: {} ({:.2} s outside the support polygon)",
        s.zmp_min_x_m,
        s.zmp_max_x_m,
        if s.zmp_inside_polygon {
            "inside"
        } else {
            "LEFT the polygon"
        },
        s.time_outside_polygon_s
    );
    out
}
