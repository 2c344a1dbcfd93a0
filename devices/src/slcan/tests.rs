use super::*;

fn lines(bytes: &[u8]) -> Vec<Result<Reply, LineError>> {
    let mut s = LineSplitter::default();
    let mut out = Vec::new();
    s.push(bytes, &mut |l| {
        out.push(match l {
            Line::Text(t) => Reply::parse(t),
            Line::Bell => Ok(Reply::Error),
        })
    });
    out
}

fn std_frame(id: u16, data: &[u8]) -> Frame {
    Frame::data(CanId::standard(id).unwrap(), data).unwrap()
}

#[test]
fn the_documented_lines_parse_to_their_frames() {
    // devices.md §3.1: `t7FF81122334455667788` is ID 0x7FF with 8 bytes; with timestamps on,
    // `t10021133A902` is ID 0x100, 2 bytes 11 33 at 0xA902 = 43 266 ms; the longest line.
    let r = lines(b"t7FF81122334455667788\rt10021133A902\rT1111222281122334455667788EA5F\r");
    assert_eq!(
        r[0],
        Ok(Reply::Frame {
            frame: std_frame(0x7FF, &[0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88]),
            timestamp_ms: None
        })
    );
    assert_eq!(
        r[1],
        Ok(Reply::Frame {
            frame: std_frame(0x100, &[0x11, 0x33]),
            timestamp_ms: Some(43_266)
        })
    );
    let Ok(Reply::Frame {
        frame,
        timestamp_ms,
    }) = r[2]
    else {
        panic!("{:?}", r[2]);
    };
    assert_eq!(frame.id, CanId::Extended(0x1111_2222));
    assert_eq!(
        frame.bytes(),
        &[0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88]
    );
    assert_eq!(timestamp_ms, Some(0xEA5F));
    assert_eq!(b"T1111222281122334455667788EA5F\r".len(), MAX_LINE);
    // One character more is discarded whole, never handed on cut short.
    let r = lines(b"T1111222281122334455667788EA5F0\rz\r");
    assert_eq!(r, [Ok(Reply::Transmitted { extended: false })]);
}

#[test]
fn every_frame_shape_round_trips_through_its_line() {
    let ids = [
        CanId::Standard(0),
        CanId::Standard(0x7FF),
        CanId::Standard(0x601),
        CanId::Extended(0),
        CanId::Extended(0x1FFF_FFFF),
    ];
    for id in ids {
        for len in 0..=8u8 {
            let data: Vec<u8> = (0..len).map(|i| 0xA0 + i * 7).collect();
            for f in [
                Frame::data(id, &data).unwrap(),
                Frame::remote(id, len).unwrap(),
            ] {
                let mut out = [0u8; MAX_LINE];
                let n = Command::Transmit(f).encode(&mut out);
                assert_eq!(out[n - 1], CR);
                assert_eq!(Command::parse(&out[..n - 1]), Ok(Command::Transmit(f)));
                for ts in [None, Some(0), Some(MAX_TIMESTAMP_MS)] {
                    let r = Reply::Frame {
                        frame: f,
                        timestamp_ms: ts,
                    };
                    let n = r.encode(&mut out);
                    assert!(n <= MAX_LINE);
                    assert_eq!(Reply::parse(&out[..n - 1]), Ok(r));
                }
            }
        }
    }
}

#[test]
fn every_command_round_trips_and_hex_reads_in_either_case() {
    let f = std_frame(0x123, &[0xde, 0xad]);
    for c in [
        Command::Empty,
        Command::Bitrate(6),
        Command::Btr(0x03, 0x1C),
        Command::Open,
        Command::ListenOnly,
        Command::Close,
        Command::Transmit(f),
        Command::Status,
        Command::Version,
        Command::Serial,
        Command::Timestamps(true),
        Command::Timestamps(false),
        Command::AcceptanceCode(0x0000_0000),
        Command::AcceptanceMask(0xFFFF_FFFF),
    ] {
        let mut out = [0u8; MAX_LINE];
        let n = c.encode(&mut out);
        assert_eq!(Command::parse(&out[..n - 1]), Ok(c), "{c:?}");
    }
    assert_eq!(Command::parse(b"t1232dEaD"), Ok(Command::Transmit(f)));
}

#[test]
fn malformed_lines_are_refused_with_the_reason() {
    use LineError::*;
    for (line, why) in [
        (&b"t8001AA"[..], IdOutOfRange(0x800)),
        (b"T200000000", IdOutOfRange(0x2000_0000)),
        (b"t1009", LengthCode(9)),
        (b"t10021", Length { kind: 't', len: 6 }),
        (b"t1002112", Length { kind: 't', len: 8 }),
        (b"t10G0", NotHex('G')),
        (b"t10", Length { kind: 't', len: 3 }),
        (b"S", Length { kind: 'S', len: 1 }),
        (b"SA", BitrateCode(10)),
        (b"Z2", Switch('2')),
        (b"Ox", Length { kind: 'O', len: 2 }),
        (b"X", Unknown('X')),
    ] {
        assert_eq!(
            Command::parse(line),
            Err(why),
            "{:?}",
            String::from_utf8_lossy(line)
        );
    }
    // A timestamp is an adapter's: a host's frame with one is the wrong length.
    assert!(Command::parse(b"t10021133A902").is_err());
    assert_eq!(Reply::parse(b"t1000EA60"), Err(Timestamp(0xEA60)));
    assert_eq!(Reply::parse(b"Q"), Err(Unknown('Q')));
}

