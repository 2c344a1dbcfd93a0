//! The Xsens MTi's low-level protocol (Xbus, devices.md §4): frames (preamble, bus id, message
//! id, length with its extended form, payload, checksum), the configuration messages a driver
//! sends, and the MTData2 measurement payload (items by data identifier, in any of the four
//! precisions), both ways: a driver parses what an emulator encodes. Multi-byte fields are
//! big-endian. Pure: bytes in, values out; nothing panics on input.

/// The first byte of every frame.
pub const PREAMBLE: u8 = 0xFA;
/// The bus id of the master device (every MTi on a serial line).
pub const BID_MASTER: u8 = 0xFF;
/// The longest payload [`Splitter`] takes, bytes (the extended length allows 65 535; an MTi's
/// MTData2 is well under 1 kB): a longer announced length is a corrupt frame.
pub const MAX_PAYLOAD: usize = 2048;

/// Message ids (devices.md §4.2); an acknowledgement is the request's id + 1.
pub mod mid {
    /// Request the device id.
    pub const REQ_DID: u8 = 0x00;
    /// The device id (4 bytes).
    pub const DEVICE_ID: u8 = 0x01;
    /// Enter measurement mode.
    pub const GOTO_MEASUREMENT: u8 = 0x10;
    /// Enter configuration mode.
    pub const GOTO_CONFIG: u8 = 0x30;
    /// MTData2: measurement data.
    pub const MTDATA2: u8 = 0x36;
    /// Sent by the device when it has booted.
    pub const WAKEUP: u8 = 0x3E;
    /// The host's answer to a wake-up (stays in configuration mode).
    pub const WAKEUP_ACK: u8 = 0x3F;
    /// Reset the device.
    pub const RESET: u8 = 0x40;
    /// An error (1 byte code).
    pub const ERROR: u8 = 0x42;
    /// Set (or, empty, request) the output configuration: N × (data id, frequency).
    pub const SET_OUTPUT_CONFIGURATION: u8 = 0xC0;
    /// Request the firmware revision (reply: [`ack`] of it, major, minor, revision).
    pub const REQ_FW_REV: u8 = 0x12;
    /// Request the product code (reply: [`ack`] of it, ASCII).
    pub const REQ_PRODUCT_CODE: u8 = 0x1C;

    /// The acknowledgement of request `m`.
    pub const fn ack(m: u8) -> u8 {
        m.wrapping_add(1)
    }
}

/// Data identifiers of the MTData2 items (devices.md §4.3), with the precision and frame bits
/// cleared.
pub mod xdi {
    /// Temperature, °C.
    pub const TEMPERATURE: u16 = 0x0810;
    /// Packet counter, u16.
    pub const PACKET_COUNTER: u16 = 0x1020;
    /// Sample time fine, u32, 10 kHz ticks.
    pub const SAMPLE_TIME_FINE: u16 = 0x1060;
    /// Orientation quaternion q0..q3.
    pub const QUATERNION: u16 = 0x2010;
    /// Acceleration, m/s².
    pub const ACCELERATION: u16 = 0x4020;
    /// Rate of turn, rad/s.
    pub const RATE_OF_TURN: u16 = 0x8020;
    /// Magnetic field, arbitrary units (normalised to the field at calibration).
    pub const MAGNETIC_FIELD: u16 = 0xC020;
    /// Status word, u32.
    pub const STATUS_WORD: u16 = 0xE020;
    /// The precision bits of a data id (bits 0–1).
    pub const PRECISION_MASK: u16 = 0x0003;
    /// The coordinate-frame bits of a data id (bits 2–3).
    pub const FRAME_MASK: u16 = 0x000C;
}

/// Status word bits (devices.md §4.3).
pub mod status {
    /// Self-test passed.
    pub const SELF_TEST: u32 = 1 << 0;
    /// The orientation filter's output is valid.
    pub const ORIENTATION_VALID: u32 = 1 << 1;
    /// Accelerometer X, Y, Z clipping (bits 8–10).
    pub const ACC_CLIP: u32 = 0b111 << 8;
    /// Gyroscope X, Y, Z clipping (bits 11–13).
    pub const GYR_CLIP: u32 = 0b111 << 11;
    /// Magnetometer X, Y, Z clipping (bits 14–16).
    pub const MAG_CLIP: u32 = 0b111 << 14;
    /// Some sensor clipped in this sample (bit 19; an older firmware's bit 19 is
    /// "retransmitted": devices.md §4.3, check the firmware in use).
    pub const CLIPPING_DETECTED: u32 = 1 << 19;
}

