//! Pictures of shapes and correspondences: an offscreen software rasteriser (what `fm-render`
//! draws; the PNG encoding is the tool's).
//!
//! * Camera: orthographic, looking at the shape from the direction of a [`View`] (azimuth about
//!   the vertical y axis, elevation above the xz plane; `front` looks along -z, y up, as FAUST
//!   and TOSCA are stored), fitted to the bounding box of the shape as seen from there, with a
//!   5 % margin.
//! * Triangles: a z-buffer, per-vertex colours interpolated across the face (barycentric), and
//!   Lambert shading from a fixed light (upper left, behind the viewer), two-sided: a face seen
//!   from its back is lit with the reversed normal, so meshes of either orientation look the
//!   same. Vertex normals are the area-weighted averages of the face normals (Gouraud).
//! * Point clouds (no faces): every point a small shaded sphere ("splat") whose radius follows
//!   the density of the points on screen.
//! * Antialiasing: every pixel is the mean of `s x s` samples (supersampling, [`Options::supersample`]).
//! * [`pair_colors`]: the standard correspondence figure: shape 1 coloured by its normalised
//!   coordinates (course figure 2.6), shape 2 by the colours pulled back through `p2p_21`.
//!
//! Rows of the sample buffer are split into bands rendered in parallel (rayon); every band
//! rasterises the primitives that overlap it, so the picture does not depend on the thread count.

pub mod colormap;

use crate::error::{FmError, Result};
use crate::fmap::transfer::xyz_rgb_functions;
use crate::shape::mesh::{cross, sub};
use rayon::prelude::*;

pub use colormap::Colormap;

/// The direction the shape is seen from, in degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// About the y axis, from +z towards +x (0 = front, 90 = right, 180 = back, -90 = left).
    pub azimuth: f64,
    /// Above the xz plane (90 = top, looking down, -z up in the picture).
    pub elevation: f64,
}

impl View {
    pub const FRONT: View = View { azimuth: 0.0, elevation: 0.0 };

    /// `front`, `back`, `left`, `right`, `top`, `bottom`, or `AZ,EL` in degrees.
    pub fn parse(s: &str) -> Result<View> {
        let named = |az, el| Ok(View { azimuth: az, elevation: el });
        match s.trim().to_ascii_lowercase().as_str() {
            "front" => named(0.0, 0.0),
            "back" => named(180.0, 0.0),
            "right" => named(90.0, 0.0),
            "left" => named(-90.0, 0.0),
            "top" => named(0.0, 90.0),
            "bottom" => named(0.0, -90.0),
            other => {
                let bad = || FmError::usage(format!("--view '{s}': expected front, back, left, right, top, bottom or AZ,EL (degrees)"));
                let (a, e) = other.split_once(',').ok_or_else(bad)?;
                let (az, el): (f64, f64) = (a.trim().parse().map_err(|_| bad())?, e.trim().parse().map_err(|_| bad())?);
                if !az.is_finite() || !el.is_finite() || el.abs() > 90.0 {
                    return Err(FmError::usage(format!("--view '{s}': elevation must be within [-90, 90] degrees")));
                }
                named(az, el)
            }
        }
    }

    /// The view frame (right, up, towards the viewer), orthonormal, in world coordinates.
    fn frame(&self) -> [[f64; 3]; 3] {
        let (az, el) = (self.azimuth.to_radians(), self.elevation.to_radians());
        let z = [az.sin() * el.cos(), el.sin(), az.cos() * el.cos()];
        // cross(y, z) normalised; well defined also at el = +-90.
        let x = [az.cos(), 0.0, -az.sin()];
        let y = cross(z, x);
        [x, y, z]
    }
}

/// What to draw and how.
#[derive(Debug, Clone)]
pub struct Options {
    pub width: usize,
    pub height: usize,
    pub view: View,
    /// Samples per pixel along each axis (1 = no antialiasing).
    pub supersample: usize,
    pub background: [u8; 3],
}

impl Default for Options {
    fn default() -> Self {
        Options { width: 800, height: 800, view: View::FRONT, supersample: 3, background: [255, 255, 255] }
    }
}

