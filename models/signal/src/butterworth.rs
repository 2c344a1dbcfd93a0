//! Butterworth filters of any order as second-order sections: low-pass, high-pass, band-pass and
//! band-stop; causal filtering with state (online) and zero-phase forward–backward filtering with
//! odd edge padding (offline).
//!
//! The design is the classical one (as `scipy.signal.butter(..., output='sos')`): the analog
//! prototype's poles on the unit circle, frequency pre-warping, the low-pass-to-X transform, the
//! bilinear transform, then poles and zeros paired into sections. Outputs match scipy's
//! `sosfilt` and `sosfiltfilt` (tests against vectors from `tests/data/butterworth_reference.py`).
//! Designing and the offline filter allocate; [`SosFilter::step`] does not.

use core::f64::consts::PI;
use nalgebra::Complex;

type C = Complex<f64>;

/// The band shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BandType {
    /// Passes below the cut-off.
    Lowpass,
    /// Passes above the cut-off.
    Highpass,
    /// Passes between two cut-offs.
    Bandpass,
    /// Stops between two cut-offs.
    Bandstop,
}

/// Why a filter could not be designed or applied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ButterError {
    /// Order 0 or above 32.
    BadOrder(usize),
    /// A cut-off outside (0, fs/2), or band edges not increasing, or the wrong number of them.
    BadCutoff,
    /// The signal is too short for the edge padding of zero-phase filtering (it needs more than
    /// `padlen` samples).
    TooShort {
        /// Samples given.
        len: usize,
        /// Padding needed on each side.
        padlen: usize,
    },
}

/// A cascade of second-order sections `[b0, b1, b2, 1, a1, a2]` (a0 normalised to 1).
#[derive(Clone, Debug, PartialEq)]
pub struct Sos {
    /// The sections, in cascade order.
    pub sections: Vec<[f64; 6]>,
}

/// Designs a digital Butterworth filter of `order` with cut-offs (Hz; one for low/high-pass, two
/// for band-pass/stop) at sample rate `fs_hz`.
///
/// ```
/// use exo_signal::butterworth::{butter, BandType};
/// let sos = butter(4, BandType::Lowpass, &[6.0], 1000.0).unwrap();
/// assert_eq!(sos.sections.len(), 2);
/// assert!((sos.gain(0.0, 1000.0) - 1.0).abs() < 1e-12);
/// assert!((sos.gain(6.0, 1000.0) - 0.5f64.sqrt()).abs() < 1e-9);
/// ```
pub fn butter(
    order: usize,
    band: BandType,
    cutoff_hz: &[f64],
    fs_hz: f64,
) -> Result<Sos, ButterError> {
    if order == 0 || order > 32 {
        return Err(ButterError::BadOrder(order));
    }
    let nyq = fs_hz / 2.0;
    let ok = |f: f64| f > 0.0 && f < nyq && f.is_finite();
    let two = matches!(band, BandType::Bandpass | BandType::Bandstop);
    let wn: Vec<f64> = match (two, cutoff_hz) {
        (false, [f]) if ok(*f) => vec![*f],
        (true, [lo, hi]) if ok(*lo) && ok(*hi) && lo < hi => vec![*lo, *hi],
        _ => return Err(ButterError::BadCutoff),
    };
    // Analog prototype: N poles on the left half of the unit circle, no zeros, gain 1.
    let n = order as f64;
    let proto: Vec<C> = (0..order)
        .map(|k| {
            let m = -(order as f64) + 1.0 + 2.0 * k as f64;
            -(C::new(0.0, PI * m / (2.0 * n))).exp()
        })
        .collect();
    // Pre-warp the edges for the bilinear transform.
    let warped: Vec<f64> = wn
        .iter()
        .map(|f| 2.0 * fs_hz * (PI * f / fs_hz).tan())
        .collect();
    let (zeros, poles, gain) = transform(&proto, band, &warped);
    let (zd, pd, kd) = bilinear(&zeros, &poles, gain, fs_hz);
    Ok(Sos {
        sections: zpk_to_sos(&zd, &pd, kd),
    })
}

