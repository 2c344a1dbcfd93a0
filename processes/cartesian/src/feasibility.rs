//! The offline feasibility check of an exercise (digest 003 §10.1): the reference ZMP the
//! references themselves imply, `ref_ZMP = ref_COG_x − (ref_COG_z/g)·ref_COG_x_ddot` (eq. 2.6),
//! sampled over the exercise against the support polygon. A2 and B1 fail it (digest §6.4: their
//! COG_x transitions alone ask for 0.143 m and 0.115 m of ZMP deviation).

use crate::{Exercise, References};
use exo_models::reference::lipm_zmp;

/// Sampling step of the check, s.
const STEP_S: f64 = 1e-3;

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
}

impl Feasibility {
    pub(crate) fn check(refs: &References, ex: &Exercise, support_x_m: [f64; 2]) -> Self {
        let [lo, hi] = support_x_m;
        let n = (ex.duration_s / STEP_S).ceil() as u64;
        let mut f = Self {
            zmp_min_m: f64::INFINITY,
            zmp_max_m: f64::NEG_INFINITY,
            first_exit_s: None,
            time_outside_s: 0.0,
            impulsive: refs.cog_x.is_impulsive(),
            support_x_m,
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
        f
    }

    /// Whether the reference ZMP stays inside the polygon for the whole exercise.
    pub fn feasible(&self) -> bool {
        self.first_exit_s.is_none()
    }
}

impl core::fmt::Display for Feasibility {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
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
