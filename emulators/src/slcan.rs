//! An SLCAN adapter emulated on a pseudo-terminal: the host's driver opens the slave side as
//! it would `/dev/ttyACM0`, and every line is answered as the adapter's personality does
//! ([`crate::slcan_adapter::Adapter`]); a frame the host transmits goes to `bus`, and whatever
//! frame the bus answers comes back to the host as a received line. The drives' CAN link
//! tested without a kernel CAN driver (this machine has no vcan).

use crate::slcan_adapter::Adapter;
use exo_devices::slcan::{Command, Frame, Line, LineSplitter, MAX_LINE, SplitCounters};
use exo_runtime::clock;
use exo_runtime::pty::PtyMaster;
use std::time::Duration;

/// What the emulated adapter did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SlcanCounters {
    /// The line splitter's counts (lines, discarded).
    pub lines: SplitCounters,
    /// Lines refused (they did not parse).
    pub refused: u64,
    /// Frames the host transmitted onto the bus.
    pub transmitted: u64,
    /// Frames handed to the host.
    pub received: u64,
    /// Reply bytes the line would not take (the host was not reading).
    pub unwritten: u64,
}

/// The bus behind the adapter: it takes each frame the host transmits and hands every frame
/// it answers with to the second argument (an emulated drive's SDO response, a TPDO on SYNC).
pub type Bus<'a> = dyn FnMut(&Frame, &mut dyn FnMut(Frame)) + 'a;

/// What the bus sends on its own (heartbeats, EMCYs): each frame to the argument.
pub type Spontaneous<'a> = dyn FnMut(&mut dyn FnMut(Frame)) + 'a;

/// How long a read waits for the host before the stop flag and the bus's own frames are
/// looked at again.
const READ_WAIT: Duration = Duration::from_millis(5);

/// Serves `adapter` on `master` until `stop()`: reads what the host sends (poll(2), no
/// spinning), answers every line, puts transmitted frames on `bus` (which hands each frame
/// the bus answers with to its second argument) and returns them to the host, stamped with
/// the adapter's millisecond clock when timestamps are on. After each read (or 5 ms without
/// one) `spontaneous` hands over what the bus sends on its own (heartbeats, EMCYs); `noise`
/// may then add to the bytes about to be written (a staged fault's garbage on the line).
pub fn serve_slcan(
    master: &PtyMaster,
    adapter: &mut Adapter,
    bus: &mut Bus<'_>,
    spontaneous: &mut Spontaneous<'_>,
    noise: &mut dyn FnMut(&mut Vec<u8>),
    stop: &dyn Fn() -> bool,
) -> std::io::Result<SlcanCounters> {
    let start = clock::now();
    let mut split = LineSplitter::default();
    let mut k = SlcanCounters::default();
    let mut input = [0u8; 256];
    let mut out: Vec<u8> = Vec::with_capacity(4 * MAX_LINE);
    while !stop() {
        let n = master.read(&mut input, READ_WAIT)?;
        out.clear();
        let mut line = [0u8; MAX_LINE];
        let now_ms = clock::now().0.saturating_sub(start.0) / 1_000_000;
        spontaneous(&mut |f| {
            if let Some(r) = adapter.received(&f, now_ms) {
                k.received += 1;
                let len = r.encode(&mut line);
                out.extend_from_slice(&line[..len]);
            }
        });
        split.push(&input[..n], &mut |l| {
            let Line::Text(t) = l else {
                return; // a host never sends BEL; nothing to answer
            };
            let cmd = Command::parse(t);
            k.refused += u64::from(cmd.is_err());
            let answer = adapter.handle(cmd);
            let mut line = [0u8; MAX_LINE];
            if let Some(r) = answer.reply {
                let len = r.encode(&mut line);
                out.extend_from_slice(&line[..len]);
            }
            if let Some(f) = answer.transmit {
                k.transmitted += 1;
                let now_ms = clock::now().0.saturating_sub(start.0) / 1_000_000;
                let adapter = &*adapter;
                bus(&f, &mut |back| {
                    if let Some(r) = adapter.received(&back, now_ms) {
                        k.received += 1;
                        let len = r.encode(&mut line);
                        out.extend_from_slice(&line[..len]);
                    }
                });
            }
        });
        noise(&mut out);
        let mut at = 0;
        while at < out.len() {
            let w = master.write(&out[at..])?;
            if w == 0 {
                k.unwritten += (out.len() - at) as u64;
                break;
            }
            at += w;
        }
    }
    k.lines = split.counters();
    Ok(k)
}
