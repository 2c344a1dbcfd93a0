//! Polhemus FASTRAK records: a streaming parser with resynchronisation, and the encoder the
//! emulator uses (reference-implementations §6.1; FASTRAK manual OPM00PI002 Rev. G).
//!
//! A record is a 3-byte header — `'0'`, the station `'1'..='4'`, the system error code (space
//! when all is well, a letter otherwise) — then the items of the output list (`O<st>,…`):
//! position (item 2, x y z), Euler angles (item 4, azimuth elevation roll), quaternion (item 11,
//! w x y z), space (item 0) or CR LF (item 1). ASCII values are `Sxxx.xx` (7 characters) for
//! position and angles and `Sx.xxxx` for the quaternion; binary values are little-endian
//! IEEE-754 `f32`. The factory-default ASCII record `O1,2,4,1` is 47 bytes.
//!
//! The parser takes bytes as they arrive, in any split, and yields every record whose header,
//! fields and trailer check; anything else is skipped one byte at a time until the next
//! plausible header, and counted. It never allocates after [`Parser::new`] and never panics on
//! input. FASTRAK records carry no checksum, so a flipped digit inside a well-formed field can
//! only be caught by the plausibility limits (|position| ≤ `max_position`, angles ±180°,
//! unit quaternions); the counters say what was rejected and why.

/// One item of the output list.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Item {
    /// Item 0: one space.
    Space,
    /// Item 1: CR LF.
    CrLf,
    /// Item 2: x, y, z position.
    Position,
    /// Item 4: azimuth, elevation, roll.
    Euler,
    /// Item 11: quaternion w, x, y, z.
    Quaternion,
}

impl Item {
    /// The item's number in the `O` command.
    pub fn code(self) -> u8 {
        match self {
            Item::Space => 0,
            Item::CrLf => 1,
            Item::Position => 2,
            Item::Euler => 4,
            Item::Quaternion => 11,
        }
    }

    fn values(self) -> usize {
        match self {
            Item::Space | Item::CrLf => 0,
            Item::Position | Item::Euler => 3,
            Item::Quaternion => 4,
        }
    }

    fn len(self, binary: bool) -> usize {
        match self {
            Item::Space => 1,
            Item::CrLf => 2,
            _ if binary => 4 * self.values(),
            _ => 7 * self.values(),
        }
    }
}

/// Largest number of items in a layout.
pub const MAX_ITEMS: usize = 8;
/// Longest record this parser handles, bytes.
pub const MAX_RECORD: usize = 3 + MAX_ITEMS * 28;

/// The record layout the tracker was told to send.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layout {
    /// Binary (`f`) or ASCII (`F`) output.
    pub binary: bool,
    items: [Item; MAX_ITEMS],
    n: usize,
}

/// Why a layout is unusable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LayoutError {
    /// No items, or more than [`MAX_ITEMS`].
    #[error("an output list needs 1..={MAX_ITEMS} items")]
    Count,
    /// An item appears twice (position, Euler and quaternion may appear once each).
    #[error("item {0} appears twice")]
    Repeated(u8),
    /// No position, Euler or quaternion item: nothing to track.
    #[error("the output list has no position, Euler or quaternion item")]
    NoData,
}

impl Layout {
    /// A layout from the output list.
    pub fn new(binary: bool, items: &[Item]) -> Result<Self, LayoutError> {
        if items.is_empty() || items.len() > MAX_ITEMS {
            return Err(LayoutError::Count);
        }
        for (i, a) in items.iter().enumerate() {
            if a.values() > 0 && items[..i].contains(a) {
                return Err(LayoutError::Repeated(a.code()));
            }
        }
        if !items.iter().any(|i| i.values() > 0) {
            return Err(LayoutError::NoData);
        }
        let mut it = [Item::Space; MAX_ITEMS];
        it[..items.len()].copy_from_slice(items);
        Ok(Self {
            binary,
            items: it,
            n: items.len(),
        })
    }

