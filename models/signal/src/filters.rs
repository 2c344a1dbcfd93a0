//! Discrete filters used at run time. Coefficients are computed in `new`; `step` is
//! allocation-free. A non-positive or non-finite `dt` skips the update and is reported.

use core::f64::consts::{PI, SQRT_2};

/// Why a filter could not be designed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FilterError {
    /// The cutoff is not inside `(0, fs/2)`.
    CutoffOutOfRange,
}

/// A second-order section, transposed direct form II.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
    z: [f64; 2],
}

impl Biquad {
    fn check(cutoff_hz: f64, fs_hz: f64) -> Result<f64, FilterError> {
        if !(cutoff_hz > 0.0 && fs_hz.is_finite() && cutoff_hz < fs_hz / 2.0) {
            return Err(FilterError::CutoffOutOfRange);
        }
        Ok((PI * cutoff_hz / fs_hz).tan())
    }

    /// Second-order Butterworth low-pass (bilinear transform, pre-warped).
    pub fn butter_lowpass(cutoff_hz: f64, fs_hz: f64) -> Result<Self, FilterError> {
        let k = Self::check(cutoff_hz, fs_hz)?;
        let n = 1.0 / (1.0 + SQRT_2 * k + k * k);
        let b0 = k * k * n;
        Ok(Self {
            b: [b0, 2.0 * b0, b0],
            a: [2.0 * (k * k - 1.0) * n, (1.0 - SQRT_2 * k + k * k) * n],
            z: [0.0; 2],
        })
    }

    /// Second-order Butterworth high-pass (bilinear transform, pre-warped).
    pub fn butter_highpass(cutoff_hz: f64, fs_hz: f64) -> Result<Self, FilterError> {
        let k = Self::check(cutoff_hz, fs_hz)?;
        let n = 1.0 / (1.0 + SQRT_2 * k + k * k);
        Ok(Self {
            b: [n, -2.0 * n, n],
            a: [2.0 * (k * k - 1.0) * n, (1.0 - SQRT_2 * k + k * k) * n],
            z: [0.0; 2],
        })
    }

    /// Filters one sample.
    pub fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.z[0];
        self.z[0] = self.b[1] * x - self.a[0] * y + self.z[1];
        self.z[1] = self.b[2] * x - self.a[1] * y;
        y
    }

    /// Sets the state to the steady state for a constant input `x`.
    pub fn settle(&mut self, x: f64) {
        let dc = (self.b[0] + self.b[1] + self.b[2]) / (1.0 + self.a[0] + self.a[1]);
        let y = dc * x;
        self.z[1] = self.b[2] * x - self.a[1] * y;
        self.z[0] = y - self.b[0] * x;
    }

    /// Gain magnitude at frequency `f_hz` for sample rate `fs_hz`.
    pub fn gain(&self, f_hz: f64, fs_hz: f64) -> f64 {
        let w = 2.0 * PI * f_hz / fs_hz;
        let (c1, s1) = (w.cos(), -w.sin());
        let (c2, s2) = ((2.0 * w).cos(), -(2.0 * w).sin());
        let num = (
            self.b[0] + self.b[1] * c1 + self.b[2] * c2,
            self.b[1] * s1 + self.b[2] * s2,
        );
        let den = (
            1.0 + self.a[0] * c1 + self.a[1] * c2,
            self.a[0] * s1 + self.a[1] * s2,
        );
        (num.0.hypot(num.1)) / (den.0.hypot(den.1))
    }
}

/// Complementary filter for one pitch angle: gyro integration, corrected toward the
/// accelerometer's gravity direction with time constant `tau_s`.
///
/// Sensor frame: `x` forward, `z` up along the segment; pitch positive forward (rotation about
/// `y`). A static sensor tilted by `φ` reads specific force `g·(−sin φ, 0, cos φ)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ComplementaryPitch {
    tau_s: f64,
    pitch: f64,
    initialised: bool,
}

/// What one complementary-filter update did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PitchUpdate {
    /// Gyro and accelerometer both used.
    Fused,
    /// The accelerometer's norm was far from g (dynamic or faulty): gyro only.
    GyroOnly,
    /// `dt` was non-positive, non-finite or implausibly long: nothing integrated.
    BadDt,
}

impl ComplementaryPitch {
    /// A filter with correction time constant `tau_s` (s, > 0).
    pub fn new(tau_s: f64) -> Self {
        Self {
            tau_s,
            pitch: 0.0,
            initialised: false,
        }
    }

    /// Current pitch estimate, rad.
    pub fn pitch(&self) -> f64 {
        self.pitch
    }

    /// Pitch from the accelerometer alone, rad: `atan2(−f_x, f_z)`.
    pub fn accel_pitch(accel: [f64; 3]) -> f64 {
        (-accel[0]).atan2(accel[2])
    }

