//! Candidate parts for clutter (course section 4.2; Cosmo, Rodolà, Masci, Torsello, Bronstein
//! 2016) and puzzles (section 4.3): each candidate is matched into the model by the 4.1 partial
//! map ([`super::partial_map`]), and it is accepted when its descriptors are explained by the
//! model's inside the found indicator, relative residual
//! `fit = ||C A - B(v)||_{2,1} / ||A||_{2,1}` at most `max_fit`, its point map is nearly an
//! isometry ([`distortion`] at most `max_distortion`), and its area is at most the model's. With
//! WKS the residual alone does not separate (FAUST part 0.32, TOSCA cat 0.31, sphere 0.34 at
//! k = 90); the distortion does (see the README). A scene with clutter is split into its connected components, each a candidate; a
//! component's basis is taken from the scene's spectrum (for a disjoint union the scene's
//! eigenfunctions live on one component each: those with at least half their mass on it,
//! renormalised, plus its constant function).
//!
//! Limitation: clutter that touches the object (one connected component) is not separated; the
//! whole component is accepted or rejected.

use super::{partial_map, PartialOptions, PartialResult};
use crate::error::{FmError, Result};
use crate::shape::Mesh;
use crate::spectral::Spectrum;
use faer::{Mat, MatRef};

/// A candidate part's verdict.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Candidate {
    pub n_vertices: usize,
    pub area: f64,
    /// Basis size used (at most the requested k).
    pub k: usize,
    /// Relative residual (see the module docs); infinite when not matched.
    pub fit: f64,
    /// The part's rank r and slope r/k (0 when not matched).
    pub r: usize,
    pub area_v: f64,
    /// Metric distortion of its point map ([`distortion`]; infinite when not matched or when
    /// the part has no mesh).
    pub distortion: f64,
    pub accepted: bool,
    /// Why the candidate was rejected (empty when accepted).
    pub reason: String,
}

/// The sub-spectrum of `s` on the vertices `verts` (a connected component of a disjoint
/// union): the constant function, then every eigenfunction with at least half its mass on
/// `verts` and a non-zero eigenvalue, restricted and renormalised, at most `kmax` columns.
/// Returns the spectrum and, per column, the column of `s` (`usize::MAX` for the constant).
pub fn sub_spectrum(s: &Spectrum, verts: &[usize], kmax: usize) -> (Spectrum, Vec<usize>) {
    let mass: Vec<f64> = verts.iter().map(|&i| s.mass[i]).collect();
    let area: f64 = mass.iter().sum();
    let lmax = s.evals.iter().fold(0.0f64, |m, &l| m.max(l.abs()));
    let mut cols = vec![usize::MAX];
    for j in 0..s.k() {
        if cols.len() >= kmax {
            break;
        }
        if s.evals[j] <= 1e-9 * lmax.max(1e-300) {
            continue;
        }
        let w: f64 = verts.iter().zip(&mass).map(|(&i, m)| m * s.evecs[(i, j)] * s.evecs[(i, j)]).sum();
        if w >= 0.5 {
            cols.push(j);
        }
    }
    let mut evecs = Mat::<f64>::zeros(verts.len(), cols.len());
    let mut evals = Vec::with_capacity(cols.len());
    for (c, &j) in cols.iter().enumerate() {
        if j == usize::MAX {
            let v = 1.0 / area.max(1e-300).sqrt();
            (0..verts.len()).for_each(|i| evecs[(i, c)] = v);
            evals.push(0.0);
        } else {
            let nrm: f64 = verts.iter().zip(&mass).map(|(&i, m)| m * s.evecs[(i, j)] * s.evecs[(i, j)]).sum::<f64>().sqrt();
            (0..verts.len()).for_each(|i| evecs[(i, c)] = s.evecs[(verts[i], j)] / nrm);
            evals.push(s.evals[j]);
        }
    }
    (Spectrum { evals, evecs, mass, mesh: None }, cols)
}

