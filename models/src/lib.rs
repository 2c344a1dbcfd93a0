//! # exo-models: body and signal models shared by several processes
//!
//! Pure numerics: no I/O, no clock, no allocation in anything a stage calls per cycle.
//!
//! - [`arm`]: the 5-DoF upper-limb model of digest 000 (FASTRAK sensors, FK, both IKs).
//! - [`arm7`]: the 7-DoF arm of digest 001: FK, swivel angle, closed-form IK, admissible set, eq. 6.3.
//! - [`arm_calibration`]: the analytic and curve-fitting calibrations of digest 000 §4.
//! - [`fit`]: sphere, plane and circle fits and a bounded Levenberg–Marquardt (calibration).
//! - [`sagittal`]: the planar sagittal model of the lower-limb exoskeleton with its patient
//!   (digest 003 §2.4–2.5): COG kinematics and Jacobian, nonlinear rigid-body dynamics, the ZMP of
//!   the moving chain and the kinematics of a trunk-mounted IMU.
//! - [`reference`]: the thesis's arctan transition primitive with analytic derivatives.
//! - [`lsq`]: damped least squares with a singular-value floor, reporting what it did.
//! - [`filters`]: second-order Butterworth biquads and the complementary pitch filter.
//! - [`butterworth`]: Butterworth filters of any order as second-order sections, causal and
//!   zero-phase (matching `scipy.signal`).
//! - [`support`]: centre of pressure from load cells and the support polygon.
//! - [`emg`]: the surface-EMG chain per channel (band-pass, notch, envelope, RMS, health).
//! - [`nmf`]: muscle-synergy extraction by non-negative matrix factorisation, VAF.
//! - [`nnls`]: allocation-free non-negative least squares (online synergy activations).
//! - [`mlp`]: a multilayer perceptron with Adam training and early stopping.
//! - [`rng`]: the seeded generator of the offline fits.
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

pub mod arm;
pub mod arm7;
pub mod arm_calibration;
pub mod attitude;
pub mod butterworth;
pub mod emg;
pub mod filters;
pub mod fit;
pub mod lsq;
pub mod madgwick;
pub mod mlp;
pub mod nmf;
pub mod nnls;
pub mod observer;
pub mod reference;
pub mod rng;
pub mod sagittal;
pub mod sts;
pub mod support;

/// Standard gravity, m/s².
pub const G: f64 = 9.81;