fn prod(v: &[C]) -> C {
    v.iter().fold(C::new(1.0, 0.0), |a, b| a * b)
}

/// Low-pass prototype (no zeros, gain 1) to the requested band, in the analog domain.
fn transform(p: &[C], band: BandType, w: &[f64]) -> (Vec<C>, Vec<C>, f64) {
    let n = p.len();
    match band {
        BandType::Lowpass => {
            let wo = w[0];
            (
                vec![],
                p.iter().map(|x| x * wo).collect(),
                wo.powi(n as i32),
            )
        }
        BandType::Highpass => {
            let wo = w[0];
            let poles: Vec<C> = p.iter().map(|x| C::new(wo, 0.0) / x).collect();
            let k = (C::new(1.0, 0.0) / prod(&p.iter().map(|x| -x).collect::<Vec<_>>())).re;
            (vec![C::new(0.0, 0.0); n], poles, k)
        }
        BandType::Bandpass => {
            let (wo, bw) = ((w[0] * w[1]).sqrt(), w[1] - w[0]);
            let mut poles = Vec::with_capacity(2 * n);
            for x in p {
                let h = x * (bw / 2.0);
                let r = (h * h - C::new(wo * wo, 0.0)).sqrt();
                poles.push(h + r);
                poles.push(h - r);
            }
            (vec![C::new(0.0, 0.0); n], poles, bw.powi(n as i32))
        }
        BandType::Bandstop => {
            let (wo, bw) = ((w[0] * w[1]).sqrt(), w[1] - w[0]);
            let mut poles = Vec::with_capacity(2 * n);
            for x in p {
                let h = C::new(bw / 2.0, 0.0) / x;
                let r = (h * h - C::new(wo * wo, 0.0)).sqrt();
                poles.push(h + r);
                poles.push(h - r);
            }
            let mut zeros = Vec::with_capacity(2 * n);
            for _ in 0..n {
                zeros.push(C::new(0.0, wo));
                zeros.push(C::new(0.0, -wo));
            }
            let k = (C::new(1.0, 0.0) / prod(&p.iter().map(|x| -x).collect::<Vec<_>>())).re;
            (zeros, poles, k)
        }
    }
}

/// Bilinear transform of an analog zpk at sample rate `fs`; missing zeros go to z = −1.
fn bilinear(z: &[C], p: &[C], k: f64, fs: f64) -> (Vec<C>, Vec<C>, f64) {
    let fs2 = C::new(2.0 * fs, 0.0);
    let mut zd: Vec<C> = z.iter().map(|x| (fs2 + x) / (fs2 - x)).collect();
    let pd: Vec<C> = p.iter().map(|x| (fs2 + x) / (fs2 - x)).collect();
    zd.resize(p.len(), C::new(-1.0, 0.0));
    let num = prod(&z.iter().map(|x| fs2 - x).collect::<Vec<_>>());
    let den = prod(&p.iter().map(|x| fs2 - x).collect::<Vec<_>>());
    (zd, pd, k * (num / den).re)
}

/// Splits roots into conjugate pairs and real roots (real parts sorted), tolerance-based.
fn pairs(roots: &[C]) -> (Vec<C>, Vec<f64>) {
    let tol = 1e-9;
    let mut complex: Vec<C> = roots.iter().copied().filter(|r| r.im > tol).collect();
    let mut real: Vec<f64> = roots
        .iter()
        .filter(|r| r.im.abs() <= tol)
        .map(|r| r.re)
        .collect();
    // Poles closest to the unit circle last, so the most resonant sections come last.
    complex.sort_by(|a, b| {
        (1.0 - a.norm())
            .abs()
            .total_cmp(&(1.0 - b.norm()).abs())
            .reverse()
    });
    real.sort_by(|a, b| {
        (1.0 - a.abs())
            .abs()
            .total_cmp(&(1.0 - b.abs()).abs())
            .reverse()
    });
    (complex, real)
}

