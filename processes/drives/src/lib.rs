//! # exo-drives: the drive side on a CAN bus
//!
//! The drives process takes the plant's place in the topology when `runtime.devices =
//! "emulated"` (`exo_types::topology::chain_of`): it subscribes to the joint stage's torque
//! commands and publishes the joint states, speaking CANopen CiA 402 to one drive per joint.
//!
//! - [`config`]: `[drives]`, the link, the bus timing and each joint's drive with its units
//!   (encoder increments, per mille of rated torque, gear), converted to SI here and nowhere
//!   else;
//! - [`guard`]: what every drive side does with the joint stage's torque commands
//!   (acceptance, watchdog, trip latch), this process's and the plant's simulated drives' alike.
//! - [`master`]: start-up (NMT, SDO configuration of mode, limits, heartbeat, PDO mappings),
//!   each cycle's frames (RPDO1 controlword and target torque, SYNC), what the drives send
//!   (TPDOs, heartbeats, EMCYs), and the safety decision: the joint stage's command through
//!   the same guard as the simulated drives ([`guard`]), and every drive off,
//!   latched, on a drive's fault, emergency, lost heartbeat or lost process data;
//! - [`node`]: the stage on the chain (one cycle per SYNC period over a [`master::Link`]).
//!
//! The library has no clock and no I/O; the `process` feature adds the SLCAN link over a
//! serial port and the loop (`process`).
#![deny(missing_docs)]

pub mod config;
pub mod guard;
pub mod master;
pub mod node;
#[cfg(feature = "process")]
pub mod process;

pub use config::Config;
