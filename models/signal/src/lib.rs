//! # exo-signal: filters and the surface-EMG chain.
//!
//! Pure numerics: no I/O, no clock, no allocation in anything a stage calls per cycle.
//!
//! - [`butterworth`]: Butterworth filters of any order as second-order sections, causal
//!   and zero-phase (matching `scipy.signal`).
//! - [`filters`]: second-order Butterworth biquads and the complementary pitch filter.
//! - [`emg`]: the surface-EMG chain per channel (band-pass, notch, envelope, RMS, health).
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

pub mod butterworth;
pub mod emg;
pub mod filters;