/// Quadratic factors `[1, c1, c2]` from conjugate pairs, then real roots two at a time, then a
/// last first-order factor `[1, −r, 0]` if the count is odd.
fn factors(roots: &[C]) -> Vec<[f64; 3]> {
    let (complex, real) = pairs(roots);
    let mut out: Vec<[f64; 3]> = complex
        .iter()
        .map(|r| [1.0, -2.0 * r.re, r.norm_sqr()])
        .collect();
    let mut it = real.chunks(2);
    for ch in it.by_ref() {
        match ch {
            [a, b] => out.push([1.0, -(a + b), a * b]),
            [a] => out.push([1.0, -a, 0.0]),
            _ => {}
        }
    }
    out
}

fn zpk_to_sos(z: &[C], p: &[C], k: f64) -> Vec<[f64; 6]> {
    let a = factors(p);
    let mut b = factors(z);
    // Match the zero factors to the pole factors one for one (orders are equal after the
    // bilinear transform); first-order pole factors take first-order zero factors.
    b.sort_by_key(|f| f[2] == 0.0);
    let mut a_sorted = a.clone();
    a_sorted.sort_by_key(|f| f[2] == 0.0);
    let mut sections: Vec<[f64; 6]> = a_sorted
        .iter()
        .zip(b.iter())
        .map(|(af, bf)| [bf[0], bf[1], bf[2], af[0], af[1], af[2]])
        .collect();
    // First-order sections first (as scipy orders them), then by pole radius, largest last.
    sections.sort_by(|x, y| {
        let rx = x[5].abs();
        let ry = y[5].abs();
        (x[5] != 0.0).cmp(&(y[5] != 0.0)).then(rx.total_cmp(&ry))
    });
    if let Some(first) = sections.first_mut() {
        for c in first.iter_mut().take(3) {
            *c *= k;
        }
    }
    sections
}

impl Sos {
    /// Gain magnitude at `f_hz` for sample rate `fs_hz`.
    pub fn gain(&self, f_hz: f64, fs_hz: f64) -> f64 {
        let w = 2.0 * PI * f_hz / fs_hz;
        let z1 = C::new(0.0, -w).exp();
        let z2 = z1 * z1;
        self.sections
            .iter()
            .map(|s| ((z2 * s[2] + z1 * s[1] + s[0]) / (z2 * s[5] + z1 * s[4] + s[3])).norm())
            .product()
    }

    /// Steady-state section states for a unit step (as `scipy.signal.sosfilt_zi`).
    pub fn step_state(&self) -> Vec<[f64; 2]> {
        let mut scale = 1.0;
        self.sections
            .iter()
            .map(|s| {
                let (b0, b1, b2, a1, a2) = (s[0], s[1], s[2], s[4], s[5]);
                let g = (b0 + b1 + b2) / (1.0 + a1 + a2);
                let zi = [scale * (b1 + b2 - (a1 + a2) * g), scale * (b2 - a2 * g)];
                scale *= g;
                zi
            })
            .collect()
    }

    /// Number of samples of odd padding zero-phase filtering uses on each side (as
    /// `scipy.signal.sosfiltfilt`'s default).
    pub fn padlen(&self) -> usize {
        let n = self.sections.len();
        let b2z = self.sections.iter().filter(|s| s[2] == 0.0).count();
        let a2z = self.sections.iter().filter(|s| s[5] == 0.0).count();
        3 * (2 * n + 1 - b2z.min(a2z))
    }

    /// Causal filtering of a whole signal from zero state (as `scipy.signal.sosfilt`).
    pub fn filter(&self, x: &[f64]) -> Vec<f64> {
        let mut f = SosFilter::new(self.clone());
        x.iter().map(|v| f.step(*v)).collect()
    }

    /// Zero-phase forward–backward filtering with odd edge padding and steady-state initial
    /// conditions (as `scipy.signal.sosfiltfilt` with its defaults).
    pub fn filtfilt(&self, x: &[f64]) -> Result<Vec<f64>, ButterError> {
        let edge = self.padlen();
        if x.len() <= edge {
            return Err(ButterError::TooShort {
                len: x.len(),
                padlen: edge,
            });
        }
        let (first, last) = (x[0], x[x.len() - 1]);
        let mut ext = Vec::with_capacity(x.len() + 2 * edge);
        ext.extend((1..=edge).rev().map(|i| 2.0 * first - x[i]));
        ext.extend_from_slice(x);
        ext.extend((1..=edge).map(|i| 2.0 * last - x[x.len() - 1 - i]));
        let zi = self.step_state();
        let mut f = SosFilter::new(self.clone());
        f.set_state(&zi, ext[0]);
        let mut y: Vec<f64> = ext.iter().map(|v| f.step(*v)).collect();
        y.reverse();
        f.set_state(&zi, y[0]);
        let mut back: Vec<f64> = y.iter().map(|v| f.step(*v)).collect();
        back.reverse();
        Ok(back[edge..back.len() - edge].to_vec())
    }
}

