//! fm-transfer: use a map. Transfer functions, segmentations and coordinates (as colours) from
//! shape 1 to shape 2 through a functional map or a point map; compose and invert maps.
//! The maths is in fmcore::fmap::transfer (course sections 2.4.6 and 2.7.1).

use clap::Parser;
use faer::{Mat, MatRef};
use fmcore::io::npy::{is_npz, npy_f64, npy_i64, npy_mat, NpzIn};
use fmcore::error::{check_finite, FmError, Result};
use fmcore::Spectrum;
use fmcore::fmap::algebra::{self, InvertMethod};
use fmcore::fmap::transfer as tr;
use fmcore::PointMap;
use fmcore::Mesh;
use fmtools::{check_binary_stdout, display_name, read_index_vec, read_input, read_matrix, read_matrix_1d, read_mesh, CommonArgs, Outputs};
use std::path::Path;

const TOOL: &str = "fm-transfer";

#[derive(Parser, Debug)]
#[command(
    name = "fm-transfer",
    version,
    about = "Transfer functions, segmentations and coordinates through a functional or point map; compose and invert maps",
    long_about = "Transfer functions, segmentations and coordinates from shape 1 to shape 2 through a functional \
map C12 (k2 x k1): g = Phi2 C12 Phi1^T M1 f, or through a point map p2p_21 (n2,): g = f[p2p_21]. \
Segmentations: the indicator function of every segment is transferred and each target vertex takes the \
label with the largest value. Map algebra: --compose C12 C23 gives C13 = C23 C12; --compose-p2p P21 P32 \
gives p2p_31 = p2p_21[p2p_32]; --invert C12 gives C21.",
    after_help = "Examples:\n  \
fm-transfer s1.npz s2.npz --fmap C12.npy f1.npy -o f2.npy\n  \
fm-transfer s1.npz s2.npz --p2p p2p_21.npy f1.npy -o f2.npy\n  \
fm-transfer s1.npz s2.npz --fmap C12.npy --labels seg1.txt -o seg2.txt --soft-out soft2.npy\n  \
fm-transfer s1.npz s2.npz --fmap C12.npy --colors-out s2_colored.ply --source-colors-out s1_colored.ply\n  \
fm-transfer --compose C12.npy C23.npy -o C13.npy\n  \
fm-transfer --compose-p2p p2p_21.npy p2p_32.npy -o p2p_31.npy\n  \
fm-transfer --invert C12.npy -o C21.npy\n\n\
S1/S2 are fm-eigs spectra (.npz with evals, evecs, mass and optionally vertices/faces); with --p2p \
they may also be meshes (OFF/OBJ/PLY). Functions are (n1, d) .npy (or text, one row per vertex); \
labels are integers (.npy or text). An output path ending in .txt is written as text."
)]
struct Args {
    /// Source shape: fm-eigs spectrum .npz (with --p2p also a mesh).
    s1: Option<String>,
    /// Target shape: fm-eigs spectrum .npz (with --p2p also a mesh).
    s2: Option<String>,
    /// Functions on the source, (n1, d) or (n1,) .npy or text.
    f1: Option<String>,

    /// Functional map C12 (k2 x k1) .npy or text.
    #[arg(long, value_name = "C12")]
    fmap: Option<String>,
    /// Point map p2p_21 (n2,): target vertex i corresponds to source vertex p2p_21[i] (0-based).
    #[arg(long, value_name = "P21")]
    p2p: Option<String>,
    /// Use only the leading K x K block of C12 (C12[:K, :K]); default: all of it.
    #[arg(short = 'k', long, value_name = "K")]
    k: Option<usize>,
    /// Segmentation of the source: one integer label per vertex (.npy or text).
    #[arg(long, value_name = "L1")]
    labels: Option<String>,

    /// Output: transferred functions (n2, d) .npy, labels (n2,) int64 .npy, or a map for the
    /// algebra modes; `.txt` writes text; default stdout.
    #[arg(short, long, value_name = "OUT")]
    output: Option<String>,
    /// With --labels: the transferred indicator functions (n2, L) .npy, columns in ascending label order.
    #[arg(long, value_name = "SOFT")]
    soft_out: Option<String>,
    /// Write the target mesh as PLY with per-vertex colours: the source xyz normalised to RGB
    /// and transferred, or the label palette with --labels.
    #[arg(long, value_name = "OUT.ply")]
    colors_out: Option<String>,
    /// Write the source mesh as PLY with the same colouring (its own xyz, or its labels).
    #[arg(long, value_name = "SRC.ply")]
    source_colors_out: Option<String>,
    /// Source mesh for --source-colors-out when S1 stores no vertices/faces.
    #[arg(long, value_name = "MESH")]
    mesh1: Option<String>,
    /// Target mesh for --colors-out when S2 stores no vertices/faces.
    #[arg(long, value_name = "MESH")]
    mesh2: Option<String>,

