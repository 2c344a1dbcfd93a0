//! The lumbar IMU as an Xsens MTi on a serial line (`runtime.devices = "emulated"`): the
//! simulated IMU's specific force, rate and field, sampled at the plant's sensor rate, through
//! an emulated device ([`crate::mti_device::MtiDevice`]: configuration, output configuration,
//! MTData2, clipping), with the faults a run stages on it: unplugged (the line closed, then
//! plugged back: a device powering up again), garbage on the line, a rate beyond the
//! gyroscope's range (every sample clipped). Pure: the process owns the pseudo-terminal.

use crate::mti_device::{DeviceCounters, Measurement, MtiDevice, Ranges};
use exo_types::ConfigError;
use serde::{Deserialize, Serialize};

/// The emulated device's id.
pub const DEVICE_ID: u32 = 0x0E70_0001;

/// What the simulated IMU measures at one sensor tick, SI, sensor frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImuSi {
    /// Specific force, m/s².
    pub accel_mps2: [f64; 3],
    /// Angular rate, rad/s.
    pub gyro_radps: [f64; 3],
    /// Magnetic flux density, T.
    pub mag_t: [f64; 3],
}

/// What a staged IMU fault does.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ImuFaultKind {
    /// The line is closed (the cable pulled) for the fault's duration, then the device is
    /// plugged back and powers up with its stored configuration.
    Unplug,
    /// Random bytes, false preambles among them, before every packet.
    Garbage,
    /// The trunk turns faster than the gyroscope's range: every sample clips.
    Clip,
}

/// A fault staged on the emulated MTi.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ImuFault {
    /// When it starts, s after the plant's start.
    pub at_s: f64,
    /// How long it lasts, s.
    pub for_s: f64,
    /// What happens.
    pub kind: ImuFaultKind,
}

impl ImuFault {
    /// Checks its times.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.at_s.is_finite() && self.at_s >= 0.0) {
            return Err(ConfigError::new(
                "plant",
                "imu_faults.at_s",
                self.at_s,
                "must be finite and >= 0",
            ));
        }
        if !(self.for_s.is_finite() && self.for_s > 0.0) {
            return Err(ConfigError::new(
                "plant",
                "imu_faults.for_s",
                self.for_s,
                "must be finite and > 0",
            ));
        }
        Ok(())
    }

    fn during(&self, t_s: f64) -> bool {
        t_s >= self.at_s && t_s < self.at_s + self.for_s
    }
}

/// What the emulated line counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LineCounters {
    /// Times it was unplugged.
    pub unplugs: u64,
    /// Garbage bytes written.
    pub garbage_bytes: u64,
    /// The device's counters (of the device plugged now).
    pub device: DeviceCounters,
}

/// The emulated MTi and its staged faults.
#[derive(Clone, Debug)]
pub struct EmulatedMti {
    base_hz: u16,
    device: MtiDevice,
    faults: Vec<ImuFault>,
    rng: u64,
    unplugs: u64,
    garbage_bytes: u64,
    plugged: bool,
}

impl EmulatedMti {
    /// A device sampling at `base_hz` (the plant's sensor rate), powered, streaming its
    /// stored configuration.
    pub fn new(base_hz: u16, faults: &[ImuFault]) -> Self {
        Self {
            base_hz,
            device: MtiDevice::new(DEVICE_ID, base_hz, Ranges::default()),
            faults: faults.to_vec(),
            rng: 0x853C_49E6_748F_EA9B,
            unplugs: 0,
            garbage_bytes: 0,
            plugged: true,
        }
    }

    /// Whether the line is plugged in at `t_s`; a device plugged back in powers up afresh.
    pub fn plugged(&mut self, t_s: f64) -> bool {
        let now = !self
            .faults
            .iter()
            .any(|f| f.kind == ImuFaultKind::Unplug && f.during(t_s));
        if now != self.plugged {
            if now {
                self.device = MtiDevice::new(DEVICE_ID, self.base_hz, Ranges::default());
            } else {
                self.unplugs += 1;
            }
            self.plugged = now;
        }
        now
    }

    /// What it counted.
    pub fn counters(&self) -> LineCounters {
        LineCounters {
            unplugs: self.unplugs,
            garbage_bytes: self.garbage_bytes,
            device: self.device.counters(),
        }
    }

    /// The device.
    pub fn device(&self) -> &MtiDevice {
        &self.device
    }

    /// Bytes from the host; the device's replies go to `out`.
    pub fn input(&mut self, bytes: &[u8], out: &mut Vec<u8>) {
        self.device.input(bytes, out);
    }