/// An 8-bit RGB picture, rows top to bottom.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl Image {
    pub fn new(width: usize, height: usize, background: [u8; 3]) -> Image {
        Image { width, height, rgb: background.repeat(width * height) }
    }
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * self.width + x);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
    /// Copy `other` with its top-left corner at (x0, y0) (clipped).
    pub fn blit(&mut self, other: &Image, x0: usize, y0: usize) {
        for y in 0..other.height.min(self.height.saturating_sub(y0)) {
            let w = other.width.min(self.width.saturating_sub(x0));
            let dst = 3 * ((y0 + y) * self.width + x0);
            self.rgb[dst..dst + 3 * w].copy_from_slice(&other.rgb[3 * y * other.width..3 * (y * other.width + w)]);
        }
    }
    /// Panels of equal size side by side, left to right, in a `width x height` picture (each
    /// panel `width / n` wide; the remainder columns, fewer than n, stay background).
    pub fn side_by_side(panels: &[Image], width: usize, height: usize, background: [u8; 3]) -> Image {
        let mut out = Image::new(width, height, background);
        let mut x = 0;
        for p in panels {
            out.blit(p, x, 0);
            x += p.width;
        }
        out
    }
}

/// Ambient and diffuse parts of the shading (ambient + diffuse = 1 for a face lit head-on).
const AMBIENT: f32 = 0.3;
const DIFFUSE: f32 = 0.7;

/// The light direction in view coordinates: from upper left, behind the viewer.
fn light() -> [f32; 3] {
    let l = [-0.35f32, 0.45, 1.0];
    let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
    [l[0] / n, l[1] / n, l[2] / n]
}

#[inline]
fn pack(c: [f32; 3]) -> u32 {
    let q = |v: f32| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u32;
    q(c[0]) | (q(c[1]) << 8) | (q(c[2]) << 16)
}

#[inline]
fn scale3(c: [f32; 3], s: f32) -> [f32; 3] {
    [c[0] * s, c[1] * s, c[2] * s]
}

