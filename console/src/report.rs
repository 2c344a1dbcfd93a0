//! The end-of-session report: the whole session's balance and task signals (kept at
//! [`HISTORY_HZ`]), the tracking errors, the ZMP's margin to the support polygon, the joint
//! loop's holds and stops, and the sit-to-stand transitions fusion detected, as one
//! self-contained HTML file (inline SVG, no script, no network). Pure: fed samples and phases.

use exo_types::StsPhase;
use std::fmt::Write;

/// Points per second kept for the report.
pub const HISTORY_HZ: f64 = 10.0;
/// The longest session kept whole, s (older points are dropped, and the report says so).
pub const HISTORY_MAX_S: f64 = 4.0 * 3600.0;

/// One point of the session (NaN where the topic was not seen).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Console time, s.
    pub t_s: f64,
    /// COG x estimate and reference, m.
    pub cog_x: [f64; 2],
    /// COG z estimate and reference, m.
    pub cog_z: [f64; 2],
    /// ZMP x estimate and reference, m.
    pub zmp_x: [f64; 2],
    /// Trunk pitch estimate and reference, rad.
    pub trunk: [f64; 2],
    /// Joint mode code (`JointMode`), 255 unknown.
    pub mode: u8,
    /// An emergency stop held the joint loop.
    pub stopped: bool,
}

/// The session as the report sees it.
#[derive(Clone, Debug, Default)]
pub struct Session {
    points: Vec<Point>,
    dropped: usize,
    /// (phase, start s, end s) of each sit-to-stand phase fusion reported.
    phases: Vec<(StsPhase, f64, f64)>,
}

/// A tracking error's figures.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Tracking {
    /// RMS of estimate − reference.
    pub rms: f64,
    /// Largest |estimate − reference|.
    pub max: f64,
    /// Points where both were known.
    pub points: usize,
}

/// The report's figures.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// Session length covered, s.
    pub seconds: f64,
    /// COG x tracking, m.
    pub cog_x_m: Tracking,
    /// COG z tracking, m.
    pub cog_z_m: Tracking,
    /// Trunk pitch tracking, rad.
    pub trunk_rad: Tracking,
    /// Smallest distance of the ZMP estimate inside the support polygon, m (negative:
    /// outside by that much).
    pub zmp_margin_m: f64,
    /// Time the ZMP estimate spent outside the polygon, s.
    pub zmp_outside_s: f64,
    /// Share of the time the joint loop tracked, percent.
    pub tracking_percent: f64,
    /// Entries into `SafeHold`.
    pub safe_holds: usize,
    /// Emergency stops (entries into a stopped hold).
    pub stops: usize,
    /// Sit-to-stand transitions (phase, duration s).
    pub transitions: Vec<(String, f64)>,
}

impl Session {
    /// Appends one point (the oldest goes beyond [`HISTORY_MAX_S`]).
    pub fn push(&mut self, p: Point) {
        let cap = (HISTORY_MAX_S * HISTORY_HZ) as usize;
        if self.points.len() >= cap {
            self.points.remove(0);
            self.dropped += 1;
        }
        self.points.push(p);
    }

    /// Fusion's phase at `t_s`: a change opens a new span.
    pub fn phase(&mut self, phase: StsPhase, t_s: f64) {
        match self.phases.last_mut() {
            Some((p, _, end)) if *p == phase => *end = t_s,
            _ => self.phases.push((phase, t_s, t_s)),
        }
    }

