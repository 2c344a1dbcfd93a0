//! The admittance inhibitor, "Inibitore" (digest 003 §5.1, §10.3): as the ZMP nears the edge of
//! the support polygon it stiffens the patient's admittance, so the patient's motion fades and
//! the offset the patient has built up is undone, bringing the posture back to the automatic
//! loop's.
//!
//! The thesis gives no thresholds. Ours: inhibition `s` rises linearly from 0, when the estimated
//! ZMP is `zone_m` inside the nearer edge, to 1 at the edge and beyond. In reading B of the
//! admittance (`β θ̇_p + k θ_p = τ`), raising k by Δk adds `−(Δk/β)·θ_p` to the patient
//! velocity; with the patient's velocity scaled down as well, the patient joints get
//! `θ̇_eff = (1 − s)·θ̇_p − s·ω_r·θ_p`, where `θ_p` is the patient offset integrated from
//! `θ̇_eff` and `ω_r = Δk_max/β` (`return_rate_per_s`). The same law applies whatever produced
//! θ̇_p (admittance, network, or motion imposed as in the thesis's simulations).

use crate::ConfigError;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Inhibitor settings (`[cartesian.inhibitor]`).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct InhibitorConfig {
    /// On or off (the thesis's simulations ran without it).
    pub enabled: bool,
    /// Distance inside the polygon's edge where inhibition starts, m.
    pub zone_m: f64,
    /// Rate at which full inhibition undoes the patient's offset, `Δk_max/β`, 1/s.
    pub return_rate_per_s: f64,
}

impl Default for InhibitorConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            zone_m: 0.04,
            return_rate_per_s: 2.0,
        }
    }
}

impl InhibitorConfig {
    pub(crate) fn validate(&self) -> Result<(), ConfigError> {
        if !(self.zone_m.is_finite() && self.zone_m > 0.0) {
            return Err(ConfigError::new(
                "cartesian",
                "inhibitor.zone_m",
                self.zone_m,
                "must be finite and > 0",
            ));
        }
        if !(self.return_rate_per_s.is_finite() && self.return_rate_per_s >= 0.0) {
            return Err(ConfigError::new(
                "cartesian",
                "inhibitor.return_rate_per_s",
                self.return_rate_per_s,
                "must be finite and >= 0",
            ));
        }
        Ok(())
    }
}

/// The inhibitor's state: the patient offset per joint and the inhibition level.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Inhibitor {
    cfg: InhibitorConfig,
    offset_rad: Vector3<f64>,
    level: f64,
    last_t: Option<f64>,
}

impl Inhibitor {
    pub(crate) fn new(cfg: InhibitorConfig) -> Self {
        Self {
            cfg,
            offset_rad: Vector3::zeros(),
            level: 0.0,
            last_t: None,
        }
    }

    /// Inhibition now, 0 to 1.
    pub(crate) fn level(&self) -> f64 {
        self.level
    }

    /// Inhibition for a ZMP at `zmp_x` in the polygon `[heel, toe]`.
    pub(crate) fn level_at(&self, zmp_x: f64, support_x_m: [f64; 2]) -> f64 {
        if !self.cfg.enabled {
            return 0.0;
        }
        let margin = (zmp_x - support_x_m[0]).min(support_x_m[1] - zmp_x);
        ((self.cfg.zone_m - margin) / self.cfg.zone_m).clamp(0.0, 1.0)
    }

    /// The patient velocities to use at exercise time `t`; `patient[j]` marks patient joints.
    pub(crate) fn apply(
        &mut self,
        theta_p: Vector3<f64>,
        zmp_x: f64,
        support_x_m: [f64; 2],
        t: f64,
        patient: &[bool; 3],
    ) -> Vector3<f64> {
        let dt = self.last_t.map_or(0.0, |p| (t - p).clamp(0.0, 0.1));
        self.last_t = Some(t);
        let s = self.level_at(zmp_x, support_x_m);
        self.level = s;
        let mut out = Vector3::zeros();
        for j in 0..3 {
            if !patient[j] {
                self.offset_rad[j] = 0.0;
                continue;
            }
            out[j] = (1.0 - s) * theta_p[j] - s * self.cfg.return_rate_per_s * self.offset_rad[j];
            self.offset_rad[j] += out[j] * dt;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOX: [f64; 2] = [-0.05, 0.15];

    #[test]
    fn inhibition_rises_linearly_across_the_zone_and_saturates_at_the_edge() {
        let i = Inhibitor::new(InhibitorConfig::default());
        assert_eq!(i.level_at(0.05, BOX), 0.0);
        assert_eq!(i.level_at(0.10, BOX), 0.0);
        assert!((i.level_at(0.13, BOX) - 0.5).abs() < 1e-12);
        assert!((i.level_at(-0.03, BOX) - 0.5).abs() < 1e-12);
        assert_eq!(i.level_at(0.15, BOX), 1.0);
        assert_eq!(i.level_at(0.3, BOX), 1.0);
        let off = Inhibitor::new(InhibitorConfig {
            enabled: false,
            ..InhibitorConfig::default()
        });
        assert_eq!(off.level_at(0.3, BOX), 0.0);
    }

    #[test]
    fn free_motion_passes_and_full_inhibition_undoes_the_offset_exponentially() {
        let mut i = Inhibitor::new(InhibitorConfig::default());
        let p = [false, true, false];
        let dt = 1.0 / 120.0;
        // 2 s of free knee motion at 0.1 rad/s: it passes unchanged and builds a 0.2 rad offset.
        let mut t = 0.0;
        for _ in 0..=240 {
            let v = i.apply(Vector3::new(0.5, 0.1, 0.5), 0.05, BOX, t, &p);
            assert_eq!(v, Vector3::new(0.0, 0.1, 0.0));
            t += dt;
        }
        let start = i.offset_rad[1];
        assert!((start - 0.2).abs() < 1e-3, "{start}");
        // ZMP at the toe: the patient's push is ignored and the offset decays at 2 1/s.
        for _ in 0..120 {
            let v = i.apply(Vector3::new(0.0, 0.1, 0.0), 0.2, BOX, t, &p);
            assert!(v[1] < 0.0);
            t += dt;
        }
        let expected = start * (1.0 - 2.0 * dt).powi(120);
        assert!(
            (i.offset_rad[1] - expected).abs() < 1e-9,
            "{}",
            i.offset_rad[1]
        );
        assert!(i.offset_rad[1] < 0.15 * start);
    }
}
