//! # exo-models: body and signal models shared by several processes
//!
//! Pure numerics: no I/O, no clock, no allocation in anything a stage calls per cycle. Grouped
//! by field:
//!
//! - [`signal`]: filters and the surface-EMG chain.
//!   - [`signal::butterworth`]: Butterworth filters of any order as second-order sections, causal
//!     and zero-phase (matching `scipy.signal`).
//!   - [`signal::filters`]: second-order Butterworth biquads and the complementary pitch filter.
//!   - [`signal::emg`]: the surface-EMG chain per channel (band-pass, notch, envelope, RMS, health).
//! - [`orientation`]: IMU orientation.
//!   - [`orientation::madgwick`]: the Madgwick IMU/MARG filter.
//!   - [`orientation::attitude`]: quaternion helpers, Euler angles, frames (NWU → ENU).
//! - [`kinematics`]: arm kinematics and calibration.
//!   - [`kinematics::arm`]: the 5-DoF upper-limb model of digest 000 (FASTRAK sensors, FK, both IKs).
//!   - [`kinematics::arm7`]: the 7-DoF arm of digest 001: FK, swivel angle, closed-form IK,
//!     admissible set, eq. 6.3.
//!   - [`kinematics::arm_calibration`]: the analytic and curve-fitting calibrations of digest 000 §4.
//!   - [`kinematics::fit`]: sphere, plane and circle fits and a bounded Levenberg–Marquardt.
//! - [`learning`]: what is fitted to data.
//!   - [`learning::nmf`]: muscle-synergy extraction by non-negative matrix factorisation, VAF.
//!   - [`learning::nnls`]: allocation-free non-negative least squares (online synergy activations).
//!   - [`learning::mlp`]: a multilayer perceptron with Adam training and early stopping.
//!   - [`learning::rng`]: the seeded generator of the offline fits.
//! - [`body`]: the lower-limb body and its control.
//!   - [`body::sagittal`]: the planar sagittal model of the lower-limb exoskeleton with its patient
//!     (digest 003 §2.4–2.5): COG kinematics and Jacobian, nonlinear rigid-body dynamics, the ZMP
//!     of the moving chain and the kinematics of a trunk-mounted IMU.
//!   - [`body::reference`]: the thesis's arctan transition primitive with analytic derivatives.
//!   - [`body::lsq`]: damped least squares with a singular-value floor, reporting what it did.
//!   - [`body::support`]: centre of pressure from load cells and the support polygon.
//!   - [`body::observer`]: the COG–ZMP state observer (kinematic COG fused with the centre of
//!     pressure, digest 003 §5.3).
//! - [`analysis`]: offline movement analysis.
//!   - [`analysis::sts`]: sit-to-stand transitions and their metrics (digest 004).
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

/// Filters and the surface-EMG chain.
pub mod signal {
    pub mod butterworth;
    pub mod emg;
    pub mod filters;
}

/// IMU orientation.
pub mod orientation {
    pub mod attitude;
    pub mod madgwick;
}

/// Arm kinematics and calibration.
pub mod kinematics {
    pub mod arm;
    pub mod arm7;
    pub mod arm_calibration;
    pub mod fit;
}

/// What is fitted to data.
pub mod learning {
    pub mod mlp;
    pub mod nmf;
    pub mod nnls;
    pub mod rng;
}

/// The lower-limb body and its control.
pub mod body {
    pub mod lsq;
    pub mod observer;
    pub mod reference;
    pub mod sagittal;
    pub mod support;
}

/// Offline movement analysis.
pub mod analysis {
    pub mod sts;
}

/// Standard gravity, m/s².
pub const G: f64 = 9.81;
