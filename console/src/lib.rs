//! # exo-console: the therapist's page
//!
//! `exo console` (and `exo run --console`) is a process of its own beside the chain: it reads
//! the domain through iceoryx2 subscribers like any other tool (never the 1 kHz topics, only
//! their mirrors), samples what a screen needs and streams it to each open page over a
//! WebSocket; it sends settings through exactly `exo set`'s validation
//! ([`exo_supervisor::set`]) and the emergency stop on its own topic
//! ([`exo_types::topology::Topic::Stop`]), which the joint stage obeys: the console asks, the
//! joint stage decides the hold.
//!
//! - [`http`]: the HTTP/1.1 it speaks (bounded, pure).
//! - [`access`]: loopback by default; another address needs a token for every change.
//! - [`telemetry`]: the newest messages sampled into the page's series (pure).
//! - [`report`]: the end-of-session report, one HTML file (pure).
//! - [`server`]: the process: the domain's thread, the acceptor, one thread per connection.
//! - [`stop`]: `exo stop`, the same stop from a terminal, confirmed by the joint stage.

pub mod access;
pub mod http;
pub mod report;
pub mod server;
pub mod stop;
pub mod telemetry;

pub use server::{ConsoleError, ConsoleOptions, ConsoleOutcome, serve};