    /// Compose functional maps: C13 = C23 C12.
    #[arg(long, num_args = 2, value_names = ["C12", "C23"])]
    compose: Option<Vec<String>>,
    /// Compose point maps: p2p_31 = p2p_21[p2p_32].
    #[arg(long, num_args = 2, value_names = ["P21", "P32"])]
    compose_p2p: Option<Vec<String>>,
    /// Invert a functional map: C21 = C12^T if orthonormal, else the least-squares pseudo-inverse.
    #[arg(long, value_name = "C12")]
    invert: Option<String>,
    /// How --invert inverts: auto (transpose when square and orthonormal within --ortho-tol),
    /// transpose, or lstsq.
    #[arg(long, value_enum, default_value_t = InvertArg::Auto)]
    invert_method: InvertArg,
    /// Orthonormality tolerance for --invert-method auto: ||C^T C - I||_F / sqrt(k1) <= TOL.
    #[arg(long, default_value_t = 1e-6, value_name = "TOL")]
    ortho_tol: f64,

    #[command(flatten)]
    common: CommonArgs,
}

/// `--invert-method`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum InvertArg {
    /// C12^T when square and orthonormal within --ortho-tol, else least squares.
    Auto,
    /// C21 = C12^T.
    Transpose,
    /// C21 = pinv(C12), least squares.
    Lstsq,
}

impl From<InvertArg> for InvertMethod {
    fn from(m: InvertArg) -> InvertMethod {
        match m {
            InvertArg::Auto => InvertMethod::Auto,
            InvertArg::Transpose => InvertMethod::Transpose,
            InvertArg::Lstsq => InvertMethod::LeastSquares,
        }
    }
}

/// A shape given on the command line: a spectrum, or (point-map mode only) a bare mesh.
struct Shape {
    name: String,
    spectrum: Option<Spectrum>,
    mesh: Option<Mesh>,
    n: usize,
}

fn read_shape(path: &str, allow_mesh: bool) -> Result<Shape> {
    let name = display_name(path).to_string();
    let bytes = read_input(path)?;
    if is_npz(&bytes) && allow_mesh {
        // Point-map mode needs only the vertex count (from `mass`) and the stored mesh: the
        // eigenvectors, the bulk of the file, are not parsed.
        let (n, mesh) = spectrum_size_and_mesh(bytes).map_err(|e| e.context(&name))?;
        Ok(Shape { name, spectrum: None, mesh, n })
    } else if is_npz(&bytes) || !allow_mesh {
        let s = Spectrum::from_npz(bytes).map_err(|e| e.context(&name))?;
        let n = s.n();
        let mesh = s.mesh.clone();
        Ok(Shape { name, spectrum: Some(s), mesh, n })
    } else {
        let m = fmcore::io::mesh::read_mesh(&bytes, path).map_err(|e| e.context(&name))?;
        Ok(Shape { name, spectrum: None, n: m.n_vertices(), mesh: Some(m) })
    }
}

/// The vertex count (length of `mass`) and the stored mesh of a spectrum `.npz`.
fn spectrum_size_and_mesh(bytes: fmtools::Input) -> Result<(usize, Option<Mesh>)> {
    let mut z = NpzIn::from_bytes(bytes)?;
    if !z.has("mass") {
        return Err(FmError::input("not an fm-eigs spectrum (no 'mass' array)"));
    }
    let n = z.req_f64("mass")?.into_vec1("mass")?.len();
    let mesh = match (z.f64("vertices")?, z.i64("faces")?) {
        (Some(v), Some(f)) => {
            if v.ndim() != 2 || v.shape[1] != 3 || f.ndim() != 2 || f.shape[1] != 3 {
                return Err(FmError::input("'vertices' and 'faces' must be (n, 3) and (m, 3)"));
            }
            check_finite(&v.data, "vertices")?;
            if v.shape[0] != n {
                return Err(FmError::input(format!("vertices has {} rows but mass has {n} values", v.shape[0])));
            }
            Some(Mesh::from_flat(&v.data, &f.data)?)
        }
        _ => None,
    };
    Ok((n, mesh))
}