/// Error message codes (the one payload byte of [`mid::ERROR`], devices.md §4.2).
pub mod error_code {
    /// The message is invalid or not implemented (or not allowed in the device's state).
    pub const INVALID_MESSAGE: u8 = 4;
    /// A parameter is out of range (an output frequency the device cannot make).
    pub const INVALID_PARAMETER: u8 = 33;
}

/// How a real value is written (a data id's bits 0–1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// IEEE float32, 4 bytes.
    Float32,
    /// Fixed point 12.20 (i32 / 2²⁰), 4 bytes.
    Fixed1220,
    /// Fixed point 16.32 (a u32 fraction, then an i16 integer part), 6 bytes.
    Fixed1632,
    /// IEEE float64, 8 bytes.
    Float64,
}

impl Precision {
    /// From a data id's low bits.
    pub fn of(id: u16) -> Precision {
        match id & xdi::PRECISION_MASK {
            0 => Precision::Float32,
            1 => Precision::Fixed1220,
            2 => Precision::Fixed1632,
            _ => Precision::Float64,
        }
    }

    /// Its bits in a data id.
    pub fn bits(self) -> u16 {
        match self {
            Precision::Float32 => 0,
            Precision::Fixed1220 => 1,
            Precision::Fixed1632 => 2,
            Precision::Float64 => 3,
        }
    }

    /// Bytes per value.
    pub fn size(self) -> usize {
        match self {
            Precision::Float32 | Precision::Fixed1220 => 4,
            Precision::Fixed1632 => 6,
            Precision::Float64 => 8,
        }
    }

    fn read(self, b: &[u8]) -> Option<f64> {
        let b = b.get(..self.size())?;
        Some(match self {
            Precision::Float32 => f64::from(f32::from_be_bytes([b[0], b[1], b[2], b[3]])),
            Precision::Fixed1220 => {
                f64::from(i32::from_be_bytes([b[0], b[1], b[2], b[3]])) / f64::from(1u32 << 20)
            }
            Precision::Fixed1632 => {
                let frac = f64::from(u32::from_be_bytes([b[0], b[1], b[2], b[3]]));
                f64::from(i16::from_be_bytes([b[4], b[5]])) + frac / 4_294_967_296.0
            }
            Precision::Float64 => {
                f64::from_be_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
            }
        })
    }

    /// Appends `v` in this precision, big-endian (a fixed-point value saturates).
    pub fn write(self, v: f64, out: &mut Vec<u8>) {
        match self {
            Precision::Float32 => out.extend_from_slice(&(v as f32).to_be_bytes()),
            Precision::Fixed1220 => {
                let x = (v * f64::from(1u32 << 20))
                    .round()
                    .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
                out.extend_from_slice(&x.to_be_bytes());
            }
            Precision::Fixed1632 => {
                let x = (v * 4_294_967_296.0)
                    .round()
                    .clamp(-140_737_488_355_328.0, 140_737_488_355_327.0)
                    as i64;
                out.extend_from_slice(&((x & 0xFFFF_FFFF) as u32).to_be_bytes());
                out.extend_from_slice(&((x >> 32) as i16).to_be_bytes());
            }
            Precision::Float64 => out.extend_from_slice(&v.to_be_bytes()),
        }
    }
}

/// Why bytes are not a message or a payload is not what its id says.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum XsensError {
    /// The checksum does not make the frame's byte sum 0 mod 256.
    #[error("checksum mismatch")]
    Checksum,
    /// An item runs past the payload's end.
    #[error("item {id:#06x} of {size} bytes runs past the payload")]
    Truncated {
        /// Its data id.
        id: u16,
        /// Its announced size.
        size: u8,
    },
    /// An item's size does not fit its data id (e.g. an acceleration of 7 bytes).
    #[error("item {id:#06x}: {size} bytes is not {want}")]
    ItemSize {
        /// Its data id.
        id: u16,
        /// Its size.
        size: u8,
        /// What the id and precision need.
        want: u8,
    },
    /// A payload too long for one frame.
    #[error("payload of {0} bytes (at most 65535)")]
    TooLong(usize),
}

