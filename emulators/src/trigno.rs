//! The EMG system as a Delsys Trigno behind its SDK server (`runtime.devices = "emulated"`):
//! the simulated electrodes' 1 kHz signal resampled (linear interpolation) to the base's rate,
//! 1925.93 Hz native or 2000 Hz upsampled, and streamed in the base's 13.5 ms frames of 26 or
//! 27 samples of all 16 channels while started; the command port answered by
//! [`crate::trigno_base::Base`]. Staged faults: the server gone (every connection closed and
//! refused for the fault's duration), a sensor off (its channel zeros, `ACTIVE?` = `NO`), stray
//! bytes on the data port (the float stream misaligned). Pure: the process owns the sockets.

use crate::trigno_base::Base;
use exo_devices::trigno::{CHANNELS, encode_sample};
use exo_types::ConfigError;
use serde::{Deserialize, Serialize};

/// What a staged EMG-system fault does.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum EmgDeviceFaultKind {
    /// The server is gone: connections closed and refused.
    Gone,
    /// One sensor off: its channel streams zeros and the base says it is not active.
    SensorOff,
    /// Three stray bytes on the data port at the fault's start.
    Garbage,
}

/// A fault staged on the emulated Trigno.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EmgDeviceFault {
    /// When it starts, s after the plant's start.
    pub at_s: f64,
    /// How long it lasts, s.
    pub for_s: f64,
    /// What happens.
    pub kind: EmgDeviceFaultKind,
    /// The sensor slot (1–16) a `sensor_off` turns off.
    #[serde(default)]
    pub sensor: u8,
}

impl EmgDeviceFault {
    /// Checks its times and sensor.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field: &'static str, v: String, why: &str| {
            Err(ConfigError::new("plant", field, v, why.to_string()))
        };
        if !(self.at_s.is_finite() && self.at_s >= 0.0) {
            return bad(
                "trigno_faults.at_s",
                self.at_s.to_string(),
                "must be finite and >= 0",
            );
        }
        if !(self.for_s.is_finite() && self.for_s > 0.0) {
            return bad(
                "trigno_faults.for_s",
                self.for_s.to_string(),
                "must be finite and > 0",
            );
        }
        if self.kind == EmgDeviceFaultKind::SensorOff
            && !(1..=CHANNELS as u8).contains(&self.sensor)
        {
            return bad(
                "trigno_faults.sensor",
                self.sensor.to_string(),
                "a sensor_off names its slot, 1..=16",
            );
        }
        Ok(())
    }

    fn during(&self, t_s: f64) -> bool {
        t_s >= self.at_s && t_s < self.at_s + self.for_s
    }
}

/// The emulated base and its staged faults.
#[derive(Clone, Debug)]
pub struct EmulatedTrigno {
    /// The base's command side.
    pub base: Base,
    sensors: usize,
    faults: Vec<(EmgDeviceFault, bool)>,
    in_rate_hz: f64,
    prev: Option<(u64, [f64; CHANNELS])>,
    index_in: u64,
    index_out: u64,
    frame: Vec<[f32; CHANNELS]>,
}

impl EmulatedTrigno {
    /// A base with `sensors` paired sensors, fed at `in_rate_hz` (the plant's EMG rate).
    pub fn new(sensors: usize, in_rate_hz: f64, faults: &[EmgDeviceFault]) -> Self {
        Self {
            base: Base::new(sensors),
            sensors,
            faults: faults.iter().map(|f| (*f, false)).collect(),
            in_rate_hz,
            prev: None,
            index_in: 0,
            index_out: 0,
            frame: Vec::with_capacity(32),
        }
    }

    /// Whether the server is gone at `t_s`.
    pub fn gone(&self, t_s: f64) -> bool {
        self.faults
            .iter()
            .any(|(f, _)| f.kind == EmgDeviceFaultKind::Gone && f.during(t_s))
    }

    /// A new data connection: the stream starts over at a sample boundary, from the next
    /// electrode sample.
    pub fn restart_stream(&mut self) {
        self.prev = None;
        self.index_in = 0;
        self.index_out = 0;
        self.frame.clear();
    }

