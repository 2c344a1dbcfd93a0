//! Surface-EMG processing per channel (digest 003 §7.4; reference-implementations §5.1):
//! Butterworth band-pass → optional mains notch → full-wave rectification → linear envelope
//! (Butterworth low-pass) and a moving RMS, plus channel health.
//!
//! - **Band**: default 20–450 Hz (De Luca et al. 2010), 4th order (two sections, as
//!   `scipy.signal.butter(2, [20, 450], 'bandpass')`). At the thesis's 1 kHz ADC the thesis's
//!   10–500 Hz band is impossible: 500 Hz *is* Nyquist (digest 003 §7.4 \[U\]); 450 Hz leaves the
//!   edge 50 Hz below it, and content above ~450 Hz is already attenuated by the ADC's
//!   anti-alias filter. With 2 kHz sampling 10–500 Hz is accepted.
//! - **Notch**: the second-order IIR notch of `scipy.signal.iirnotch` (quality factor Q).
//! - **Envelope**: low-pass (default 6 Hz, 2nd order) of |x|; **RMS** over a sliding window
//!   (default 100 ms), eq. 3.2.
//! - **Health**, judged on blocks of `window_s`: *flat* (the raw signal's standard deviation
//!   below `flat_v`: a broken lead or a dead amplifier), *saturated* (more than
//!   `saturated_fraction` of the samples at the ADC rails, as acquisition flags them),
//!   *electrode off* (band RMS above `max_rms_v`, far beyond surface EMG's ±10 mV envelope of
//!   §7.1, or mains hum carrying more than `mains_fraction` of the band power: a floating
//!   input picks up the mains). A bad block marks the channel bad until a whole good block.
//!
//! Designing allocates; [`Channel::step`] does not.

use crate::butterworth::{BandType, Sos, SosFilter, butter};
use serde::{Deserialize, Serialize};

/// The processing chain's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChainConfig {
    /// Band-pass edges, Hz.
    pub band_hz: [f64; 2],
    /// Band-pass order (even: order/2 sections per edge pair).
    pub band_order: usize,
    /// Mains notch centre, Hz; 0 turns the notch off (the health check still watches 50 Hz).
    pub notch_hz: f64,
    /// Notch quality factor (centre / −3 dB width).
    pub notch_q: f64,
    /// Linear-envelope low-pass cut-off, Hz.
    pub envelope_hz: f64,
    /// Linear-envelope order.
    pub envelope_order: usize,
    /// Moving-RMS window, s.
    pub rms_window_s: f64,
    /// Channel health.
    pub health: HealthConfig,
}

impl Default for ChainConfig {
    fn default() -> Self {
        Self {
            band_hz: [20.0, 450.0],
            band_order: 4,
            notch_hz: 0.0,
            notch_q: 30.0,
            envelope_hz: 6.0,
            envelope_order: 2,
            rms_window_s: 0.1,
            health: HealthConfig::default(),
        }
    }
}

/// Channel-health thresholds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HealthConfig {
    /// Block length, s.
    pub window_s: f64,
    /// Raw standard deviation below which a channel is flat, V.
    pub flat_v: f64,
    /// Band RMS above which the electrode counts as off, V.
    pub max_rms_v: f64,
    /// Share of band power at the mains frequency above which the electrode counts as off.
    pub mains_fraction: f64,
    /// Mains frequency the health check watches, Hz.
    pub mains_hz: f64,
    /// Share of saturated samples above which a channel counts as saturated.
    pub saturated_fraction: f64,
}

impl Default for HealthConfig {
    fn default() -> Self {
        Self {
            window_s: 0.2,
            flat_v: 1e-6,
            max_rms_v: 5e-3,
            mains_fraction: 0.5,
            mains_hz: 50.0,
            saturated_fraction: 0.01,
        }
    }
}

/// A channel's health.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum Health {
    /// Usable.
    #[default]
    Ok = 0,
    /// No signal.
    Flat = 1,
    /// At the ADC rails.
    Saturated = 2,
    /// Electrode off the skin.
    ElectrodeOff = 3,
}

/// Why a chain could not be designed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("emg.{field} = {value}: {expected}")]
pub struct ChainError {
    /// The setting.
    pub field: &'static str,
    /// Its value.
    pub value: String,
    /// What it must be.
    pub expected: String,
}

