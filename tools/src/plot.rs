//! A tiny raster plotter for the cumulative error curves of `fm-eval --plot`: axes, grid,
//! ticks, polylines and a legend, drawn into an RGB buffer and encoded with the `png` crate.
//! Text uses a built-in 5x7 bitmap font (upper case, digits, common punctuation; lower case is
//! drawn as upper case), scaled 2x.

use fmcore::error::{FmError, Result};

type Rgb = [u8; 3];

const WHITE: Rgb = [255, 255, 255];
const BLACK: Rgb = [0, 0, 0];
const GRID: Rgb = [225, 225, 225];
/// Distinct line colours (blue, orange, green, red, purple, brown, pink, grey, olive, cyan).
pub const PALETTE: [Rgb; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// 5x7 glyphs, rows top to bottom, '#' = ink.
const FONT: &[(char, [&str; 7])] = &[
    ('A', [".###.", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"]),
    ('B', ["####.", "#...#", "#...#", "####.", "#...#", "#...#", "####."]),
    ('C', [".###.", "#...#", "#....", "#....", "#....", "#...#", ".###."]),
    ('D', ["####.", "#...#", "#...#", "#...#", "#...#", "#...#", "####."]),
    ('E', ["#####", "#....", "#....", "####.", "#....", "#....", "#####"]),
    ('F', ["#####", "#....", "#....", "####.", "#....", "#....", "#...."]),
    ('G', [".###.", "#...#", "#....", "#.###", "#...#", "#...#", ".####"]),
    ('H', ["#...#", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"]),
    ('I', [".###.", "..#..", "..#..", "..#..", "..#..", "..#..", ".###."]),
    ('J', ["..###", "...#.", "...#.", "...#.", "...#.", "#..#.", ".##.."]),
    ('K', ["#...#", "#..#.", "#.#..", "##...", "#.#..", "#..#.", "#...#"]),
    ('L', ["#....", "#....", "#....", "#....", "#....", "#....", "#####"]),
    ('M', ["#...#", "##.##", "#.#.#", "#.#.#", "#...#", "#...#", "#...#"]),
    ('N', ["#...#", "#...#", "##..#", "#.#.#", "#..##", "#...#", "#...#"]),
    ('O', [".###.", "#...#", "#...#", "#...#", "#...#", "#...#", ".###."]),
    ('P', ["####.", "#...#", "#...#", "####.", "#....", "#....", "#...."]),
    ('Q', [".###.", "#...#", "#...#", "#...#", "#.#.#", "#..#.", ".##.#"]),
    ('R', ["####.", "#...#", "#...#", "####.", "#.#..", "#..#.", "#...#"]),
    ('S', [".####", "#....", "#....", ".###.", "....#", "....#", "####."]),
    ('T', ["#####", "..#..", "..#..", "..#..", "..#..", "..#..", "..#.."]),
    ('U', ["#...#", "#...#", "#...#", "#...#", "#...#", "#...#", ".###."]),
    ('V', ["#...#", "#...#", "#...#", "#...#", "#...#", ".#.#.", "..#.."]),
    ('W', ["#...#", "#...#", "#...#", "#.#.#", "#.#.#", "#.#.#", ".#.#."]),
    ('X', ["#...#", "#...#", ".#.#.", "..#..", ".#.#.", "#...#", "#...#"]),
    ('Y', ["#...#", "#...#", ".#.#.", "..#..", "..#..", "..#..", "..#.."]),
    ('Z', ["#####", "....#", "...#.", "..#..", ".#...", "#....", "#####"]),
    ('0', [".###.", "#...#", "#..##", "#.#.#", "##..#", "#...#", ".###."]),
    ('1', ["..#..", ".##..", "..#..", "..#..", "..#..", "..#..", ".###."]),
    ('2', [".###.", "#...#", "....#", "...#.", "..#..", ".#...", "#####"]),
    ('3', ["#####", "...#.", "..#..", "...#.", "....#", "#...#", ".###."]),
    ('4', ["...#.", "..##.", ".#.#.", "#..#.", "#####", "...#.", "...#."]),
    ('5', ["#####", "#....", "####.", "....#", "....#", "#...#", ".###."]),
    ('6', ["..##.", ".#...", "#....", "####.", "#...#", "#...#", ".###."]),
    ('7', ["#####", "....#", "...#.", "..#..", ".#...", ".#...", ".#..."]),
    ('8', [".###.", "#...#", "#...#", ".###.", "#...#", "#...#", ".###."]),
    ('9', [".###.", "#...#", "#...#", ".####", "....#", "...#.", ".##.."]),
    ('.', [".....", ".....", ".....", ".....", ".....", ".##..", ".##.."]),
    (',', [".....", ".....", ".....", ".....", ".##..", "..#..", ".#..."]),
    (':', [".....", ".##..", ".##..", ".....", ".##..", ".##..", "....."]),
    (';', [".....", ".##..", ".##..", ".....", ".##..", "..#..", ".#..."]),
    ('-', [".....", ".....", ".....", "#####", ".....", ".....", "....."]),
    ('_', [".....", ".....", ".....", ".....", ".....", ".....", "#####"]),
    ('+', [".....", "..#..", "..#..", "#####", "..#..", "..#..", "....."]),
    ('=', [".....", ".....", "#####", ".....", "#####", ".....", "....."]),
    ('/', [".....", "....#", "...#.", "..#..", ".#...", "#....", "....."]),
    ('(', ["...#.", "..#..", ".#...", ".#...", ".#...", "..#..", "...#."]),
    (')', [".#...", "..#..", "...#.", "...#.", "...#.", "..#..", ".#..."]),
    ('[', [".###.", ".#...", ".#...", ".#...", ".#...", ".#...", ".###."]),
    (']', [".###.", "...#.", "...#.", "...#.", "...#.", "...#.", ".###."]),
    ('%', ["##...", "##..#", "...#.", "..#..", ".#...", "#..##", "...##"]),
    ('\'', ["..#..", "..#..", ".#...", ".....", ".....", ".....", "....."]),
    ('*', [".....", "..#..", "#.#.#", ".###.", "#.#.#", "..#..", "....."]),
    ('<', ["...#.", "..#..", ".#...", "#....", ".#...", "..#..", "...#."]),
    ('>', [".#...", "..#..", "...#.", "....#", "...#.", "..#..", ".#..."]),
    ('!', ["..#..", "..#..", "..#..", "..#..", "..#..", ".....", "..#.."]),
    ('?', [".###.", "#...#", "....#", "...#.", "..#..", ".....", "..#.."]),
    ('#', [".#.#.", ".#.#.", "#####", ".#.#.", "#####", ".#.#.", ".#.#."]),
    (' ', [".....", ".....", ".....", ".....", ".....", ".....", "....."]),
];

fn glyph(c: char) -> &'static [&'static str; 7] {
    let c = c.to_ascii_uppercase();
    FONT.iter().find(|(g, _)| *g == c).or_else(|| FONT.iter().find(|(g, _)| *g == '?')).map(|(_, rows)| rows).unwrap()
}

/// An RGB raster.
pub struct Canvas {
    pub w: usize,
    pub h: usize,
    pub px: Vec<u8>,
}

/// Text scale (pixels per font pixel) and advance per character.
const SCALE: usize = 2;
pub const CHAR_W: usize = 6 * SCALE;
pub const CHAR_H: usize = 7 * SCALE;

impl Canvas {
    pub fn new(w: usize, h: usize) -> Self {
        Canvas { w, h, px: WHITE.repeat(w * h) }
    }
    pub fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = 3 * (y as usize * self.w + x as usize);
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }
    pub fn get(&self, x: usize, y: usize) -> Rgb {
        let i = 3 * (y * self.w + x);
        [self.px[i], self.px[i + 1], self.px[i + 2]]
    }
    pub fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb) {
        for y in y0.min(y1)..=y0.max(y1) {
            for x in x0.min(x1)..=x0.max(x1) {
                self.set(x, y, c);
            }
        }
    }
    /// A line of the given thickness (square brush) between two points (DDA).
    pub fn line(&mut self, (xa, ya): (f64, f64), (xb, yb): (f64, f64), thick: i64, c: Rgb) {
        let steps = ((xb - xa).abs().max((yb - ya).abs()).ceil() as i64).max(1);
        let r0 = -(thick - 1) / 2;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = ((xa + t * (xb - xa)).round() as i64, (ya + t * (yb - ya)).round() as i64);
            for dy in r0..r0 + thick {
                for dx in r0..r0 + thick {
                    self.set(x + dx, y + dy, c);
                }
            }
        }
    }
    /// Text with its top-left corner at (x, y).
    pub fn text(&mut self, x: i64, y: i64, s: &str, c: Rgb) {
        for (k, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            let ox = x + (k * CHAR_W) as i64;
            for (r, row) in g.iter().enumerate() {
                for (col, b) in row.bytes().enumerate() {
                    if b == b'#' {
                        let (px, py) = (ox + (col * SCALE) as i64, y + (r * SCALE) as i64);
                        self.rect(px, py, px + SCALE as i64 - 1, py + SCALE as i64 - 1, c);
                    }
                }
            }
        }
    }
    pub fn text_width(s: &str) -> i64 {
        (s.chars().count() * CHAR_W) as i64 - SCALE as i64
    }
    pub fn to_png(&self) -> Result<Vec<u8>> {
        encode_png(self.w, self.h, &self.px)
    }
}

/// An 8-bit RGB buffer (rows top to bottom) as PNG bytes.
pub fn encode_png(w: usize, h: usize, rgb: &[u8]) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(|e| FmError::output(format!("PNG encoding failed ({e})")))?;
        wr.write_image_data(rgb).map_err(|e| FmError::output(format!("PNG encoding failed ({e})")))?;
    }
    Ok(out)
}