#[test]
fn the_splitter_cuts_on_cr_and_bel_and_discards_what_is_too_long() {
    let mut s = LineSplitter::default();
    let mut got: Vec<String> = Vec::new();
    let mut feed = |s: &mut LineSplitter, b: &[u8]| {
        s.push(b, &mut |l| {
            got.push(match l {
                Line::Text(t) => String::from_utf8_lossy(t).into_owned(),
                Line::Bell => "<BEL>".into(),
            })
        })
    };
    // Split across pushes, CR LF tolerated, a BEL cuts a line short.
    feed(&mut s, b"t12");
    feed(&mut s, b"30\r\nz\r\x07t1\x07");
    let long = [b'A'; 40];
    feed(&mut s, &long);
    feed(&mut s, b"\rV1013\r");
    assert_eq!(got, ["t1230", "z", "<BEL>", "<BEL>", "V1013"]);
    let c = s.counters();
    assert_eq!(c.lines, 5);
    assert_eq!(c.discarded, 2); // "t1" cut by the BEL, the 40 A's
    assert_eq!(c.discarded_bytes, 42);
}

#[test]
fn bitrate_codes_follow_each_adapters_table() {
    use Personality::*;
    assert_eq!(bitrate_bps(7, Lawicel), Some(800_000));
    assert_eq!(bitrate_bps(7, Canable), Some(750_000));
    // python-can's mapping (devices.md §3.1): 750 kbit/s → S7, 83.3 kbit/s → S9.
    assert_eq!(bitrate_code(750_000, Canable), Some(7));
    assert_eq!(bitrate_code(83_300, Lawicel), Some(9));
    assert_eq!(bitrate_code(500_000, Lawicel), Some(6));
    assert_eq!(bitrate_code(300_000, Lawicel), None);
    assert_eq!(bitrate_bps(10, Lawicel), None);
}

#[test]
fn arbitrary_bytes_never_panic_and_every_accepted_frame_re_encodes_to_its_line() {
    let state = std::cell::Cell::new(11u64);
    let next = || {
        let s = state
            .get()
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        state.set(s);
        s >> 33
    };
    let mut s = LineSplitter::default();
    let (mut frames, mut refused) = (0, 0);
    let letters = b"tTrRzZFVNSOCLMmsX";
    let hex = b"0123456789ABCDEFabcdef";
    const HEXU: &[u8; 16] = b"0123456789ABCDEF";
    for _ in 0..50_000 {
        // A line of the grammar's shape (a type letter, hex digits of a random count), now
        // and then a random byte in it, now and then no CR: most are refused, some are frames.
        let mut line = Vec::new();
        if next() % 2 == 0 {
            let digit = |line: &mut Vec<u8>, n: u64| {
                for _ in 0..n {
                    line.push(hex[next() as usize % hex.len()]);
                }
            };
            // Frame-shaped: letter, identifier, length code, that many data bytes give or
            // take a digit, maybe a timestamp; then maybe one character changed.
            let letter = b"tTrR"[next() as usize % 4];
            line.push(letter);
            digit(&mut line, if letter.is_ascii_uppercase() { 8 } else { 3 });
            let dlc = next() % 10;
            line.push(HEXU[dlc as usize]);
            if letter == b't' || letter == b'T' {
                let n = (2 * dlc + next() % 3).saturating_sub(1);
                digit(&mut line, n);
            }
            if next() % 2 == 0 {
                digit(&mut line, 4);
            }
            if next() % 8 == 0 {
                let i = next() as usize % line.len();
                line[i] = next() as u8;
            }
        } else {
            line.push(letters[next() as usize % letters.len()]);
            for _ in 0..next() % 34 {
                line.push(if next() % 40 == 0 {
                    next() as u8
                } else {
                    hex[next() as usize % hex.len()]
                });
            }
        }
        if next() % 20 != 0 {
            line.push(CR);
        }
        s.push(&line, &mut |l| {
            let Line::Text(t) = l else { return };
            let _ = Command::parse(t);
            match Reply::parse(t) {
                Ok(r @ Reply::Frame { .. }) => {
                    frames += 1;
                    let mut out = [0u8; MAX_LINE];
                    let n = r.encode(&mut out);
                    assert_eq!(
                        out[..n - 1].to_ascii_uppercase(),
                        t.to_ascii_uppercase(),
                        "{r:?}"
                    );
                }
                Ok(_) => {}
                Err(_) => refused += 1,
            }
        });
    }
    assert!(frames > 1_000 && refused > 1_000, "{frames} {refused}");
    assert!(s.counters().discarded > 0);
}