    /// The factory default: ASCII position, Euler angles, CR LF (`O1,2,4,1`, 47 bytes).
    pub fn factory_ascii() -> Self {
        Self {
            binary: false,
            items: [
                Item::Position,
                Item::Euler,
                Item::CrLf,
                Item::Space,
                Item::Space,
                Item::Space,
                Item::Space,
                Item::Space,
            ],
            n: 3,
        }
    }

    /// The items.
    pub fn items(&self) -> &[Item] {
        &self.items[..self.n]
    }

    /// Record length, bytes.
    pub fn record_len(&self) -> usize {
        3 + self
            .items()
            .iter()
            .map(|i| i.len(self.binary))
            .sum::<usize>()
    }
}

/// One record, in the tracker's units (position in the commanded unit, angles in degrees).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Record {
    /// Station 1..=4.
    pub station: u8,
    /// The system error code byte (b' ' when none).
    pub error: u8,
    /// Position x, y, z, if in the layout.
    pub position: Option<[f64; 3]>,
    /// Azimuth, elevation, roll in degrees, if in the layout.
    pub euler_deg: Option<[f64; 3]>,
    /// Quaternion w, x, y, z, if in the layout.
    pub quaternion: Option<[f64; 4]>,
}

/// What the parser rejected, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Records accepted.
    pub records: u64,
    /// Bytes skipped while looking for a header.
    pub skipped_bytes: u64,
    /// Candidate records whose fields did not parse (format) or whose trailer was wrong.
    pub malformed: u64,
    /// Well-formed records with a value beyond the plausibility limits.
    pub implausible: u64,
    /// Records from a station that is not active.
    pub inactive_station: u64,
    /// Accepted records that carried a system error code.
    pub device_errors: u64,
}

/// The streaming parser.
#[derive(Clone, Debug)]
pub struct Parser {
    layout: Layout,
    active: [bool; 4],
    max_position: f64,
    buf: [u8; 2 * MAX_RECORD],
    len: usize,
    counters: Counters,
}

impl Parser {
    /// A parser for `layout`, accepting records of the `active` stations (1..=4 → index 0..4) and
    /// positions up to `max_position` in magnitude per axis (the tracker's unit).
    pub fn new(layout: Layout, active: [bool; 4], max_position: f64) -> Self {
        Self {
            layout,
            active,
            max_position,
            buf: [0; 2 * MAX_RECORD],
            len: 0,
            counters: Counters::default(),
        }
    }

    /// The counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Carries counters over to a fresh parser (after the port was reopened).
    pub fn restore_counters(&mut self, c: Counters) {
        self.counters = c;
    }

    /// Feeds `bytes`; calls `out` for every record completed.
    pub fn push(&mut self, bytes: &[u8], out: &mut dyn FnMut(Record)) {
        for &b in bytes {
            if self.len == self.buf.len() {
                // Cannot happen with the scan below (it consumes whenever a record could fit),
                // but never index out of bounds on input.
                self.buf.copy_within(1.., 0);
                self.len -= 1;
                self.counters.skipped_bytes += 1;
            }
            self.buf[self.len] = b;
            self.len += 1;
            self.scan(out);
        }
    }

    fn scan(&mut self, out: &mut dyn FnMut(Record)) {
        let n = self.layout.record_len();
        loop {
            // Drop bytes until the buffer starts with a plausible header.
            let mut start = 0;
            while start < self.len && !self.header_prefix_ok(start) {
                start += 1;
            }
            if start > 0 {
                self.counters.skipped_bytes += start as u64;
                self.consume(start);
            }
            if self.len < n {
                return;
            }
            match self.decode(&self.buf[..n]) {
                Ok(r) => {
                    self.consume(n);
                    let idx = usize::from(r.station.saturating_sub(1)).min(3);
                    if !self.active[idx] {
                        self.counters.inactive_station += 1;
                        continue;
                    }
                    self.counters.records += 1;
                    if r.error != b' ' {
                        self.counters.device_errors += 1;
                    }
                    out(r);
                }
                Err(Bad::Implausible) => {
                    // Well-formed but impossible: most likely a misaligned candidate, so
                    // resynchronise from the next byte rather than skip a whole record.
                    self.counters.implausible += 1;
                    self.counters.skipped_bytes += 1;
                    self.consume(1);
                }
                Err(Bad::Malformed) => {
                    // Resynchronise: the next record may start inside this one.
                    self.counters.malformed += 1;
                    self.counters.skipped_bytes += 1;
                    self.consume(1);
                }
            }
        }
    }

