//! # exo-plot: small PNG line plots for reports
//!
//! Stacked panels of time series with axes, ticks, a legend and horizontal guide lines (the
//! support polygon's edges). No dependencies beyond `flate2`; text is drawn with a built-in 5×7
//! bitmap font (upper case, digits and a few symbols), so the output is byte-identical on every
//! machine. A leaf: nothing of exo-pipeline's.
#![deny(missing_docs)]

use std::io::Write;

/// An RGB colour.
pub type Rgb = [u8; 3];

/// Colours for series, in order.
pub const PALETTE: [Rgb; 5] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [148, 103, 189],
    [255, 127, 14],
];
const GREY: Rgb = [150, 150, 150];
const BLACK: Rgb = [0, 0, 0];
const GUIDE: Rgb = [120, 120, 120];

/// One line.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points (x, y); non-finite points break the line.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: Rgb,
    /// Dashed.
    pub dashed: bool,
}

/// One panel: its lines, title, y label and horizontal guides.
#[derive(Clone, Debug, Default)]
pub struct Panel {
    /// Title above the panel.
    pub title: String,
    /// Lines.
    pub series: Vec<Series>,
    /// Horizontal guide lines (y values), drawn dashed grey.
    pub guides: Vec<f64>,
}

/// A figure: panels stacked vertically, sharing the x axis label.
#[derive(Clone, Debug, Default)]
pub struct Figure {
    /// Panels, top to bottom.
    pub panels: Vec<Panel>,
    /// x axis label (under the last panel).
    pub x_label: String,
}

struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Self {
        Self {
            w,
            h,
            px: vec![255; w * h * 3],
        }
    }

    fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: Rgb, dashed: bool) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as i64).clamp(1, 100_000);
        for i in 0..=n {
            if dashed && (i / 6) % 2 == 1 {
                continue;
            }
            let f = i as f64 / n as f64;
            let x = (x0 + (x1 - x0) * f).round() as i64;
            let y = (y0 + (y1 - y0) * f).round() as i64;
            self.set(x, y, c);
            self.set(x, y + 1, c);
        }
    }

    fn text(&mut self, x: i64, y: i64, s: &str, c: Rgb) {
        let mut cx = x;
        for ch in s.chars() {
            let g = glyph(ch.to_ascii_uppercase());
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        self.set(cx + col, y + row as i64, c);
                    }
                }
            }
            cx += 6;
        }
    }

    fn png(&self, mut out: impl Write) -> std::io::Result<()> {
        out.write_all(b"\x89PNG\r\n\x1a\n")?;
        let mut ihdr = Vec::with_capacity(13);
        ihdr.extend_from_slice(&(self.w as u32).to_be_bytes());
        ihdr.extend_from_slice(&(self.h as u32).to_be_bytes());
        ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
        chunk(&mut out, b"IHDR", &ihdr)?;
        let mut raw = Vec::with_capacity((self.w * 3 + 1) * self.h);
        for row in self.px.chunks(self.w * 3) {
            raw.push(0);
            raw.extend_from_slice(row);
        }
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(&raw)?;
        chunk(&mut out, b"IDAT", &z.finish()?)?;
        chunk(&mut out, b"IEND", &[])
    }
}

fn crc32(parts: &[&[u8]]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for p in parts {
        for b in *p {
            c ^= u32::from(*b);
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
    }
    !c
}

fn chunk(out: &mut impl Write, kind: &[u8; 4], data: &[u8]) -> std::io::Result<()> {
    out.write_all(&(data.len() as u32).to_be_bytes())?;
    out.write_all(kind)?;
    out.write_all(data)?;
    out.write_all(&crc32(&[kind, data]).to_be_bytes())
}

/// "Nice" tick values covering `[lo, hi]`.
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= 6.0)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut v = Vec::new();
    while t <= hi + step * 1e-9 && v.len() < 20 {
        v.push(if t.abs() < step * 1e-9 { 0.0 } else { t });
        t += step;
    }
    v
}

fn label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else if a >= 0.01 {
        format!("{v:.3}")
    } else {
        format!("{v:.1e}")
    }
}

impl Figure {
    /// Writes the figure as a PNG file at `path` (an error names the file).
    pub fn save(&self, path: &std::path::Path) -> std::io::Result<()> {
        let f = std::fs::File::create(path).map_err(|e| {
            std::io::Error::new(e.kind(), format!("{}: cannot create: {e}", path.display()))
        })?;
        self.write_png(std::io::BufWriter::new(f))
    }