/// One curve: x and y values and its legend label.
pub struct Series {
    pub label: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

/// Layout of the plot area.
pub struct Frame {
    pub left: i64,
    pub top: i64,
    pub right: i64,
    pub bottom: i64,
    pub xmax: f64,
    pub ymax: f64,
}

impl Frame {
    pub fn map(&self, x: f64, y: f64) -> (f64, f64) {
        let fx = self.left as f64 + (x / self.xmax).clamp(0.0, 1.0) * (self.right - self.left) as f64;
        let fy = self.bottom as f64 - (y / self.ymax).clamp(0.0, 1.0) * (self.bottom - self.top) as f64;
        (fx, fy)
    }
}

/// Width, height of the cumulative-curve image.
pub const PLOT_W: usize = 960;
pub const PLOT_H: usize = 640;

/// The frame used by [`cumulative_curves`] (exposed for tests that probe pixels).
pub fn curve_frame(xmax: f64) -> Frame {
    Frame { left: 90, top: 60, right: PLOT_W as i64 - 30, bottom: PLOT_H as i64 - 80, xmax, ymax: 1.0 }
}

/// Cumulative error curves: x = geodesic error in [0, xmax], y = fraction of pairs (drawn as %),
/// a legend in the lower right corner.
pub fn cumulative_curves(series: &[Series], title: &str, xlabel: &str, xmax: f64) -> Result<Vec<u8>> {
    if series.is_empty() {
        return Err(FmError::usage("nothing to plot"));
    }
    let mut cv = Canvas::new(PLOT_W, PLOT_H);
    let f = curve_frame(xmax);
    // Grid and ticks: x every xmax/5, y every 20%.
    for i in 0..=5 {
        let xv = xmax * i as f64 / 5.0;
        let (x, _) = f.map(xv, 0.0);
        cv.line((x, f.top as f64), (x, f.bottom as f64), 1, GRID);
        cv.line((x, f.bottom as f64), (x, f.bottom as f64 + 6.0), 2, BLACK);
        let lab = format!("{xv:.2}");
        cv.text(x as i64 - Canvas::text_width(&lab) / 2, f.bottom + 12, &lab, BLACK);
    }
    for i in 0..=5 {
        let yv = i as f64 / 5.0;
        let (_, y) = f.map(0.0, yv);
        cv.line((f.left as f64, y), (f.right as f64, y), 1, GRID);
        cv.line((f.left as f64 - 6.0, y), (f.left as f64, y), 2, BLACK);
        let lab = format!("{}", i * 20);
        cv.text(f.left - 12 - Canvas::text_width(&lab), y as i64 - CHAR_H as i64 / 2, &lab, BLACK);
    }
    // Axes box.
    let (l, t, r, b) = (f.left as f64, f.top as f64, f.right as f64, f.bottom as f64);
    for (p, q) in [((l, t), (r, t)), ((r, t), (r, b)), ((r, b), (l, b)), ((l, b), (l, t))] {
        cv.line(p, q, 2, BLACK);
    }
    // Labels.
    cv.text((PLOT_W as i64 - Canvas::text_width(title)) / 2, 18, title, BLACK);
    cv.text((f.left + f.right) / 2 - Canvas::text_width(xlabel) / 2, f.bottom + 42, xlabel, BLACK);
    cv.text(10, f.top - 24, "% OF PAIRS", BLACK);
    // Curves, the first ones thicker so that curves drawn on top of each other stay visible.
    for (k, s) in series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let thick = (6 - 2 * k as i64).max(2);
        let pts: Vec<(f64, f64)> = s.x.iter().zip(&s.y).map(|(&x, &y)| f.map(x, y)).collect();
        for w in pts.windows(2) {
            cv.line(w[0], w[1], thick, c);
        }
        if pts.len() == 1 {
            cv.rect(pts[0].0 as i64 - 2, pts[0].1 as i64 - 2, pts[0].0 as i64 + 2, pts[0].1 as i64 + 2, c);
        }
    }
    // Legend: white box with a border, one swatch + label per series, lower right.
    let lw = series.iter().map(|s| Canvas::text_width(&s.label)).max().unwrap_or(0) + 60;
    let row = CHAR_H as i64 + 10;
    let lh = row * series.len() as i64 + 10;
    let (lx1, ly1) = (f.right - 14, f.bottom - 14);
    let (lx0, ly0) = (lx1 - lw, ly1 - lh);
    cv.rect(lx0, ly0, lx1, ly1, WHITE);
    for (p, q) in [((lx0, ly0), (lx1, ly0)), ((lx1, ly0), (lx1, ly1)), ((lx1, ly1), (lx0, ly1)), ((lx0, ly1), (lx0, ly0))] {
        cv.line((p.0 as f64, p.1 as f64), (q.0 as f64, q.1 as f64), 1, BLACK);
    }
    for (k, s) in series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let y = ly0 + 10 + row * k as i64;
        cv.rect(lx0 + 10, y + CHAR_H as i64 / 2 - 2, lx0 + 40, y + CHAR_H as i64 / 2 + 2, c);
        cv.text(lx0 + 50, y, &s.label, BLACK);
    }
    cv.to_png()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_glyph_is_5x7() {
        for (c, rows) in FONT {
            for r in rows {
                assert_eq!(r.len(), 5, "glyph {c:?}");
                assert!(r.bytes().all(|b| b == b'#' || b == b'.'), "glyph {c:?}");
            }
        }
    }

    #[test]
    fn png_has_signature_and_curve_pixels() {
        let s = Series { label: "a".into(), x: vec![0.0, 0.25], y: vec![0.0, 1.0] };
        let png = cumulative_curves(&[s], "T", "X", 0.25).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        // Decode and look at the middle of the diagonal: the first palette colour.
        let dec = png::Decoder::new(std::io::Cursor::new(png));
        let mut rd = dec.read_info().unwrap();
        let mut buf = vec![0; rd.output_buffer_size().unwrap()];
        let info = rd.next_frame(&mut buf).unwrap();
        assert_eq!((info.width as usize, info.height as usize), (PLOT_W, PLOT_H));
        let (x, y) = curve_frame(0.25).map(0.125, 0.5);
        let i = 3 * (y.round() as usize * PLOT_W + x.round() as usize);
        assert_eq!(&buf[i..i + 3], &PALETTE[0]);
        // and a background pixel well off the curve is white
        let (x, y) = curve_frame(0.25).map(0.2, 0.3);
        let i = 3 * (y.round() as usize * PLOT_W + x.round() as usize + 3);
        assert_eq!(&buf[i..i + 3], &WHITE);
    }
}

