//! An Xsens MTi's side of Xbus (devices.md §4), for an emulator: the configuration and
//! measurement states, the messages a driver sends in each (device id, output configuration,
//! go to measurement, reset and its wake-up), and the MTData2 packets it streams, each item at
//! its configured frequency and precision, with the status word's clipping flags set and the
//! clipped values saturated at the sensor's range (devices.md §6). Pure: bytes in, bytes out;
//! the caller owns the line and the clock (one [`MtiDevice::sample`] per tick of the sensor's
//! base rate).
//!
//! What it models of a real MTi and what it does not: it emulates the items an IMU driver
//! reads (packet counter, sample time, acceleration, rate of turn, magnetic field,
//! temperature, status word) and refuses others (the on-board orientation filter's outputs)
//! with an invalid-parameter error; a configuration message in the measurement state is
//! refused with an invalid-message error **\[UNVERIFIED: what a real MTi answers there\]**.

use exo_devices::xsens::{self, Precision, Splitter, error_code, mid, status, xdi};

/// A sensor's full-scale ranges (beyond them it clips).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ranges {
    /// Accelerometer, m/s² per axis.
    pub accel_mps2: f64,
    /// Gyroscope, rad/s per axis.
    pub gyro_radps: f64,
    /// Magnetometer, a.u. per axis.
    pub mag_au: f64,
}

impl Default for Ranges {
    /// ±16 g, ±2000 °/s, ±8 a.u. (MTi-1-series datasheet figures **\[UNVERIFIED\]**).
    fn default() -> Self {
        Self {
            accel_mps2: 16.0 * 9.80665,
            gyro_radps: 2000f64.to_radians(),
            mag_au: 8.0,
        }
    }
}

/// What the sensor measures at one tick, in its frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Measurement {
    /// Specific force, m/s².
    pub accel_mps2: [f64; 3],
    /// Angular rate, rad/s.
    pub gyro_radps: [f64; 3],
    /// Magnetic field, a.u. (1 = the field where the magnetometer was mapped).
    pub mag_au: [f64; 3],
    /// Temperature, °C.
    pub temperature_c: f64,
}

/// The device's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// Configuration: it answers configuration messages and streams nothing.
    Config,
    /// Measurement: it streams MTData2 as configured.
    Measurement,
    /// Just reset: it sent WakeUp and goes to measurement after `ticks_left` ticks unless the
    /// host acknowledges it (then it stays in configuration).
    WakingUp {
        /// Ticks until it goes to measurement.
        ticks_left: u32,
    },
}

/// What the device counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DeviceCounters {
    /// Messages from the host.
    pub messages: u64,
    /// Messages refused with an error message.
    pub refused: u64,
    /// MTData2 packets sent.
    pub packets: u64,
    /// Samples in which some axis clipped.
    pub clipped: u64,
    /// Resets.
    pub resets: u64,
}

/// The items it emulates (data id with the precision bits cleared).
const EMULATED: [u16; 7] = [
    xdi::PACKET_COUNTER,
    xdi::SAMPLE_TIME_FINE,
    xdi::ACCELERATION,
    xdi::RATE_OF_TURN,
    xdi::MAGNETIC_FIELD,
    xdi::TEMPERATURE,
    xdi::STATUS_WORD,
];

/// The most items an output configuration may hold.
pub const MAX_OUTPUTS: usize = 32;

/// "Every sample": the output frequency of an item that follows the base rate.
pub const EVERY_SAMPLE: u16 = 0xFFFF;

/// An emulated MTi.
#[derive(Clone, Debug)]
pub struct MtiDevice {
    device_id: u32,
    base_hz: u16,
    ranges: Ranges,
    state: State,
    outputs: Vec<(u16, u16)>,
    splitter: Splitter,
    tick: u64,
    counter: u16,
    sample_time_fine: u32,
    counters: DeviceCounters,
    reply: Vec<u8>,
}