/// Render a shape: `faces` may be empty (a point cloud, drawn as splats); `colors` has one RGB
/// in [0, 1] per vertex. Errors on sizes that do not fit.
pub fn render(vertices: &[[f64; 3]], faces: &[[usize; 3]], colors: &[[f32; 3]], opt: &Options) -> Result<Image> {
    let n = vertices.len();
    if colors.len() != n {
        return Err(FmError::input(format!("{} colours for {n} vertices", colors.len())));
    }
    if opt.width == 0 || opt.height == 0 || opt.supersample == 0 {
        return Err(FmError::usage("the picture size and the supersampling must be positive"));
    }
    let ss = opt.supersample;
    let (ws, hs) = (opt.width * ss, opt.height * ss);
    if ws.checked_mul(hs).is_none_or(|s| s > 1 << 28) {
        return Err(FmError::usage(format!("{}x{} pixels at {ss}x{ss} samples is too large", opt.width, opt.height)));
    }
    let bg = pack([opt.background[0] as f32 / 255.0, opt.background[1] as f32 / 255.0, opt.background[2] as f32 / 255.0]);
    if n == 0 {
        return Ok(Image::new(opt.width, opt.height, opt.background));
    }

    // View coordinates.
    let [fx, fy, fz] = opt.view.frame();
    let d = |p: [f64; 3], a: [f64; 3]| p[0] * a[0] + p[1] * a[1] + p[2] * a[2];
    let pv: Vec<[f64; 3]> = vertices.par_iter().map(|&p| [d(p, fx), d(p, fy), d(p, fz)]).collect();
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in &pv {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let (ex, ey) = (hi[0] - lo[0], hi[1] - lo[1]);
    let margin = 0.05;
    let fit = |extent: f64, size: usize| if extent > 0.0 { size as f64 * (1.0 - 2.0 * margin) / extent } else { f64::INFINITY };
    let mut scale = fit(ex, ws).min(fit(ey, hs));
    if !scale.is_finite() {
        scale = ws.min(hs) as f64 / 4.0; // one point
    }
    let (cx, cy) = ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0);
    // Screen samples: x right, y down, depth z in view units (larger = nearer).
    let screen: Vec<[f32; 3]> = pv
        .iter()
        .map(|p| [((p[0] - cx) * scale + ws as f64 / 2.0) as f32, (hs as f64 / 2.0 - (p[1] - cy) * scale) as f32, p[2] as f32])
        .collect();

    let mut zbuf = vec![f32::NEG_INFINITY; ws * hs];
    let mut cbuf = vec![bg; ws * hs];
    let lv = light();
    let bands = (rayon::current_num_threads() * 4).max(1);
    let band_h = hs.div_ceil(bands);

    if faces.is_empty() {
        // Splats: radius so that the points would cover about the picture of the shape.
        let area = (ex * scale).max(1.0) * (ey * scale).max(1.0);
        let r = ((area / n as f64).sqrt() * 0.75).clamp(1.0 * ss as f64, 24.0 * ss as f64) as f32;
        let zr = r / scale as f32;
        zbuf.par_chunks_mut(band_h * ws).zip(cbuf.par_chunks_mut(band_h * ws)).enumerate().for_each(|(b, (zb, cb))| {
            let (y0, y1) = (b * band_h, ((b + 1) * band_h).min(hs));
            for (i, s) in screen.iter().enumerate() {
                if s[1] + r < y0 as f32 || s[1] - r >= y1 as f32 {
                    continue;
                }
                let py0 = (s[1] - r).floor().max(y0 as f32) as usize;
                let py1 = ((s[1] + r).ceil() as isize).min(y1 as isize - 1);
                let px0 = (s[0] - r).floor().max(0.0) as usize;
                let px1 = ((s[0] + r).ceil() as isize).min(ws as isize - 1);
                for py in py0 as isize..=py1 {
                    let dy = (py as f32 + 0.5 - s[1]) / r;
                    for px in px0 as isize..=px1 {
                        let dx = (px as f32 + 0.5 - s[0]) / r;
                        let q = dx * dx + dy * dy;
                        if q > 1.0 {
                            continue;
                        }
                        let nz = (1.0 - q).sqrt();
                        let z = s[2] + zr * nz;
                        let k = (py as usize - y0) * ws + px as usize;
                        if z > zb[k] {
                            zb[k] = z;
                            let lam = (dx * lv[0] - dy * lv[1] + nz * lv[2]).max(0.0);
                            cb[k] = pack(scale3(colors[i], AMBIENT + DIFFUSE * lam));
                        }
                    }
                }
            }
        });
    } else {
        if let Some((fi, f)) = faces.iter().enumerate().find(|(_, f)| f.iter().any(|&v| v >= n)) {
            return Err(FmError::input(format!("face {fi} {f:?} has a vertex index out of range ({n} vertices)")));
        }
        // Vertex normals in view coordinates (area-weighted face normals), shaded both ways.
        let mut nrm = vec![[0.0f64; 3]; n];
        for f in faces {
            let c = cross(sub(pv[f[1]], pv[f[0]]), sub(pv[f[2]], pv[f[0]]));
            for &v in f {
                for a in 0..3 {
                    nrm[v][a] += c[a];
                }
            }
        }
        let shade: Vec<([f32; 3], [f32; 3])> = nrm
            .par_iter()
            .zip(colors.par_iter())
            .map(|(nv, &c)| {
                let l = (nv[0] * nv[0] + nv[1] * nv[1] + nv[2] * nv[2]).sqrt();
                let dl = if l > 0.0 { ((nv[0] * lv[0] as f64 + nv[1] * lv[1] as f64 + nv[2] * lv[2] as f64) / l) as f32 } else { 1.0 };
                (scale3(c, AMBIENT + DIFFUSE * dl.max(0.0)), scale3(c, AMBIENT + DIFFUSE * (-dl).max(0.0)))
            })
            .collect();
        zbuf.par_chunks_mut(band_h * ws).zip(cbuf.par_chunks_mut(band_h * ws)).enumerate().for_each(|(b, (zb, cb))| {
            let (y0, y1) = (b * band_h, ((b + 1) * band_h).min(hs));
            for f in faces {
                let (p0, p1, p2) = (screen[f[0]], screen[f[1]], screen[f[2]]);
                let ymin = p0[1].min(p1[1]).min(p2[1]);
                let ymax = p0[1].max(p1[1]).max(p2[1]);
                // Sample centres at integer + 0.5: rows whose centre lies in [ymin, ymax].
                let ry0 = ((ymin - 0.5).ceil().max(y0 as f32)) as isize;
                let ry1 = ((ymax - 0.5).floor() as isize).min(y1 as isize - 1);
                if ry0 > ry1 {
                    continue;
                }
                let xmin = p0[0].min(p1[0]).min(p2[0]);
                let xmax = p0[0].max(p1[0]).max(p2[0]);
                let rx0 = ((xmin - 0.5).ceil().max(0.0)) as isize;
                let rx1 = ((xmax - 0.5).floor() as isize).min(ws as isize - 1);
                if rx0 > rx1 {
                    continue;
                }
                // Twice the signed area on screen (y down): negative = counter-clockwise in view
                // coordinates = the front of the face towards the viewer.
                let area = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p2[0] - p0[0]) * (p1[1] - p0[1]);
                if area == 0.0 || !area.is_finite() {
                    continue;
                }
                let front = area < 0.0;
                let pick = |v: usize| if front { shade[v].0 } else { shade[v].1 };
                let (c0, c1, c2) = (pick(f[0]), pick(f[1]), pick(f[2]));
                let inv = 1.0 / area;
                // Barycentric weight of corner k: edge function of the opposite edge / area,
                // linear in (x, y): w = a x + b y + c.
                let edge = |pa: [f32; 3], pb: [f32; 3]| {
                    let (a, b) = ((pa[1] - pb[1]) * inv, (pb[0] - pa[0]) * inv);
                    (a, b, -(a * pa[0] + b * pa[1]))
                };
                let (e0, e1, e2) = (edge(p1, p2), edge(p2, p0), edge(p0, p1));
                for py in ry0..=ry1 {
                    let y = py as f32 + 0.5;
                    let row = (py as usize - y0) * ws;
                    let x = rx0 as f32 + 0.5;
                    let (mut w0, mut w1, mut w2) = (e0.0 * x + e0.1 * y + e0.2, e1.0 * x + e1.1 * y + e1.2, e2.0 * x + e2.1 * y + e2.2);
                    for px in rx0..=rx1 {
                        if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                            let z = w0 * p0[2] + w1 * p1[2] + w2 * p2[2];
                            let k = row + px as usize;
                            if z > zb[k] {
                                zb[k] = z;
                                cb[k] = pack([
                                    w0 * c0[0] + w1 * c1[0] + w2 * c2[0],
                                    w0 * c0[1] + w1 * c1[1] + w2 * c2[1],
                                    w0 * c0[2] + w1 * c1[2] + w2 * c2[2],
                                ]);
                            }
                        }
                        w0 += e0.0;
                        w1 += e1.0;
                        w2 += e2.0;
                    }
                }
            }
        });
    }
    drop(zbuf);

    // Box filter down to the picture.
    let (w, h) = (opt.width, opt.height);
    let mut rgb = vec![0u8; 3 * w * h];
    let inv = 1.0 / (ss * ss) as f32;
    rgb.par_chunks_mut(3 * w).enumerate().for_each(|(y, row)| {
        for x in 0..w {
            let mut acc = [0u32; 3];
            for sy in 0..ss {
                let base = (y * ss + sy) * ws + x * ss;
                for &c in &cbuf[base..base + ss] {
                    acc[0] += c & 255;
                    acc[1] += (c >> 8) & 255;
                    acc[2] += (c >> 16) & 255;
                }
            }
            for a in 0..3 {
                row[3 * x + a] = (acc[a] as f32 * inv + 0.5) as u8;
            }
        }
    });
    Ok(Image { width: w, height: h, rgb })
}