/// The mesh to colour: `--meshX` if given, else the one stored in the spectrum.
fn colour_mesh(shape: &Shape, override_path: &Option<String>, flag: &str) -> Result<Mesh> {
    let mesh = match override_path {
        Some(p) => read_mesh(p)?,
        None => shape.mesh.clone().ok_or_else(|| {
            FmError::usage(format!("{}: stores no vertices/faces; give the mesh with {flag} MESH", shape.name))
        })?,
    };
    if mesh.n_vertices() != shape.n {
        let what = override_path.as_deref().unwrap_or(&shape.name);
        return Err(FmError::input(format!(
            "{what}: the mesh has {} vertices but {} has {}",
            mesh.n_vertices(),
            shape.name,
            shape.n
        )));
    }
    Ok(mesh)
}

fn is_txt(path: &str) -> bool {
    Path::new(path).extension().is_some_and(|e| e.eq_ignore_ascii_case("txt"))
}

/// A matrix as `.npy` (or text for .txt): 1-D when `one_d` and it has one column.
fn matrix_bytes(path: Option<&str>, m: MatRef<'_, f64>, one_d: bool) -> Vec<u8> {
    if path.is_some_and(is_txt) {
        let mut s = String::new();
        for i in 0..m.nrows() {
            let row: Vec<String> = (0..m.ncols()).map(|j| format!("{:e}", m[(i, j)])).collect();
            s.push_str(&row.join(" "));
            s.push('\n');
        }
        s.into_bytes()
    } else if one_d && m.ncols() == 1 {
        let v: Vec<f64> = (0..m.nrows()).map(|i| m[(i, 0)]).collect();
        npy_f64(&[v.len()], &v)
    } else {
        npy_mat(m)
    }
}

fn index_bytes(path: Option<&str>, v: &[i64]) -> Vec<u8> {
    if path.is_some_and(is_txt) {
        let mut s = String::with_capacity(v.len() * 6);
        for x in v {
            s.push_str(&x.to_string());
            s.push('\n');
        }
        s.into_bytes()
    } else {
        npy_i64(&[v.len()], v)
    }
}

/// Add an output to the run's transaction, refusing binary data on a terminal (a `.txt` path is
/// never stdout).
fn add(outs: &mut Outputs, path: Option<&str>, bytes: Vec<u8>) -> Result<()> {
    check_binary_stdout(path)?;
    outs.add_bytes(path, bytes)
}

fn ply_bytes(mesh: &Mesh, colors: &[[u8; 3]]) -> Result<Vec<u8>> {
    Ok(fmcore::io::mesh::write_ply(mesh, Some(colors)))
}

fn usage(msg: &str) -> FmError {
    FmError::usage(msg.to_string())
}

fn algebra(a: &Args) -> Result<()> {
    let out = a.output.as_deref();
    let mut outs = Outputs::new();
    if let Some(v) = &a.compose {
        let c12 = read_matrix(&v[0])?;
        let c23 = read_matrix(&v[1])?;
        let c13 = algebra::compose_fmaps(c12.as_ref(), c23.as_ref())
            .map_err(|e| e.context(format!("{} then {}", display_name(&v[0]), display_name(&v[1]))))?;
        add(&mut outs, out, matrix_bytes(out, c13.as_ref(), false))?;
    } else if let Some(v) = &a.compose_p2p {
        let p21 = read_index_vec(&v[0])?;
        let p32 = read_index_vec(&v[1])?;
        // Shape 1's size is unknown here: only non-negativity of p2p_21 can be checked.
        // -1 (unmatched) in either map gives -1 in the composition.
        let (p21, u21) = PointMap::from_i64_partial(&p21, usize::MAX, None).map_err(|e| e.context(display_name(&v[0])))?;
        let (p32, u32_) = PointMap::from_i64_partial(&p32, usize::MAX, None).map_err(|e| e.context(display_name(&v[1])))?;
        let (p21, p32) = (p21.into_vec(), p32.into_vec());
        let p31 = algebra::compose_p2p(&p21, &p32).map_err(|e| e.context(display_name(&v[1])))?;
        let p31: Vec<i64> = p31.iter().enumerate().map(|(i, &x)| if u32_[i] || u21[p32[i]] { -1 } else { x as i64 }).collect();
        add(&mut outs, out, index_bytes(out, &p31))?;
    } else if let Some(p) = &a.invert {
        let c12 = read_matrix(p)?;
        let method = InvertMethod::from(a.invert_method);
        if !(a.ortho_tol >= 0.0) {
            return Err(usage("--ortho-tol must be a non-negative number"));
        }
        let (c21, rep) = algebra::invert_fmap(c12.as_ref(), method, a.ortho_tol).map_err(|e| e.context(display_name(p)))?;
        let why = match (a.invert_method, rep.method) {
            (InvertArg::Auto, "transpose") => format!("orthonormal within {:e}", a.ortho_tol),
            (InvertArg::Auto, _) if !rep.square => "not square".to_string(),
            (InvertArg::Auto, _) => format!("not orthonormal within {:e}", a.ortho_tol),
            _ => "as requested".to_string(),
        };
        if !a.common.quiet {
            eprintln!(
                "{TOOL}: invert: C is {}x{}, ||C^T C - I||_F/sqrt(k1) = {:.3e}, cond = {:.4e}, rank {}: {} ({why})",
                c12.nrows(),
                c12.ncols(),
                rep.ortho_error,
                rep.cond,
                rep.rank,
                if rep.method == "transpose" { "C21 = C12^T" } else { "C21 = pinv(C12), least squares" }
            );
        }
        add(&mut outs, out, matrix_bytes(out, c21.as_ref(), false))?;
    }
    outs.commit()
}