impl MtiDevice {
    /// A device with id `device_id` sampling at `base_hz`, in measurement with its stored
    /// configuration (every emulated item but the temperature at every sample, float32), as
    /// a powered MTi streams before any host talks to it.
    pub fn new(device_id: u32, base_hz: u16, ranges: Ranges) -> Self {
        let outputs = EMULATED
            .iter()
            .filter(|id| **id != xdi::TEMPERATURE)
            .map(|id| (*id, EVERY_SAMPLE))
            .collect();
        Self {
            device_id,
            base_hz: base_hz.max(1),
            ranges,
            state: State::Measurement,
            outputs,
            splitter: Splitter::default(),
            tick: 0,
            counter: 0,
            sample_time_fine: 0,
            counters: DeviceCounters::default(),
            reply: Vec::with_capacity(64),
        }
    }

    /// Its state.
    pub fn state(&self) -> State {
        self.state
    }

    /// Its output configuration: (data id, frequency Hz) per item.
    pub fn outputs(&self) -> &[(u16, u16)] {
        &self.outputs
    }

    /// What it counted.
    pub fn counters(&self) -> DeviceCounters {
        self.counters
    }

    /// What its line splitter counted (bytes from the host that were no message).
    pub fn line(&self) -> xsens::SplitCounters {
        self.splitter.counters()
    }

    /// Takes bytes from the host; its replies are appended to `out`.
    pub fn input(&mut self, bytes: &[u8], out: &mut Vec<u8>) {
        let mut msgs: Vec<(u8, u8, Vec<u8>)> = Vec::new();
        self.splitter.push(bytes, &mut |m| {
            msgs.push((m.bid, m.mid, m.payload.to_vec()));
        });
        for (bid, m, payload) in msgs {
            if bid != xsens::BID_MASTER {
                continue; // addressed to another device on the bus
            }
            self.counters.messages += 1;
            self.message(m, &payload, out);
        }
    }

    fn send(&mut self, m: u8, payload: &[u8], out: &mut Vec<u8>) {
        // Every payload here is far below the extended length's limit.
        let _ = xsens::encode(m, payload, out);
    }

    fn refuse(&mut self, code: u8, out: &mut Vec<u8>) {
        self.counters.refused += 1;
        self.send(mid::ERROR, &[code], out);
    }

    fn message(&mut self, m: u8, payload: &[u8], out: &mut Vec<u8>) {
        let configuring = self.state != State::Measurement;
        match m {
            mid::REQ_DID => {
                let id = self.device_id.to_be_bytes();
                self.send(mid::DEVICE_ID, &id, out);
            }
            mid::GOTO_CONFIG => {
                self.state = State::Config;
                self.send(mid::ack(m), &[], out);
            }
            mid::GOTO_MEASUREMENT if configuring => {
                self.state = State::Measurement;
                self.tick = 0;
                self.send(mid::ack(m), &[], out);
            }
            mid::RESET => {
                self.counters.resets += 1;
                self.send(mid::ack(m), &[], out);
                self.send(mid::WAKEUP, &[], out);
                self.counter = 0;
                self.state = State::WakingUp {
                    ticks_left: u32::from(self.base_hz / 2).max(1),
                };
            }
            mid::WAKEUP_ACK => {
                if let State::WakingUp { .. } = self.state {
                    self.state = State::Config;
                }
            }
            mid::REQ_PRODUCT_CODE if configuring => {
                self.send(mid::ack(m), b"MTi-EMULATED", out);
            }
            mid::REQ_FW_REV if configuring => self.send(mid::ack(m), &[1, 0, 0], out),
            mid::SET_OUTPUT_CONFIGURATION if configuring => self.configure(payload, out),
            _ => self.refuse(error_code::INVALID_MESSAGE, out),
        }
    }

    fn configure(&mut self, payload: &[u8], out: &mut Vec<u8>) {
        if !payload.is_empty() {
            let Some(items) = xsens::parse_output_configuration(payload) else {
                return self.refuse(error_code::INVALID_PARAMETER, out);
            };
            let ok = items.len() <= MAX_OUTPUTS
                && items.iter().all(|(id, hz)| {
                    let base = id & !(xdi::PRECISION_MASK | xdi::FRAME_MASK);
                    // Integers have no precision or frame bits; reals in the ENU frame only.
                    let exact = matches!(
                        base,
                        xdi::PACKET_COUNTER | xdi::SAMPLE_TIME_FINE | xdi::STATUS_WORD
                    );
                    EMULATED.contains(&base)
                        && (if exact {
                            *id == base
                        } else {
                            id & xdi::FRAME_MASK == 0
                        })
                        && self.divisor(*hz).is_some()
                });
            if !ok {
                return self.refuse(error_code::INVALID_PARAMETER, out);
            }
            self.outputs = items;
        }
        let now = xsens::output_configuration(&self.outputs);
        self.send(mid::ack(mid::SET_OUTPUT_CONFIGURATION), &now, out);
    }