fn bad(field: &'static str, value: impl ToString, expected: impl ToString) -> ChainError {
    ChainError {
        field,
        value: value.to_string(),
        expected: expected.to_string(),
    }
}

impl ChainConfig {
    /// Checks the settings against the sample rate.
    pub fn validate(&self, fs_hz: f64) -> Result<(), ChainError> {
        let nyq = fs_hz / 2.0;
        let [lo, hi] = self.band_hz;
        if !(lo > 0.0 && lo < hi) {
            return Err(bad(
                "band_hz",
                format!("{lo}–{hi}"),
                "must satisfy 0 < low < high",
            ));
        }
        if !(hi < nyq) {
            return Err(bad(
                "band_hz",
                format!("{lo}–{hi}"),
                format!(
                    "the upper edge must be below Nyquist ({nyq} Hz at {fs_hz} Hz); the thesis's \
                     10–500 Hz band needs at least 2 kHz sampling (digest 003 §7.4)"
                ),
            ));
        }
        if self.band_order == 0 || !self.band_order.is_multiple_of(2) || self.band_order > 16 {
            return Err(bad("band_order", self.band_order, "must be even, 2..=16"));
        }
        if !(self.notch_hz == 0.0 || (self.notch_hz > 0.0 && self.notch_hz < nyq)) {
            return Err(bad(
                "notch_hz",
                self.notch_hz,
                "must be 0 (off) or in (0, fs/2)",
            ));
        }
        if !(self.notch_q > 0.5 && self.notch_q < 1000.0) {
            return Err(bad("notch_q", self.notch_q, "must be in (0.5, 1000)"));
        }
        if !(self.envelope_hz > 0.0 && self.envelope_hz < nyq) {
            return Err(bad("envelope_hz", self.envelope_hz, "must be in (0, fs/2)"));
        }
        if !(1..=8).contains(&self.envelope_order) {
            return Err(bad("envelope_order", self.envelope_order, "must be 1..=8"));
        }
        if !(self.rms_window_s * fs_hz >= 1.0 && self.rms_window_s <= 2.0) {
            return Err(bad(
                "rms_window_s",
                self.rms_window_s,
                "must hold ≥ 1 sample and be ≤ 2 s",
            ));
        }
        let h = &self.health;
        if !(h.window_s * fs_hz >= 10.0 && h.window_s <= 5.0) {
            return Err(bad(
                "health.window_s",
                h.window_s,
                "must hold ≥ 10 samples and be ≤ 5 s",
            ));
        }
        for (v, f) in [
            (h.flat_v, "health.flat_v"),
            (h.max_rms_v, "health.max_rms_v"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(f, v, "must be finite and > 0"));
            }
        }
        for (v, f) in [
            (h.mains_fraction, "health.mains_fraction"),
            (h.saturated_fraction, "health.saturated_fraction"),
        ] {
            if !(v > 0.0 && v <= 1.0) {
                return Err(bad(f, v, "must be in (0, 1]"));
            }
        }
        if !(h.mains_hz > 0.0 && h.mains_hz < nyq) {
            return Err(bad("health.mains_hz", h.mains_hz, "must be in (0, fs/2)"));
        }
        Ok(())
    }
}

/// The second-order notch of `scipy.signal.iirnotch(f0, Q, fs)`.
pub fn iirnotch(f0_hz: f64, q: f64, fs_hz: f64) -> Sos {
    let w0 = core::f64::consts::TAU * f0_hz / fs_hz;
    let bw = w0 / q;
    // Gain at the −3 dB edges is 1/√2, so β = tan(bw/2)·√(1 − g²)/g = tan(bw/2).
    let beta = (bw / 2.0).tan();
    let gain = 1.0 / (1.0 + beta);
    let c = w0.cos();
    Sos {
        sections: vec![[
            gain,
            -2.0 * gain * c,
            gain,
            1.0,
            -2.0 * gain * c,
            2.0 * gain - 1.0,
        ]],
    }
}

/// Sliding sums over a fixed window (ring buffer; the sum is recomputed every lap so that
/// rounding never accumulates).
#[derive(Clone, Debug)]
struct Window {
    buf: Vec<f64>,
    pos: usize,
    filled: usize,
    sum: f64,
}

impl Window {
    fn new(n: usize) -> Self {
        Self {
            buf: vec![0.0; n.max(1)],
            pos: 0,
            filled: 0,
            sum: 0.0,
        }
    }

