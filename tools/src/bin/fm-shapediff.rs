//! fm-shapediff: shape difference operators (course section 5.1; Rustamov et al. 2013) of a map,
//! as pyFM 1.3.1's `area_SD`, `conformal_SD` and `compute_SD`, and of a collection of shapes
//! against a base shape (PCA embedding, distances). The maths is in
//! fmcore::collection::shape_difference.

use clap::Parser;
use faer::Mat;
use fmcore::collection::shape_difference::{self as sd, SdType, ShapeDifference};
use fmcore::error::{FmError, Result};
use fmcore::io::npy::{npy_f64, npy_mat, NpzOut};
use fmcore::Spectrum;
use fmtools::{check_outputs, display_name, read_index_vec, read_matrix, read_spectrum, read_spectrum_first, warn, CommonArgs, Outputs};
use std::path::{Path, PathBuf};

const TOOL: &str = "fm-shapediff";

#[derive(Parser, Debug)]
#[command(
    name = "fm-shapediff",
    version,
    about = "Shape difference operators D_A (area) and D_C (conformal) of a map, or of a collection against a base shape",
    long_about = "Shape difference operators (Rustamov et al. 2013; course 5.1), k1 x k1, acting on the \
spectral coefficients of functions on shape 1, as pyFM 1.3.1:\n  \
from C12 (k2 x k1): D_A = C12^T C12 (area_SD), D_C = pinv(Lambda1) C12^T Lambda2 C12 (conformal_SD);\n  \
from a point map (compute_SD): --type spectral: C12 = Phi2^T M2 Phi1[p2p_21] with k2 = 3 k1 (at most \
what S2 stores), then the formulas above; --type semican: F = Phi1[p2p_21, :k1], D_A = F^T M2 F, \
D_C = pinv(Lambda1) F^T W2 F (M2 the mass of S2, W2 the cotangent stiffness of its mesh).\n\
pinv is numpy's (eigenvalues with |lambda| <= 1e-15 max |lambda| give 0, usually the constant mode's \
row; when lambda_0 escapes the cutoff, row 0 of D_C is 1/lambda_0 times round-off, as in pyFM: ignore it).\n\
Collection mode (--collection): every shape j of the list against the base b, from DIR/C_b_j.npy \
(C12 with shape 1 = the base, as fm-network or fm-solve base j writes them; the base itself, when its \
file is missing, gets the identity map), then a PCA embedding of the flattened operators and their \
Frobenius distances.",
    after_help = "Examples:\n  \
fm-shapediff s1.npz s2.npz C12.npy -o sd.npz\n  \
fm-shapediff s1.npz s2.npz --p2p p2p_21.npy -k 50 --type semican -o sd.npz\n  \
fm-shapediff --collection shapes.txt --maps maps/ --base 0 -o sds.npz --embed-out embed.json --plot embed.png\n\n\
Outputs: SD.npz with `area` and `conformal` (k1, k1) float64. Collection: SDS.npz with `area`, \
`conformal` (N, k1, k1), `pca_area`, `pca_conformal` (N, d) (principal coordinates, largest first), \
`dist_area`, `dist_conformal` (N, N) Frobenius distances; E.json: shapes, base, k, and per operator \
the coordinates and the fraction of variance of each component. SHAPES.txt: one fm-eigs spectrum a \
line (relative paths from the list's folder; `#` comments)."
)]
struct Args {
    /// Source spectrum (fm-eigs .npz).
    s1: Option<String>,
    /// Target spectrum (fm-eigs .npz).
    s2: Option<String>,
    /// The functional map C12 (k2, k1) .npy or text (or use --p2p).
    c12: Option<String>,
    /// A point map p2p_21 (n2,) int64 .npy or text instead of C12 (pyFM compute_SD).
    #[arg(long, value_name = "P21", conflicts_with = "c12")]
    p2p: Option<String>,
    /// Basis size on shape 1 (k1): default all of C12's columns, or with --p2p all of S1's eigenpairs.
    #[arg(short = 'k', long, value_name = "K")]
    k: Option<usize>,
    /// Basis size on shape 2 (k2, spectral type): default C12's rows, or with --p2p 3 k1 (at most S2's).
    #[arg(long, value_name = "K2")]
    k2: Option<usize>,
    /// spectral (through C12) or semican (shape 2 in its hat basis; needs --p2p).
    #[arg(long = "type", default_value = "spectral", value_name = "TYPE")]
    sd_type: SdType,
    /// Full information: S1 and S2 are meshes with the same faces; SD.npz stores shape 2's full FEM
    /// mass and cotangent stiffness (hat basis; D_A = M1^-1 M2 and D_C = W1^+ W2 implied), for
    /// fm-shape-from-sd.
    #[arg(long, conflicts_with_all = ["c12", "p2p", "collection"])]
    hat: bool,
    /// Collection mode: a list of spectra (one a line).
    #[arg(long, value_name = "SHAPES.txt", requires = "maps", conflicts_with_all = ["s1", "s2", "c12", "p2p"])]
    collection: Option<String>,
    /// Collection mode: the folder of the maps C_b_j.npy.
    #[arg(long, value_name = "DIR", requires = "collection")]
    maps: Option<String>,
    /// Collection mode: index of the base shape in the list.
    #[arg(long, default_value_t = 0, value_name = "B")]
    base: usize,
    /// Collection mode: PCA dimensions.
    #[arg(long, default_value_t = 2, value_name = "D")]
    dims: usize,
    /// Collection mode: the embedding as JSON.
    #[arg(long, value_name = "E.json", requires = "collection")]
    embed_out: Option<String>,
    /// Collection mode: a PNG scatter plot of the conformal embedding (the first two principal
    /// coordinates of D_C), each shape labelled by its line number (from 0), the base in orange.
    #[arg(long, value_name = "PLOT.png", requires = "collection")]
    plot: Option<String>,
    /// Output .npz (default stdout).
    #[arg(short, long, value_name = "OUT")]
    output: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, body)
}