/// Appends the frame of message `mid` with `payload` to `out`, from or to the master device
/// (the extended length when the payload is longer than 254 bytes).
pub fn encode(mid: u8, payload: &[u8], out: &mut Vec<u8>) -> Result<(), XsensError> {
    encode_on(BID_MASTER, mid, payload, out)
}

/// [`encode`] on bus id `bid`.
pub fn encode_on(bid: u8, mid: u8, payload: &[u8], out: &mut Vec<u8>) -> Result<(), XsensError> {
    if payload.len() > 0xFFFF {
        return Err(XsensError::TooLong(payload.len()));
    }
    let start = out.len();
    out.extend_from_slice(&[PREAMBLE, bid, mid]);
    if payload.len() < 0xFF {
        out.push(payload.len() as u8);
    } else {
        out.push(0xFF);
        out.extend_from_slice(&(payload.len() as u16).to_be_bytes());
    }
    out.extend_from_slice(payload);
    let sum = out[start + 1..].iter().fold(0u8, |s, b| s.wrapping_add(*b));
    out.push(0u8.wrapping_sub(sum));
    Ok(())
}

/// One message as it came off the line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Message<'a> {
    /// Bus id.
    pub bid: u8,
    /// Message id.
    pub mid: u8,
    /// Payload.
    pub payload: &'a [u8],
}

/// What [`Splitter`] counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SplitCounters {
    /// Messages handed on.
    pub messages: u64,
    /// Frames whose checksum failed (the splitter resynchronised at the next preamble).
    pub bad_checksum: u64,
    /// Frames announcing a payload over [`MAX_PAYLOAD`].
    pub too_long: u64,
    /// Bytes skipped while looking for a frame.
    pub skipped_bytes: u64,
}

/// Cuts a byte stream into checked messages, resynchronising after garbage, a bad checksum
/// or an impossible length (it rescans from the byte after the false preamble).
#[derive(Clone, Debug, Default)]
pub struct Splitter {
    buf: Vec<u8>,
    counters: SplitCounters,
}

impl Splitter {
    /// What it counted.
    pub fn counters(&self) -> SplitCounters {
        self.counters
    }

    /// Takes `bytes`; every complete, checked message goes to `on`.
    pub fn push(&mut self, bytes: &[u8], on: &mut dyn FnMut(Message<'_>)) {
        self.buf.extend_from_slice(bytes);
        let mut at = 0;
        loop {
            // Find a preamble.
            match self.buf[at..].iter().position(|b| *b == PREAMBLE) {
                Some(p) => {
                    self.counters.skipped_bytes += p as u64;
                    at += p;
                }
                None => {
                    self.counters.skipped_bytes += (self.buf.len() - at) as u64;
                    at = self.buf.len();
                    break;
                }
            }
            match frame_at(&self.buf[at..]) {
                Candidate::Checked { head, len } => {
                    self.counters.messages += 1;
                    let rest = &self.buf[at..];
                    on(Message {
                        bid: rest[1],
                        mid: rest[2],
                        payload: &rest[head..head + len],
                    });
                    at += head + len + 1;
                }
                Candidate::BadChecksum => {
                    self.counters.bad_checksum += 1;
                    self.counters.skipped_bytes += 1;
                    at += 1;
                }
                Candidate::TooLong => {
                    self.counters.too_long += 1;
                    self.counters.skipped_bytes += 1;
                    at += 1;
                }
                Candidate::Incomplete => {
                    // A false preamble announcing a long frame would hold back everything
                    // after it until that many bytes arrived: a later preamble that already
                    // starts a complete, checked frame shows it false.
                    let later = (at + 1..self.buf.len()).find(|q| {
                        self.buf[*q] == PREAMBLE
                            && matches!(frame_at(&self.buf[*q..]), Candidate::Checked { .. })
                    });
                    match later {
                        Some(q) => {
                            self.counters.skipped_bytes += (q - at) as u64;
                            at = q;
                        }
                        None => break,
                    }
                }
            }
        }
        self.buf.drain(..at);
    }
}

/// What the bytes at a preamble are.
enum Candidate {
    /// A whole frame whose checksum holds: its header length and payload length.
    Checked { head: usize, len: usize },
    /// A whole frame whose checksum fails.
    BadChecksum,
    /// A length over [`MAX_PAYLOAD`].
    TooLong,
    /// Not all there yet.
    Incomplete,
}

fn frame_at(rest: &[u8]) -> Candidate {
    if rest.len() < 4 {
        return Candidate::Incomplete;
    }
    let (len, head) = if rest[3] == 0xFF {
        if rest.len() < 6 {
            return Candidate::Incomplete;
        }
        (usize::from(u16::from_be_bytes([rest[4], rest[5]])), 6)
    } else {
        (usize::from(rest[3]), 4)
    };
    if len > MAX_PAYLOAD {
        return Candidate::TooLong;
    }
    let total = head + len + 1;
    let Some(frame) = rest.get(1..total) else {
        return Candidate::Incomplete;
    };
    if frame.iter().fold(0u8, |s, b| s.wrapping_add(*b)) == 0 {
        Candidate::Checked { head, len }
    } else {
        Candidate::BadChecksum
    }
}

/// One MTData2 packet's values (those present).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MtData {
    /// Packet counter.
    pub packet_counter: Option<u16>,
    /// Sample time fine, 10 kHz ticks.
    pub sample_time_fine: Option<u32>,
    /// Orientation quaternion (q0 = w, q1, q2, q3).
    pub quaternion: Option<[f64; 4]>,
    /// Acceleration, m/s², sensor frame.
    pub acceleration_mps2: Option<[f64; 3]>,
    /// Rate of turn, rad/s, sensor frame.
    pub rate_of_turn_radps: Option<[f64; 3]>,
    /// Magnetic field, a.u., sensor frame.
    pub magnetic_field: Option<[f64; 3]>,
    /// Temperature, °C.
    pub temperature_c: Option<f64>,
    /// Status word ([`status`]).
    pub status: Option<u32>,
    /// Items of other ids (skipped).
    pub unknown_items: u8,
}

