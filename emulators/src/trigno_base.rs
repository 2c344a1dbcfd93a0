//! A Delsys Trigno base's side of the SDK server's command port (devices.md §5.2), for the
//! emulator: what it answers to each command a client sends, over the protocol of
//! [`exo_devices::trigno`]. Pure: bytes in, bytes out.

use exo_devices::trigno::{
    BANNER, CHANNELS, Endian, FRAME_INTERVAL_S, PacketSplitter, SAMPLES_PER_FRAME,
    SAMPLES_PER_FRAME_UPSAMPLED, packet, yes,
};

/// What the server counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BaseCounters {
    /// Commands taken.
    pub commands: u64,
    /// Commands answered `INVALID COMMAND`.
    pub invalid: u64,
    /// Samples streamed.
    pub samples: u64,
}

/// A Trigno base's side of the command port, for an emulator.
#[derive(Clone, Debug)]
pub struct Base {
    /// Sensors paired, per slot 1..=16.
    pub paired: [bool; CHANNELS],
    /// Sensors active (paired and on), per slot.
    pub active: [bool; CHANNELS],
    /// Whether it streams.
    pub running: bool,
    /// Whether this client is the master.
    pub master: bool,
    /// Upsampling on (2000 Hz).
    pub upsampling: bool,
    /// Backwards compatibility on (2000 Hz, the legacy layout).
    pub backwards_compatible: bool,
    /// The data ports' byte order.
    pub endian: Endian,
    /// Whether the client asked to quit.
    pub quit: bool,
    splitter: PacketSplitter,
    counters: BaseCounters,
}

impl Base {
    /// A base with the first `sensors` slots paired and active, stopped, native rate,
    /// little-endian.
    pub fn new(sensors: usize) -> Self {
        let mut paired = [false; CHANNELS];
        for p in paired.iter_mut().take(sensors) {
            *p = true;
        }
        Self {
            paired,
            active: paired,
            running: false,
            master: false,
            upsampling: false,
            backwards_compatible: false,
            endian: Endian::Little,
            quit: false,
            splitter: PacketSplitter::default(),
            counters: BaseCounters::default(),
        }
    }

    /// What it counted.
    pub fn counters(&self) -> BaseCounters {
        self.counters
    }

    /// Counts samples streamed.
    pub fn streamed(&mut self, n: u64) {
        self.counters.samples += n;
    }

    /// EMG samples per frame now.
    pub fn samples_per_frame(&self) -> u32 {
        if self.upsampling || self.backwards_compatible {
            SAMPLES_PER_FRAME_UPSAMPLED
        } else {
            SAMPLES_PER_FRAME
        }
    }

    /// The EMG rate now, Hz.
    pub fn emg_rate_hz(&self) -> f64 {
        f64::from(self.samples_per_frame()) / FRAME_INTERVAL_S
    }

    /// Takes bytes from the client; every reply goes to `out`.
    pub fn input(&mut self, bytes: &[u8], out: &mut Vec<u8>) {
        let mut cmds = Vec::new();
        self.splitter.push(bytes, &mut |c| cmds.push(c.to_string()));
        for c in cmds {
            self.counters.commands += 1;
            let reply = self.answer(&c);
            if reply == "INVALID COMMAND" {
                self.counters.invalid += 1;
            }
            packet(&reply, out);
        }
    }

    fn sensor(&self, words: &[&str]) -> Option<(usize, String)> {
        let n: usize = words.get(1)?.parse().ok()?;
        if !(1..=CHANNELS).contains(&n) {
            return None;
        }
        let i = n - 1;
        let (paired, active) = (self.paired[i], self.active[i]);
        let rest = words[2..].join(" ");
        let r = match rest.as_str() {
            "PAIRED?" => yes(paired).to_string(),
            "ACTIVE?" => yes(active).to_string(),
            "TYPE?" if paired => "D".to_string(),
            "MODE?" if paired => "40".to_string(),
            "EMGCHANNELCOUNT?" => u8::from(paired).to_string(),
            "AUXCHANNELCOUNT?" => if paired { "3" } else { "0" }.to_string(),
            "STARTINDEX?" => n.to_string(),
            "SERIAL?" if paired => format!("EMU{n:05}"),
            "TYPE?" | "MODE?" | "SERIAL?" => "INVALID SENSOR".to_string(),
            "CHANNEL 1 RATE?" => format!("{:.3}", self.emg_rate_hz()),
            "CHANNEL 1 SAMPLES?" => self.samples_per_frame().to_string(),
            "CHANNEL 1 UNITS?" => "V".to_string(),
            "CHANNEL 1 GAIN?" => "909".to_string(),
            _ => return None,
        };
        Some((i, r))
    }

