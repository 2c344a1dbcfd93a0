//! What a run or a simulation writes: the signal CSV and the summary.

use exo_types::{JointCommand, JointReference, TaskState};
use std::io::Write;

/// One row of `signals.csv`: one outer-loop cycle. Units in the column names.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignalRow {
    /// Values in [`SignalRow::COLUMNS`] order.
    pub values: [f64; 24],
}

impl SignalRow {
    /// Column names, with units (SI; angles in rad).
    pub const COLUMNS: [&'static str; 24] = [
        "t_s",
        "cog_x_ref_m",
        "cog_x_m",
        "cog_z_ref_m",
        "cog_z_m",
        "zmp_x_ref_m",
        "zmp_x_m",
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