/// Metric distortion of a point map from a part into the model: 30 farthest-point samples a, b
/// of the part, `sum |d_N(a, b) - d_M(T a, T b)| / sum d_N(a, b)` with edge-graph (Dijkstra)
/// distances. Near 0 for a near-isometric part (a left-right flip too), large for a shape that
/// is not a part of the model.
pub fn distortion(part: &Mesh, model: &Mesh, p2p_21: &[usize]) -> f64 {
    use crate::geodesic::graph::{dijkstra, farthest_point_sampling, EdgeGraph};
    let (gn, gm) = (EdgeGraph::new(part), EdgeGraph::new(model));
    let (samples, _) = farthest_point_sampling(&gn, 30, 0);
    let dn: Vec<Vec<f64>> = samples.iter().map(|&a| dijkstra(&gn, a)).collect();
    let dm: Vec<Vec<f64>> = samples.iter().map(|&a| dijkstra(&gm, p2p_21[a])).collect();
    let (mut num, mut den) = (0.0, 0.0);
    for (i, &a) in samples.iter().enumerate() {
        for (j, &b) in samples.iter().enumerate().skip(i + 1) {
            let (x, y) = (dn[i][b], dm[j][p2p_21[a]]);
            if x.is_finite() {
                den += x;
                num += if y.is_finite() { (x - y).abs() } else { x };
            }
        }
    }
    if den > 0.0 {
        num / den
    } else {
        f64::INFINITY
    }
}

/// Match one candidate part into the model and judge it.
pub fn judge(
    model: &Spectrum,
    mesh_model: &Mesh,
    g: MatRef<'_, f64>,
    part: &Spectrum,
    mesh_part: Option<&Mesh>,
    f: MatRef<'_, f64>,
    opt: &PartialOptions,
    max_fit: f64,
    max_distortion: f64,
    on_iter: &mut dyn FnMut(&str),
) -> Result<(Candidate, Option<PartialResult>)> {
    let area: f64 = part.mass.iter().sum();
    let area_model: f64 = model.mass.iter().sum();
    let k = opt.k.min(part.k());
    let mut cand = Candidate { n_vertices: part.n(), area, k, fit: f64::INFINITY, r: 0, area_v: 0.0, distortion: f64::INFINITY, accepted: false, reason: String::new() };
    if area > area_model {
        cand.reason = format!("area {area:.6} larger than the model's {area_model:.6}");
        return Ok((cand, None));
    }
    let kmin = 6;
    if k < kmin {
        cand.reason = format!("only {k} eigenfunctions (at least {kmin} needed)");
        return Ok((cand, None));
    }
    let o = PartialOptions { k, ..opt.clone() };
    let res = partial_map(model, part, mesh_model, g, f, &o, on_iter)?;
    cand.fit = res.fit;
    cand.r = res.r;
    cand.area_v = res.area_v;
    if let Some(m) = mesh_part {
        cand.distortion = distortion(m, mesh_model, &res.p2p_21);
    }
    if res.fit > max_fit {
        cand.reason = format!("relative residual {:.3} above {max_fit}", res.fit);
    } else if mesh_part.is_some() && !(cand.distortion <= max_distortion) {
        cand.reason = format!("metric distortion {:.3} above {max_distortion}", cand.distortion);
    } else {
        cand.accepted = true;
    }
    Ok((cand, Some(res)))
}

/// What [`clutter_map`] computed.
#[derive(Debug, Clone)]
pub struct ClutterResult {
    /// Model -> scene map (k_scene x k): rows of the scene's eigenfunctions (the first k_scene
    /// of the scene's spectrum) on the accepted components, zero elsewhere.
    pub c12: Mat<f64>,
    /// Indicator on the model, (n_model,): the largest eta(v) over the accepted components.
    pub v: Vec<f64>,
    /// Indicator on the scene, (n_scene,): 1 on accepted components, 0 elsewhere.
    pub u: Vec<f64>,
    /// A model vertex per scene vertex, -1 outside the accepted components.
    pub p2p_21: Vec<i64>,
    /// Connected component per scene vertex.
    pub component: Vec<usize>,
    pub candidates: Vec<Candidate>,
}