/// A scatter plot of 2-D points (e.g. a PCA embedding): equal scales on both axes around the
/// points' bounding box, a dot per point coloured by `groups[i]` (PALETTE), and its label when
/// given. `title` on top.
pub fn scatter(points: &[(f64, f64)], groups: &[usize], labels: &[String], title: &str) -> Result<Vec<u8>> {
    if points.is_empty() {
        return Err(FmError::usage("nothing to plot"));
    }
    let mut cv = Canvas::new(PLOT_W, PLOT_H);
    let (left, top, right, bottom) = (60i64, 60i64, PLOT_W as i64 - 60, PLOT_H as i64 - 60);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in points {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let span = ((x1 - x0) / (right - left) as f64).max((y1 - y0) / (bottom - top) as f64).max(1e-300) * 1.1;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (mx, my) = ((left + right) as f64 / 2.0, (top + bottom) as f64 / 2.0);
    let map = |x: f64, y: f64| (mx + (x - cx) / span, my - (y - cy) / span);
    for (p, q) in [((left, top), (right, top)), ((right, top), (right, bottom)), ((right, bottom), (left, bottom)), ((left, bottom), (left, top))] {
        cv.line((p.0 as f64, p.1 as f64), (q.0 as f64, q.1 as f64), 2, BLACK);
    }
    // Axes through the origin when it is inside.
    let (ox, oy) = map(0.0, 0.0);
    if ox > left as f64 && ox < right as f64 {
        cv.line((ox, top as f64), (ox, bottom as f64), 1, GRID);
    }
    if oy > top as f64 && oy < bottom as f64 {
        cv.line((left as f64, oy), (right as f64, oy), 1, GRID);
    }
    cv.text((PLOT_W as i64 - Canvas::text_width(title)) / 2, 18, title, BLACK);
    cv.text((left + right) / 2 - Canvas::text_width("PC1") / 2, bottom + 16, "PC1", BLACK);
    cv.text(10, (top + bottom) / 2, "PC2", BLACK);
    for (i, &(x, y)) in points.iter().enumerate() {
        let (px, py) = map(x, y);
        let c = PALETTE[groups.get(i).copied().unwrap_or(0) % PALETTE.len()];
        cv.rect(px as i64 - 5, py as i64 - 5, px as i64 + 5, py as i64 + 5, c);
        if let Some(l) = labels.get(i) {
            cv.text(px as i64 + 8, py as i64 - CHAR_H as i64 / 2, l, BLACK);
        }
    }
    cv.to_png()
}