    /// Renders the figure as PNG into `out`.
    pub fn write_png(&self, out: impl Write) -> std::io::Result<()> {
        let (w, ph) = (900usize, 240usize);
        let h = ph * self.panels.len().max(1) + 30;
        let mut c = Canvas::new(w, h);
        let (left, right) = (80.0, w as f64 - 20.0);
        let (x_lo, x_hi) = self.x_range();
        for (k, p) in self.panels.iter().enumerate() {
            let top = (k * ph) as f64 + 28.0;
            let bottom = top + ph as f64 - 60.0;
            let (y_lo, y_hi) = p.y_range();
            let sx = |x: f64| left + (x - x_lo) / (x_hi - x_lo) * (right - left);
            let sy = |y: f64| bottom - (y - y_lo) / (y_hi - y_lo) * (bottom - top);
            c.text(left as i64, top as i64 - 18, &p.title, BLACK);
            for t in ticks(y_lo, y_hi) {
                let y = sy(t);
                c.line((left - 4.0, y), (left, y), BLACK, false);
                c.line((left, y), (right, y), [235, 235, 235], false);
                let s = label(t);
                c.text(
                    left as i64 - 8 - 6 * s.len() as i64,
                    y as i64 - 3,
                    &s,
                    BLACK,
                );
            }
            for t in ticks(x_lo, x_hi) {
                let x = sx(t);
                c.line((x, bottom), (x, bottom + 4.0), BLACK, false);
                let s = label(t);
                c.text(x as i64 - 3 * s.len() as i64, bottom as i64 + 8, &s, BLACK);
            }
            for g in &p.guides {
                if (y_lo..=y_hi).contains(g) {
                    c.line((left, sy(*g)), (right, sy(*g)), GUIDE, true);
                }
            }
            for s in &p.series {
                let mut prev: Option<(f64, f64)> = None;
                for &(x, y) in &s.points {
                    if !(x.is_finite() && y.is_finite()) {
                        prev = None;
                        continue;
                    }
                    let q = (sx(x), sy(y.clamp(y_lo, y_hi)));
                    if let Some(a) = prev {
                        c.line(a, q, s.color, s.dashed);
                    }
                    prev = Some(q);
                }
            }
            c.line((left, top), (left, bottom), BLACK, false);
            c.line((left, bottom), (right, bottom), BLACK, false);
            c.line((right, top), (right, bottom), GREY, false);
            c.line((left, top), (right, top), GREY, false);
            // Legend, top right.
            let mut ly = top as i64 + 6;
            for s in &p.series {
                let lx = right as i64 - 8 - 6 * s.label.len() as i64 - 26;
                c.line(
                    (lx as f64, ly as f64 + 3.0),
                    (lx as f64 + 18.0, ly as f64 + 3.0),
                    s.color,
                    s.dashed,
                );
                c.text(lx + 24, ly, &s.label, BLACK);
                ly += 11;
            }
        }
        c.text(
            (w / 2) as i64 - 3 * self.x_label.len() as i64,
            h as i64 - 16,
            &self.x_label,
            BLACK,
        );
        c.png(out)
    }

    fn x_range(&self) -> (f64, f64) {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for p in &self.panels {
            for s in &p.series {
                for (x, _) in &s.points {
                    if x.is_finite() {
                        lo = lo.min(*x);
                        hi = hi.max(*x);
                    }
                }
            }
        }
        if !(lo.is_finite() && hi > lo) {
            (0.0, 1.0)
        } else {
            (lo, hi)
        }
    }
}

impl Panel {
    fn y_range(&self) -> (f64, f64) {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for s in &self.series {
            for (_, y) in &s.points {
                if y.is_finite() {
                    lo = lo.min(*y);
                    hi = hi.max(*y);
                }
            }
        }
        for g in &self.guides {
            lo = lo.min(*g);
            hi = hi.max(*g);
        }
        if !(lo.is_finite() && hi.is_finite()) {
            return (-1.0, 1.0);
        }
        let pad = ((hi - lo) * 0.08).max(1e-6);
        (lo - pad, hi + pad)
    }
}

/// 5×7 glyphs, one byte per row, bit 4 the leftmost column.
fn glyph(c: char) -> [u8; 7] {
    match c {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        '.' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C],
        ',' => [0x00, 0x00, 0x00, 0x00, 0x0C, 0x04, 0x08],
        '-' => [0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00],
        '+' => [0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00],
        '_' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1F],
        ':' => [0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x0C, 0x00],
        '/' => [0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00],
        '(' | '[' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' | ']' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '=' => [0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '°' => [0x0C, 0x12, 0x12, 0x0C, 0x00, 0x00, 0x00],
        ' ' => [0; 7],
        _ => [0x1F, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1F],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_png_is_well_formed_and_deterministic() {
        let fig = Figure {
            panels: vec![Panel {
                title: "COG_Z [M]".into(),
                series: vec![Series {
                    label: "REF".into(),
                    points: (0..100)
                        .map(|i| (i as f64 * 0.1, (i as f64 * 0.1).sin()))
                        .collect(),
                    color: PALETTE[0],
                    dashed: false,
                }],
                guides: vec![-0.5, 0.5],
            }],
            x_label: "T [S]".into(),
        };
        let mut a = Vec::new();
        fig.write_png(&mut a).unwrap();
        let mut b = Vec::new();
        fig.write_png(&mut b).unwrap();
        assert_eq!(a, b);
        assert_eq!(&a[..8], b"\x89PNG\r\n\x1a\n");
        // IHDR: width 900, height 240 + 30.
        assert_eq!(&a[12..16], b"IHDR");
        assert_eq!(u32::from_be_bytes([a[16], a[17], a[18], a[19]]), 900);
        assert_eq!(u32::from_be_bytes([a[20], a[21], a[22], a[23]]), 270);
        // The CRC of IEND is the well-known constant.
        assert_eq!(&a[a.len() - 4..], &[0xAE, 0x42, 0x60, 0x82]);
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 15.0), vec![0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0]);
        let t = ticks(-0.05, 0.15);
        assert!(t[0] >= -0.05 && t[t.len() - 1] <= 0.15 + 1e-12);
        assert!(t.len() >= 4);
    }
}
