//! # exo-chain: the chain without IPC
//!
//! Everything about a run that needs no process and no shared memory:
//!
//! - [`config`]: the whole configuration of a run ([`config::ExoConfig`]: `[runtime]` and a
//!   section per stage), loaded, overridden (`--set`) and validated;
//! - [`scenario`]: the thesis's exercises as shipped configuration overlays;
//! - [`bus`]: the simulator's wiring: a mailbox per stage input of the profile's topology
//!   table, every message routed by it, every mismatch between a stage and the table recorded;
//! - [`sim`]: every stage's node in the table's order on a virtual 1 kHz clock (`exo simulate`,
//!   most tests, the synergy training protocol);
//! - [`reach`]: the upper limb's reaching chain in lock-step (`exo arm reach`);
//! - [`report`]: what a run or a simulation writes (the signal CSV, the exercise plots).
//!
//! It depends on the stage libraries (never their `process` feature), on the model crates and on
//! `exo-plot`; never on iceoryx2 or `exo-runtime` (checked in CI).
#![deny(missing_docs)]

pub mod bus;
pub mod config;
pub mod reach;
pub mod report;
pub mod scenario;
pub mod sim;

pub use config::{ExoConfig, LoadError};
