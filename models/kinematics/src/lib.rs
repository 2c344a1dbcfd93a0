//! # exo-kinematics: arm kinematics and calibration.
//!
//! Pure numerics: no I/O, no clock, no allocation in anything a stage calls per cycle.
//!
//! - [`arm`]: the 5-DoF upper-limb model of digest 000 (FASTRAK sensors, FK, both IKs).
//! - [`arm7`]: the 7-DoF arm of digest 001: FK, swivel angle, closed-form IK,
//!   admissible set, eq. 6.3.
//! - [`arm_map`]: the 7-DoF configuration as the 5-DoF model's angles (and back).
//! - [`arm_calibration`]: the analytic and curve-fitting calibrations of digest 000 §4.
//! - [`fit`]: sphere, plane and circle fits and a bounded Levenberg–Marquardt.
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

pub mod arm;
pub mod arm7;
pub mod arm_calibration;
pub mod arm_map;
pub mod fit;