    /// The electrodes' samples (volts, `[sample][channel]`, at the plant's rate) at `t_s`:
    /// while started, whole frames of the base's rate are appended to `out`.
    pub fn emg(&mut self, samples: &[[f64; CHANNELS]], t_s: f64, out: &mut Vec<u8>) {
        // Sensors off now.
        let mut off = [false; CHANNELS];
        for (f, _) in &self.faults {
            if f.kind == EmgDeviceFaultKind::SensorOff && f.during(t_s) {
                off[usize::from(f.sensor) - 1] = true;
            }
        }
        for (i, active) in self.base.active.iter_mut().enumerate() {
            *active = self.base.paired[i] && !off[i];
        }
        if !self.base.running {
            self.restart_stream();
            return;
        }
        for (f, done) in &mut self.faults {
            if f.kind == EmgDeviceFaultKind::Garbage && f.during(t_s) && !*done {
                *done = true;
                out.extend_from_slice(&[0x5A, 0xA5, 0x3C]);
            }
        }
        let rate_out = self.base.emg_rate_hz();
        for s in samples {
            let mut v = [0f64; CHANNELS];
            for (c, x) in v.iter_mut().enumerate().take(self.sensors) {
                if !off[c] {
                    *x = s[c];
                }
            }
            let i = self.index_in;
            self.index_in += 1;
            // Base sample k is at k / rate_out; electrode sample i at i / rate_in.
            let due = ((i as f64) * rate_out / self.in_rate_hz).floor() as u64 + 1;
            let prev = self.prev.unwrap_or((i, v));
            while self.index_out < due {
                let t = self.index_out as f64 * self.in_rate_hz / rate_out;
                let w = if i == prev.0 {
                    1.0
                } else {
                    ((t - prev.0 as f64) / (i - prev.0) as f64).clamp(0.0, 1.0)
                };
                let mut o = [0f32; CHANNELS];
                for (c, x) in o.iter_mut().enumerate() {
                    *x = (prev.1[c] + w * (v[c] - prev.1[c])) as f32;
                }
                self.frame.push(o);
                self.index_out += 1;
                if self.frame.len() == self.base.samples_per_frame() as usize {
                    for x in &self.frame {
                        encode_sample(x, self.base.endian, out);
                    }
                    self.base.streamed(self.frame.len() as u64);
                    self.frame.clear();
                }
            }
            self.prev = Some((i, v));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_devices::trigno::{PacketSplitter, SampleSplitter, packet};

    fn ask(e: &mut EmulatedTrigno, cmd: &str) -> String {
        let (mut p, mut out) = (Vec::new(), Vec::new());
        packet(cmd, &mut p);
        e.base.input(&p, &mut out);
        let mut r = String::new();
        PacketSplitter::default().push(&out, &mut |x| r = x.to_string());
        r
    }

    fn ramp(n: usize, from: usize) -> Vec<[f64; CHANNELS]> {
        (from..from + n)
            .map(|k| {
                let mut s = [0.0; CHANNELS];
                s[0] = k as f64 * 1e-6;
                s[5] = -(k as f64) * 1e-6;
                s
            })
            .collect()
    }

    #[test]
    fn started_it_streams_whole_frames_at_the_bases_rate() {
        let mut e = EmulatedTrigno::new(6, 1000.0, &[]);
        let mut out = Vec::new();
        e.emg(&ramp(100, 0), 0.0, &mut out);
        assert!(out.is_empty(), "nothing before START");
        assert_eq!(ask(&mut e, "START"), "OK");
        // 1.35 s of electrode samples: 100 frames of 26 at 1925.93 Hz (and a part frame).
        e.emg(&ramp(1350, 0), 0.0, &mut out);
        assert_eq!(out.len() % (26 * 64), 0);
        let mut got = Vec::new();
        SampleSplitter::default().push(&out, &mut |s| got.push(*s));
        assert_eq!(got.len(), 26 * 99);
        // A ramp stays a ramp: base sample k at k / 1925.93 s, 1 µV per ms.
        for (k, s) in got.iter().enumerate().step_by(97) {
            let want = k as f64 / 1925.926 * 1e-3;
            assert!(
                (f64::from(s[0]) - want).abs() < 1e-9,
                "{k}: {} {want}",
                s[0]
            );
            assert!((f64::from(s[5]) + want).abs() < 1e-9);
            assert_eq!(s[6], 0.0, "unpaired slots stream zeros");
        }
    }

    #[test]
    fn a_sensor_off_streams_zeros_and_says_so_and_garbage_shifts_the_stream_once() {
        let faults = [
            EmgDeviceFault {
                at_s: 1.0,
                for_s: 1.0,
                kind: EmgDeviceFaultKind::SensorOff,
                sensor: 6,
            },
            EmgDeviceFault {
                at_s: 3.0,
                for_s: 1.0,
                kind: EmgDeviceFaultKind::Garbage,
                sensor: 0,
            },
            EmgDeviceFault {
                at_s: 5.0,
                for_s: 1.0,
                kind: EmgDeviceFaultKind::Gone,
                sensor: 0,
            },
        ];
        let mut e = EmulatedTrigno::new(6, 1000.0, &faults);
        ask(&mut e, "START");
        let mut out = Vec::new();
        e.emg(&ramp(100, 1000), 1.5, &mut out);
        assert_eq!(ask(&mut e, "SENSOR 6 ACTIVE?"), "NO");
        assert_eq!(ask(&mut e, "SENSOR 6 PAIRED?"), "YES");
        let mut got = Vec::new();
        SampleSplitter::default().push(&out, &mut |s| got.push(*s));
        assert!(got.iter().all(|s| s[5] == 0.0) && got.iter().any(|s| s[0] != 0.0));
        e.emg(&ramp(10, 1100), 2.5, &mut Vec::new());
        assert_eq!(ask(&mut e, "SENSOR 6 ACTIVE?"), "YES");
        let mut out = Vec::new();
        e.emg(&ramp(30, 3000), 3.1, &mut out);
        e.emg(&ramp(30, 3030), 3.2, &mut out);
        assert_eq!(out.len() % 64, 3, "three stray bytes, once");
        assert!(!e.gone(4.9) && e.gone(5.5) && !e.gone(6.0));
    }

    #[test]
    fn a_fault_that_names_no_sensor_is_refused() {
        let f = EmgDeviceFault {
            at_s: 1.0,
            for_s: 1.0,
            kind: EmgDeviceFaultKind::SensorOff,
            sensor: 0,
        };
        assert!(f.validate().unwrap_err().to_string().contains("sensor"));
    }
}