    fn push(&mut self, v: f64) -> f64 {
        let n = self.buf.len();
        self.sum += v - self.buf[self.pos];
        self.buf[self.pos] = v;
        self.pos += 1;
        if self.pos == n {
            self.pos = 0;
            self.sum = self.buf.iter().sum();
        }
        self.filled = (self.filled + 1).min(n);
        self.sum / self.filled as f64
    }
}

/// Block statistics for the health verdict.
#[derive(Clone, Copy, Debug, Default)]
struct Block {
    n: usize,
    raw_sum: f64,
    raw_sum2: f64,
    band2: f64,
    no_mains2: f64,
    saturated: usize,
}

/// One channel's running chain.
#[derive(Clone, Debug)]
pub struct Channel {
    band: SosFilter,
    notch: Option<SosFilter>,
    mains: SosFilter,
    envelope: SosFilter,
    rms: Window,
    block: Block,
    block_len: usize,
    health_cfg: HealthConfig,
    health: Health,
    last: Output,
}

/// What a channel gives per sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Output {
    /// Linear envelope, V.
    pub envelope_v: f64,
    /// Moving RMS of the band-passed signal, V.
    pub rms_v: f64,
}

impl Channel {
    /// A channel at rest, for sample rate `fs_hz`.
    pub fn new(cfg: &ChainConfig, fs_hz: f64) -> Result<Self, ChainError> {
        cfg.validate(fs_hz)?;
        let design = |r: Result<Sos, _>, field| {
            r.map_err(|e| bad(field, format!("{e:?}"), "a realisable filter"))
        };
        let band = design(
            butter(cfg.band_order / 2, BandType::Bandpass, &cfg.band_hz, fs_hz),
            "band_hz",
        )?;
        let envelope = design(
            butter(
                cfg.envelope_order,
                BandType::Lowpass,
                &[cfg.envelope_hz],
                fs_hz,
            ),
            "envelope_hz",
        )?;
        Ok(Self {
            band: SosFilter::new(band),
            notch: (cfg.notch_hz > 0.0)
                .then(|| SosFilter::new(iirnotch(cfg.notch_hz, cfg.notch_q, fs_hz))),
            mains: SosFilter::new(iirnotch(cfg.health.mains_hz, 10.0, fs_hz)),
            envelope: SosFilter::new(envelope),
            rms: Window::new((cfg.rms_window_s * fs_hz).round() as usize),
            block: Block::default(),
            block_len: (cfg.health.window_s * fs_hz).round() as usize,
            health_cfg: cfg.health.clone(),
            health: Health::Ok,
            last: Output::default(),
        })
    }

    /// One sample `x` (V); `saturated` when acquisition flagged it at the rails.
    pub fn step(&mut self, x: f64, saturated: bool) -> Output {
        let b = self.band.step(x);
        let clean = match &mut self.notch {
            Some(n) => n.step(b),
            None => b,
        };
        let no_mains = self.mains.step(b);
        self.last = Output {
            envelope_v: self.envelope.step(clean.abs()),
            rms_v: self.rms.push(clean * clean).max(0.0).sqrt(),
        };
        let blk = &mut self.block;
        blk.n += 1;
        blk.raw_sum += x;
        blk.raw_sum2 += x * x;
        blk.band2 += b * b;
        blk.no_mains2 += no_mains * no_mains;
        blk.saturated += usize::from(saturated);
        if blk.n >= self.block_len {
            self.health = self.judge();
            self.block = Block::default();
        }
        self.last
    }

    fn judge(&self) -> Health {
        let b = &self.block;
        let h = &self.health_cfg;
        let n = b.n as f64;
        let var = (b.raw_sum2 / n - (b.raw_sum / n).powi(2)).max(0.0);
        let band_ms = b.band2 / n;
        let mains_share = if b.band2 > 0.0 {
            ((b.band2 - b.no_mains2) / b.band2).max(0.0)
        } else {
            0.0
        };
        if b.saturated as f64 > h.saturated_fraction * n {
            Health::Saturated
        } else if var.sqrt() < h.flat_v {
            Health::Flat
        } else if band_ms.sqrt() > h.max_rms_v || mains_share > h.mains_fraction {
            Health::ElectrodeOff
        } else {
            Health::Ok
        }
    }

    /// The latest verdict.
    pub fn health(&self) -> Health {
        self.health
    }

    /// The latest output.
    pub fn output(&self) -> Output {
        self.last
    }
}

