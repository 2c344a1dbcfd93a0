//! The offline feasibility check of an exercise (digest 003 §10.1): the reference ZMP the
//! references themselves imply, `ref_ZMP = ref_COG_x − (ref_COG_z/g)·ref_COG_x_ddot` (eq. 2.6),
//! sampled over the exercise against the support polygon. A2 and B1 fail it (digest §6.4: their
//! COG_x transitions alone ask for 0.143 m and 0.115 m of ZMP deviation).
//!
//! When every Cartesian task is automatic the references are the whole pose asked for, and the
//! check also holds them against the highest COG the body can reach at that trunk pitch and
//! COG_x ([`SagittalModel::highest_cog_z`], legs straight): A1's end (trunk 60°, COG_x 0,
//! COG_z 0.8 m) is 6.5 cm above it.

use crate::{Exercise, References};
use exo_body::reference::lipm_zmp;
use exo_body::sagittal::SagittalModel;

/// Sampling step of the check, s.
const STEP_S: f64 = 1e-3;
/// Sampling step of the reach check, s.
const REACH_STEP_S: f64 = 1e-2;
/// A COG_z reference this far above the reachable bound is reported, m.
const REACH_TOLERANCE_M: f64 = 1e-3;

/// References that ask for a COG height no pose reaches.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Unreachable {
    /// First exercise time the reference is out of reach, s.
    pub first_s: f64,
    /// Time spent out of reach, s.
    pub time_s: f64,
    /// Time of the largest shortfall, s.
    pub worst_s: f64,
    /// COG_z asked for then, m.
    pub asked_m: f64,
    /// The highest COG_z at that trunk pitch and COG_x, m (`None`: no pose puts the COG at
    /// that COG_x).
    pub highest_m: Option<f64>,
    /// The trunk pitch reference then, rad.
    pub trunk_rad: f64,
    /// The COG_x reference then, m.
    pub cog_x_m: f64,
}

/// What the check found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feasibility {
    /// Smallest reference ZMP x, m.
    pub zmp_min_m: f64,
    /// Largest reference ZMP x, m.
    pub zmp_max_m: f64,
    /// First exercise time the reference ZMP is outside the polygon, s.
    pub first_exit_s: Option<f64>,
    /// Time the reference ZMP spends outside, s.
    pub time_outside_s: f64,
    /// The COG_x reference jumps (a step or ramp corner): its reference ZMP is unbounded.
    pub impulsive: bool,
    /// The polygon checked, `[heel, toe]`, m.
    pub support_x_m: [f64; 2],
    /// Where the references ask for more height than the body has (checked only when all
    /// three tasks are automatic).
    pub reach: Option<Unreachable>,
}

impl Feasibility {
    pub(crate) fn check(
        refs: &References,
        ex: &Exercise,
        support_x_m: [f64; 2],
        automatic: [bool; 3],
        model: &SagittalModel,
    ) -> Self {
        let [lo, hi] = support_x_m;
        let n = (ex.duration_s / STEP_S).ceil() as u64;
        let mut f = Self {
            zmp_min_m: f64::INFINITY,
            zmp_max_m: f64::NEG_INFINITY,
            first_exit_s: None,
            time_outside_s: 0.0,
            impulsive: refs.cog_x.is_impulsive(),
            support_x_m,
            reach: None,
        };
        for i in 0..=n {
            let t = (i as f64 * STEP_S).min(ex.duration_s);
            let z = lipm_zmp(
                refs.cog_x.value(t),
                refs.cog_x.accel(t),
                refs.cog_z.value(t),
            );
            f.zmp_min_m = f.zmp_min_m.min(z);
            f.zmp_max_m = f.zmp_max_m.max(z);
            if !(lo..=hi).contains(&z) {
                f.first_exit_s.get_or_insert(t);
                f.time_outside_s += STEP_S;
            }
        }
        if f.impulsive && f.first_exit_s.is_none() {
            f.first_exit_s = Some(ex.cog_x.start_s.max(0.0));
        }
        if automatic.iter().all(|a| *a) {
            f.reach = reach(refs, ex, model);
        }
        f
    }

    /// Whether the reference ZMP stays inside the polygon for the whole exercise and the
    /// references stay within reach.
    pub fn feasible(&self) -> bool {
        self.first_exit_s.is_none() && self.reach.is_none()
    }
}

fn reach(refs: &References, ex: &Exercise, model: &SagittalModel) -> Option<Unreachable> {
    let n = (ex.duration_s / REACH_STEP_S).ceil() as u64;
    let mut out: Option<Unreachable> = None;
    let mut worst_gap = f64::NEG_INFINITY;
    for i in 0..=n {
        let t = (i as f64 * REACH_STEP_S).min(ex.duration_s);
        let (x, z, trunk) = (
            refs.cog_x.value(t),
            refs.cog_z.value(t),
            refs.trunk.value(t),
        );
        let highest = model.highest_cog_z(trunk, x);
        let gap = highest.map_or(f64::INFINITY, |h| z - h);
        if gap <= REACH_TOLERANCE_M {
            continue;
        }
        let u = out.get_or_insert(Unreachable {
            first_s: t,
            time_s: 0.0,
            worst_s: t,
            asked_m: z,
            highest_m: highest,
            trunk_rad: trunk,
            cog_x_m: x,
        });
        u.time_s += REACH_STEP_S;
        if gap > worst_gap {
            worst_gap = gap;
            (u.worst_s, u.asked_m, u.highest_m, u.trunk_rad, u.cog_x_m) = (t, z, highest, trunk, x);
        }
    }
    out
}

impl core::fmt::Display for Unreachable {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "the references ask for COG_z {:.3} m with the trunk at {:.1}° and COG_x {:.3} m \
             (t = {:.2} s; out of reach from {:.2} s for {:.2} s), ",
            self.asked_m,
            self.trunk_rad.to_degrees(),
            self.cog_x_m,
            self.worst_s,
            self.first_s,
            self.time_s
        )?;
        match self.highest_m {
            Some(h) => write!(f, "where the body reaches at most {h:.3} m (legs straight)"),
            None => write!(f, "where no pose puts the COG"),
        }
    }
}

impl core::fmt::Display for Feasibility {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        self.fmt_zmp(f)?;
        if let Some(u) = &self.reach {
            write!(f, "; {u}")?;
        }
        Ok(())
    }
}

impl Feasibility {
    fn fmt_zmp(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let [lo, hi] = self.support_x_m;
        if self.impulsive {
            return write!(
                f,
                "the COG_x reference jumps, so its reference ZMP is unbounded (support [{lo}, {hi}] m)"
            );
        }
        match self.first_exit_s {
            None => write!(
                f,
                "reference ZMP in [{:.3}, {:.3}] m, inside the support [{lo}, {hi}] m",
                self.zmp_min_m, self.zmp_max_m
            ),
            Some(t) => write!(
                f,
                "reference ZMP in [{:.3}, {:.3}] m leaves the support [{lo}, {hi}] m at {t:.2} s \
                 for {:.2} s; a slower COG_x transition keeps it inside",
                self.zmp_min_m, self.zmp_max_m, self.time_outside_s
            ),
        }
    }
}