    /// Whether the bytes from `at` could begin a record (as far as they go).
    fn header_prefix_ok(&self, at: usize) -> bool {
        let h = &self.buf[at..self.len];
        let ok0 = h.first().is_none_or(|b| *b == b'0');
        let ok1 = h.get(1).is_none_or(|b| (b'1'..=b'4').contains(b));
        let ok2 = h
            .get(2)
            .is_none_or(|b| *b == b' ' || b.is_ascii_alphabetic());
        ok0 && ok1 && ok2
    }

    fn consume(&mut self, k: usize) {
        let k = k.min(self.len);
        self.buf.copy_within(k..self.len, 0);
        self.len -= k;
    }

    fn decode(&self, rec: &[u8]) -> Result<Record, Bad> {
        let mut r = Record {
            station: rec[1] - b'0',
            error: rec[2],
            ..Record::default()
        };
        let mut at = 3;
        for item in self.layout.items() {
            let len = item.len(self.layout.binary);
            let field = rec.get(at..at + len).ok_or(Bad::Malformed)?;
            at += len;
            match item {
                Item::Space => {
                    if field != b" " {
                        return Err(Bad::Malformed);
                    }
                }
                Item::CrLf => {
                    if field != b"\r\n" {
                        return Err(Bad::Malformed);
                    }
                }
                Item::Position | Item::Euler => {
                    let v = self.values::<3>(field, 2)?;
                    if *item == Item::Position {
                        if v.iter().any(|x| x.abs() > self.max_position) {
                            return Err(Bad::Implausible);
                        }
                        r.position = Some(v);
                    } else {
                        if v.iter().any(|x| x.abs() > 180.0) {
                            return Err(Bad::Implausible);
                        }
                        r.euler_deg = Some(v);
                    }
                }
                Item::Quaternion => {
                    let v = self.values::<4>(field, 4)?;
                    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                    // ASCII keeps 4 decimals: a unit quaternion's norm is within ~2e-4 of 1.
                    if (norm - 1.0).abs() > 1e-3 {
                        return Err(Bad::Implausible);
                    }
                    r.quaternion = Some(v);
                }
            }
        }
        Ok(r)
    }