    fn next(&mut self) -> u64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        self.rng
    }

    /// One sensor tick at `t_s` with the simulated IMU's `s`: the device's packet (after the
    /// faults active then) goes to `out`.
    pub fn sample(&mut self, s: &ImuSi, t_s: f64, out: &mut Vec<u8>) {
        let active = |k: ImuFaultKind| self.faults.iter().any(|f| f.kind == k && f.during(t_s));
        let mut m = Measurement {
            accel_mps2: s.accel_mps2,
            gyro_radps: s.gyro_radps,
            mag_au: s.mag_t.map(|b| b / exo_types::device::MTI_TESLA_PER_AU),
            temperature_c: 30.0,
        };
        if active(ImuFaultKind::Clip) {
            m.gyro_radps[1] += 50.0;
        }
        if active(ImuFaultKind::Garbage) {
            let n = 8 + (self.next() % 40) as usize;
            for _ in 0..n {
                let x = self.next();
                out.push(if x.is_multiple_of(7) {
                    exo_devices::xsens::PREAMBLE
                } else {
                    x as u8
                });
            }
            self.garbage_bytes += n as u64;
        }
        self.device.sample(&m, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_devices::xsens::{Splitter, mid, parse_mtdata2, status};

    const S: ImuSi = ImuSi {
        accel_mps2: [0.5, 0.0, 9.8],
        gyro_radps: [0.0, 0.3, 0.0],
        mag_t: [20e-6, 0.0, -45e-6],
    };

    fn packets(bytes: &[u8]) -> (Vec<exo_devices::xsens::MtData>, u64) {
        let mut v = Vec::new();
        let mut sp = Splitter::default();
        sp.push(bytes, &mut |m| {
            if m.mid == mid::MTDATA2 {
                v.push(parse_mtdata2(m.payload).unwrap());
            }
        });
        (v, sp.counters().skipped_bytes)
    }

    #[test]
    fn the_simulated_imu_goes_out_in_si_and_the_field_in_arbitrary_units() {
        let mut e = EmulatedMti::new(120, &[]);
        let mut out = Vec::new();
        e.sample(&S, 0.0, &mut out);
        let (p, skipped) = packets(&out);
        assert_eq!((p.len(), skipped), (1, 0));
        let mag = p[0].magnetic_field.unwrap();
        assert!(
            (mag[0] - 0.4).abs() < 1e-6 && (mag[2] + 0.9).abs() < 1e-6,
            "{mag:?}"
        );
        assert!((p[0].rate_of_turn_radps.unwrap()[1] - 0.3).abs() < 1e-7);
    }

    #[test]
    fn staged_faults_unplug_garbage_and_clip_in_their_windows_only() {
        let faults = [
            ImuFault {
                at_s: 1.0,
                for_s: 0.5,
                kind: ImuFaultKind::Unplug,
            },
            ImuFault {
                at_s: 2.0,
                for_s: 0.1,
                kind: ImuFaultKind::Garbage,
            },
            ImuFault {
                at_s: 3.0,
                for_s: 0.1,
                kind: ImuFaultKind::Clip,
            },
        ];
        let mut e = EmulatedMti::new(120, &faults);
        // Configured away from its stored configuration before the unplug.
        let mut cfg = Vec::new();
        exo_devices::xsens::encode(mid::GOTO_CONFIG, &[], &mut cfg).unwrap();
        e.input(&cfg, &mut Vec::new());
        assert!(e.plugged(0.5));
        assert!(!e.plugged(1.2));
        assert!(e.plugged(1.6));
        assert_eq!(e.counters().unplugs, 1);
        // Plugged back, it powers up measuring.
        let mut out = Vec::new();
        e.sample(&S, 1.6, &mut out);
        assert_eq!(packets(&out).0.len(), 1);
        out.clear();
        e.sample(&S, 2.05, &mut out);
        let (p, skipped) = packets(&out);
        assert_eq!(p.len(), 1, "the packet after the garbage is whole");
        assert!(skipped >= 8);
        assert!(e.counters().garbage_bytes >= 8);
        out.clear();
        e.sample(&S, 3.05, &mut out);
        e.sample(&S, 3.2, &mut out);
        let (p, _) = packets(&out);
        assert_ne!(p[0].status.unwrap() & status::GYR_CLIP, 0);
        assert_eq!(p[1].status.unwrap() & status::GYR_CLIP, 0);
    }

    #[test]
    fn a_fault_without_a_duration_is_refused_by_name() {
        let f = ImuFault {
            at_s: 1.0,
            for_s: 0.0,
            kind: ImuFaultKind::Unplug,
        };
        assert!(f.validate().unwrap_err().to_string().contains("for_s"));
    }
}