/// Match a scene with clutter (shape 2) into a model (shape 1), one candidate per connected
/// component of the scene (see the module docs).
#[allow(clippy::too_many_arguments)]
pub fn clutter_map(
    model: &Spectrum,
    mesh_model: &Mesh,
    g: MatRef<'_, f64>,
    scene: &Spectrum,
    mesh_scene: &Mesh,
    f: MatRef<'_, f64>,
    opt: &PartialOptions,
    max_fit: f64,
    max_distortion: f64,
    on_iter: &mut dyn FnMut(&str),
) -> Result<ClutterResult> {
    if mesh_scene.n_vertices() != scene.n() {
        return Err(FmError::input(format!("scene: the mesh has {} vertices but the spectrum {}", mesh_scene.n_vertices(), scene.n())));
    }
    if f.nrows() != scene.n() || g.nrows() != model.n() {
        return Err(FmError::input(format!("descriptors have {} and {} rows but the shapes have {} and {} vertices", g.nrows(), f.nrows(), model.n(), scene.n())));
    }
    if mesh_scene.faces.is_empty() {
        return Err(FmError::input("scene: the mesh has no faces"));
    }
    let (label, nc) = crate::shape::topology::components(mesh_scene);
    let (n1, n2) = (model.n(), scene.n());
    let k = opt.k;
    let mut c12 = Mat::<f64>::zeros(scene.k(), k);
    let mut v = vec![0.0; n1];
    let mut u = vec![0.0; n2];
    let mut p2p = vec![-1i64; n2];
    let mut candidates = Vec::new();
    for c in 0..nc {
        let verts: Vec<usize> = (0..n2).filter(|&i| label[i] == c).collect();
        let (sub, cols) = sub_spectrum(scene, &verts, k);
        // Descriptor columns renormalised to unit M-norm on the component (fm-descriptors
        // normalised them over the whole scene, which leaves a per-column factor that depends
        // on the clutter; a WKS column becomes the component's own, up to that factor).
        let mut fc = Mat::from_fn(verts.len(), f.ncols(), |i, j| f[(verts[i], j)]);
        for j in 0..fc.ncols() {
            let nrm = (0..verts.len()).map(|i| sub.mass[i] * fc[(i, j)] * fc[(i, j)]).sum::<f64>().sqrt();
            if nrm > 0.0 {
                (0..verts.len()).for_each(|i| fc[(i, j)] /= nrm);
            }
        }
        on_iter(&format!("component {} of {nc}: {} vertices, {} eigenfunctions", c + 1, verts.len(), sub.k()));
        let sub_mesh = mesh_scene.submesh(&verts);
        let (cand, res) = judge(model, mesh_model, g, &sub, Some(&sub_mesh), fc.as_ref(), opt, max_fit, max_distortion, on_iter)?;
        if let (true, Some(res)) = (cand.accepted, res) {
            for (i, &x) in verts.iter().enumerate() {
                u[x] = 1.0;
                p2p[x] = res.p2p_21[i] as i64;
            }
            for (a, b) in v.iter_mut().zip(&res.v) {
                *a = f64::max(*a, *b);
            }
            // res.c is (k_c x k_c), part -> model; C12 rows = scene columns.
            for (jc, &js) in cols.iter().enumerate().take(res.c.ncols()) {
                if js != usize::MAX && js < c12.nrows() {
                    for i in 0..res.c.nrows().min(k) {
                        c12[(js, i)] = res.c[(i, jc)];
                    }
                }
            }
        }
        candidates.push(cand);
    }
    Ok(ClutterResult { c12, v, u, p2p_21: p2p, component: label, candidates })
}