/// Offline envelopes of a whole recording, one column per channel: the causal chain run over
/// each column (as the online stage sees it). `x[c]` is channel c's samples (V).
pub fn envelopes(
    cfg: &ChainConfig,
    fs_hz: f64,
    x: &[Vec<f64>],
) -> Result<Vec<Vec<f64>>, ChainError> {
    x.iter()
        .map(|col| {
            let mut ch = Channel::new(cfg, fs_hz)?;
            Ok(col.iter().map(|v| ch.step(*v, false).envelope_v).collect())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::{PI, TAU};
    use exo_learning::rng::SplitMix64;

    fn run(ch: &mut Channel, n: usize, mut f: impl FnMut(usize) -> f64) -> Output {
        let mut out = Output::default();
        for i in 0..n {
            out = ch.step(f(i), false);
        }
        out
    }

    #[test]
    fn sine_in_band_gives_mean_absolute_and_rms_values() {
        let fs = 1000.0;
        let mut ch = Channel::new(&ChainConfig::default(), fs).unwrap();
        let a = 1e-3;
        let out = run(&mut ch, 3000, |i| a * (TAU * 97.0 * i as f64 / fs).sin());
        // |A sin| has mean 2A/π and RMS A/√2; the band's gain at 97 Hz is 1 within 0.2 %.
        assert!(
            (out.envelope_v - 2.0 * a / PI).abs() < 0.02 * 2.0 * a / PI,
            "{out:?}"
        );
        assert!((out.rms_v - a / 2f64.sqrt()).abs() < 0.01 * a, "{out:?}");
        assert_eq!(ch.health(), Health::Ok);
    }

    #[test]
    fn out_of_band_motion_artefact_is_removed() {
        let fs = 1000.0;
        let mut ch = Channel::new(&ChainConfig::default(), fs).unwrap();
        let out = run(&mut ch, 4000, |i| 2e-3 * (TAU * 2.0 * i as f64 / fs).sin());
        // 2 Hz is a decade below the 20 Hz edge of a 2nd-order-per-edge band: ≥ 40 dB down.
        assert!(out.rms_v < 2e-3 * 0.01 / 2f64.sqrt() * 1.2, "{out:?}");
    }

    #[test]
    fn the_notch_nulls_its_centre_and_passes_dc() {
        let fs = 1000.0;
        let sos = iirnotch(50.0, 30.0, fs);
        assert!(sos.gain(50.0, fs) < 1e-12);
        assert!((sos.gain(0.0, fs) - 1.0).abs() < 1e-12);
        // −3 dB at f0 ± f0/(2Q) (bilinear warping shifts it by well under a percent here).
        let edge = sos.gain(50.0 + 50.0 / 60.0, fs);
        assert!((edge - 0.5f64.sqrt()).abs() < 0.01, "{edge}");
    }

    #[test]
    fn health_flags_flat_saturated_and_floating_electrodes_and_recovers() {
        let fs = 1000.0;
        let cfg = ChainConfig::default();
        let mut rng = SplitMix64::new(3);
        let mut ch = Channel::new(&cfg, fs).unwrap();
        run(&mut ch, 400, |_| 1e-4 * rng.normal());
        assert_eq!(ch.health(), Health::Ok);
        run(&mut ch, 400, |_| 3e-4);
        assert_eq!(ch.health(), Health::Flat);
        let mut rng = SplitMix64::new(4);
        run(&mut ch, 400, |i| {
            2e-3 * (TAU * 50.0 * i as f64 / fs).sin() + 1e-5 * rng.normal()
        });
        assert_eq!(ch.health(), Health::ElectrodeOff);
        for _ in 0..400 {
            ch.step(1e-4 * rng.normal(), true);
        }
        assert_eq!(ch.health(), Health::Saturated);
        run(&mut ch, 400, |_| 1e-4 * rng.normal());
        assert_eq!(ch.health(), Health::Ok);
    }

    #[test]
    fn settings_are_checked_against_the_rate() {
        let mut c = ChainConfig::default();
        c.band_hz = [10.0, 500.0];
        let e = c.validate(1000.0).unwrap_err();
        assert_eq!(e.field, "band_hz");
        assert!(e.expected.contains("2 kHz"), "{e}");
        assert!(c.validate(2000.0).is_ok());
        c = ChainConfig::default();
        c.band_order = 3;
        assert_eq!(c.validate(1000.0).unwrap_err().field, "band_order");
    }
}