/// 8-bit colours to [0, 1].
pub fn colors_from_u8(c: &[[u8; 3]]) -> Vec<[f32; 3]> {
    c.iter().map(|c| [c[0] as f32 / 255.0, c[1] as f32 / 255.0, c[2] as f32 / 255.0]).collect()
}

/// The colours of the correspondence figure: shape 1 by its coordinates normalised to the
/// bounding box (x -> red, y -> green, z -> blue), and shape 2 by the colour of its image
/// `p2p_21[i]` on shape 1. Errors on an index out of range.
pub fn pair_colors(vertices1: &[[f64; 3]], p2p_21: &[usize]) -> Result<(Vec<[f32; 3]>, Vec<[f32; 3]>)> {
    let xyz = xyz_rgb_functions(vertices1);
    let c1: Vec<[f32; 3]> = (0..vertices1.len()).map(|i| [xyz[(i, 0)] as f32, xyz[(i, 1)] as f32, xyz[(i, 2)] as f32]).collect();
    let c2 = p2p_21
        .iter()
        .enumerate()
        .map(|(i, &j)| {
            c1.get(j).copied().ok_or_else(|| FmError::input(format!("entry {i} = {j} is out of range (shape 1 has {} vertices)", c1.len())))
        })
        .collect::<Result<_>>()?;
    Ok((c1, c2))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::primitives::{icosphere, subdivide};

    fn red(n: usize) -> Vec<[f32; 3]> {
        vec![[1.0, 0.0, 0.0]; n]
    }

    #[test]
    fn red_sphere_centre_and_corners() {
        let s = icosphere(3);
        let opt = Options { width: 64, height: 48, ..Options::default() };
        let img = render(&s.vertices, &s.faces, &red(s.n_vertices()), &opt).unwrap();
        let c = img.pixel(32, 24);
        assert!(c[0] > 180 && c[1] < 20 && c[2] < 20, "{c:?}");
        for (x, y) in [(0, 0), (63, 0), (0, 47), (63, 47)] {
            assert_eq!(img.pixel(x, y), [255, 255, 255]);
        }
    }

    #[test]
    fn orientation_does_not_matter_and_threads_do_not_either() {
        let s = icosphere(2);
        let flipped: Vec<[usize; 3]> = s.faces.iter().map(|f| [f[0], f[2], f[1]]).collect();
        let opt = Options { width: 40, height: 40, ..Options::default() };
        let a = render(&s.vertices, &s.faces, &red(s.n_vertices()), &opt).unwrap();
        let b = render(&s.vertices, &flipped, &red(s.n_vertices()), &opt).unwrap();
        // The same up to rounding (corners taken in another order).
        let worst = a.rgb.iter().zip(&b.rgb).map(|(x, y)| x.abs_diff(*y)).max().unwrap();
        assert!(worst <= 2, "differ by {worst}");
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let c = one.install(|| render(&s.vertices, &s.faces, &red(s.n_vertices()), &opt).unwrap());
        assert_eq!(a, c);
    }

    #[test]
    fn points_as_splats() {
        let s = subdivide(&icosphere(2), 2);
        let opt = Options { width: 50, height: 50, ..Options::default() };
        let img = render(&s.vertices, &[], &red(s.n_vertices()), &opt).unwrap();
        let c = img.pixel(25, 25);
        assert!(c[0] > 150 && c[1] < 30, "{c:?}");
        assert_eq!(img.pixel(0, 0), [255, 255, 255]);
    }

    /// `cargo test --release -p fmcore timing_200k -- --ignored --nocapture`: 1024x768 (3x3
    /// samples) of a 200k-triangle sphere.
    #[test]
    #[ignore]
    fn timing_200k_triangles() {
        let s = subdivide(&icosphere(2), 25);
        assert_eq!(s.n_faces(), 200_000);
        let c = crate::fmap::transfer::xyz_rgb_functions(&s.vertices);
        let colors: Vec<[f32; 3]> = (0..s.n_vertices()).map(|i| [c[(i, 0)] as f32, c[(i, 1)] as f32, c[(i, 2)] as f32]).collect();
        for ss in [1, 2, 3] {
            let opt = Options { width: 1024, height: 768, supersample: ss, ..Options::default() };
            let mut t: Vec<f64> = (0..7)
                .map(|_| {
                    let t0 = std::time::Instant::now();
                    render(&s.vertices, &s.faces, &colors, &opt).unwrap();
                    t0.elapsed().as_secs_f64()
                })
                .collect();
            t.sort_by(f64::total_cmp);
            eprintln!("render 1024x768, {ss}x{ss} samples, 200000 triangles, {} threads: median {:.1} ms (min {:.1})", rayon::current_num_threads(), 1e3 * t[3], 1e3 * t[0]);
        }
    }

    #[test]
    fn views() {
        assert_eq!(View::parse("back").unwrap(), View { azimuth: 180.0, elevation: 0.0 });
        assert_eq!(View::parse("30, -10").unwrap(), View { azimuth: 30.0, elevation: -10.0 });
        assert!(View::parse("sideways").is_err());
        assert!(View::parse("0,100").is_err());
        // front looks along -z: the frame's z is +z.
        let f = View::FRONT.frame();
        assert_eq!(f[2], [0.0, 0.0, 1.0]);
        let t = View::parse("top").unwrap().frame();
        assert!((t[1][2] + 1.0).abs() < 1e-12); // -z is up in the picture
    }
}