    fn answer(&mut self, command: &str) -> String {
        let up = command.to_ascii_uppercase();
        let words: Vec<&str> = up.split_whitespace().collect();
        let ok = "OK".to_string();
        match words.as_slice() {
            ["START"] => {
                self.running = true;
                ok
            }
            ["STOP"] => {
                self.running = false;
                ok
            }
            ["QUIT"] => {
                self.quit = true;
                self.running = false;
                "BYE".to_string()
            }
            ["MASTER"] => {
                self.master = true;
                "NEW MASTER".to_string()
            }
            ["MASTER?"] => yes(self.master).to_string(),
            ["VERSION?"] => BANNER.rsplit(' ').next().unwrap_or("").to_string(),
            ["FRAME", "INTERVAL?"] => format!("{FRAME_INTERVAL_S}"),
            ["MAX", "SAMPLES", "EMG?"] => self.samples_per_frame().to_string(),
            ["MAX", "SAMPLES", "AUX?"] => "2".to_string(),
            ["UPSAMPLING?"] => yes(self.upsampling).to_string(),
            ["UPSAMPLE", on] if *on == "ON" || *on == "OFF" => {
                self.upsampling = *on == "ON";
                ok
            }
            ["BACKWARDS", "COMPATIBILITY?"] => yes(self.backwards_compatible).to_string(),
            ["BACKWARDS", "COMPATIBILITY", on] if *on == "ON" || *on == "OFF" => {
                self.backwards_compatible = *on == "ON";
                ok
            }
            ["ENDIANNESS?"] | ["ENDIANESS?"] => match self.endian {
                Endian::Little => "LITTLE".to_string(),
                Endian::Big => "BIG".to_string(),
            },
            ["ENDIAN", "LITTLE"] => {
                self.endian = Endian::Little;
                ok
            }
            ["ENDIAN", "BIG"] => {
                self.endian = Endian::Big;
                ok
            }
            ["SENSOR", ..] => self
                .sensor(&words)
                .map_or_else(|| "INVALID COMMAND".to_string(), |(_, r)| r),
            _ => "INVALID COMMAND".to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ask(b: &mut Base, cmd: &str) -> String {
        let mut out = Vec::new();
        let mut p = Vec::new();
        packet(cmd, &mut p);
        b.input(&p, &mut out);
        let mut got = Vec::new();
        PacketSplitter::default().push(&out, &mut |r| got.push(r.to_string()));
        assert_eq!(got.len(), 1, "{cmd}: {out:?}");
        got.remove(0)
    }

    #[test]
    fn the_base_answers_the_clients_queries_as_devices_md_tabulates() {
        let mut b = Base::new(6);
        assert_eq!(ask(&mut b, "MASTER?"), "NO");
        assert_eq!(ask(&mut b, "MASTER"), "NEW MASTER");
        assert_eq!(ask(&mut b, "FRAME INTERVAL?"), "0.0135");
        assert_eq!(ask(&mut b, "MAX SAMPLES EMG?"), "26");
        assert!((b.emg_rate_hz() - 1925.926).abs() < 1e-3);
        assert_eq!(ask(&mut b, "UPSAMPLE ON"), "OK");
        assert_eq!(ask(&mut b, "max samples emg?"), "27"); // case does not matter
        assert!((b.emg_rate_hz() - 2000.0).abs() < 1e-9);
        assert_eq!(ask(&mut b, "SENSOR 6 PAIRED?"), "YES");
        assert_eq!(ask(&mut b, "SENSOR 7 PAIRED?"), "NO");
        assert_eq!(ask(&mut b, "SENSOR 7 TYPE?"), "INVALID SENSOR");
        assert_eq!(ask(&mut b, "SENSOR 17 PAIRED?"), "INVALID COMMAND");
        assert_eq!(ask(&mut b, "ENDIANESS?"), "LITTLE"); // both spellings
        assert_eq!(ask(&mut b, "ENDIAN BIG"), "OK");
        assert_eq!(ask(&mut b, "ENDIANNESS?"), "BIG");
        assert_eq!(ask(&mut b, "START"), "OK");
        assert!(b.running);
        assert_eq!(ask(&mut b, "RATE?"), "INVALID COMMAND");
        assert_eq!(b.counters().invalid, 2);
    }

    #[test]
    fn arbitrary_bytes_from_the_client_never_panic() {
        let mut b = Base::new(16);
        let mut x = 0x1234_5678_9ABC_DEF1u64;
        let mut out = Vec::new();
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
            b.input(&bytes, &mut out);
            out.clear();
        }
    }
}