    /// The figures, with the polygon `[heel, toe]` (m).
    pub fn metrics(&self, support_x_m: [f64; 2]) -> Metrics {
        let pts = &self.points;
        let tracking = |f: fn(&Point) -> [f64; 2]| {
            let e: Vec<f64> = pts
                .iter()
                .map(f)
                .filter(|[a, b]| a.is_finite() && b.is_finite())
                .map(|[a, b]| a - b)
                .collect();
            if e.is_empty() {
                return Tracking::default();
            }
            Tracking {
                rms: (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt(),
                max: e.iter().fold(0.0, |m: f64, x| m.max(x.abs())),
                points: e.len(),
            }
        };
        let dt = |k: usize| {
            if k + 1 < pts.len() {
                pts[k + 1].t_s - pts[k].t_s
            } else {
                0.0
            }
        };
        let [heel, toe] = support_x_m;
        let mut margin = f64::INFINITY;
        let mut outside = 0.0;
        let mut tracked = 0.0;
        let mut holds = 0;
        let mut stops = 0;
        for (k, p) in pts.iter().enumerate() {
            let z = p.zmp_x[0];
            if z.is_finite() {
                let m = (z - heel).min(toe - z);
                margin = margin.min(m);
                if m < 0.0 {
                    outside += dt(k);
                }
            }
            if p.mode == exo_types::JointMode::Track as u8 {
                tracked += dt(k);
            }
            let prev = k.checked_sub(1).map(|i| pts[i]);
            let entered = |now: bool, before: bool| now && !before;
            let hold = p.mode == exo_types::JointMode::SafeHold as u8;
            if entered(hold, prev.is_some_and(|q| q.mode == p.mode)) {
                holds += 1;
            }
            if entered(p.stopped, prev.is_some_and(|q| q.stopped)) {
                stops += 1;
            }
        }
        let seconds = match (pts.first(), pts.last()) {
            (Some(a), Some(b)) => b.t_s - a.t_s,
            _ => 0.0,
        };
        Metrics {
            seconds,
            cog_x_m: tracking(|p| p.cog_x),
            cog_z_m: tracking(|p| p.cog_z),
            trunk_rad: tracking(|p| p.trunk),
            zmp_margin_m: if margin.is_finite() { margin } else { f64::NAN },
            zmp_outside_s: outside,
            tracking_percent: if seconds > 0.0 {
                tracked / seconds * 100.0
            } else {
                0.0
            },
            safe_holds: holds,
            stops,
            // A transition that fusion saw begin and end: the span between its neighbours.
            transitions: self
                .phases
                .windows(3)
                .filter(|w| matches!(w[1].0, StsPhase::SitToStand | StsPhase::StandToSit))
                .map(|w| (w[1].0.name().to_string(), w[2].1 - w[1].1))
                .collect(),
        }
    }

    /// The report as one HTML file.
    pub fn html(&self, title: &str, support_x_m: [f64; 2]) -> String {
        let m = self.metrics(support_x_m);
        let mut h = String::new();
        let _ = write!(
            h,
            "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\
             <style>body{{font:14px system-ui,sans-serif;margin:24px;color:#1c2430}}\
             table{{border-collapse:collapse}}td,th{{padding:3px 10px;border-bottom:1px solid #ddd;text-align:right}}\
             td:first-child,th:first-child{{text-align:left}}svg{{background:#fff;border:1px solid #ddd;margin:6px 0}}</style>\
             </head><body><h1>{t}</h1>",
            t = escape(title)
        );
        let _ = write!(
            h,
            "<p>{:.1} s of session, sampled at {HISTORY_HZ} Hz{}.</p>",
            m.seconds,
            if self.dropped > 0 {
                format!(
                    "; the first {} points were dropped (longer than {} h)",
                    self.dropped,
                    HISTORY_MAX_S / 3600.0
                )
            } else {
                String::new()
            }
        );
        h.push_str(
            "<table><tr><th>task</th><th>RMS error</th><th>max error</th><th>points</th></tr>",
        );
        for (name, unit, scale, t) in [
            ("COG x", "mm", 1e3, m.cog_x_m),
            ("COG z", "mm", 1e3, m.cog_z_m),
            (
                "trunk pitch",
                "°",
                180.0 / std::f64::consts::PI,
                m.trunk_rad,
            ),
        ] {
            let _ = write!(
                h,
                "<tr><td>{name}</td><td>{:.2} {unit}</td><td>{:.2} {unit}</td><td>{}</td></tr>",
                t.rms * scale,
                t.max * scale,
                t.points
            );
        }
        let _ = write!(
            h,
            "</table><p>ZMP: smallest margin to the support polygon [{:.3}, {:.3}] m: <b>{:.1} mm</b>{}; \
             outside for {:.2} s. Joint loop tracking {:.1} % of the time; {} safe holds, {} emergency stops.</p>",
            support_x_m[0],
            support_x_m[1],
            m.zmp_margin_m * 1e3,
            if m.zmp_margin_m < 0.0 {
                " (outside)"
            } else {
                ""
            },
            m.zmp_outside_s,
            m.tracking_percent,
            m.safe_holds,
            m.stops
        );
        if m.transitions.is_empty() {
            h.push_str("<p>No sit-to-stand transition was seen whole.</p>");
        } else {
            h.push_str("<table><tr><th>transition</th><th>duration</th></tr>");
            for (p, d) in &m.transitions {
                let _ = write!(h, "<tr><td>{p}</td><td>{d:.2} s</td></tr>");
            }
            h.push_str("</table>");
        }
        let band = Some(support_x_m);
        for (name, unit, f, band) in [
            (
                "COG x",
                "m",
                (|p: &Point| p.cog_x) as fn(&Point) -> [f64; 2],
                None,
            ),
            ("COG z", "m", |p: &Point| p.cog_z, None),
            (
                "ZMP x (support polygon shaded)",
                "m",
                |p: &Point| p.zmp_x,
                band,
            ),
            ("Trunk pitch", "rad", |p: &Point| p.trunk, None),
        ] {
            svg(&mut h, name, unit, &self.points, f, band);
        }
        h.push_str("</body></html>\n");
        h
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// One plot: estimate (solid) and reference (dashed) over the session.
fn svg(
    h: &mut String,
    name: &str,
    unit: &str,
    pts: &[Point],
    f: fn(&Point) -> [f64; 2],
    band: Option<[f64; 2]>,
) {
    let (w, ht, l, r, t, b) = (900.0, 180.0, 60.0, 10.0, 10.0, 24.0);
    let vals = pts.iter().flat_map(f).chain(band.into_iter().flatten());
    let (mut lo, mut hi) = vals
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    let _ = write!(h, "<h3>{} [{unit}]</h3>", escape(name));
    let (Some(first), Some(last)) = (pts.first(), pts.last()) else {
        h.push_str("<p>no data</p>");
        return;
    };
    if !lo.is_finite() {
        h.push_str("<p>no data</p>");
        return;
    }
    if hi - lo < 1e-9 {
        hi += 1e-3;
        lo -= 1e-3;
    }
    let span = (last.t_s - first.t_s).max(1e-9);
    let x = |s: f64| l + (s - first.t_s) / span * (w - l - r);
    let y = |v: f64| t + (hi - v) / (hi - lo) * (ht - t - b);
    let _ = write!(
        h,
        "<svg width=\"{w}\" height=\"{ht}\" viewBox=\"0 0 {w} {ht}\">"
    );
    if let Some([a, c]) = band {
        let _ = write!(
            h,
            "<rect x=\"{l}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#2e7d32\" fill-opacity=\"0.1\"/>",
            y(c),
            w - l - r,
            y(a) - y(c)
        );
    }
    for k in 0..=4 {
        let v = lo + (hi - lo) * k as f64 / 4.0;
        let _ = write!(
            h,
            "<line x1=\"{l}\" x2=\"{:.1}\" y1=\"{:.1}\" y2=\"{:.1}\" stroke=\"#e3e7ec\"/><text x=\"2\" y=\"{:.1}\" font-size=\"11\" fill=\"#6b7684\">{v:.4}</text>",
            w - r,
            y(v),
            y(v),
            y(v) + 4.0
        );
    }
    let _ = write!(
        h,
        "<text x=\"{l}\" y=\"{:.1}\" font-size=\"11\" fill=\"#6b7684\">{:.1} s</text><text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\" fill=\"#6b7684\">{:.1} s</text>",
        ht - 6.0,
        first.t_s,
        w - r - 50.0,
        ht - 6.0,
        last.t_s
    );
    for (i, (color, dash)) in [("#1565c0", ""), ("#c62828", " stroke-dasharray=\"5 4\"")]
        .iter()
        .enumerate()
    {
        let mut d = String::new();
        let mut pen = false;
        for p in pts {
            let v = f(p)[i];
            if !v.is_finite() {
                pen = false;
                continue;
            }
            let _ = write!(
                d,
                "{}{:.1},{:.1} ",
                if pen { "L" } else { "M" },
                x(p.t_s),
                y(v)
            );
            pen = true;
        }
        let _ = write!(
            h,
            "<path d=\"{d}\" fill=\"none\" stroke=\"{color}\" stroke-width=\"1.5\"{dash}/>"
        );
    }
    h.push_str("</svg>");
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_types::JointMode;

    fn point(t: f64, zmp: f64, mode: JointMode, stopped: bool) -> Point {
        Point {
            t_s: t,
            cog_x: [0.01, 0.0],
            cog_z: [0.9 - 0.002, 0.9],
            zmp_x: [zmp, 0.0],
            trunk: [f64::NAN, 0.0],
            mode: mode as u8,
            stopped,
        }
    }

    #[test]
    fn the_figures_are_the_closed_form_ones_of_a_known_session() {
        let mut s = Session::default();
        // 10 s at 10 Hz: tracking for 6 s, then a stopped hold; the ZMP sweeps from 0.001 to
        // 0.201 m, leaving the toe (0.15 m) for its last 2.5 s.
        for k in 0..=100 {
            let t = k as f64 * 0.1;
            let (mode, stopped) = if t < 6.0 {
                (JointMode::Track, false)
            } else {
                (JointMode::SafeHold, true)
            };
            s.push(point(t, 0.02 * t + 0.001, mode, stopped));
        }
        s.phase(StsPhase::Standing, 0.0);
        s.phase(StsPhase::StandToSit, 2.0);
        s.phase(StsPhase::StandToSit, 3.0);
        s.phase(StsPhase::Seated, 4.5);
        let m = s.metrics([-0.05, 0.15]);
        assert!((m.seconds - 10.0).abs() < 1e-9);
        assert!((m.cog_x_m.rms - 0.01).abs() < 1e-12 && (m.cog_x_m.max - 0.01).abs() < 1e-12);
        assert!((m.cog_z_m.rms - 0.002).abs() < 1e-12);
        assert_eq!(m.trunk_rad.points, 0);
        // Margin: at 0.201 m the toe is 0.051 m behind.
        assert!((m.zmp_margin_m + 0.051).abs() < 1e-12, "{}", m.zmp_margin_m);
        // Outside from 7.5 s (0.151 m) to the end: 25 intervals of 0.1 s.
        assert!((m.zmp_outside_s - 2.5).abs() < 1e-9, "{}", m.zmp_outside_s);
        assert!(
            (m.tracking_percent - 60.0).abs() < 1e-9,
            "{}",
            m.tracking_percent
        );
        assert_eq!((m.safe_holds, m.stops), (1, 1));
        assert_eq!(m.transitions.len(), 1);
        assert_eq!(m.transitions[0].0, "StandToSit");
        assert!((m.transitions[0].1 - 2.5).abs() < 1e-12);
        let html = s.html("Session <1>", [-0.05, 0.15]);
        assert!(html.contains("Session &lt;1&gt;") && !html.contains("<script"));
        assert_eq!(html.matches("<svg").count(), 4);
        assert!(html.contains("-51.0 mm</b> (outside)"), "{html}");
    }

    #[test]
    fn an_empty_session_reports_no_data_never_a_panic() {
        let s = Session::default();
        let m = s.metrics([-0.05, 0.15]);
        assert_eq!(m.seconds, 0.0);
        assert!(m.zmp_margin_m.is_nan());
        let html = s.html("empty", [-0.05, 0.15]);
        assert!(html.contains("no data"));
    }
}
