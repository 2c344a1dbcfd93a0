//! SLCAN, the Lawicel ASCII protocol of serial-line CAN adapters (CANable, USBtin, CANUSB;
//! devices.md §3): every command and every received frame is one text line ending in CR, an
//! error is a lone BEL. [`LineSplitter`] cuts a byte stream into lines; [`Command`] is what a
//! host sends, [`Reply`] what an adapter sends back, each with its parser and encoder, in the
//! two personalities devices.md describes (an adapter's side of the conversation is the
//! emulators' `exo_emulators::slcan_adapter`).
//!
//! Frames are classic CAN (0–8 data bytes): a length code above 8 (CAN FD) is refused.
//! Received frames may carry the adapter's millisecond timestamp (`Z1`: four hex digits,
//! 0000–EA5F, wrapping every 60 s). Hex is read in either case and written in upper case.

/// The longest line either side sends, CR included: an extended frame with 8 data bytes and
/// a timestamp is 30 characters and its CR (`T1111222281122334455667788EA5F\r`).
pub const MAX_LINE: usize = 31;

/// CR: the end of every line, and an adapter's "OK".
pub const CR: u8 = b'\r';
/// BEL: an adapter's "error".
pub const BEL: u8 = 0x07;

/// The largest timestamp an adapter sends, ms (it wraps to 0 after 59 999).
pub const MAX_TIMESTAMP_MS: u16 = 0xEA5F;

pub use crate::can::{CanId, Frame};

/// Why a line was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LineError {
    /// The first character names no command or reply.
    #[error("unknown line type {0:?}")]
    Unknown(char),
    /// A character that must be a hex digit is not.
    #[error("{0:?} is not a hex digit")]
    NotHex(char),
    /// Too few or too many characters for what the line's type carries.
    #[error("a {kind} line of {len} characters")]
    Length {
        /// The line's type.
        kind: char,
        /// Its length without the CR.
        len: usize,
    },
    /// A standard identifier above 0x7FF or an extended one above 0x1FFFFFFF.
    #[error("identifier 0x{0:X} out of range")]
    IdOutOfRange(u32),
    /// A data length code above 8 (a CAN FD length).
    #[error("data length code {0} (classic CAN: 0-8)")]
    LengthCode(u8),
    /// A timestamp above 0xEA5F (59 999 ms).
    #[error("timestamp 0x{0:X} above 0xEA5F")]
    Timestamp(u16),
    /// A bitrate code above 9 (`Sn`).
    #[error("bitrate code S{0}")]
    BitrateCode(u8),
    /// A switch other than 0 or 1 (`Zn`).
    #[error("switch {0:?} (0 or 1)")]
    Switch(char),
}

/// What a host sends an adapter (devices.md §3.1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// A bare CR (python-can sends one for the CAN FD data bitrate it does not set).
    Empty,
    /// `Sn`: a standard bitrate by its code (see [`bitrate_bps`]).
    Bitrate(u8),
    /// `sxxyy`: the SJA1000's BTR0 and BTR1.
    Btr(u8, u8),
    /// `O`: open the channel.
    Open,
    /// `L`: open it listen-only.
    ListenOnly,
    /// `C`: close it.
    Close,
    /// `t`, `T`, `r`, `R`: transmit a frame.
    Transmit(Frame),
    /// `F`: the status flags.
    Status,
    /// `V`: the version.
    Version,
    /// `N`: the serial number.
    Serial,
    /// `Zn`: timestamps on received frames off or on.
    Timestamps(bool),
    /// `Mxxxxxxxx`: the acceptance code.
    AcceptanceCode(u32),
    /// `mxxxxxxxx`: the acceptance mask.
    AcceptanceMask(u32),
}

/// What an adapter sends a host.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reply {
    /// A received frame, with the adapter's timestamp if timestamps are on.
    Frame {
        /// The frame.
        frame: Frame,
        /// Milliseconds, 0–59 999.
        timestamp_ms: Option<u16>,
    },
    /// A bare CR: the last command was accepted.
    Ok,
    /// A BEL: the last command was refused.
    Error,
    /// `z` / `Z`: a standard / extended frame was queued for transmission (CANUSB).
    Transmitted {
        /// Whether it was an extended frame.
        extended: bool,
    },
    /// `Fxx`: the status flags (bit 0 RX FIFO full, 1 TX FIFO full, 2 error warning, 3 data
    /// overrun, 5 error passive, 6 arbitration lost, 7 bus error).
    Status(u8),
    /// `V…`: the version, as sent (up to [`MAX_LINE`] − 2 bytes; `len` of them used).
    Version {
        /// The characters after `V`.
        text: [u8; MAX_LINE - 2],
        /// How many.
        len: u8,
    },
    /// `N…`: the serial number, as sent.
    Serial {
        /// The characters after `N`.
        text: [u8; MAX_LINE - 2],
        /// How many.
        len: u8,
    },
}