    /// Updates with gyro rate about `y` (rad/s), specific force (m/s²) and `dt` (s).
    pub fn update(&mut self, gyro_y: f64, accel: [f64; 3], dt: f64, max_dt: f64) -> PitchUpdate {
        let norm = (accel[0] * accel[0] + accel[1] * accel[1] + accel[2] * accel[2]).sqrt();
        let accel_ok = (0.5 * exo_types::G..=1.5 * exo_types::G).contains(&norm);
        if !self.initialised {
            if accel_ok {
                self.pitch = Self::accel_pitch(accel);
                self.initialised = true;
                return PitchUpdate::Fused;
            }
            return PitchUpdate::GyroOnly;
        }
        if !(dt > 0.0 && dt <= max_dt && gyro_y.is_finite()) {
            return PitchUpdate::BadDt;
        }
        let predicted = self.pitch + gyro_y * dt;
        if accel_ok {
            let k = dt / (self.tau_s + dt);
            self.pitch = predicted + k * (Self::accel_pitch(accel) - predicted);
            PitchUpdate::Fused
        } else {
            self.pitch = predicted;
            PitchUpdate::GyroOnly
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn butterworth_lowpass_is_minus_three_db_at_cutoff_and_unity_at_dc() {
        let f = Biquad::butter_lowpass(6.0, 1000.0).unwrap();
        assert_relative_eq!(f.gain(0.0, 1000.0), 1.0, epsilon = 1e-12);
        assert_relative_eq!(f.gain(6.0, 1000.0), 1.0 / SQRT_2, epsilon = 1e-9);
        // The bilinear Butterworth is the analog prototype at the pre-warped frequency:
        // |H(f)| = 1/√(1 + (tan(πf/fs)/tan(πfc/fs))⁴), at every frequency.
        for f_hz in [1.0, 12.0, 60.0, 250.0, 450.0] {
            let r = (PI * f_hz / 1000.0).tan() / (PI * 6.0 / 1000.0).tan();
            let expected = 1.0 / (1.0 + r.powi(4)).sqrt();
            assert_relative_eq!(
                f.gain(f_hz, 1000.0),
                expected,
                epsilon = 1e-12,
                max_relative = 1e-9
            );
        }
    }

    #[test]
    fn butterworth_highpass_blocks_dc_and_is_minus_three_db_at_cutoff() {
        let mut f = Biquad::butter_highpass(20.0, 1000.0).unwrap();
        assert_relative_eq!(f.gain(20.0, 1000.0), 1.0 / SQRT_2, epsilon = 1e-9);
        let mut y = 0.0;
        for _ in 0..5000 {
            y = f.step(1.0);
        }
        assert!(y.abs() < 1e-9);
    }

    #[test]
    fn time_response_matches_the_frequency_response() {
        let fs = 1000.0;
        let mut f = Biquad::butter_lowpass(10.0, fs).unwrap();
        let freq = 15.0;
        let mut peak: f64 = 0.0;
        for n in 0..20000 {
            let y = f.step((2.0 * PI * freq * n as f64 / fs).sin());
            if n > 10000 {
                peak = peak.max(y.abs());
            }
        }
        assert_relative_eq!(peak, f.gain(freq, fs), epsilon = 2e-3);
    }

    #[test]
    fn settle_removes_the_start_transient() {
        let mut f = Biquad::butter_lowpass(5.0, 120.0).unwrap();
        f.settle(2.5);
        assert_relative_eq!(f.step(2.5), 2.5, epsilon = 1e-12);
    }

    #[test]
    fn bad_cutoffs_are_refused() {
        assert!(Biquad::butter_lowpass(600.0, 1000.0).is_err());
        assert!(Biquad::butter_lowpass(0.0, 1000.0).is_err());
        assert!(Biquad::butter_highpass(f64::NAN, 1000.0).is_err());
    }

    #[test]
    fn complementary_filter_converges_to_a_static_tilt_and_rejects_gyro_bias_drift() {
        let tilt: f64 = 0.3;
        let acc = [-exo_types::G * tilt.sin(), 0.0, exo_types::G * tilt.cos()];
        let mut f = ComplementaryPitch::new(0.5);
        f.update(0.0, [0.0, 0.0, exo_types::G], 0.01, 0.1);
        for _ in 0..1000 {
            f.update(0.01, acc, 1.0 / 120.0, 0.1);
        }
        // Bias 0.01 rad/s leaves a steady error of bias·τ = 5 mrad.
        assert!((f.pitch() - tilt - 0.005).abs() < 1e-3, "{}", f.pitch());
        assert_eq!(f.update(0.0, acc, -1.0, 0.1), PitchUpdate::BadDt);
        assert_eq!(f.update(0.0, [0.0; 3], 0.01, 0.1), PitchUpdate::GyroOnly);
    }
}