/// A running cascade (transposed direct form II per section): allocation-free `step`.
#[derive(Clone, Debug)]
pub struct SosFilter {
    sos: Sos,
    state: Vec<[f64; 2]>,
}

impl SosFilter {
    /// A filter at zero state.
    pub fn new(sos: Sos) -> Self {
        let state = vec![[0.0; 2]; sos.sections.len()];
        Self { sos, state }
    }

    /// Sets the state to `zi` scaled by `x0` (the steady state for a constant input `x0`).
    pub fn set_state(&mut self, zi: &[[f64; 2]], x0: f64) {
        for (s, z) in self.state.iter_mut().zip(zi) {
            *s = [z[0] * x0, z[1] * x0];
        }
    }

    /// Filters one sample.
    pub fn step(&mut self, x: f64) -> f64 {
        let mut v = x;
        for (s, z) in self.sos.sections.iter().zip(self.state.iter_mut()) {
            let y = s[0] * v + z[0];
            z[0] = s[1] * v - s[4] * y + z[1];
            z[1] = s[2] * v - s[5] * y;
            v = y;
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gain_is_minus_three_db_at_the_edges_and_unity_in_the_pass_band() {
        let fs = 1000.0;
        let lp = butter(5, BandType::Lowpass, &[50.0], fs).unwrap();
        assert!((lp.gain(50.0, fs) - 0.5f64.sqrt()).abs() < 1e-9);
        // The band centre is the geometric mean of the pre-warped edges, mapped back.
        let centre = |lo: f64, hi: f64| {
            fs / PI * ((PI * lo / fs).tan() * (PI * hi / fs).tan()).sqrt().atan()
        };
        let bp = butter(3, BandType::Bandpass, &[20.0, 200.0], fs).unwrap();
        assert!((bp.gain(20.0, fs) - 0.5f64.sqrt()).abs() < 1e-9);
        assert!((bp.gain(200.0, fs) - 0.5f64.sqrt()).abs() < 1e-9);
        assert!((bp.gain(centre(20.0, 200.0), fs) - 1.0).abs() < 1e-9);
        let bs = butter(2, BandType::Bandstop, &[45.0, 55.0], fs).unwrap();
        assert!(bs.gain(centre(45.0, 55.0), fs) < 1e-9);
        assert!((bs.gain(45.0, fs) - 0.5f64.sqrt()).abs() < 1e-9);
        assert!((bs.gain(0.0, fs) - 1.0).abs() < 1e-12);
        let hp = butter(4, BandType::Highpass, &[20.0], fs).unwrap();
        assert!(hp.gain(0.0, fs) < 1e-12);
        assert!((hp.gain(499.0, fs) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn bad_designs_are_refused() {
        assert_eq!(
            butter(0, BandType::Lowpass, &[5.0], 100.0),
            Err(ButterError::BadOrder(0))
        );
        assert_eq!(
            butter(2, BandType::Lowpass, &[60.0], 100.0),
            Err(ButterError::BadCutoff)
        );
        assert_eq!(
            butter(2, BandType::Bandpass, &[20.0], 100.0),
            Err(ButterError::BadCutoff)
        );
        assert_eq!(
            butter(2, BandType::Bandpass, &[30.0, 20.0], 100.0),
            Err(ButterError::BadCutoff)
        );
        let sos = butter(4, BandType::Lowpass, &[5.0], 100.0).unwrap();
        assert!(matches!(
            sos.filtfilt(&[1.0; 10]),
            Err(ButterError::TooShort { .. })
        ));
    }
}
