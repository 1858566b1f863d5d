//! fm-render: pictures of shapes and correspondences, PNG out. The rasteriser is
//! fmcore::render (orthographic camera fitted to the shape, z-buffer, Lambert shading,
//! supersampling; point clouds as splats); this shell reads the inputs, picks the colours and
//! encodes the PNG.

use clap::Parser;
use fmcore::error::{FmError, Result};
use fmcore::fmap::transfer as tr;
use fmcore::io::npy::{is_npy, is_npz, npy_is_u8, NpzIn};
use fmcore::render::{self, Colormap, Image, Options, View};
use fmcore::PointMap;
use fmtools::{check_binary_stdout, display_name, read_index_vec, read_input, read_matrix, read_mesh, CommonArgs, Outputs};

const TOOL: &str = "fm-render";

#[derive(Parser, Debug)]
#[command(
    name = "fm-render",
    version,
    about = "Render a shape, or a correspondence between two shapes, to PNG (software rasteriser)",
    long_about = "Render a shape to PNG: an orthographic camera fitted to its bounding box, a z-buffer, \
per-vertex colours interpolated over the faces, Lambert shading from a fixed light and supersampling \
antialiasing. Meshes without faces (and (n, 3) point arrays) are drawn as splats. With --pair: the \
standard correspondence figure, shape 1 coloured by its normalised coordinates (x -> red, y -> green, \
z -> blue) and shape 2 by the colours pulled back through p2p_21 (vertex i of shape 2 takes the colour \
of vertex p2p_21[i] of shape 1), side by side in two panels of equal size seen from the same view; \
with --error a third panel of the per-vertex error.",
    after_help = "Examples:\n  \
fm-render shape.off -o shape.png\n  \
fm-render shape.off --function hks.npy --cmap coolwarm --view back -o hks.png\n  \
fm-render shape.off --labels seg.txt --view 30,20 --size 1024,768 -o seg.png\n  \
fm-render --pair s1.off s2.off p2p_21.npy -o pair.png\n  \
fm-render --pair s1.npz s2.npz p2p_21.npy --error err.npy -o pair.png\n\n\
MESH is OFF/OBJ/PLY, an fm-laplace/fm-eigs .npz that stores vertices (and faces), or an (n, 3) \
.npy/text array of points. Views: front (looking along -z, y up), back, left, right, top, bottom, \
or AZ,EL in degrees (azimuth about y from +z towards +x, elevation upwards). --size is the size of \
the whole picture (default 800,800; 1200,600 for --pair, 1500,500 with --error)."
)]
struct Args {
    /// MESH, or with --pair: MESH1 MESH2 P21.
    #[arg(value_name = "INPUTS", required = true)]
    inputs: Vec<String>,
    /// The correspondence figure of MESH1 MESH2 P21 (p2p_21: (n2,) integers, 0-based).
    #[arg(long)]
    pair: bool,
    /// Per-vertex colours (n, 3): floats in [0, 1] or uint8 .npy, or text.
    #[arg(long, value_name = "RGB", conflicts_with_all = ["function", "labels", "pair"])]
    colors: Option<String>,
    /// A function (n,) to show through --cmap.
    #[arg(long, value_name = "F", conflicts_with_all = ["labels", "pair"])]
    function: Option<String>,
    /// A segmentation (n,) integer labels, one palette colour per label.
    #[arg(long, value_name = "L", conflicts_with = "pair")]
    labels: Option<String>,
    /// With --pair: per-vertex error (n2, or n1) for a third panel.
    #[arg(long, value_name = "E", requires = "pair")]
    error: Option<String>,
    /// Colour map of --function and --error.
    #[arg(long, value_enum, default_value_t = CmapArg::Viridis)]
    cmap: CmapArg,
    /// Value range LO,HI of the colour map (default: min,max of --function; 0,max of --error).
    #[arg(long, value_name = "LO,HI")]
    range: Option<String>,
    /// View direction: front, back, left, right, top, bottom or AZ,EL (degrees).
    #[arg(long, default_value = "front", value_name = "VIEW")]
    view: String,
    /// Picture size W,H in pixels (the whole picture, all panels).
    #[arg(long, value_name = "W,H")]
    size: Option<String>,
    /// Supersampling: S x S samples per pixel (1 = no antialiasing).
    #[arg(long, default_value_t = 3, value_name = "S")]
    ssaa: usize,
    /// Output PNG (`-`: stdout).
    #[arg(short, long, value_name = "OUT.png", required = true)]
    output: String,
    #[command(flatten)]
    common: CommonArgs,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum CmapArg {
    Viridis,
    Coolwarm,
}

impl From<CmapArg> for Colormap {
    fn from(c: CmapArg) -> Colormap {
        match c {
            CmapArg::Viridis => Colormap::Viridis,
            CmapArg::Coolwarm => Colormap::Coolwarm,
        }
    }
}

/// A shape to draw: vertices and faces (none for a point cloud).
struct Shape {
    vertices: Vec<[f64; 3]>,
    faces: Vec<[usize; 3]>,
}

fn read_shape(path: &str) -> Result<Shape> {
    let name = display_name(path);
    let lower = path.to_ascii_lowercase();
    let bytes = read_input(path)?;
    if is_npz(&bytes) {
        let mut z = NpzIn::from_bytes(bytes).map_err(|e| e.context(name))?;
        let v = z.f64("vertices").map_err(|e| e.context(name))?.ok_or_else(|| {
            FmError::input(format!("{name}: stores no 'vertices' (compute the spectrum from a mesh, or give the mesh file)"))
        })?;
        let vertices = points(&v.data, &v.shape, name)?;
        let faces = match z.i64("faces").map_err(|e| e.context(name))? {
            None => Vec::new(),
            Some(f) => {
                if f.shape.len() != 2 || f.shape[1] != 3 {
                    return Err(FmError::input(format!("{name}: 'faces' must be (m, 3), not {:?}", f.shape)));
                }
                let n = vertices.len() as i64;
                f.data
                    .chunks(3)
                    .enumerate()
                    .map(|(i, c)| {
                        if c.iter().any(|&x| x < 0 || x >= n) {
                            Err(FmError::input(format!("{name}: face {i} {c:?} has a vertex index out of range ({n} vertices)")))
                        } else {
                            Ok([c[0] as usize, c[1] as usize, c[2] as usize])
                        }
                    })
                    .collect::<Result<_>>()?
            }
        };
        return Ok(Shape { vertices, faces });
    }
    drop(bytes);
    if is_npy_or_points(path, &lower)? {
        let m = read_matrix(path)?;
        if m.ncols() != 3 || m.nrows() == 0 {
            return Err(FmError::input(format!("{name}: points must be (n, 3) with n > 0, not ({}, {})", m.nrows(), m.ncols())));
        }
        return Ok(Shape { vertices: (0..m.nrows()).map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]]).collect(), faces: Vec::new() });
    }
    let mesh = read_mesh(path)?;
    Ok(Shape { vertices: mesh.vertices, faces: mesh.faces })
}