/// Standard bitrate codes differ between adapters at S7 (devices.md §3.1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Personality {
    /// Lawicel's protocol as written: S7 = 800 kbit/s, every command answered CR or BEL.
    #[default]
    Lawicel,
    /// The CANable's stock firmware: S7 = 750 kbit/s, no acknowledgements at all, no `F`, `N`,
    /// `Z`, `s`.
    Canable,
}

/// The bitrate of code `Sn`, bit/s (S9 = 83.3 kbit/s, the common extension).
pub fn bitrate_bps(code: u8, p: Personality) -> Option<u32> {
    Some(match code {
        0 => 10_000,
        1 => 20_000,
        2 => 50_000,
        3 => 100_000,
        4 => 125_000,
        5 => 250_000,
        6 => 500_000,
        7 if p == Personality::Canable => 750_000,
        7 => 800_000,
        8 => 1_000_000,
        9 => 83_300,
        _ => return None,
    })
}

/// The code `Sn` of bitrate `bps`, if the adapter has one.
pub fn bitrate_code(bps: u32, p: Personality) -> Option<u8> {
    (0..=9).find(|c| bitrate_bps(*c, p) == Some(bps))
}

fn hex_value(b: u8) -> Result<u8, LineError> {
    match b {
        b'0'..=b'9' => Ok(b - b'0'),
        b'a'..=b'f' => Ok(b - b'a' + 10),
        b'A'..=b'F' => Ok(b - b'A' + 10),
        _ => Err(LineError::NotHex(char::from(b))),
    }
}