fn reals<const N: usize>(id: u16, b: &[u8]) -> Result<[f64; N], XsensError> {
    let p = Precision::of(id);
    let want = p.size() * N;
    if b.len() != want {
        return Err(XsensError::ItemSize {
            id,
            size: b.len() as u8,
            want: want as u8,
        });
    }
    let mut v = [0.0; N];
    for (i, x) in v.iter_mut().enumerate() {
        *x = p.read(&b[i * p.size()..]).unwrap_or(0.0);
    }
    Ok(v)
}

fn int(id: u16, b: &[u8], n: usize) -> Result<u32, XsensError> {
    if b.len() != n {
        return Err(XsensError::ItemSize {
            id,
            size: b.len() as u8,
            want: n as u8,
        });
    }
    Ok(b.iter().fold(0u32, |v, x| (v << 8) | u32::from(*x)))
}

/// Parses an MTData2 payload: items of data id (u16), size (u8) and value.
pub fn parse_mtdata2(payload: &[u8]) -> Result<MtData, XsensError> {
    let mut d = MtData::default();
    let mut at = 0;
    while at < payload.len() {
        let Some(h) = payload.get(at..at + 3) else {
            return Err(XsensError::Truncated {
                id: 0,
                size: (payload.len() - at) as u8,
            });
        };
        let id = u16::from_be_bytes([h[0], h[1]]);
        let size = h[2];
        let Some(b) = payload.get(at + 3..at + 3 + usize::from(size)) else {
            return Err(XsensError::Truncated { id, size });
        };
        match id & !(xdi::PRECISION_MASK | xdi::FRAME_MASK) {
            xdi::PACKET_COUNTER => d.packet_counter = Some(int(id, b, 2)? as u16),
            xdi::SAMPLE_TIME_FINE => d.sample_time_fine = Some(int(id, b, 4)?),
            xdi::STATUS_WORD => d.status = Some(int(id, b, 4)?),
            xdi::QUATERNION => d.quaternion = Some(reals::<4>(id, b)?),
            xdi::ACCELERATION => d.acceleration_mps2 = Some(reals::<3>(id, b)?),
            xdi::RATE_OF_TURN => d.rate_of_turn_radps = Some(reals::<3>(id, b)?),
            xdi::MAGNETIC_FIELD => d.magnetic_field = Some(reals::<3>(id, b)?),
            xdi::TEMPERATURE => d.temperature_c = Some(reals::<1>(id, b)?[0]),
            _ => d.unknown_items = d.unknown_items.saturating_add(1),
        }
        at += 3 + usize::from(size);
    }
    Ok(d)
}