    fn values<const K: usize>(&self, field: &[u8], decimals: usize) -> Result<[f64; K], Bad> {
        let mut v = [0.0; K];
        for (i, x) in v.iter_mut().enumerate() {
            *x = if self.layout.binary {
                let b = field.get(4 * i..4 * i + 4).ok_or(Bad::Malformed)?;
                let f = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                if !f.is_finite() {
                    return Err(Bad::Malformed);
                }
                f64::from(f)
            } else {
                parse_fixed(field.get(7 * i..7 * i + 7).ok_or(Bad::Malformed)?, decimals)?
            };
        }
        Ok(v)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Bad {
    Malformed,
    Implausible,
}

/// A 7-character fixed-point field: optional leading spaces, an optional sign, digits, a point
/// and exactly `decimals` digits (`Sxxx.xx`, `Sx.xxxx`).
fn parse_fixed(f: &[u8], decimals: usize) -> Result<f64, Bad> {
    let s = core::str::from_utf8(f).map_err(|_| Bad::Malformed)?;
    let t = s.trim_start_matches(' ');
    let body = t.strip_prefix(['-', '+']).unwrap_or(t);
    let (int, frac) = body.split_once('.').ok_or(Bad::Malformed)?;
    if int.is_empty()
        || !int.bytes().all(|b| b.is_ascii_digit())
        || frac.len() != decimals
        || !frac.bytes().all(|b| b.is_ascii_digit())
    {
        return Err(Bad::Malformed);
    }
    t.parse::<f64>().map_err(|_| Bad::Malformed)
}

/// Encodes `r` in `layout` (the emulator's side). Values beyond the ASCII field width are
/// clamped to what the field can print.
pub fn encode(layout: &Layout, r: &Record, out: &mut Vec<u8>) {
    out.extend_from_slice(&[b'0', b'0' + r.station.clamp(1, 4), r.error]);
    let put = |out: &mut Vec<u8>, v: &[f64], decimals: usize| {
        for x in v {
            if layout.binary {
                out.extend_from_slice(&(*x as f32).to_le_bytes());
            } else {
                let lim = if decimals == 2 { 999.99 } else { 9.9999 };
                out.extend_from_slice(format!("{:7.*}", decimals, x.clamp(-lim, lim)).as_bytes());
            }
        }
    };
    for item in layout.items() {
        match item {
            Item::Space => out.push(b' '),
            Item::CrLf => out.extend_from_slice(b"\r\n"),
            Item::Position => put(out, &r.position.unwrap_or_default(), 2),
            Item::Euler => put(out, &r.euler_deg.unwrap_or_default(), 2),
            Item::Quaternion => put(out, &r.quaternion.unwrap_or([1.0, 0.0, 0.0, 0.0]), 4),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(station: u8, k: u32) -> Record {
        let t = f64::from(k) * 0.01;
        let (h, a) = (0.3 * t.sin(), 0.2 * t.cos());
        let q = [
            (h / 2.0).cos() * (a / 2.0).cos(),
            (h / 2.0).sin() * (a / 2.0).cos(),
            (h / 2.0).cos() * (a / 2.0).sin(),
            -(h / 2.0).sin() * (a / 2.0).sin(),
        ];
        // Values on the ASCII grid, so both encodings round-trip exactly (f32 aside).
        let r2 = |x: f64| (x * 100.0).round() / 100.0;
        let r4 = |x: f64| (x * 1e4).round() / 1e4;
        Record {
            station,
            error: b' ',
            position: Some([r2(30.0 * t.sin()), r2(-12.5 + t), r2(40.0 * t.cos())]),
            euler_deg: Some([r2(170.0 * t.sin()), r2(-45.0 * t.cos()), r2(3.0 * t)]),
            quaternion: Some(q.map(r4)),
        }
    }

    #[test]
    fn the_factory_record_is_47_bytes_and_parses_a_manual_style_line() {
        let l = Layout::factory_ascii();
        assert_eq!(l.record_len(), 47);
        assert_eq!(
            super::super::Command::OutputList {
                station: 1,
                list: l
            }
            .to_bytes(),
            b"O1,2,4,1\r"
        );
        let line = b"01   12.34 -56.78  90.12 123.45 -67.89   0.01\r\n";
        assert_eq!(line.len(), 47);
        let mut p = Parser::new(l, [true; 4], 200.0);
        let mut got = Vec::new();
        p.push(line, &mut |r| got.push(r));
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].station, 1);
        assert_eq!(got[0].position, Some([12.34, -56.78, 90.12]));
        assert_eq!(got[0].euler_deg, Some([123.45, -67.89, 0.01]));
        // The VRPN binary layout O<n>,2,11,0 is 32 bytes.
        let vrpn = Layout::new(true, &[Item::Position, Item::Quaternion, Item::Space]).unwrap();
        assert_eq!(vrpn.record_len(), 32);
    }

    #[test]
    fn both_encodings_round_trip_in_any_split() {
        for binary in [false, true] {
            let l = Layout::new(
                binary,
                &[Item::Position, Item::Euler, Item::Quaternion, Item::CrLf],
            )
            .unwrap();
            let mut bytes = Vec::new();
            let recs: Vec<Record> = (0..200).map(|k| rec(1 + (k % 2) as u8, k)).collect();
            for r in &recs {
                encode(&l, r, &mut bytes);
            }
            let mut p = Parser::new(l, [true, true, false, false], 200.0);
            let mut got = Vec::new();
            for chunk in bytes.chunks(13) {
                p.push(chunk, &mut |r| got.push(r));
            }
            assert_eq!(got.len(), recs.len(), "binary {binary}: {:?}", p.counters());
            for (g, r) in got.iter().zip(&recs) {
                assert_eq!(g.station, r.station);
                for (a, b) in g.position.unwrap().iter().zip(r.position.unwrap()) {
                    assert!((a - b).abs() < 1e-4, "{a} {b}");
                }
                for (a, b) in g.quaternion.unwrap().iter().zip(r.quaternion.unwrap()) {
                    assert!((a - b).abs() < 1e-6);
                }
            }
            assert_eq!(p.counters().skipped_bytes, 0);
        }
    }

    /// 1 % of the bytes of a long stream corrupted (flipped, dropped or inserted): every record
    /// whose bytes arrived intact is parsed, with its exact values; the rest are counted.
    #[test]
    fn a_stream_with_one_percent_corrupted_bytes_loses_only_the_damaged_records() {
        for binary in [false, true] {
            let l = Layout::new(binary, &[Item::Position, Item::Euler, Item::CrLf]).unwrap();
            let mut state = 0x9E37_79B9_7F4A_7C15u64 ^ u64::from(binary);
            let mut rnd = || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state
            };
            let mut stream = Vec::new();
            let mut intact = Vec::new();
            for k in 0..3000 {
                let r = rec(1, k);
                let mut one = Vec::new();
                encode(&l, &r, &mut one);
                let mut damaged = false;
                let mut i = 0;
                while i < one.len() {
                    if rnd() % 100 == 0 {
                        damaged = true;
                        match rnd() % 3 {
                            0 => one[i] ^= 1 << (rnd() % 8),
                            1 => {
                                one.remove(i);
                                continue;
                            }
                            _ => one.insert(i, rnd() as u8),
                        }
                    }
                    i += 1;
                }
                if !damaged {
                    intact.push(r);
                }
                stream.extend(one);
            }
            let mut p = Parser::new(l, [true, false, false, false], 200.0);
            let mut got = Vec::new();
            for chunk in stream.chunks(64) {
                p.push(chunk, &mut |r| got.push(r));
            }
            let c = *p.counters();
            // Every intact record is among the parsed ones, in order (binary values are f32).
            let same =
                |a: &[f64; 3], b: &[f64; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-4);
            let mut it = got.iter();
            for r in &intact {
                assert!(
                    it.any(|g| same(&g.position.unwrap(), &r.position.unwrap())
                        && same(&g.euler_deg.unwrap(), &r.euler_deg.unwrap())),
                    "binary {binary}: intact {r:?} was lost; {c:?}"
                );
            }
            let damaged = 3000 - intact.len() as u64;
            assert!(damaged > 500, "{damaged}");
            assert!(
                c.malformed + c.implausible + c.inactive_station > 0,
                "{c:?}"
            );
            // What got through damaged was caught by nothing: for ASCII only a changed digit
            // can do that; it stays a minority of the damaged records.
            assert!(
                c.records - intact.len() as u64 <= damaged / 2,
                "binary {binary}: {c:?}"
            );
        }
    }

    #[test]
    fn bad_layouts_are_refused() {
        assert_eq!(Layout::new(false, &[]), Err(LayoutError::Count));
        assert_eq!(
            Layout::new(false, &[Item::Position, Item::Position]),
            Err(LayoutError::Repeated(2))
        );
        assert_eq!(
            Layout::new(true, &[Item::Space, Item::CrLf]),
            Err(LayoutError::NoData)
        );
    }

    #[test]
    fn arbitrary_bytes_never_panic() {
        let mut state = 7u64;
        for binary in [false, true] {
            let l = Layout::new(binary, &[Item::Position, Item::Quaternion, Item::Space]).unwrap();
            let mut p = Parser::new(l, [true; 4], 200.0);
            let mut n = 0;
            for _ in 0..20_000 {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                // Bias towards header bytes so that candidate records are common.
                let b = match state >> 61 {
                    0 => b'0',
                    1 => b'1',
                    2 => b' ',
                    _ => (state >> 33) as u8,
                };
                p.push(&[b], &mut |r| {
                    assert!(r.position.unwrap().iter().all(|x| x.abs() <= 200.0));
                    n += 1;
                });
            }
            assert!(p.counters().skipped_bytes > 0);
            let _ = n;
        }
    }
}