fn hex(s: &[u8]) -> Result<u32, LineError> {
    s.iter()
        .try_fold(0u32, |acc, b| Ok((acc << 4) | u32::from(hex_value(*b)?)))
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// Writes `v` as `digits` upper-case hex digits at `out[at..]`; returns the end.
fn put_hex(out: &mut [u8; MAX_LINE], at: usize, v: u32, digits: usize) -> usize {
    for i in 0..digits {
        out[at + i] = HEX[((v >> (4 * (digits - 1 - i))) & 0xF) as usize];
    }
    at + digits
}

/// A frame line's body after its type letter: identifier, length code, data, and (replies
/// only) a timestamp.
fn parse_frame(line: &[u8], timestamp: bool) -> Result<(Frame, Option<u16>), LineError> {
    let kind = line[0];
    let (extended, remote) = match kind {
        b't' => (false, false),
        b'T' => (true, false),
        b'r' => (false, true),
        _ => (true, true), // 'R'
    };
    let id_digits = if extended { 8 } else { 3 };
    let bad_len = LineError::Length {
        kind: char::from(kind),
        len: line.len(),
    };
    let head = 1 + id_digits + 1;
    if line.len() < head {
        return Err(bad_len);
    }
    let raw = hex(&line[1..1 + id_digits])?;
    let id = if extended {
        CanId::extended(raw)
    } else {
        u16::try_from(raw).ok().and_then(CanId::standard)
    }
    .ok_or(LineError::IdOutOfRange(raw))?;
    let len = hex_value(line[head - 1])?;
    if len > 8 {
        return Err(LineError::LengthCode(len));
    }
    let data_digits = if remote { 0 } else { 2 * usize::from(len) };
    let rest = line.len() - head;
    let ts = match rest.checked_sub(data_digits) {
        Some(0) => None,
        Some(4) if timestamp => {
            let t = hex(&line[head + data_digits..])? as u16;
            if t > MAX_TIMESTAMP_MS {
                return Err(LineError::Timestamp(t));
            }
            Some(t)
        }
        _ => return Err(bad_len),
    };
    let mut data = [0u8; 8];
    for (i, d) in data.iter_mut().take(data_digits / 2).enumerate() {
        *d = hex(&line[head + 2 * i..head + 2 * i + 2])? as u8;
    }
    Ok((
        Frame {
            id,
            remote,
            len,
            data,
        },
        ts,
    ))
}

/// Writes a frame line (type letter, identifier, length, data, timestamp; no CR).
fn put_frame(out: &mut [u8; MAX_LINE], frame: &Frame, timestamp_ms: Option<u16>) -> usize {
    let (letter, digits) = match (frame.id, frame.remote) {
        (CanId::Standard(_), false) => (b't', 3),
        (CanId::Extended(_), false) => (b'T', 8),
        (CanId::Standard(_), true) => (b'r', 3),
        (CanId::Extended(_), true) => (b'R', 8),
    };
    out[0] = letter;
    let mut at = put_hex(out, 1, frame.id.raw(), digits);
    at = put_hex(out, at, u32::from(frame.len.min(8)), 1);
    for b in frame.bytes() {
        at = put_hex(out, at, u32::from(*b), 2);
    }
    if let Some(t) = timestamp_ms {
        at = put_hex(out, at, u32::from(t.min(MAX_TIMESTAMP_MS)), 4);
    }
    at
}

impl Command {
    /// Parses one line (without its CR).
    pub fn parse(line: &[u8]) -> Result<Command, LineError> {
        let Some(&first) = line.first() else {
            return Ok(Command::Empty);
        };
        let len_err = || LineError::Length {
            kind: char::from(first),
            len: line.len(),
        };
        let exactly = |n: usize| {
            if line.len() == n {
                Ok(())
            } else {
                Err(len_err())
            }
        };
        Ok(match first {
            b'S' => {
                exactly(2)?;
                let c = hex_value(line[1])?;
                if c > 9 {
                    return Err(LineError::BitrateCode(c));
                }
                Command::Bitrate(c)
            }
            b's' => {
                exactly(5)?;
                Command::Btr(hex(&line[1..3])? as u8, hex(&line[3..5])? as u8)
            }
            b'O' => exactly(1).map(|()| Command::Open)?,
            b'L' => exactly(1).map(|()| Command::ListenOnly)?,
            b'C' => exactly(1).map(|()| Command::Close)?,
            b'F' => exactly(1).map(|()| Command::Status)?,
            b'V' => exactly(1).map(|()| Command::Version)?,
            b'N' => exactly(1).map(|()| Command::Serial)?,
            b'Z' => {
                exactly(2)?;
                match line[1] {
                    b'0' => Command::Timestamps(false),
                    b'1' => Command::Timestamps(true),
                    c => return Err(LineError::Switch(char::from(c))),
                }
            }
            b'M' | b'm' => {
                exactly(9)?;
                let v = hex(&line[1..])?;
                if first == b'M' {
                    Command::AcceptanceCode(v)
                } else {
                    Command::AcceptanceMask(v)
                }
            }
            b't' | b'T' | b'r' | b'R' => Command::Transmit(parse_frame(line, false)?.0),
            c => return Err(LineError::Unknown(char::from(c))),
        })
    }

    /// Writes the command's line into `out`, CR included; returns its length.
    pub fn encode(&self, out: &mut [u8; MAX_LINE]) -> usize {
        let end = match *self {
            Command::Empty => 0,
            Command::Bitrate(c) => {
                out[0] = b'S';
                put_hex(out, 1, u32::from(c.min(15)), 1)
            }
            Command::Btr(a, b) => {
                out[0] = b's';
                let at = put_hex(out, 1, u32::from(a), 2);
                put_hex(out, at, u32::from(b), 2)
            }
            Command::Open => one(out, b'O'),
            Command::ListenOnly => one(out, b'L'),
            Command::Close => one(out, b'C'),
            Command::Status => one(out, b'F'),
            Command::Version => one(out, b'V'),
            Command::Serial => one(out, b'N'),
            Command::Timestamps(on) => {
                out[0] = b'Z';
                out[1] = if on { b'1' } else { b'0' };
                2
            }
            Command::AcceptanceCode(v) => {
                out[0] = b'M';
                put_hex(out, 1, v, 8)
            }
            Command::AcceptanceMask(v) => {
                out[0] = b'm';
                put_hex(out, 1, v, 8)
            }
            Command::Transmit(f) => put_frame(out, &f, None),
        };
        out[end] = CR;
        end + 1
    }
}

fn one(out: &mut [u8; MAX_LINE], c: u8) -> usize {
    out[0] = c;
    1
}

fn text(s: &[u8]) -> ([u8; MAX_LINE - 2], u8) {
    let mut t = [0u8; MAX_LINE - 2];
    let n = s.len().min(t.len());
    t[..n].copy_from_slice(&s[..n]);
    (t, n as u8)
}

impl Reply {
    /// A version reply (`V…`) carrying `s` (cut to the line's length).
    pub fn version(s: &[u8]) -> Reply {
        let (text, len) = text(s);
        Reply::Version { text, len }
    }

    /// A serial-number reply (`N…`) carrying `s` (cut to the line's length).
    pub fn serial(s: &[u8]) -> Reply {
        let (text, len) = text(s);
        Reply::Serial { text, len }
    }

    /// Parses one line (without its terminator); [`Line::Bell`] is [`Reply::Error`].
    pub fn parse(line: &[u8]) -> Result<Reply, LineError> {
        let Some(&first) = line.first() else {
            return Ok(Reply::Ok);
        };
        Ok(match first {
            b't' | b'T' | b'r' | b'R' => {
                let (frame, timestamp_ms) = parse_frame(line, true)?;
                Reply::Frame {
                    frame,
                    timestamp_ms,
                }
            }
            b'z' | b'Z' if line.len() == 1 => Reply::Transmitted {
                extended: first == b'Z',
            },
            b'F' if line.len() == 3 => Reply::Status(hex(&line[1..])? as u8),
            b'V' => {
                let (text, len) = text(&line[1..]);
                Reply::Version { text, len }
            }
            b'N' => {
                let (text, len) = text(&line[1..]);
                Reply::Serial { text, len }
            }
            b'z' | b'Z' | b'F' => {
                return Err(LineError::Length {
                    kind: char::from(first),
                    len: line.len(),
                });
            }
            c => return Err(LineError::Unknown(char::from(c))),
        })
    }

    /// Writes the reply into `out`, its terminator included (a BEL for [`Reply::Error`], CR
    /// otherwise); returns its length.
    pub fn encode(&self, out: &mut [u8; MAX_LINE]) -> usize {
        let end = match *self {
            Reply::Error => {
                out[0] = BEL;
                return 1;
            }
            Reply::Ok => 0,
            Reply::Frame {
                frame,
                timestamp_ms,
            } => put_frame(out, &frame, timestamp_ms),
            Reply::Transmitted { extended } => one(out, if extended { b'Z' } else { b'z' }),
            Reply::Status(f) => {
                out[0] = b'F';
                put_hex(out, 1, u32::from(f), 2)
            }
            Reply::Version { text, len } | Reply::Serial { text, len } => {
                out[0] = if matches!(self, Reply::Version { .. }) {
                    b'V'
                } else {
                    b'N'
                };
                let n = usize::from(len).min(text.len());
                out[1..1 + n].copy_from_slice(&text[..n]);
                1 + n
            }
        };
        out[end] = CR;
        end + 1
    }
}

/// One piece of the stream [`LineSplitter`] cut.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Line<'a> {
    /// A line that ended in CR, without it.
    Text(&'a [u8]),
    /// A BEL (an adapter's error; it ends any line in progress, which is discarded and
    /// counted).
    Bell,
}

/// What a [`LineSplitter`] has seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SplitCounters {
    /// Lines handed on.
    pub lines: u64,
    /// Lines longer than [`MAX_LINE`], or cut off by a BEL: discarded.
    pub discarded: u64,
    /// Bytes in discarded lines.
    pub discarded_bytes: u64,
}

