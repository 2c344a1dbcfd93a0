//! The drives process: the SLCAN adapter on its serial port ([`SlcanLink`]), the drives'
//! start-up, then [`DrivesNode`] on absolute deadlines at the SYNC rate. On the way out every
//! drive is sent disable voltage, and the run's bus counters are logged.

use crate::config::Config;
use crate::master::{Link, LinkError, Master, start_up};
use crate::node::DrivesNode;
use exo_devices::can::Frame;
use exo_devices::canopen::{NodeId, cw, rpdo_id};
use exo_devices::slcan::{Command, Line, LineSplitter, MAX_LINE, Personality, Reply, bitrate_code};
use exo_runtime::args::StageArgs;
use exo_runtime::clock;
use exo_runtime::node::{Periodically, run_periodic};
use exo_runtime::{StageError, run_stage};
use exo_types::{MonoTime, Stage};
use std::collections::VecDeque;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

/// The stand-alone binary's entry point.
pub fn main() -> ExitCode {
    ExitCode::from(run(exo_runtime::args::parse()))
}

/// What the link counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Frames written.
    pub sent: u64,
    /// Frames received.
    pub received: u64,
    /// Lines that did not parse, or replies the host does not expect.
    pub bad_lines: u64,
    /// BELs: commands the adapter refused.
    pub refused: u64,
}

/// An SLCAN adapter (Lawicel or CANable) on a serial port.
pub struct SlcanLink {
    tty: serialport::TTYPort,
    split: LineSplitter,
    pending: VecDeque<Frame>,
    counters: LinkCounters,
    /// Whether the adapter answers commands (Lawicel) or not (CANable).
    acknowledges: bool,
    /// The lines of one exchange, reused.
    out: Vec<u8>,
}

/// `@domain/NAME` → the file in the domain folder; anything else as given.
pub fn resolve_port(port: &str, domain_root: &Path) -> PathBuf {
    exo_runtime::domain::resolve_in(port, domain_root)
}

impl SlcanLink {
    /// Opens `port` (retrying until `give_up` while it does not exist yet: the plant creates
    /// the emulated adapter's), closes the channel, sets `bitrate_bps` and opens it.
    pub fn open(
        port: &Path,
        adapter: crate::config::Adapter,
        bitrate_bps: u32,
        give_up: MonoTime,
        stop: &dyn Fn() -> bool,
    ) -> Result<Self, LinkError> {
        let tty = loop {
            match serialport::new(port.to_string_lossy(), 115_200)
                .timeout(Duration::from_millis(50))
                .open_native()
            {
                Ok(t) => break t,
                Err(e) if clock::now() >= give_up || stop() => {
                    return Err(LinkError::Io(std::io::Error::other(format!(
                        "cannot open {}: {e}",
                        port.display()
                    ))));
                }
                Err(_) => {
                    clock::sleep_until(clock::now().plus_secs(0.02));
                }
            }
        };
        let mut link = Self {
            tty,
            split: LineSplitter::default(),
            pending: VecDeque::new(),
            counters: LinkCounters::default(),
            acknowledges: adapter.personality() == Personality::Lawicel,
            out: Vec::with_capacity(8 * MAX_LINE),
        };
        let code = bitrate_code(bitrate_bps, adapter.personality())
            .ok_or(LinkError::Refused("the bitrate (no SLCAN code)"))?;
        // Close first (an adapter left open refuses S), whatever it answers.
        link.command(&Command::Close, "close")?;
        if !link.command(&Command::Bitrate(code), "the bitrate")? {
            return Err(LinkError::Refused("the bitrate"));
        }
        if !link.command(&Command::Open, "open")? {
            return Err(LinkError::Refused("open"));
        }
        Ok(link)
    }

    /// Sends one command and waits up to 100 ms for its CR (true) or BEL (false); true at
    /// once for an adapter that acknowledges nothing.
    fn command(&mut self, c: &Command, what: &'static str) -> Result<bool, LinkError> {
        let mut line = [0u8; MAX_LINE];
        let n = c.encode(&mut line);
        self.tty.write_all(&line[..n])?;
        if !self.acknowledges {
            return Ok(true);
        }
        let until = clock::now().plus_secs(0.1);
        let mut answer = None;
        while answer.is_none() && clock::now() < until {
            let mut buf = [0u8; 256];
            let n = self.read_some(&mut buf, until)?;
            let mut frames = Vec::new();
            let mut bad = 0;
            self.split.push(&buf[..n], &mut |l| match l {
                Line::Bell => answer = Some(false),
                Line::Text(t) => match Reply::parse(t) {
                    Ok(Reply::Ok) => answer = Some(true),
                    Ok(Reply::Frame { frame, .. }) => frames.push(frame),
                    Ok(_) => {}
                    Err(_) => bad += 1,
                },
            });
            self.counters.bad_lines += bad;
            self.pending.extend(frames);
        }
        match answer {
            Some(a) => Ok(a),
            None => Err(LinkError::Io(std::io::Error::new(
                std::io::ErrorKind::TimedOut,
                format!("no answer from the adapter to {what}"),
            ))),
        }
    }

    /// Reads what is there, waiting until `until` at most; 0 on a timeout.
    fn read_some(&mut self, buf: &mut [u8], until: MonoTime) -> Result<usize, LinkError> {
        let left = until.0.saturating_sub(clock::now().0);
        if left == 0 {
            return Ok(0);
        }
        let _ = serialport::SerialPort::set_timeout(&mut self.tty, Duration::from_nanos(left));
        match self.tty.read(buf) {
            Ok(0) => Err(LinkError::Io(std::io::Error::new(
                std::io::ErrorKind::UnexpectedEof,
                "the adapter's port ended",
            ))),
            Ok(n) => Ok(n),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted
                ) =>
            {
                Ok(0)
            }
            Err(e) => Err(LinkError::Io(e)),
        }
    }

    /// What the link counted.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }
}