/// Appends the MTData2 payload of `d` to `out`, its real values in `precision` (items in the
/// order an MTi sends them: counter, time, quaternion, acceleration, rate of turn, field,
/// temperature, status).
pub fn encode_mtdata2(d: &MtData, precision: Precision, out: &mut Vec<u8>) {
    let p = precision.bits();
    let mut item = |id: u16, body: &dyn Fn(&mut Vec<u8>)| {
        out.extend_from_slice(&id.to_be_bytes());
        let at = out.len();
        out.push(0);
        body(out);
        out[at] = (out.len() - at - 1) as u8;
    };
    if let Some(c) = d.packet_counter {
        item(xdi::PACKET_COUNTER, &|o| {
            o.extend_from_slice(&c.to_be_bytes())
        });
    }
    if let Some(t) = d.sample_time_fine {
        item(xdi::SAMPLE_TIME_FINE, &|o| {
            o.extend_from_slice(&t.to_be_bytes())
        });
    }
    let reals = |v: &[f64], o: &mut Vec<u8>| {
        for x in v {
            precision.write(*x, o);
        }
    };
    if let Some(q) = d.quaternion {
        item(xdi::QUATERNION | p, &|o| reals(&q, o));
    }
    if let Some(a) = d.acceleration_mps2 {
        item(xdi::ACCELERATION | p, &|o| reals(&a, o));
    }
    if let Some(w) = d.rate_of_turn_radps {
        item(xdi::RATE_OF_TURN | p, &|o| reals(&w, o));
    }
    if let Some(m) = d.magnetic_field {
        item(xdi::MAGNETIC_FIELD | p, &|o| reals(&m, o));
    }
    if let Some(t) = d.temperature_c {
        item(xdi::TEMPERATURE | p, &|o| reals(&[t], o));
    }
    if let Some(s) = d.status {
        item(xdi::STATUS_WORD, &|o| o.extend_from_slice(&s.to_be_bytes()));
    }
}

/// The SetOutputConfiguration payload for `items`: (data id, output frequency Hz) each.
pub fn output_configuration(items: &[(u16, u16)]) -> Vec<u8> {
    let mut v = Vec::with_capacity(items.len() * 4);
    for (id, hz) in items {
        v.extend_from_slice(&id.to_be_bytes());
        v.extend_from_slice(&hz.to_be_bytes());
    }
    v
}

