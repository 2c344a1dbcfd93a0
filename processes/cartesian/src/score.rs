//! The exercise outcome, accumulated from the task states: what the summary and the tests
//! compare with the thesis's reported behaviour.

use exo_body::support::SupportBox;
use exo_types::TaskState;
use serde::Serialize;

/// Accumulates an exercise's tracking errors and ZMP excursion.
#[derive(Clone, Debug)]
pub struct ExerciseScore {
    support: SupportBox,
    settle_s: f64,
    duration_s: f64,
    last_t: Option<f64>,
    s: ScoreSummary,
    sq_cog_z: f64,
}

/// The outcome of an exercise (errors are reference − estimate).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ScoreSummary {
    /// Outer-loop cycles scored.
    pub cycles: u64,
    /// Exercise time reached, s.
    pub exercise_time_s: f64,
    /// Whether the exercise ran to its end.
    pub completed: bool,
    /// Largest |COG_z error| over the whole exercise, m.
    pub cog_z_max_error_m: f64,
    /// Largest |COG_z error| after the start-up position phase, m.
    pub cog_z_max_error_after_settle_m: f64,
    /// RMS COG_z error after the start-up position phase, m.
    pub cog_z_rms_error_m: f64,
    /// Largest |COG_x error| after the start-up position phase, m.
    pub cog_x_max_error_m: f64,
    /// Largest |trunk error| after the start-up position phase, rad.
    pub trunk_max_error_rad: f64,
    /// Smallest ZMP x, m.
    pub zmp_min_x_m: f64,
    /// Largest ZMP x, m.
    pub zmp_max_x_m: f64,
    /// Time the ZMP spent outside the support polygon, s.
    pub time_outside_polygon_s: f64,
    /// Whether the ZMP stayed inside the support polygon throughout.
    pub zmp_inside_polygon: bool,
    /// Largest condition number of the Jacobian solve.
    pub max_condition_number: f64,
    /// Smallest trunk pitch, rad.
    pub trunk_min_rad: f64,
    /// Largest trunk pitch, rad.
    pub trunk_max_rad: f64,
    /// Largest admittance inhibition, 0 to 1.
    pub max_inhibition: f64,
    /// Tasks kept by the automatic loop at some point (COG_x, COG_z, trunk): only their
    /// errors are scored; a task the patient drives has no reference to miss.
    pub automatic_tasks: [bool; 3],
}

impl ExerciseScore {
    /// A score for an exercise of `duration_s`, with the position phase of `settle_s` excluded
    /// from the after-settle errors.
    pub fn new(support: SupportBox, settle_s: f64, duration_s: f64) -> Self {
        Self {
            support,
            settle_s,
            duration_s,
            last_t: None,
            s: ScoreSummary {
                zmp_min_x_m: f64::INFINITY,
                zmp_max_x_m: f64::NEG_INFINITY,
                zmp_inside_polygon: true,
                trunk_min_rad: f64::INFINITY,
                trunk_max_rad: f64::NEG_INFINITY,
                ..ScoreSummary::default()
            },
            sq_cog_z: 0.0,
        }
    }

    /// Adds one task state.
    pub fn add(&mut self, t: &TaskState) {
        let s = &mut self.s;
        let time = t.exercise_time_s;
        let dt = self
            .last_t
            .map(|p| (time - p).clamp(0.0, 0.1))
            .unwrap_or(0.0);
        self.last_t = Some(time);
        s.cycles += 1;
        s.exercise_time_s = s.exercise_time_s.max(time);
        s.completed = s.exercise_time_s >= self.duration_s - 0.02;
        let auto = crate::mask_bits(t.automatic_mask);
        for (k, a) in auto.iter().enumerate() {
            s.automatic_tasks[k] |= *a;
        }
        let ez = (t.cog_ref_m[1] - t.cog_est_m[1]).abs();
        if auto[1] {
            s.cog_z_max_error_m = s.cog_z_max_error_m.max(ez);
        }
        if time >= self.settle_s {
            if auto[1] {
                s.cog_z_max_error_after_settle_m = s.cog_z_max_error_after_settle_m.max(ez);
                self.sq_cog_z += ez * ez;
            }
            if auto[0] {
                s.cog_x_max_error_m = s
                    .cog_x_max_error_m
                    .max((t.cog_ref_m[0] - t.cog_est_m[0]).abs());
            }
            if auto[2] {
                s.trunk_max_error_rad = s
                    .trunk_max_error_rad
                    .max((t.trunk_ref_rad - t.trunk_est_rad).abs());
            }
        }
        s.trunk_min_rad = s.trunk_min_rad.min(t.trunk_est_rad);
        s.trunk_max_rad = s.trunk_max_rad.max(t.trunk_est_rad);
        s.max_inhibition = s.max_inhibition.max(t.inhibition);
        let z = t.zmp_est_x_m;
        s.zmp_min_x_m = s.zmp_min_x_m.min(z);
        s.zmp_max_x_m = s.zmp_max_x_m.max(z);
        if !self.support.contains_x(z) {
            s.zmp_inside_polygon = false;
            s.time_outside_polygon_s += dt;
        }
        if t.condition_number.is_finite() {
            s.max_condition_number = s.max_condition_number.max(t.condition_number);
        }
    }

    /// The outcome so far.
    pub fn summary(&self) -> ScoreSummary {
        let mut s = self.s;
        let n = self.s.cycles.max(1) as f64;
        s.cog_z_rms_error_m = (self.sq_cog_z / n).sqrt();
        if s.cycles == 0 {
            s.zmp_min_x_m = 0.0;
            s.zmp_max_x_m = 0.0;
            s.trunk_min_rad = 0.0;
            s.trunk_max_rad = 0.0;
        }
        s
    }
}