impl Link for SlcanLink {
    fn bad_lines(&self) -> u64 {
        self.counters.bad_lines
    }

    fn exchange(
        &mut self,
        out: &[Frame],
        wait: Duration,
        on: &mut dyn FnMut(&Frame) -> bool,
    ) -> Result<(), LinkError> {
        // One write for the cycle's lines, in a buffer kept between cycles (no allocation in
        // the 1 kHz loop once it has held a cycle's frames).
        self.out.clear();
        let mut line = [0u8; MAX_LINE];
        for f in out {
            let n = Command::Transmit(*f).encode(&mut line);
            self.out.extend_from_slice(&line[..n]);
        }
        if !self.out.is_empty() {
            self.tty.write_all(&self.out)?;
            self.counters.sent += out.len() as u64;
        }
        // What arrived after the last exchange was done goes first.
        while let Some(f) = self.pending.pop_front() {
            if on(&f) {
                return Ok(());
            }
        }
        let until = MonoTime(clock::now().0 + wait.as_nanos() as u64);
        let mut buf = [0u8; 512];
        let mut done = false;
        loop {
            // Until `on` is satisfied, wait for the answers; then take what is already there
            // without waiting, so that nothing piles up in the line between cycles.
            let n = self.read_some(&mut buf, if done { clock::now() } else { until })?;
            if n == 0 {
                return Ok(());
            }
            let (mut bad, mut refused, mut got) = (0, 0, 0);
            self.split.push(&buf[..n], &mut |l| match l {
                Line::Bell => refused += 1,
                Line::Text(t) => match Reply::parse(t) {
                    Ok(Reply::Frame { frame, .. }) => {
                        got += 1;
                        done |= on(&frame);
                    }
                    Ok(Reply::Ok | Reply::Transmitted { .. }) => {}
                    Ok(_) | Err(_) => bad += 1,
                },
            });
            self.counters.received += got;
            self.counters.bad_lines += bad;
            self.counters.refused += refused;
        }
    }
}

/// `exo drives probe`: opens the adapter on `port` and reads what each of `cfg`'s drives
/// says about itself ([`crate::master::probe`]); waits `open_timeout_s` for the port at most.
pub fn probe_port(cfg: &Config, port: &Path) -> Result<Vec<crate::master::Probed>, LinkError> {
    let give_up = clock::now().plus_secs(cfg.open_timeout_s);
    let mut link = SlcanLink::open(port, cfg.adapter, cfg.bitrate_bps, give_up, &|| false)?;
    crate::master::probe(cfg, &mut link)
}

/// Runs the drives process.
pub fn run(args: StageArgs) -> u8 {
    run_stage(Stage::Drives, args, |ctx| {
        let cfg: Config = ctx.section(Config::validate)?;
        let port = resolve_port(&cfg.port, ctx.domain.root());
        let give_up = clock::now().plus_secs(cfg.open_timeout_s);
        let mut link = SlcanLink::open(
            &port,
            cfg.adapter,
            cfg.bitrate_bps,
            give_up,
            &exo_runtime::signals::requested,
        )
        .map_err(|e| StageError::runtime("the CAN adapter", std::io::Error::other(e)))?;
        tracing::info!(
            "drives: SLCAN adapter on {} open at {} bit/s",
            port.display(),
            cfg.bitrate_bps
        );
        let report = start_up(&cfg, &mut link)
            .map_err(|e| StageError::runtime("drive start-up", std::io::Error::other(e)))?;
        tracing::info!(
            "drives: {} drives configured ({} SDO requests), operational",
            report.drives,
            report.sdo_requests
        );
        // The drives count as operational from the first cycle (the loop's ports open first).
        let master = Master::new(&cfg);
        let mut node = DrivesNode::new(master, link);
        let how = Periodically {
            deferred_offset_ns: 0,
            first_after_a_period: true,
            // Late by a period or more: skip ahead rather than send SYNCs back to back.
            max_catch_up: 0,
            helper_outputs: &[],
        };
        let result = run_periodic(ctx, &mut node, how);
        let m = node.master();
        let (errors, last) = node.link_errors();
        let k = m.counters();
        let l = node.link().counters();
        tracing::info!(
            "drives: {} cycles, {} TPDOs, {} heartbeats, {} EMCYs, {} late replies, {} bad frames, {} trips ({:?}), {} re-enables; link: {} sent, {} received, {} bad lines, {} refused, {errors} errors{}",
            k.cycles,
            k.tpdos,
            k.heartbeats,
            k.emcys,
            k.late_replies,
            k.bad_frames,
            k.trips,
            m.first_trip(),
            k.re_enables,
            l.sent,
            l.received,
            l.bad_lines,
            l.refused,
            last.map(|e| format!(" (last: {e})")).unwrap_or_default()
        );
        // Every drive off on the way out (the drives' RPDO deadline would do it too).
        let off: Vec<Frame> = cfg
            .joints
            .iter()
            .filter_map(|j| {
                let n = NodeId::new(j.node_id)?;
                let mut b = [0u8; 4];
                b[..2].copy_from_slice(&cw::DISABLE_VOLTAGE.to_le_bytes());
                Frame::data(rpdo_id(1, n), &b)
            })
            .collect();
        let mut link = node;
        let _ = link_exchange(&mut link, &off);
        result
    })
}

fn link_exchange(node: &mut DrivesNode<SlcanLink>, frames: &[Frame]) -> Result<(), LinkError> {
    node.link_mut()
        .exchange(frames, Duration::ZERO, &mut |_| true)
}
