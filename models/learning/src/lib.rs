//! # exo-learning: what is fitted to data.
//!
//! Pure numerics: no I/O, no clock, no allocation in anything a stage calls per cycle.
//!
//! - [`nmf`]: muscle-synergy extraction by non-negative matrix factorisation, VAF.
//! - [`nnls`]: allocation-free non-negative least squares (online synergy activations).
//! - [`mlp`]: a multilayer perceptron with Adam training and early stopping.
//! - [`ridge`]: ridge regression, the linear baseline.
//! - [`rng`]: the seeded generator of the offline fits.
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

pub mod mlp;
pub mod nmf;
pub mod nnls;
pub mod ridge;
pub mod rng;
