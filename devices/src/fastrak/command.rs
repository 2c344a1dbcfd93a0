//! FASTRAK commands, host → device: the encoder the driver's start-up uses and the streaming
//! decoder the emulator uses, so both ends agree on every byte.
//!
//! Single-character commands act at once (`c` `C` `F` `f` `u` `U` `P`, `^Y`); the parameterised
//! ones are a letter, comma-separated arguments and a CR (`l1,1⏎`, `O1,2,11,1⏎`). The decoder
//! takes bytes in any split, never allocates and never panics; a line it cannot read is
//! [`Decoded::Unknown`] (the device ignores it too).

use super::record::{Item, Layout, MAX_ITEMS};

/// Longest parameterised command line the decoder keeps, bytes (the rest of a longer line is
/// dropped and the line reads as unknown).
pub const MAX_LINE: usize = 256;

/// One command to the tracker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    /// `c`: stop continuous output.
    StopContinuous,
    /// `C`: continuous output (records at the measurement rate).
    Continuous,
    /// `F`: ASCII records.
    Ascii,
    /// `f`: binary records (little-endian `f32`).
    Binary,
    /// `u`: positions in centimetres.
    Centimetres,
    /// `U`: positions in inches (the factory setting).
    Inches,
    /// `P`: one record of every active station (polled mode).
    Poll,
    /// `^Y` (0x19): reinitialise to the factory state.
    Reinitialise,
    /// `l<station>,<0|1>⏎`: a station off or on.
    Station {
        /// Station 1..=4.
        station: u8,
        /// On.
        on: bool,
    },
    /// `O<station>,<items>⏎`: a station's output list (the layout's `binary` flag is not part
    /// of the command: `F`/`f` set it for every station).
    OutputList {
        /// Station 1..=4.
        station: u8,
        /// The items, in order.
        list: Layout,
    },
    /// A parameterised command the emulator accepts without modelling it: hemisphere `H`,
    /// filters `x` and `v`, serial settings `o` (the letter).
    Other(u8),
}

/// The `^Y` byte.
const REINITIALISE: u8 = 0x19;

impl Command {
    /// Appends the command's bytes to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        let single = |out: &mut Vec<u8>, b: u8| out.push(b);
        match *self {
            Command::StopContinuous => single(out, b'c'),
            Command::Continuous => single(out, b'C'),
            Command::Ascii => single(out, b'F'),
            Command::Binary => single(out, b'f'),
            Command::Centimetres => single(out, b'u'),
            Command::Inches => single(out, b'U'),
            Command::Poll => single(out, b'P'),
            Command::Reinitialise => single(out, REINITIALISE),
            Command::Station { station, on } => {
                out.extend_from_slice(format!("l{station},{}\r", u8::from(on)).as_bytes());
            }
            Command::OutputList { station, list } => {
                out.extend_from_slice(format!("O{station}").as_bytes());
                for i in list.items() {
                    out.extend_from_slice(format!(",{}", i.code()).as_bytes());
                }
                out.push(b'\r');
            }
            Command::Other(letter) => {
                out.push(letter);
                out.push(b'\r');
            }
        }
    }

    /// The command's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::new();
        self.encode(&mut v);
        v
    }
}

/// What the decoder made of a byte.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Decoded {
    /// A whole command.
    Command(Command),
    /// A line that is no command this protocol knows (or a malformed one).
    Unknown,
}

/// The streaming decoder of host → device bytes.
#[derive(Clone, Debug)]
pub struct CommandDecoder {
    line: [u8; MAX_LINE],
    len: usize,
}

impl Default for CommandDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl CommandDecoder {
    /// A decoder with nothing pending.
    pub fn new() -> Self {
        Self {
            line: [0; MAX_LINE],
            len: 0,
        }
    }

    /// Takes one byte; yields a command (or an unknown line) when one is complete.
    pub fn push(&mut self, b: u8) -> Option<Decoded> {
        if self.len == 0 {
            let single = match b {
                b'c' => Command::StopContinuous,
                b'C' => Command::Continuous,
                b'F' => Command::Ascii,
                b'f' => Command::Binary,
                b'u' => Command::Centimetres,
                b'U' => Command::Inches,
                b'P' => Command::Poll,
                REINITIALISE => Command::Reinitialise,
                b'\r' | b'\n' => return None,
                _ => {
                    self.line[0] = b;
                    self.len = 1;
                    return None;
                }
            };
            return Some(Decoded::Command(single));
        }
        if b == b'\r' || b == b'\n' {
            let n = core::mem::take(&mut self.len);
            return Some(parse_line(&self.line[..n]));
        }
        if let Some(slot) = self.line.get_mut(self.len) {
            *slot = b;
            self.len += 1;
        }
        None
    }
}