/// A SetOutputConfiguration payload's (data id, frequency) pairs; `None` if its length is not
/// a multiple of 4.
pub fn parse_output_configuration(payload: &[u8]) -> Option<Vec<(u16, u16)>> {
    if !payload.len().is_multiple_of(4) {
        return None;
    }
    Some(
        payload
            .chunks_exact(4)
            .map(|c| {
                (
                    u16::from_be_bytes([c[0], c[1]]),
                    u16::from_be_bytes([c[2], c[3]]),
                )
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(mid: u8, payload: &[u8]) -> Vec<u8> {
        let mut v = Vec::new();
        encode(mid, payload, &mut v).unwrap();
        v
    }

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .filter(|t| *t != "|")
            .map(|t| u8::from_str_radix(t, 16).unwrap())
            .collect()
    }

    #[test]
    fn the_configuration_messages_are_devices_mds_vectors() {
        assert_eq!(frame(mid::GOTO_CONFIG, &[]), hex("FA FF 30 00 D1"));
        assert_eq!(
            frame(mid::ack(mid::GOTO_CONFIG), &[]),
            hex("FA FF 31 00 D0")
        );
        assert_eq!(frame(mid::GOTO_MEASUREMENT, &[]), hex("FA FF 10 00 F1"));
        assert_eq!(frame(mid::REQ_DID, &[]), hex("FA FF 00 00 01"));
        // A payload of 255 bytes or more takes the extended length.
        let long = vec![7u8; 300];
        let f = frame(mid::MTDATA2, &long);
        assert_eq!(&f[..6], &[0xFA, 0xFF, 0x36, 0xFF, 0x01, 0x2C]);
        assert_eq!(f.len(), 6 + 300 + 1);
        let mut got = Vec::new();
        Splitter::default().push(&f, &mut |m| got.push(m.payload.len()));
        assert_eq!(got, [300]);
    }

    /// devices.md §4.3's real frame (checksum verified there).
    const REAL: &str = "FA FF 36 31 | 10 20 02 DF C5 | 10 60 04 00 45 9D A0 | 40 20 0C BE DC 9A FA \
        3F 54 9F 37 41 1C BB 70 | 80 20 0C BB AA 5C 80 3B 8C 55 01 BB 81 33 00 | E0 20 04 00 00 00 81 | 45";

    #[test]
    fn a_real_mtdata2_frame_decodes_to_its_published_values() {
        let mut msgs = Vec::new();
        let mut s = Splitter::default();
        s.push(&hex(REAL), &mut |m| {
            msgs.push((m.mid, parse_mtdata2(m.payload)));
        });
        assert_eq!(msgs.len(), 1);
        let (m, d) = msgs.pop().unwrap();
        assert_eq!(m, mid::MTDATA2);
        let d = d.unwrap();
        assert_eq!(d.packet_counter, Some(0xDFC5));
        assert_eq!(d.sample_time_fine, Some(0x0045_9DA0));
        let a = d.acceleration_mps2.unwrap();
        for (got, want) in a.iter().zip([-0.431, 0.831, 9.796]) {
            assert!((got - want).abs() < 5e-4, "{a:?}");
        }
        // Gyroscope at rest: a few mrad/s.
        assert!(d.rate_of_turn_radps.unwrap().iter().all(|w| w.abs() < 0.01));
        assert_eq!(d.status, Some(0x81));
        assert_eq!(d.status.unwrap() & status::SELF_TEST, status::SELF_TEST);
        assert_eq!(d.unknown_items, 0);
        // Re-encoded in float32 it is the same frame, byte for byte.
        let mut payload = Vec::new();
        encode_mtdata2(&d, Precision::Float32, &mut payload);
        assert_eq!(frame(mid::MTDATA2, &payload), hex(REAL));
    }

    #[test]
    fn every_precision_round_trips_within_its_resolution() {
        let d = MtData {
            packet_counter: Some(9),
            sample_time_fine: Some(123_456),
            quaternion: Some([0.9, 0.1, -0.3, 0.2]),
            acceleration_mps2: Some([-0.43, 0.83, 9.79]),
            rate_of_turn_radps: Some([0.001, -2.5, 30.0]),
            magnetic_field: Some([0.3, -0.1, 0.9]),
            temperature_c: Some(31.5),
            status: Some(status::SELF_TEST | status::ORIENTATION_VALID | (1 << 9)),
            unknown_items: 0,
        };
        for (p, tol) in [
            (Precision::Float32, 1e-5),
            (Precision::Fixed1220, 1e-6),
            (Precision::Fixed1632, 1e-9),
            (Precision::Float64, 0.0),
        ] {
            let mut b = Vec::new();
            encode_mtdata2(&d, p, &mut b);
            let back = parse_mtdata2(&b).unwrap();
            let close = |x: &[f64], y: &[f64]| {
                x.iter()
                    .zip(y)
                    .all(|(a, b)| (a - b).abs() <= tol * a.abs().max(1.0))
            };
            assert!(
                close(&back.quaternion.unwrap(), &d.quaternion.unwrap()),
                "{p:?}"
            );
            assert!(close(
                &back.acceleration_mps2.unwrap(),
                &d.acceleration_mps2.unwrap()
            ));
            assert!(close(
                &back.rate_of_turn_radps.unwrap(),
                &d.rate_of_turn_radps.unwrap()
            ));
            assert!(close(
                &back.magnetic_field.unwrap(),
                &d.magnetic_field.unwrap()
            ));
            assert_eq!(back.status, d.status);
            assert_eq!(back.status.unwrap() & status::ACC_CLIP, 1 << 9);
        }
        // A negative fixed 16.32: integer part −3, fraction 0.25.
        let mut b = Vec::new();
        Precision::Fixed1632.write(-2.75, &mut b);
        assert_eq!(b, [0x40, 0, 0, 0, 0xFF, 0xFD]);
        assert_eq!(Precision::Fixed1632.read(&b), Some(-2.75));
    }

    #[test]
    fn bad_items_are_errors_and_unknown_ones_are_counted() {
        // An acceleration of 11 bytes.
        let bad = [0x40, 0x20, 0x0B, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        assert!(matches!(
            parse_mtdata2(&bad),
            Err(XsensError::ItemSize { id: 0x4020, .. })
        ));
        // An item running past the end.
        assert!(matches!(
            parse_mtdata2(&[0x10, 0x20, 0x02, 0xDF]),
            Err(XsensError::Truncated {
                id: 0x1020,
                size: 2
            })
        ));
        assert!(parse_mtdata2(&[0x10]).is_err());
        let d = parse_mtdata2(&[0x50, 0x42, 0x01, 0x00]).unwrap();
        assert_eq!(d.unknown_items, 1);
        let cfg = output_configuration(&[(xdi::ACCELERATION, 100), (xdi::STATUS_WORD, 0xFFFF)]);
        assert_eq!(cfg, [0x40, 0x20, 0, 100, 0xE0, 0x20, 0xFF, 0xFF]);
        assert_eq!(
            parse_output_configuration(&cfg),
            Some(vec![(0x4020, 100), (0xE020, 0xFFFF)])
        );
        assert_eq!(parse_output_configuration(&cfg[..3]), None);
    }

    #[test]
    fn the_splitter_resynchronises_after_garbage_a_bad_checksum_and_a_cut_frame() {
        let good = hex(REAL);
        let mut bad = good.clone();
        bad[10] ^= 0x40; // one flipped bit: the checksum fails
        let mut stream = vec![0x00, 0x13];
        stream.extend_from_slice(&bad);
        // A false preamble announcing 250 bytes must not hold back the good frame after it.
        stream.extend_from_slice(&[0xFA, 0x13, 0xFA]);
        stream.extend_from_slice(&good);
        stream.extend_from_slice(&[0xFA, 0xFF, 0x36, 0xFF, 0xFF, 0xFF]); // 65 535 announced
        stream.extend_from_slice(&frame(mid::GOTO_CONFIG, &[]));
        let mut s = Splitter::default();
        let mut got = Vec::new();
        // Byte by byte: frames cut anywhere are put back together.
        for b in &stream {
            s.push(std::slice::from_ref(b), &mut |m| got.push(m.mid));
        }
        assert_eq!(got, [mid::MTDATA2, mid::GOTO_CONFIG]);
        let k = s.counters();
        assert!(k.bad_checksum >= 1 && k.too_long >= 1, "{k:?}");
        assert_eq!(k.messages, 2);
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_every_message_taken_re_encodes_to_its_bytes() {
        let mut x = 0x2545_F491_4F6C_DD1Du64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut s = Splitter::default();
        let mut taken: Vec<(u8, u8, Vec<u8>)> = Vec::new();
        for round in 0..3000 {
            let mut chunk: Vec<u8> = (0..(next() % 64))
                .map(|_| {
                    let r = next();
                    // Preambles and bus ids often, so that frames start.
                    match r % 7 {
                        0 => PREAMBLE,
                        1 => BID_MASTER,
                        _ => (r >> 8) as u8,
                    }
                })
                .collect();
            if round % 5 == 0 {
                // A real frame now and then, sometimes with a payload that is no MTData2.
                let mut payload = Vec::new();
                for _ in 0..(next() % 40) {
                    payload.push(next() as u8);
                }
                encode(mid::MTDATA2, &payload, &mut chunk).unwrap();
            }
            s.push(&chunk, &mut |m| {
                let _ = parse_mtdata2(m.payload);
                taken.push((m.bid, m.mid, m.payload.to_vec()));
            });
        }
        assert!(taken.len() > 100, "{}", taken.len());
        // Each message taken, encoded again, is taken again unchanged.
        for (bid, m, payload) in &taken {
            let mut again = Vec::new();
            encode_on(*bid, *m, payload, &mut again).unwrap();
            let mut back = Vec::new();
            Splitter::default().push(&again, &mut |x| {
                back.push((x.bid, x.mid, x.payload.to_vec()));
            });
            assert_eq!(back, [(*bid, *m, payload.clone())]);
        }
    }
}