/// A point array: `.npy`, or `.xyz`/`.txt`/`.csv` text.
fn is_npy_or_points(path: &str, lower: &str) -> Result<bool> {
    if [".xyz", ".txt", ".csv", ".npy"].iter().any(|e| lower.ends_with(e)) {
        return Ok(true);
    }
    if path == "-" {
        return Ok(false);
    }
    let head = std::fs::File::open(path).and_then(|mut f| {
        let mut b = [0u8; 8];
        let n = std::io::Read::read(&mut f, &mut b)?;
        Ok(b[..n].to_vec())
    });
    Ok(head.is_ok_and(|h| is_npy(&h)))
}

fn points(data: &[f64], shape: &[usize], name: &str) -> Result<Vec<[f64; 3]>> {
    if shape.len() != 2 || shape[1] != 3 || shape[0] == 0 {
        return Err(FmError::input(format!("{name}: 'vertices' must be (n, 3) with n > 0, not {shape:?}")));
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(FmError::input(format!("{name}: vertex {} has a non-finite coordinate", i / 3)));
    }
    Ok(data.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
}

fn parse_pair<T: std::str::FromStr>(s: &str, flag: &str, what: &str) -> Result<(T, T)> {
    let bad = || FmError::usage(format!("{flag} '{s}': expected {what}"));
    let (a, b) = s.split_once(',').ok_or_else(bad)?;
    Ok((a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?))
}

/// A per-vertex scalar (n,) or (n, 1) of `n` values.
fn read_scalar(path: &str, n: Option<usize>, what: &str) -> Result<Vec<f64>> {
    let name = display_name(path);
    let m = read_matrix(path)?;
    if m.ncols() != 1 {
        return Err(FmError::input(format!("{name}: {what} must be one value per vertex, (n,) or (n, 1), not ({}, {})", m.nrows(), m.ncols())));
    }
    if let Some(n) = n.filter(|&n| n != m.nrows()) {
        return Err(FmError::input(format!("{name}: {} values but the shape has {n} vertices", m.nrows())));
    }
    Ok(m.col_as_slice(0).to_vec())
}

fn read_colors(path: &str, n: usize) -> Result<Vec<[f32; 3]>> {
    let name = display_name(path);
    let bytes = read_input(path)?;
    let u8_input = is_npy(&bytes) && npy_is_u8(&bytes);
    drop(bytes);
    let m = read_matrix(path)?;
    if m.nrows() != n || m.ncols() != 3 {
        return Err(FmError::input(format!("{name}: colours must be (n, 3) = ({n}, 3), not ({}, {})", m.nrows(), m.ncols())));
    }
    let s = if u8_input { 1.0 / 255.0 } else { 1.0 };
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let c = [m[(i, 0)] * s, m[(i, 1)] * s, m[(i, 2)] * s];
        if let Some(v) = c.iter().find(|v| !(0.0..=1.0).contains(*v)) {
            return Err(FmError::input(format!(
                "{name}: row {i} has the value {} outside [0, 1] (float colours are in [0, 1]; 0..255 needs a uint8 array)",
                v / s
            )));
        }
        out.push([c[0] as f32, c[1] as f32, c[2] as f32]);
    }
    Ok(out)
}