fn transfer(a: &Args) -> Result<()> {
    let (s1p, s2p) = match (&a.s1, &a.s2) {
        (Some(x), Some(y)) => (x, y),
        _ => return Err(usage("give the source and target shapes: fm-transfer S1.npz S2.npz --fmap C12.npy F1.npy")),
    };
    let through_p2p = match (&a.fmap, &a.p2p) {
        (Some(_), None) => false,
        (None, Some(_)) => true,
        (Some(_), Some(_)) => return Err(usage("give either --fmap or --p2p, not both")),
        (None, None) => return Err(usage("give the map: --fmap C12.npy or --p2p P21.npy")),
    };
    if a.f1.is_some() && a.labels.is_some() {
        return Err(usage("give either functions (F1) or --labels, not both"));
    }
    if a.f1.is_none() && a.labels.is_none() {
        if a.output.is_some() {
            return Err(usage("-o needs something to transfer: F1 (functions) or --labels L1"));
        }
        if a.colors_out.is_none() && a.source_colors_out.is_none() {
            return Err(usage("nothing to do: give F1, --labels, --colors-out or --source-colors-out"));
        }
    }
    if a.soft_out.is_some() && a.labels.is_none() {
        return Err(usage("--soft-out needs --labels"));
    }
    if a.k.is_some() && through_p2p {
        return Err(usage("-k applies to --fmap only"));
    }
    if a.k == Some(0) {
        return Err(usage("-k must be at least 1"));
    }

    let s1 = read_shape(s1p, through_p2p)?;
    let s2 = read_shape(s2p, through_p2p)?;

    // The map, as a closure-free enum so both paths share the code below.
    enum Map {
        F { c: Mat<f64> },
        /// `unmatched[i]`: p2p_21[i] was -1 (fm-partial --clutter); g[i] is NaN, label -1.
        P { p: Vec<usize>, unmatched: Vec<bool> },
    }
    let map = if let Some(cp) = &a.fmap {
        let mut c = read_matrix(cp)?;
        if let Some(k) = a.k {
            let (r, cc) = (k.min(c.nrows()), k.min(c.ncols()));
            c = c.as_ref().submatrix(0, 0, r, cc).to_owned();
        }
        let (sp1, sp2) = (s1.spectrum.as_ref().unwrap(), s2.spectrum.as_ref().unwrap());
        tr::check_fmap_fits(c.as_ref(), sp1.k(), sp2.k()).map_err(|e| e.context(display_name(cp)))?;
        Map::F { c }
    } else {
        let pp = a.p2p.as_ref().unwrap();
        let raw = read_index_vec(pp)?;
        let (p, unmatched) = PointMap::from_i64_partial(&raw, s1.n, Some(s2.n)).map_err(|e| e.context(display_name(pp)))?;
        Map::P { p: p.into_vec(), unmatched }
    };
    let apply = |f: MatRef<'_, f64>| -> Result<Mat<f64>> {
        match &map {
            Map::F { c } => {
                let (sp1, sp2) = (s1.spectrum.as_ref().unwrap(), s2.spectrum.as_ref().unwrap());
                tr::transfer_fmap(c.as_ref(), sp1.evecs.as_ref(), &sp1.mass, sp2.evecs.as_ref(), f)
            }
            Map::P { p, unmatched } => {
                let mut g = tr::transfer_p2p(p, f);
                for (i, _) in unmatched.iter().enumerate().filter(|(_, &u)| u) {
                    (0..g.ncols()).for_each(|j| g[(i, j)] = f64::NAN);
                }
                Ok(g)
            }
        }
    };

    let mut outs = Outputs::new();
    let out = a.output.as_deref();
    // Colours of each side, decided by the mode.
    let mut colors1: Option<Vec<[u8; 3]>> = None;
    let mut colors2: Option<Vec<[u8; 3]>> = None;
    let want_colors = a.colors_out.is_some() || a.source_colors_out.is_some();

    if let Some(lp) = &a.labels {
        let l1 = read_index_vec(lp)?;
        if l1.len() != s1.n {
            return Err(FmError::input(format!(
                "{}: {} labels but the source shape {} has {} vertices",
                display_name(lp),
                l1.len(),
                s1.name,
                s1.n
            )));
        }
        if l1.is_empty() {
            return Err(FmError::input(format!("{}: no labels", display_name(lp))));
        }
        let t = match &map {
            Map::F { c } => {
                let (sp1, sp2) = (s1.spectrum.as_ref().unwrap(), s2.spectrum.as_ref().unwrap());
                tr::transfer_labels_fmap(c.as_ref(), sp1.evecs.as_ref(), &sp1.mass, sp2.evecs.as_ref(), &l1)?
            }
            Map::P { p, unmatched } => {
                let mut t = tr::transfer_labels_p2p(p, &l1)?;
                for (i, _) in unmatched.iter().enumerate().filter(|(_, &u)| u) {
                    t.labels[i] = -1;
                    (0..t.soft.ncols()).for_each(|j| t.soft[(i, j)] = 0.0);
                }
                t
            }
        };
        // Labels go to -o; without -o, to stdout unless other outputs were asked for.
        if out.is_some() || (a.soft_out.is_none() && !want_colors) {
            add(&mut outs, out, index_bytes(out, &t.labels))?;
        }
        if let Some(sp) = &a.soft_out {
            add(&mut outs, Some(sp), matrix_bytes(Some(sp), t.soft.as_ref(), false))?;
        }
        if want_colors {
            colors1 = Some(tr::label_colors(&l1, &t.classes));
            colors2 = Some(tr::label_colors(&t.labels, &t.classes));
        }
    } else {
        if let Some(fp) = &a.f1 {
            let (f, one_d) = read_matrix_1d(fp)?;
            if f.nrows() != s1.n {
                return Err(FmError::input(format!(
                    "{}: {} rows but the source shape {} has {} vertices",
                    display_name(fp),
                    f.nrows(),
                    s1.name,
                    s1.n
                )));
            }
            let g = apply(f.as_ref())?;
            add(&mut outs, out, matrix_bytes(out, g.as_ref(), one_d))?;
        }
        if want_colors {
            // Course figure 2.6: the source xyz scaled to [0,1]^3 are the colours; the target
            // gets the transferred colour functions (clamped to [0,1]).
            let m1 = colour_mesh(&s1, &a.mesh1, "--mesh1")?;
            let rgb1 = tr::xyz_rgb_functions(&m1.vertices);
            colors1 = Some(tr::rgb_to_u8(rgb1.as_ref()));
            if a.colors_out.is_some() {
                let rgb2 = apply(rgb1.as_ref())?;
                colors2 = Some(tr::rgb_to_u8(rgb2.as_ref()));
            }
        }
    }
    if let Some(p) = &a.colors_out {
        let m2 = colour_mesh(&s2, &a.mesh2, "--mesh2")?;
        add(&mut outs, Some(p), ply_bytes(&m2, colors2.as_ref().unwrap())?)?;
    }
    if let Some(p) = &a.source_colors_out {
        let m1 = colour_mesh(&s1, &a.mesh1, "--mesh1")?;
        add(&mut outs, Some(p), ply_bytes(&m1, colors1.as_ref().unwrap())?)?;
    }
    outs.commit()
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, |a| {
        let n_alg = [a.compose.is_some(), a.compose_p2p.is_some(), a.invert.is_some()].iter().filter(|&&b| b).count();
        if n_alg > 1 {
            return Err(usage("give only one of --compose, --compose-p2p, --invert"));
        }
        if n_alg == 1 {
            let transfer_opts = a.s1.is_some()
                || a.fmap.is_some()
                || a.p2p.is_some()
                || a.labels.is_some()
                || a.soft_out.is_some()
                || a.colors_out.is_some()
                || a.source_colors_out.is_some()
                || a.k.is_some();
            if transfer_opts {
                return Err(usage("--compose/--compose-p2p/--invert take no shapes and no transfer options"));
            }
            return algebra(a);
        }
        transfer(a)
    })
}