    /// Every how many ticks an item of frequency `hz` goes out (none: not a frequency the
    /// base rate divides into).
    fn divisor(&self, hz: u16) -> Option<u64> {
        if hz == EVERY_SAMPLE {
            return Some(1);
        }
        (hz > 0 && hz <= self.base_hz && self.base_hz.is_multiple_of(hz))
            .then(|| u64::from(self.base_hz / hz))
    }

    /// One tick of the base rate: in measurement, appends the MTData2 packet of the items due
    /// (measured `m`, clipped at the sensor's ranges) to `out`.
    pub fn sample(&mut self, m: &Measurement, out: &mut Vec<u8>) {
        self.sample_time_fine = self
            .sample_time_fine
            .wrapping_add(10_000 / u32::from(self.base_hz));
        match self.state {
            State::Config => return,
            State::WakingUp { ticks_left } => {
                self.state = if ticks_left <= 1 {
                    State::Measurement
                } else {
                    State::WakingUp {
                        ticks_left: ticks_left - 1,
                    }
                };
                return;
            }
            State::Measurement => {}
        }
        let tick = self.tick;
        self.tick += 1;
        let mut sw = status::SELF_TEST | status::ORIENTATION_VALID;
        let clip = |v: [f64; 3], range: f64, first_bit: u32, sw: &mut u32| {
            let mut c = v;
            for (i, x) in c.iter_mut().enumerate() {
                if !(x.abs() <= range) {
                    *x = if x.is_nan() {
                        0.0
                    } else {
                        x.clamp(-range, range)
                    };
                    *sw |= 1 << (first_bit + i as u32);
                }
            }
            c
        };
        let acc = clip(m.accel_mps2, self.ranges.accel_mps2, 8, &mut sw);
        let gyr = clip(m.gyro_radps, self.ranges.gyro_radps, 11, &mut sw);
        let mag = clip(m.mag_au, self.ranges.mag_au, 14, &mut sw);
        if sw & (status::ACC_CLIP | status::GYR_CLIP | status::MAG_CLIP) != 0 {
            sw |= status::CLIPPING_DETECTED;
            sw &= !status::ORIENTATION_VALID;
            self.counters.clipped += 1;
        }
        self.reply.clear();
        let mut any = false;
        for i in 0..self.outputs.len() {
            let (id, hz) = self.outputs[i];
            if self.divisor(hz).is_none_or(|k| !tick.is_multiple_of(k)) {
                continue;
            }
            any = true;
            let p = Precision::of(id);
            let body = &mut self.reply;
            body.extend_from_slice(&id.to_be_bytes());
            let at = body.len();
            body.push(0);
            let reals = |v: &[f64], b: &mut Vec<u8>| v.iter().for_each(|x| p.write(*x, b));
            match id & !(xdi::PRECISION_MASK | xdi::FRAME_MASK) {
                xdi::PACKET_COUNTER => body.extend_from_slice(&self.counter.to_be_bytes()),
                xdi::SAMPLE_TIME_FINE => {
                    body.extend_from_slice(&self.sample_time_fine.to_be_bytes());
                }
                xdi::ACCELERATION => reals(&acc, body),
                xdi::RATE_OF_TURN => reals(&gyr, body),
                xdi::MAGNETIC_FIELD => reals(&mag, body),
                xdi::TEMPERATURE => reals(&[m.temperature_c], body),
                _ => body.extend_from_slice(&sw.to_be_bytes()), // the status word
            }
            body[at] = (body.len() - at - 1) as u8;
        }
        if any {
            self.counter = self.counter.wrapping_add(1);
            self.counters.packets += 1;
            let payload = std::mem::take(&mut self.reply);
            let _ = xsens::encode(mid::MTDATA2, &payload, out);
            self.reply = payload;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_devices::xsens::{Message, parse_mtdata2};

    fn messages(bytes: &[u8]) -> Vec<(u8, Vec<u8>)> {
        let mut v = Vec::new();
        Splitter::default().push(bytes, &mut |m: Message<'_>| {
            v.push((m.mid, m.payload.to_vec()))
        });
        v
    }

    fn host(m: u8, payload: &[u8]) -> Vec<u8> {
        let mut v = Vec::new();
        xsens::encode(m, payload, &mut v).unwrap();
        v
    }

    const STILL: Measurement = Measurement {
        accel_mps2: [0.0, 0.0, 9.81],
        gyro_radps: [0.01, -0.02, 0.03],
        mag_au: [0.4, 0.0, -0.9],
        temperature_c: 30.0,
    };

    #[test]
    fn a_powered_device_streams_its_stored_configuration_until_told_otherwise() {
        let mut d = MtiDevice::new(0x0360_0001, 100, Ranges::default());
        let mut out = Vec::new();
        d.sample(&STILL, &mut out);
        d.sample(&STILL, &mut out);
        let got = messages(&out);
        assert_eq!(got.len(), 2);
        let p: Vec<_> = got
            .iter()
            .map(|(m, b)| {
                assert_eq!(*m, mid::MTDATA2);
                parse_mtdata2(b).unwrap()
            })
            .collect();
        assert_eq!(p[0].packet_counter, Some(0));
        assert_eq!(p[1].packet_counter, Some(1));
        // 100 Hz in 10 kHz ticks.
        assert_eq!(
            p[1].sample_time_fine.unwrap() - p[0].sample_time_fine.unwrap(),
            100
        );
        let a = p[0].acceleration_mps2.unwrap();
        assert!((a[2] - 9.81).abs() < 1e-5, "{a:?}"); // float32
        assert_eq!(
            p[0].status,
            Some(status::SELF_TEST | status::ORIENTATION_VALID)
        );
        assert_eq!(p[0].temperature_c, None);
    }

    #[test]
    fn the_configuration_handshake_sets_items_frequencies_and_precision() {
        let mut d = MtiDevice::new(7, 120, Ranges::default());
        let mut out = Vec::new();
        d.input(&host(mid::GOTO_CONFIG, &[]), &mut out);
        assert_eq!(d.state(), State::Config);
        d.sample(&STILL, &mut out); // nothing streams in configuration
        d.input(&host(mid::REQ_DID, &[]), &mut out);
        let want = [
            (xdi::PACKET_COUNTER, EVERY_SAMPLE),
            (xdi::ACCELERATION | Precision::Fixed1632.bits(), 60),
            (xdi::RATE_OF_TURN | Precision::Float64.bits(), 120),
            (xdi::STATUS_WORD, 120),
        ];
        let cfg = xsens::output_configuration(&want);
        d.input(&host(mid::SET_OUTPUT_CONFIGURATION, &cfg), &mut out);
        d.input(&host(mid::GOTO_MEASUREMENT, &[]), &mut out);
        let got = messages(&out);
        assert_eq!(got[0], (mid::ack(mid::GOTO_CONFIG), vec![]));
        assert_eq!(got[1], (mid::DEVICE_ID, vec![0, 0, 0, 7]));
        assert_eq!(got[2], (mid::ack(mid::SET_OUTPUT_CONFIGURATION), cfg));
        assert_eq!(got[3], (mid::ack(mid::GOTO_MEASUREMENT), vec![]));
        assert_eq!(got.len(), 4);
        out.clear();
        for _ in 0..4 {
            d.sample(&STILL, &mut out);
        }
        let p: Vec<_> = messages(&out)
            .iter()
            .map(|(_, b)| parse_mtdata2(b).unwrap())
            .collect();
        assert_eq!(p.len(), 4);
        // The acceleration at half the rate, in fixed 16.32 (resolution 2⁻³²).
        let acc: Vec<_> = p.iter().map(|x| x.acceleration_mps2.is_some()).collect();
        assert_eq!(acc, [true, false, true, false]);
        assert!((p[0].acceleration_mps2.unwrap()[2] - 9.81).abs() < 1e-9);
        assert_eq!(p[1].rate_of_turn_radps, Some(STILL.gyro_radps)); // float64: exact
        assert_eq!(p[3].magnetic_field, None);
    }

    #[test]
    fn what_it_cannot_make_or_may_not_do_now_is_refused_with_an_error() {
        let mut d = MtiDevice::new(7, 100, Ranges::default());
        let mut out = Vec::new();
        // In measurement, a configuration message is refused.
        d.input(&host(mid::SET_OUTPUT_CONFIGURATION, &[]), &mut out);
        d.input(&host(mid::GOTO_CONFIG, &[]), &mut out);
        for cfg in [
            xsens::output_configuration(&[(xdi::ACCELERATION, 30)]), // 100 is no multiple of 30
            xsens::output_configuration(&[(xdi::QUATERNION, 100)]),  // the filter is not emulated
            xsens::output_configuration(&[(xdi::ACCELERATION | 0x4, 100)]), // NED
            xsens::output_configuration(&[(xdi::PACKET_COUNTER | 1, 100)]),
            vec![0x40, 0x20, 0x00], // not whole pairs
        ] {
            d.input(&host(mid::SET_OUTPUT_CONFIGURATION, &cfg), &mut out);
        }
        d.input(&host(0x77, &[]), &mut out);
        let got = messages(&out);
        let errors: Vec<_> = got.iter().filter(|(m, _)| *m == mid::ERROR).collect();
        assert_eq!(errors.len(), 7, "{got:?}");
        assert_eq!(errors[0].1, [error_code::INVALID_MESSAGE]);
        assert!(
            errors[1..6]
                .iter()
                .all(|e| e.1 == [error_code::INVALID_PARAMETER])
        );
        assert_eq!(d.counters().refused, 7);
        // The stored configuration is unchanged.
        assert_eq!(d.outputs().len(), 6);
    }

    #[test]
    fn a_clipping_axis_is_saturated_and_flagged() {
        let r = Ranges::default();
        let mut d = MtiDevice::new(7, 100, r);
        let mut out = Vec::new();
        let hard = Measurement {
            accel_mps2: [0.0, -200.0, 9.81],
            gyro_radps: [40.0, 0.0, f64::NAN],
            ..STILL
        };
        d.sample(&hard, &mut out);
        let p = parse_mtdata2(&messages(&out)[0].1).unwrap();
        let sw = p.status.unwrap();
        assert_eq!(sw & status::ACC_CLIP, 1 << 9);
        assert_eq!(sw & status::GYR_CLIP, (1 << 11) | (1 << 13));
        assert_ne!(sw & status::CLIPPING_DETECTED, 0);
        assert_eq!(sw & status::ORIENTATION_VALID, 0);
        let a = p.acceleration_mps2.unwrap();
        assert!((a[1] + r.accel_mps2).abs() < 1e-4, "{a:?}");
        let g = p.rate_of_turn_radps.unwrap();
        assert!((g[0] - r.gyro_radps).abs() < 1e-5 && g[2] == 0.0, "{g:?}");
        assert_eq!(d.counters().clipped, 1);
    }

    #[test]
    fn after_a_reset_it_wakes_up_and_measures_unless_the_host_acknowledges() {
        let mut d = MtiDevice::new(7, 10, Ranges::default());
        let mut out = Vec::new();
        d.input(&host(mid::RESET, &[]), &mut out);
        let got = messages(&out);
        assert_eq!(
            got.iter().map(|g| g.0).collect::<Vec<_>>(),
            [mid::ack(mid::RESET), mid::WAKEUP]
        );
        out.clear();
        for _ in 0..5 {
            d.sample(&STILL, &mut out); // half a second at 10 Hz: still waking
        }
        assert!(out.is_empty());
        d.sample(&STILL, &mut out);
        assert_eq!(messages(&out).len(), 1);
        assert_eq!(d.state(), State::Measurement);
        // Acknowledged, it stays in configuration.
        d.input(&host(mid::RESET, &[]), &mut out);
        d.input(&host(mid::WAKEUP_ACK, &[]), &mut out);
        assert_eq!(d.state(), State::Config);
    }

    #[test]
    fn arbitrary_bytes_from_the_host_never_panic() {
        let mut d = MtiDevice::new(7, 100, Ranges::default());
        let mut x = 0x2545_F491_4F6C_DD1Du64;
        let mut out = Vec::new();
        for round in 0..2000 {
            let mut bytes = Vec::new();
            for _ in 0..(round % 37) {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                bytes.push(if x.is_multiple_of(9) {
                    xsens::PREAMBLE
                } else {
                    x as u8
                });
            }
            d.input(&bytes, &mut out);
            d.sample(&STILL, &mut out);
            out.clear();
        }
    }
}
