//! # exo-analysis: offline movement analysis.
//!
//! Pure numerics: no I/O, no clock, no allocation in anything a stage calls per cycle.
//!
//! - [`sts`]: sit-to-stand transitions and their metrics (digest 004).
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

pub mod sts;
