//! The Delsys Trigno SDK server's protocol (Trigno Control Utility over TCP, devices.md §5): the
//! command port's ASCII packets (a command or a reply ends with a blank line, `\r\n\r\n`; the
//! server greets with a banner), the commands a client sends, and the EMG data port's stream
//! of float32 samples (16 channels, channel 1 first, little-endian unless told otherwise).
//! The server's side of the conversation is the emulator's (`exo_emulators::trigno_base`).
//! Pure: bytes in, values out; nothing panics on input.

/// Channels of the EMG data port (one per sensor slot).
pub const CHANNELS: usize = 16;
/// Bytes of one sample of every channel.
pub const SAMPLE_BYTES: usize = CHANNELS * 4;
/// The end of a command or a reply.
pub const TERMINATOR: &[u8] = b"\r\n\r\n";
/// The longest packet taken (anything longer is cut and counted).
pub const MAX_PACKET: usize = 512;
/// The default command port.
pub const COMMAND_PORT: u16 = 50040;
/// The default EMG data port.
pub const EMG_PORT: u16 = 50043;
/// The EMG range, V: a sensor clips at ±11 mV.
pub const EMG_RANGE_V: f64 = 0.011;
/// The banner a server sends on connection (the version differs per release).
pub const BANNER: &str = "Delsys Trigno System Digital Protocol Version 3.6.0";

/// Appends command (or reply) `text` as a packet.
pub fn packet(text: &str, out: &mut Vec<u8>) {
    out.extend_from_slice(text.as_bytes());
    out.extend_from_slice(TERMINATOR);
}

/// Cuts the command port's byte stream into packets (text without the terminator).
#[derive(Clone, Debug, Default)]
pub struct PacketSplitter {
    buf: Vec<u8>,
    /// Packets longer than [`MAX_PACKET`] (cut there).
    pub oversize: u64,
    /// Packets that were not ASCII (taken with their bytes replaced).
    pub not_ascii: u64,
}

impl PacketSplitter {
    /// Takes `bytes`; every complete packet goes to `on`, trimmed of surrounding blanks.
    pub fn push(&mut self, bytes: &[u8], on: &mut dyn FnMut(&str)) {
        for b in bytes {
            self.buf.push(*b);
            if self.buf.ends_with(TERMINATOR) {
                let body = &self.buf[..self.buf.len() - TERMINATOR.len()];
                if !body.is_ascii() {
                    self.not_ascii += 1;
                }
                let text = String::from_utf8_lossy(body);
                on(text.trim());
                self.buf.clear();
            } else if self.buf.len() > MAX_PACKET {
                self.oversize += 1;
                self.buf.clear();
            }
        }
    }
}

/// Byte order of the data ports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Endian {
    /// Little-endian (the default).
    #[default]
    Little,
    /// Big-endian (`ENDIAN BIG`).
    Big,
}

/// Cuts the EMG data port's stream into samples of [`CHANNELS`] values, V.
#[derive(Clone, Debug, Default)]
pub struct SampleSplitter {
    buf: Vec<u8>,
    /// Byte order.
    pub endian: Endian,
}

impl SampleSplitter {
    /// A splitter of a stream in `endian`.
    pub fn new(endian: Endian) -> Self {
        Self {
            buf: Vec::new(),
            endian,
        }
    }

    /// Bytes held back (a sample not yet whole).
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// Takes `bytes`; every whole sample goes to `on`.
    pub fn push(&mut self, bytes: &[u8], on: &mut dyn FnMut(&[f32; CHANNELS])) {
        self.buf.extend_from_slice(bytes);
        let whole = self.buf.len() / SAMPLE_BYTES * SAMPLE_BYTES;
        for chunk in self.buf[..whole].chunks_exact(SAMPLE_BYTES) {
            let mut s = [0f32; CHANNELS];
            for (v, b) in s.iter_mut().zip(chunk.chunks_exact(4)) {
                let b = [b[0], b[1], b[2], b[3]];
                *v = match self.endian {
                    Endian::Little => f32::from_le_bytes(b),
                    Endian::Big => f32::from_be_bytes(b),
                };
            }
            on(&s);
        }
        self.buf.drain(..whole);
    }
}

/// Appends one sample of every channel to `out`.
pub fn encode_sample(s: &[f32; CHANNELS], endian: Endian, out: &mut Vec<u8>) {
    for v in s {
        out.extend_from_slice(&match endian {
            Endian::Little => v.to_le_bytes(),
            Endian::Big => v.to_be_bytes(),
        });
    }
}

/// A yes/no reply.
pub fn yes(b: bool) -> &'static str {
    if b { "YES" } else { "NO" }
}

/// Reads a yes/no reply.
pub fn is_yes(reply: &str) -> Option<bool> {
    match reply.trim().to_ascii_uppercase().as_str() {
        "YES" => Some(true),
        "NO" => Some(false),
        _ => None,
    }
}

/// The frame interval of the base, s (devices.md §5.1).
pub const FRAME_INTERVAL_S: f64 = 0.0135;
/// EMG samples per frame, native.
pub const SAMPLES_PER_FRAME: u32 = 26;
/// EMG samples per frame, upsampled or backwards compatible (2000 Hz).
pub const SAMPLES_PER_FRAME_UPSAMPLED: u32 = 27;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packets_and_samples_are_cut_from_any_split_of_the_stream() {
        let mut bytes = Vec::new();
        packet("START", &mut bytes);
        packet("SENSOR 1 ACTIVE?", &mut bytes);
        let mut got = Vec::new();
        let mut sp = PacketSplitter::default();
        for b in &bytes {
            sp.push(std::slice::from_ref(b), &mut |p| got.push(p.to_string()));
        }
        assert_eq!(got, ["START", "SENSOR 1 ACTIVE?"]);
        for endian in [Endian::Little, Endian::Big] {
            let mut s = [0f32; CHANNELS];
            for (i, v) in s.iter_mut().enumerate() {
                *v = i as f32 * 1e-4 - 5e-4;
            }
            let mut data = Vec::new();
            encode_sample(&s, endian, &mut data);
            encode_sample(&s, endian, &mut data);
            let mut got = Vec::new();
            let mut sp = SampleSplitter::new(endian);
            for chunk in data.chunks(7) {
                sp.push(chunk, &mut |x| got.push(*x));
            }
            assert_eq!(got, [s, s]);
            assert_eq!(sp.pending(), 0);
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_long_packets_are_cut() {
        let mut x = 0x1234_5678_9ABC_DEF1u64;
        for round in 0..2000 {
            let mut bytes = Vec::new();
            for _ in 0..(round % 53) {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                bytes.push(match x % 13 {
                    0 => b'\r',
                    1 => b'\n',
                    2 => b' ',
                    _ => x as u8,
                });
            }
            PacketSplitter::default().push(&bytes, &mut |_| {});
            SampleSplitter::default().push(&bytes, &mut |_| {});
        }
        let mut sp = PacketSplitter::default();
        sp.push(&vec![b'A'; 2 * MAX_PACKET], &mut |_| panic!("no packet"));
        assert_eq!(sp.oversize, 1);
    }
}