fn sd_npz(d: &ShapeDifference) -> Result<Vec<u8>> {
    let mut z = NpzOut::new();
    z.add("area", npy_mat(d.area.as_ref()));
    z.add("conformal", npy_mat(d.conformal.as_ref()));
    z.to_bytes()
}

fn body(a: &Args) -> Result<()> {
    let out = a.output.as_deref();
    let mut outs = vec![out];
    for e in [&a.embed_out, &a.plot].into_iter().flatten() {
        outs.push(Some(e.as_str()));
    }
    check_outputs(&outs)?;
    if a.k == Some(0) || a.k2 == Some(0) {
        return Err(FmError::usage("-k and --k2 must be at least 1"));
    }
    if a.hat {
        return hat(a);
    }
    if let Some(list) = &a.collection {
        return collection(a, list, a.maps.as_deref().unwrap_or("."));
    }
    let (Some(p1), Some(p2)) = (&a.s1, &a.s2) else {
        return Err(FmError::usage("give S1.npz S2.npz and C12.npy (or --p2p P21.npy), or --collection SHAPES.txt --maps DIR"));
    };
    let third = a.c12.as_deref().or(a.p2p.as_deref()).ok_or_else(|| FmError::usage("give the map: C12.npy or --p2p P21.npy"))?;
    if [p1.as_str(), p2.as_str(), third].iter().filter(|p| **p == "-").count() > 1 {
        return Err(FmError::usage("only one input can be read from stdin ('-')"));
    }
    // Only the eigenpairs used are read (the map first, to know how many).
    let d = if let Some(cp) = &a.c12 {
        if a.sd_type == SdType::Semican {
            return Err(FmError::usage("--type semican needs a point map (--p2p), not C12"));
        }
        let c = read_matrix(cp)?;
        let (s1, s2) = (spectrum(p1, a.k.unwrap_or(c.ncols()))?, spectrum(p2, a.k2.unwrap_or(c.nrows()))?);
        single_from_fmap(&c, cp, &s1, p1, &s2, p2, a.k, a.k2)?
    } else {
        let pp = a.p2p.as_deref().unwrap();
        let raw = read_index_vec(pp)?;
        let s1 = spectrum(p1, a.k.unwrap_or(usize::MAX))?;
        let k1 = a.k.unwrap_or(s1.k());
        let k2_read = match a.sd_type {
            SdType::Spectral => a.k2.unwrap_or(3 * k1),
            SdType::Semican => 1,
        };
        let s2 = spectrum(p2, k2_read)?;
        let p = fmcore::PointMap::from_i64(&raw, s1.n(), Some(s2.n())).map_err(|e| e.context(display_name(pp)))?;
        if k1 > s1.k() {
            return Err(FmError::input(format!("{}: -k {k1} but the spectrum stores {} eigenpairs", display_name(p1), s1.k())));
        }
        if let Some(k2) = a.k2 {
            if k2 > s2.k() && a.sd_type == SdType::Spectral {
                return Err(FmError::input(format!("{}: --k2 {k2} but the spectrum stores {} eigenpairs", display_name(p2), s2.k())));
            }
        } else if a.sd_type == SdType::Spectral && 3 * k1 > s2.k() {
            warn(TOOL, a.common.quiet, &format!("k2 = {} (S2's eigenpairs; pyFM's default 3 k1 = {} is more)", s2.k(), 3 * k1));
        }
        if a.sd_type == SdType::Semican && s2.mesh.is_none() {
            return Err(FmError::input(format!("{}: --type semican needs shape 2's mesh (a spectrum with vertices and faces)", display_name(p2))));
        }
        sd::compute_sd(&s1, &s2, Some(k1), a.k2, Some(p.as_slice()), a.sd_type)?
    };
    Outputs::with(|o| o.add_bytes(out, sd_npz(&d)?))
}