fn xyz_colors(v: &[[f64; 3]]) -> Vec<[f32; 3]> {
    let m = tr::xyz_rgb_functions(v);
    (0..v.len()).map(|i| [m[(i, 0)] as f32, m[(i, 1)] as f32, m[(i, 2)] as f32]).collect()
}

fn run(a: &Args) -> Result<()> {
    check_binary_stdout(Some(&a.output))?;
    let view = View::parse(&a.view)?;
    let range = a.range.as_deref().map(|r| parse_pair::<f64>(r, "--range", "LO,HI (two numbers)")).transpose()?;
    if let Some((lo, hi)) = range {
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(FmError::usage(format!("--range {lo},{hi}: expected finite LO < HI")));
        }
    }
    if a.ssaa == 0 || a.ssaa > 8 {
        return Err(FmError::usage(format!("--ssaa {}: expected 1..8", a.ssaa)));
    }
    let panels = if !a.pair { 1 } else if a.error.is_some() { 3 } else { 2 };
    let want = if a.pair { 3 } else { 1 };
    if a.inputs.len() != want {
        return Err(FmError::usage(if a.pair {
            format!("--pair takes MESH1 MESH2 P21, got {} inputs", a.inputs.len())
        } else {
            format!("one MESH expected, got {} (for a correspondence: --pair MESH1 MESH2 P21)", a.inputs.len())
        }));
    }
    if a.inputs.iter().filter(|p| *p == "-").count() > 1 {
        return Err(FmError::usage("only one input can be read from stdin ('-')"));
    }
    let (w, h) = match &a.size {
        Some(s) => parse_pair::<usize>(s, "--size", "W,H (two positive integers)")?,
        None => [(800, 800), (1200, 600), (1500, 500)][panels - 1],
    };
    if w < panels || h == 0 || w > 16384 || h > 16384 {
        return Err(FmError::usage(format!("--size {w},{h}: expected 1..16384 pixels each way ({panels} panels side by side)")));
    }
    let opt = Options { width: w / panels, height: h, view, supersample: a.ssaa, ..Options::default() };
    let bg = opt.background;

    let image = if !a.pair {
        let s = read_shape(&a.inputs[0])?;
        let n = s.vertices.len();
        let colors = if let Some(p) = &a.colors {
            read_colors(p, n)?
        } else if let Some(p) = &a.function {
            Colormap::from(a.cmap).colors(&read_scalar(p, Some(n), "a function")?, range)
        } else if let Some(p) = &a.labels {
            let labels = read_index_vec(p)?;
            if labels.len() != n {
                return Err(FmError::input(format!("{}: {} labels but the shape has {n} vertices", display_name(p), labels.len())));
            }
            let (classes, _) = tr::label_classes(&labels);
            render::colors_from_u8(&tr::label_colors(&labels, &classes))
        } else {
            xyz_colors(&s.vertices)
        };
        let img = render::render(&s.vertices, &s.faces, &colors, &opt).map_err(|e| e.context(display_name(&a.inputs[0])))?;
        Image::side_by_side(&[img], w, h, bg)
    } else {
        let (s1, s2) = (read_shape(&a.inputs[0])?, read_shape(&a.inputs[1])?);
        let (n1, n2) = (s1.vertices.len(), s2.vertices.len());
        let p21 = &a.inputs[2];
        let raw = read_index_vec(p21)?;
        let map = PointMap::from_i64(&raw, n1, Some(n2)).map_err(|e| e.context(display_name(p21)))?;
        let (c1, c2) = render::pair_colors(&s1.vertices, map.as_slice()).map_err(|e| e.context(display_name(p21)))?;
        let mut imgs = Vec::with_capacity(3);
        imgs.push(render::render(&s1.vertices, &s1.faces, &c1, &opt).map_err(|e| e.context(display_name(&a.inputs[0])))?);
        imgs.push(render::render(&s2.vertices, &s2.faces, &c2, &opt).map_err(|e| e.context(display_name(&a.inputs[1])))?);
        if let Some(p) = &a.error {
            let e = read_scalar(p, None, "the error")?;
            let on2 = e.len() == n2;
            if !on2 && e.len() != n1 {
                return Err(FmError::input(format!(
                    "{}: {} values, expected one per vertex of shape 2 ({n2}) or of shape 1 ({n1})",
                    display_name(p),
                    e.len()
                )));
            }
            let max = e.iter().cloned().fold(0.0f64, f64::max);
            let colors = Colormap::from(a.cmap).colors(&e, Some(range.unwrap_or((0.0, if max > 0.0 { max } else { 1.0 }))));
            let s = if on2 { &s2 } else { &s1 };
            imgs.push(render::render(&s.vertices, &s.faces, &colors, &opt)?);
        }
        Image::side_by_side(&imgs, w, h, bg)
    };
    let png = fmtools::plot::encode_png(image.width, image.height, &image.rgb)?;
    Outputs::with(|o| o.add_bytes(Some(&a.output), png))
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, run)
}