/// Cuts a byte stream into CR-terminated lines and BELs, without allocating; a line longer
/// than [`MAX_LINE`] is discarded up to its CR and counted (never handed on cut short). A
/// line feed is ignored (some hosts send CR LF).
#[derive(Clone, Debug)]
pub struct LineSplitter {
    buf: [u8; MAX_LINE],
    len: usize,
    overflowed: bool,
    counters: SplitCounters,
}

impl Default for LineSplitter {
    fn default() -> Self {
        Self {
            buf: [0; MAX_LINE],
            len: 0,
            overflowed: false,
            counters: SplitCounters::default(),
        }
    }
}

impl LineSplitter {
    /// What it has seen so far.
    pub fn counters(&self) -> SplitCounters {
        self.counters
    }

    fn discard(&mut self) {
        if self.len > 0 || self.overflowed {
            self.counters.discarded += 1;
            self.counters.discarded_bytes += self.len as u64;
        }
        self.len = 0;
        self.overflowed = false;
    }

    /// Feeds `bytes`; calls `on_line` for each line or BEL completed.
    pub fn push(&mut self, bytes: &[u8], on_line: &mut dyn FnMut(Line<'_>)) {
        for &b in bytes {
            match b {
                CR => {
                    if self.overflowed {
                        self.discard();
                    } else {
                        self.counters.lines += 1;
                        let n = self.len;
                        self.len = 0;
                        on_line(Line::Text(&self.buf[..n]));
                    }
                }
                BEL => {
                    self.discard();
                    self.counters.lines += 1;
                    on_line(Line::Bell);
                }
                b'\n' => {}
                _ if self.overflowed => self.counters.discarded_bytes += 1,
                _ if self.len < MAX_LINE - 1 => {
                    self.buf[self.len] = b;
                    self.len += 1;
                }
                _ => {
                    self.overflowed = true;
                    self.counters.discarded_bytes += 1;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