/// A parameterised command line (without its CR).
fn parse_line(line: &[u8]) -> Decoded {
    let Ok(s) = core::str::from_utf8(line) else {
        return Decoded::Unknown;
    };
    let Some(letter) = s.bytes().next() else {
        return Decoded::Unknown;
    };
    let mut args = s[1..].split(',').map(str::trim);
    let station = args
        .next()
        .and_then(|a| a.parse::<u8>().ok())
        .filter(|s| (1..=4).contains(s));
    match (letter, station) {
        (b'O', Some(station)) => {
            let mut items = [Item::Space; MAX_ITEMS];
            let mut n = 0;
            for a in args {
                let item = match a {
                    "0" => Item::Space,
                    "1" => Item::CrLf,
                    "2" => Item::Position,
                    "4" => Item::Euler,
                    "11" => Item::Quaternion,
                    _ => return Decoded::Unknown,
                };
                let Some(slot) = items.get_mut(n) else {
                    return Decoded::Unknown;
                };
                *slot = item;
                n += 1;
            }
            match Layout::new(false, &items[..n]) {
                Ok(list) => Decoded::Command(Command::OutputList { station, list }),
                Err(_) => Decoded::Unknown,
            }
        }
        (b'l', Some(station)) => match args.next() {
            Some("1") => Decoded::Command(Command::Station { station, on: true }),
            Some("0") => Decoded::Command(Command::Station { station, on: false }),
            _ => Decoded::Unknown,
        },
        (b'H' | b'x' | b'v' | b'o', _) => Decoded::Command(Command::Other(letter)),
        _ => Decoded::Unknown,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode_all(bytes: &[u8]) -> Vec<Decoded> {
        let mut d = CommandDecoder::new();
        bytes.iter().filter_map(|b| d.push(*b)).collect()
    }

    #[test]
    fn every_command_decodes_to_itself_in_any_split() {
        let list = Layout::new(false, &[Item::Position, Item::Quaternion, Item::CrLf]).unwrap();
        let all = [
            Command::StopContinuous,
            Command::Continuous,
            Command::Ascii,
            Command::Binary,
            Command::Centimetres,
            Command::Inches,
            Command::Poll,
            Command::Reinitialise,
            Command::Station {
                station: 3,
                on: true,
            },
            Command::Station {
                station: 1,
                on: false,
            },
            Command::OutputList { station: 2, list },
            Command::Other(b'H'),
        ];
        let mut bytes = Vec::new();
        for c in &all {
            c.encode(&mut bytes);
        }
        let want: Vec<Decoded> = all.iter().map(|c| Decoded::Command(*c)).collect();
        assert_eq!(decode_all(&bytes), want);
        // Split at every point: the decoder keeps its state between pushes.
        for cut in 0..bytes.len() {
            let mut d = CommandDecoder::new();
            let mut got: Vec<Decoded> = bytes[..cut].iter().filter_map(|b| d.push(*b)).collect();
            got.extend(bytes[cut..].iter().filter_map(|b| d.push(*b)));
            assert_eq!(got, want, "cut at {cut}");
        }
    }

    #[test]
    fn the_manuals_byte_strings_are_what_the_encoder_writes() {
        let list = Layout::new(false, &[Item::Position, Item::Euler, Item::CrLf]).unwrap();
        assert_eq!(
            Command::OutputList { station: 1, list }.to_bytes(),
            b"O1,2,4,1\r"
        );
        assert_eq!(
            Command::Station {
                station: 2,
                on: false
            }
            .to_bytes(),
            b"l2,0\r"
        );
        assert_eq!(Command::Reinitialise.to_bytes(), [0x19]);
    }

    #[test]
    fn malformed_lines_are_unknown_and_never_panic() {
        for bad in [
            &b"O5,2,1\r"[..], // no station 5
            b"O1,3\r",        // no item 3
            b"O1,1\r",        // nothing to track
            b"O1,2,2,1\r",    // position twice
            b"l1,2\r",        // neither on nor off
            b"lx,1\r",        // no station
            b"Z\r",           // no such command
            b"O1,\xff\xfe\r", // not UTF-8
        ] {
            assert_eq!(decode_all(bad), vec![Decoded::Unknown], "{bad:?}");
        }
        // A line longer than the buffer is cut, reads as unknown, and the decoder goes on.
        let mut long = b"O1".to_vec();
        long.extend(std::iter::repeat_n(b',', 1000));
        long.extend_from_slice(b"\rC");
        assert_eq!(
            decode_all(&long),
            vec![Decoded::Unknown, Decoded::Command(Command::Continuous)]
        );
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut d = CommandDecoder::new();
        for _ in 0..100_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let _ = d.push(x as u8);
        }
    }
}
