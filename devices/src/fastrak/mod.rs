//! The Polhemus FASTRAK (FASTRAK manual OPM00PI002 Rev. G; reference-implementations §6.1):
//! [`record`] for what the device sends, [`command`] for what the host sends it.

pub mod command;
pub mod record;

pub use command::{Command, CommandDecoder, Decoded};
pub use record::{
    Counters, Item, Layout, LayoutError, MAX_ITEMS, MAX_RECORD, Parser, Record, encode,
};