/// `--hat`: shape 2's full mass and stiffness on the shared faces.
fn hat(a: &Args) -> Result<()> {
    let (Some(p1), Some(p2)) = (&a.s1, &a.s2) else {
        return Err(FmError::usage("--hat needs two meshes: MESH1 MESH2"));
    };
    let (m1, m2) = (fmtools::read_mesh(p1)?, fmtools::read_mesh(p2)?);
    if !fmcore::collection::shape_from_operators::same_connectivity(&m1, &m2) {
        return Err(FmError::input(format!(
            "{}: its faces differ from those of {} ({} vertices, {} faces against {}, {}; --hat needs the same connectivity)",
            display_name(p2),
            display_name(p1),
            m2.n_vertices(),
            m2.n_faces(),
            m1.n_vertices(),
            m1.n_faces()
        )));
    }
    let g2 = fmcore::Geometry::new(&m2);
    let (mm, ww) = (fmcore::operators::laplacian::full_mass(&g2), fmcore::operators::laplacian::cotan_stiffness(&g2));
    let bytes = fmcore::io::formats::hat_sd_to_npz(&mm, &ww, &m1)?;
    Outputs::with(|o| o.add_bytes(a.output.as_deref(), bytes))
}

/// Operators of C12 (read from `cp`), truncated to k2 x k1 when asked; checked against the spectra.
fn single_from_fmap(c: &Mat<f64>, cp: &str, s1: &Spectrum, p1: &str, s2: &Spectrum, p2: &str, k1: Option<usize>, k2: Option<usize>) -> Result<ShapeDifference> {
    let (r, k) = c.shape();
    let k1 = k1.unwrap_or(k);
    let k2 = k2.unwrap_or(r);
    if k1 > k || k2 > r {
        return Err(FmError::input(format!("{}: the functional map is {r}x{k} but {k2}x{k1} was asked for", display_name(cp))));
    }
    if k1 > s1.k() {
        return Err(FmError::input(format!("{}: the functional map has {k1} columns but the spectrum stores {} eigenpairs", display_name(p1), s1.k())));
    }
    if k2 > s2.k() {
        return Err(FmError::input(format!("{}: the functional map has {k2} rows but the spectrum stores {} eigenpairs", display_name(p2), s2.k())));
    }
    sd::from_fmap(c.as_ref().submatrix(0, 0, k2, k1), &s1.evals, &s2.evals)
}

/// The first `max_k` eigenpairs of a spectrum (all when fewer are stored); error when empty.
fn spectrum(path: &str, max_k: usize) -> Result<Spectrum> {
    let s = read_spectrum_first(path, max_k.max(1))?;
    if s.n() == 0 || s.k() == 0 {
        return Err(FmError::input(format!("{}: the spectrum is empty ({} vertices, {} eigenpairs)", display_name(path), s.n(), s.k())));
    }
    Ok(s)
}

fn read_list(path: &str) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(path).map_err(|e| FmError::input(format!("{path}: cannot read ({e})")))?;
    let dir = Path::new(path).parent().unwrap_or(Path::new(""));
    let items: Vec<String> = text
        .lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty())
        .map(|l| if Path::new(l).is_absolute() { l.to_string() } else { dir.join(l).to_string_lossy().into_owned() })
        .collect();
    if items.is_empty() {
        return Err(FmError::input(format!("{path}: no shapes listed")));
    }
    Ok(items)
}

#[derive(serde::Serialize)]
struct Embedding {
    coords: Vec<Vec<f64>>,
    explained: Vec<f64>,
}

