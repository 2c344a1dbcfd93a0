//! The upper-limb inner loop (digest 001 profile): a joint PD with gravity compensation for the
//! 7-DoF arm, `τ = G(q) + K_P (q_ref + q̇_ref·age − q) + K_D (q̇_ref − q̇)` (the 120 Hz reference
//! carried forward at its velocity), each joint's torque clamped, and a stale reference held
//! safely (the posture at the moment it went stale, zero velocity).

use exo_kinematics::arm7::{ArmDynamics, JOINTS};

/// Gains and limits.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmPdConfig {
    /// Proportional gain per joint, N·m/rad.
    pub kp: [f64; JOINTS],
    /// Derivative gain per joint, N·m·s/rad.
    pub kd: [f64; JOINTS],
    /// Torque limit per joint, N·m.
    pub torque_limit_nm: [f64; JOINTS],
    /// A reference older than this is stale: hold, s.
    pub reference_timeout_s: f64,
}

impl Default for ArmPdConfig {
    fn default() -> Self {
        Self {
            kp: [400.0, 400.0, 150.0, 250.0, 30.0, 20.0, 20.0],
            kd: [20.0, 20.0, 6.0, 10.0, 1.0, 0.6, 0.6],
            torque_limit_nm: [60.0, 60.0, 30.0, 40.0, 8.0, 6.0, 6.0],
            reference_timeout_s: 0.020,
        }
    }
}

/// The controller.
#[derive(Clone, Debug)]
pub struct ArmPd {
    cfg: ArmPdConfig,
    model: ArmDynamics,
    hold: Option<[f64; JOINTS]>,
    /// Cycles a torque was clamped.
    pub limited: u64,
    /// Times the reference went stale.
    pub stale: u64,
}

impl ArmPd {
    /// A controller with `cfg`, compensating gravity with `model`.
    pub fn new(cfg: ArmPdConfig, model: ArmDynamics) -> Self {
        Self {
            cfg,
            model,
            hold: None,
            limited: 0,
            stale: 0,
        }
    }

    /// Whether it is holding for want of a fresh reference.
    pub fn holding(&self) -> bool {
        self.hold.is_some()
    }

    /// Torques for the state `(q, qd)` and the newest reference with its age (s).
    pub fn step(
        &mut self,
        q: &[f64; JOINTS],
        qd: &[f64; JOINTS],
        reference: Option<(&[f64; JOINTS], &[f64; JOINTS], f64)>,
    ) -> [f64; JOINTS] {
        let fresh = reference.filter(|(a, v, age)| {
            *age <= self.cfg.reference_timeout_s && a.iter().chain(v.iter()).all(|x| x.is_finite())
        });
        let (target, vel) = match fresh {
            Some((a, v, age)) => {
                self.hold = None;
                // The 120 Hz reference carried forward at its velocity between outer cycles.
                (std::array::from_fn(|i| a[i] + v[i] * age), *v)
            }
            None => {
                if self.hold.is_none() {
                    self.stale += 1;
                    self.hold = Some(*q);
                }
                (self.hold.unwrap_or(*q), [0.0; JOINTS])
            }
        };
        let g = self.model.gravity(q);
        let mut limited = false;
        let tau = std::array::from_fn(|i| {
            let e = exo_kinematics::arm::wrap(target[i] - q[i]);
            let t = g[i] + self.cfg.kp[i] * e + self.cfg.kd[i] * (vel[i] - qd[i]);
            let lim = self.cfg.torque_limit_nm[i];
            if t.abs() > lim {
                limited = true;
            }
            t.clamp(-lim, lim)
        });
        self.limited += u64::from(limited);
        tau
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reaches_a_step_and_holds_when_the_reference_goes_stale() {
        let model = ArmDynamics::default();
        let mut pd = ArmPd::new(ArmPdConfig::default(), model);
        let mut q = [1.0, 0.6, 0.3, 1.0, 3.0, 1.7, 3.0];
        let mut qd = [0.0; JOINTS];
        let target = [1.2, 0.8, 0.5, 1.2, 3.2, 1.8, 3.1];
        for _ in 0..2000 {
            let tau = pd.step(&q, &qd, Some((&target, &[0.0; JOINTS], 0.005)));
            assert!(
                tau.iter()
                    .zip(ArmPdConfig::default().torque_limit_nm)
                    .all(|(t, l)| t.abs() <= l)
            );
            model.step(&mut q, &mut qd, &tau, 1e-3);
        }
        for k in 0..JOINTS {
            assert!((q[k] - target[k]).abs() < 1e-3, "joint {k}: {}", q[k]);
        }
        // Stale: held where it was, against gravity.
        let here = q;
        for _ in 0..2000 {
            let tau = pd.step(&q, &qd, Some((&[0.0; JOINTS], &[0.0; JOINTS], 0.5)));
            model.step(&mut q, &mut qd, &tau, 1e-3);
        }
        assert!(pd.holding() && pd.stale == 1);
        for k in 0..JOINTS {
            assert!((q[k] - here[k]).abs() < 1e-3);
        }
        // NaN references are stale too.
        let nan = [f64::NAN; JOINTS];
        let tau = pd.step(&q, &qd, Some((&nan, &[0.0; JOINTS], 0.0)));
        assert!(tau.iter().all(|t| t.is_finite()));
    }
}
