//! The upper-limb reaching chain in lock-step (digest 001): the outer loop's [`ArmTask`] at
//! 120 Hz choosing φ and the seven joint references, the joint loop's [`ArmPd`] at 1 kHz, the
//! simulated arm ([`ArmDynamics`]) integrated at 1 kHz. Deterministic; the multi-process wiring
//! of this chain is the next step (issue 8).

use exo_cartesian::arm::{ArmStatus, ArmTask, ArmTaskConfig, Refusal, hand_of, swivel_of};
use exo_joint::arm::{ArmPd, ArmPdConfig};
use exo_models::kinematics::arm::wrap;
use exo_models::kinematics::arm7::{Arm7, ArmDynamics, JOINTS};
use serde::Serialize;

/// One outer-loop cycle of a run.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct ReachRow {
    /// Time, s.
    pub t_s: f64,
    /// Hand target, m.
    pub target_m: [f64; 3],
    /// Simulated wrist, m.
    pub wrist_m: [f64; 3],
    /// Wrist position error, m.
    pub error_m: f64,
    /// The simulated arm's swivel angle, rad.
    pub swivel_rad: f64,
    /// The human-like φ for the target pose, rad.
    pub human_like_rad: f64,
    /// Joint angles, rad.
    pub q_rad: [f64; JOINTS],
    /// Holding (a refused pose on the way).
    pub holding: bool,
}

/// What a run did.
#[derive(Clone, Debug, Serialize)]
pub struct ReachSummary {
    /// Simulated time, s.
    pub duration_s: f64,
    /// Largest wrist error, m.
    pub max_error_m: f64,
    /// RMS wrist error, m.
    pub rms_error_m: f64,
    /// Wrist error at the end, m.
    pub final_error_m: f64,
    /// RMS difference between the arm's φ and the human-like φ, degrees.
    pub swivel_rms_deg: f64,
    /// Largest such difference, degrees.
    pub swivel_max_deg: f64,
    /// Outer cycles holding.
    pub holding_cycles: usize,
    /// Joint cycles with a torque clamped.
    pub torque_limited_cycles: u64,
    /// Largest |torque|, N·m.
    pub peak_torque_nm: f64,
    /// Every outer cycle.
    #[serde(skip)]
    pub rows: Vec<ReachRow>,
}

/// Runs the reaching exercise for `duration_s` (default: the exercise plus 0.5 s).
pub fn simulate_reach(
    cfg: &ArmTaskConfig,
    duration_s: Option<f64>,
) -> Result<ReachSummary, Refusal> {
    let arm = Arm7::default();
    let model = ArmDynamics::default();
    let mut task = ArmTask::new(arm, cfg)?;
    let mut pd = ArmPd::new(ArmPdConfig::default(), model);
    let duration = duration_s.unwrap_or(task.duration_s() + 0.5);
    // The arm starts at rest in the start pose, at its human-like φ.
    let first = task.step(0.0, 0.0);
    let mut q = first.angle_rad;
    let mut qd = [0.0; JOINTS];
    let dt = 1e-3;
    let mut reference = first;
    let mut ref_t = 0.0;
    let mut rows = Vec::new();
    let (mut sq, mut max, mut ssq, mut smax, mut n, mut ns) =
        (0.0, 0.0f64, 0.0, 0.0f64, 0usize, 0usize);
    let mut peak = 0.0f64;
    let mut holding = 0;
    let steps = (duration / dt).round() as usize;
    let mut next_outer = 0usize;
    for k in 0..=steps {
        let t = k as f64 * dt;
        if k >= next_outer {
            // The outer loop: the state it sees is the arm now.
            let (w, _) = hand_of(&arm, cfg.side, &q);
            let phi = swivel_of(&arm, cfg.side, &q).unwrap_or(f64::NAN);
            if k > 0 {
                reference = task.step(t, t - ref_t);
            }
            ref_t = t;
            let e = (w - reference.wrist_m).norm();
            let is_holding = matches!(reference.status, ArmStatus::Holding(_));
            holding += usize::from(is_holding);
            if !is_holding {
                sq += e * e;
                max = max.max(e);
                n += 1;
                if phi.is_finite() {
                    let d = wrap(phi - reference.human_like_rad).abs();
                    ssq += d * d;
                    smax = smax.max(d);
                    ns += 1;
                }
            }
            rows.push(ReachRow {
                t_s: t,
                target_m: reference.wrist_m.into(),
                wrist_m: w.into(),
                error_m: e,
                swivel_rad: phi,
                human_like_rad: reference.human_like_rad,
                q_rad: q,
                holding: is_holding,
            });
            next_outer = ((rows.len() as f64) * 1000.0 / 120.0).round() as usize;
        }
        let tau = pd.step(
            &q,
            &qd,
            Some((&reference.angle_rad, &reference.velocity_radps, t - ref_t)),
        );
        peak = tau.iter().fold(peak, |m, x| m.max(x.abs()));
        model.step(&mut q, &mut qd, &tau, dt);
    }
    Ok(ReachSummary {
        duration_s: duration,
        max_error_m: max,
        rms_error_m: if n > 0 {
            (sq / n as f64).sqrt()
        } else {
            f64::NAN
        },
        final_error_m: rows.last().map_or(f64::NAN, |r| r.error_m),
        swivel_rms_deg: if ns > 0 {
            (ssq / ns as f64).sqrt().to_degrees()
        } else {
            f64::NAN
        },
        swivel_max_deg: smax.to_degrees(),
        holding_cycles: holding,
        torque_limited_cycles: pd.limited,
        peak_torque_nm: peak,
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reaching_exercise_keeps_the_hand_within_a_centimetre() {
        let s = simulate_reach(&ArmTaskConfig::default(), None).unwrap();
        eprintln!(
            "max {:.2} mm rms {:.2} mm final {:.2} mm; swivel rms {:.2}° max {:.2}°; peak {:.1} N·m; limited {}",
            s.max_error_m * 1e3,
            s.rms_error_m * 1e3,
            s.final_error_m * 1e3,
            s.swivel_rms_deg,
            s.swivel_max_deg,
            s.peak_torque_nm,
            s.torque_limited_cycles
        );
        // Issue 8: the hand within 1 cm of its target, a human-like φ.
        assert!(s.max_error_m < 0.01, "{} m", s.max_error_m);
        assert!(s.final_error_m < 0.002);
        assert_eq!(s.holding_cycles, 0);
        assert!(s.swivel_max_deg < 2.0);
        // Smooth bounds (refined edges): eq. 6.3 does not jump, no torque saturates.
        assert_eq!(s.torque_limited_cycles, 0);
    }
}