#[derive(serde::Serialize)]
struct EmbedJson {
    shapes: Vec<String>,
    base: usize,
    k: usize,
    area: Embedding,
    conformal: Embedding,
}

fn collection(a: &Args, list: &str, dir: &str) -> Result<()> {
    let shapes = read_list(list)?;
    let n = shapes.len();
    let b = a.base;
    if b >= n {
        return Err(FmError::usage(format!("--base {b} but {list} lists {n} shapes")));
    }
    let spectra: Vec<Spectrum> = shapes.iter().map(|p| read_spectrum(p)).collect::<Result<_>>()?;
    // The maps C_b_j (None for the base without a file).
    let mut maps: Vec<Option<(Mat<f64>, String)>> = Vec::with_capacity(n);
    for j in 0..n {
        let p: PathBuf = Path::new(dir).join(format!("C_{b}_{j}.npy"));
        let ps = p.to_string_lossy().into_owned();
        if p.exists() {
            maps.push(Some((read_matrix(&ps)?, ps)));
        } else if j == b {
            maps.push(None);
        } else {
            return Err(FmError::input(format!("{ps}: cannot read (no map from the base {b} to shape {j})")));
        }
    }
    let kmin = maps.iter().flatten().map(|(c, _)| c.ncols()).min().unwrap_or(spectra[b].k());
    let k1 = a.k.unwrap_or(kmin);
    let mut ops: Vec<ShapeDifference> = Vec::with_capacity(n);
    for (j, m) in maps.iter().enumerate() {
        let d = match m {
            Some((c, ps)) => single_from_fmap(c, ps, &spectra[b], &shapes[b], &spectra[j], &shapes[j], Some(k1), a.k2.map(|k2| k2.min(c.nrows())))?,
            None => {
                if k1 > spectra[b].k() {
                    return Err(FmError::input(format!("{}: -k {k1} but the spectrum stores {} eigenpairs", shapes[b], spectra[b].k())));
                }
                sd::from_fmap(Mat::<f64>::identity(k1, k1).as_ref(), &spectra[b].evals, &spectra[b].evals)?
            }
        };
        ops.push(d);
    }
    let area: Vec<Mat<f64>> = ops.iter().map(|d| d.area.clone()).collect();
    let conf: Vec<Mat<f64>> = ops.iter().map(|d| d.conformal.clone()).collect();
    let (pa, ea) = sd::pca(&area, a.dims)?;
    let (pc, ec) = sd::pca(&conf, a.dims)?;
    let (da, dc) = (sd::distances(&area), sd::distances(&conf));
    let stack = |v: &[Mat<f64>]| {
        let mut data = Vec::with_capacity(n * k1 * k1);
        for m in v {
            for r in 0..k1 {
                for c in 0..k1 {
                    data.push(m[(r, c)]);
                }
            }
        }
        npy_f64(&[n, k1, k1], &data)
    };
    let mut z = NpzOut::new();
    z.add("area", stack(&area));
    z.add("conformal", stack(&conf));
    z.add("pca_area", npy_mat(pa.as_ref()));
    z.add("pca_conformal", npy_mat(pc.as_ref()));
    z.add("dist_area", npy_mat(da.as_ref()));
    z.add("dist_conformal", npy_mat(dc.as_ref()));
    let rows = |m: &Mat<f64>| (0..m.nrows()).map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect()).collect();
    let json = EmbedJson {
        shapes: shapes.clone(),
        base: b,
        k: k1,
        area: Embedding { coords: rows(&pa), explained: ea },
        conformal: Embedding { coords: rows(&pc), explained: ec },
    };
    Outputs::with(|o| {
        o.add_bytes(a.output.as_deref(), z.to_bytes()?)?;
        if let Some(e) = &a.embed_out {
            o.add_json(Some(e), &json)?;
        }
        if let Some(p) = &a.plot {
            let pts: Vec<(f64, f64)> = (0..n).map(|i| (pc[(i, 0)], if pc.ncols() > 1 { pc[(i, 1)] } else { 0.0 })).collect();
            let groups: Vec<usize> = (0..n).map(|i| usize::from(i == b)).collect();
            let labels: Vec<String> = (0..n).map(|i| i.to_string()).collect();
            o.add_bytes(Some(p), fmtools::plot::scatter(&pts, &groups, &labels, "CONFORMAL SHAPE DIFFERENCES, PCA")?)?;
        }
        Ok(())
    })
}
