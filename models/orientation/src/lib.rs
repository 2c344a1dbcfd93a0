//! # exo-orientation: IMU orientation.
//!
//! Pure numerics: no I/O, no clock, no allocation in anything a stage calls per cycle.
//!
//! - [`madgwick`]: the Madgwick IMU/MARG filter.
//! - [`attitude`]: quaternion helpers, Euler angles, frames (NWU → ENU).
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

pub mod attitude;
pub mod madgwick;
