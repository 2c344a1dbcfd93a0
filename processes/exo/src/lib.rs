//! # exo: the exo-pipeline command line
//!
//! `exo run` launches the six processes and supervises them; `exo simulate` runs the same
//! stages in lock-step in one process; `exo config` shows and checks configurations;
//! `exo stage NAME` is how `exo run` starts each child (one binary, six processes).

pub mod config;
pub mod report;
pub mod sim;
