//! Continuous maps by vector field flows (course section 7.6; Corman, Ovsjanikov, Chambolle 2015,
//! "Continuous matching via vector field flow", Algorithm 4).
//!
//! **Which side the flow composes on.** A point map T: shape 2 -> shape 1 (`p2p_21`) has the
//! functional map `C_T = Phi2^T M2 Pi_T Phi1` (k2 x k1), the pull-back `f -> f o T`. Let `phi` be
//! the time-1 flow of a tangent field V on **shape 1**; its pull-back `f -> f o phi` is
//! `exp(D_V)` (k1 x k1, [`crate::operators::vector_field`]). The deformed map `phi o T0` (move each
//! image point `T0(y)` along the flow) pulls back as `f -> (f o phi) o T0`, so
//!
//! `C_{phi o T0} = C_T0 exp(D_V)`: the flow acts on the right, in shape 1's basis.
//!
//! **The energy.** With fields `V = sum_i a_i V_i` from a basis of B fields on shape 1
//! (`grad phi_1, n x grad phi_1, grad phi_2, ...`, [`crate::operators::vector_field::design_basis`])
//! and `A(a) = sum_i a_i D_i` (`D_i = D_{V_i}`, linear in V),
//!
//! `E(a) = || C_T0 exp(A(a)) - C12 ||_F^2`.
//!
//! **The gradient.** With `R = C_T0 exp(A) - C12` and L the Frechet derivative of expm,
//! `dE = 2 <R, C_T0 L(A, dA)> = 2 <C_T0^T R, L(A, dA)>`. Since
//! `L(A, E) = int_0^1 e^{sA} E e^{(1-s)A} ds`, `<F, L(A, E)> = <L(A^T, F), E>`, so one Frechet
//! derivative gives the whole gradient: `G = L(A^T, C_T0^T R)`, `dE/da_i = 2 <G, D_i>_F`
//! ([`energy_and_gradient`]; L via the block identity `exp([[X, F], [0, X]]) = [[e^X, L(X, F)],
//! [0, e^X]]`, [`crate::operators::vector_field::expm_frechet`]). Cost per evaluation: one k1 x k1
//! and one 2k1 x 2k1 expm, plus O(B k1^2).
//!
//! **Minimisation.** L-BFGS (memory 10, Armijo backtracking) from `a = 0` over coordinates in
//! which every `D_i` has unit Frobenius norm (the gradients of higher eigenfunctions are
//! longer); the coefficients are returned for the fields as given. With `C12 = C_T0` the gradient
//! at 0 vanishes and `a = 0` exactly.
//!
//! **The map.** Each image point `T0(y)` (a vertex of shape 1) is advected along V for time 1
//! ([`crate::operators::advection`]): for every vertex y of shape 2, a face and barycentric
//! coordinates on shape 1, and the nearest corner as the new `p2p_21`.
//!
//! **Refinement ([`Refine::Precise`], the default).** The flow is a diffeomorphism of shape 1, so
//! `phi o T0` keeps every jump of T0, and a vertex map from nearest neighbours in the spectral
//! embedding (fm-p2p) jumps at the scale of the mesh: adjacent vertices of shape 2 land one or
//! two rings apart, or on the same vertex. At ZoomOut's fixed point (`C12 ~ C_T0`) the flow has
//! nothing left to move (measured on FAUST_r: |a| ~ 1e-4, 0 to 18 vertices changed), so the map
//! is exactly as continuous as T0. The refinement replaces each advected point by the precise
//! point of [`precise_points`] around its nearest vertex w (the point of a face around w whose
//! embedding `sum_c b_c (Phi1 C12^T)[v_c]` is nearest to `Phi2[y]`; it can only lower the
//! embedding residual of w), then rounds it to the nearest corner. (Starting the advection at
//! the precise points instead, with the fit on their functional map, does worse: C12 of ZoomOut
//! is the functional map of the vertex map, so the fit pulls the points back towards its jitter.)

use crate::numerics::lbfgs;
use crate::error::{FmError, Result};
use crate::operators::advection::{Advector, SurfacePoint};
use crate::operators::vector_field::{self as vf, FaceField, ReducedBasis};
use crate::shape::geometry::Geometry;
use crate::shape::mesh::{norm, sub, Mesh};
use faer::{Mat, MatRef};

/// `<X, Y>_F`.
fn frob_dot(x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..x.ncols() {
        s += x.col(j).iter().zip(y.col(j).iter()).map(|(a, b)| a * b).sum::<f64>();
    }
    s
}

/// `sum_i a_i D_i`.
fn combine(ops: &[Mat<f64>], a: &[f64]) -> Mat<f64> {
    let k = ops[0].nrows();
    let mut m = Mat::<f64>::zeros(k, k);
    for (d, &w) in ops.iter().zip(a) {
        if w != 0.0 {
            m += faer::Scale(w) * d;
        }
    }
    m
}

fn check_problem(c_t0: MatRef<'_, f64>, c12: MatRef<'_, f64>, ops: &[Mat<f64>]) -> Result<()> {
    if c_t0.shape() != c12.shape() {
        return Err(FmError::input(format!(
            "the initial map's functional map is {} x {} but C12 is {} x {}",
            c_t0.nrows(),
            c_t0.ncols(),
            c12.nrows(),
            c12.ncols()
        )));
    }
    let k1 = c12.ncols();
    if ops.is_empty() {
        return Err(FmError::input("no basis fields"));
    }
    if let Some(d) = ops.iter().find(|d| d.nrows() != k1 || d.ncols() != k1) {
        return Err(FmError::input(format!("a field operator is {} x {} but C12 has {k1} columns", d.nrows(), d.ncols())));
    }
    Ok(())
}

/// `E(a)` and its gradient (module docs): `c_t0`, `c12` (k2 x k1), `ops` B operators (k1 x k1).
pub fn energy_and_gradient(c_t0: MatRef<'_, f64>, c12: MatRef<'_, f64>, ops: &[Mat<f64>], a: &[f64]) -> Result<(f64, Vec<f64>)> {
    check_problem(c_t0, c12, ops)?;
    if a.len() != ops.len() {
        return Err(FmError::input(format!("{} coefficients for {} fields", a.len(), ops.len())));
    }
    let amat = combine(ops, a);
    let e = vf::expm(amat.as_ref())?;
    let r = c_t0 * &e - c12;
    let energy = frob_dot(r.as_ref(), r.as_ref());
    let f = c_t0.transpose() * &r;
    let g = vf::expm_frechet(amat.transpose(), f.as_ref())?;
    let grad = ops.iter().map(|d| 2.0 * frob_dot(g.as_ref(), d.as_ref())).collect();
    Ok((energy, grad))
}

/// Options of [`fit_flow`].
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// Most L-BFGS iterations.
    pub max_iters: usize,
    /// Stop when `|grad| <= grad_tol * max(1, |grad at 0|)` or the energy falls below
    /// `grad_tol^2 ||C12||_F^2`.
    pub grad_tol: f64,
    /// L-BFGS memory.
    pub memory: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions { max_iters: 200, grad_tol: 1e-8, memory: 10 }
    }
}

/// The result of [`fit_flow`].
#[derive(Debug, Clone)]
pub struct FlowFit {
    /// Coefficients of the basis fields (B,).
    pub a: Vec<f64>,
    /// `E(0) = ||C_T0 - C12||_F^2` and `E(a)`.
    pub energy_init: f64,
    pub energy: f64,
    pub iters: usize,
    /// Energy evaluations (line-search trials included).
    pub evals: usize,
    pub converged: bool,
}

/// Minimise `E(a)` (module docs) by L-BFGS from `a = 0`.
pub fn fit_flow(c_t0: MatRef<'_, f64>, c12: MatRef<'_, f64>, ops: &[Mat<f64>], opts: &FitOptions) -> Result<FlowFit> {
    check_problem(c_t0, c12, ops)?;
    let b = ops.len();
    // Unit-norm coordinates: a_i = y_i / |D_i| (zero operators stay at 0).
    let norms: Vec<f64> = ops.iter().map(|d| d.norm_l2()).collect();
    let unit: Vec<Mat<f64>> = ops.iter().zip(&norms).map(|(d, &n)| if n > 0.0 { faer::Scale(1.0 / n) * d } else { d.clone() }).collect();
    // Errors at 0 are the caller's (bad shapes); at a trial point (expm overflow) they reject
    // the step.
    energy_and_gradient(c_t0, c12, &unit, &vec![0.0; b])?;
    let etol = opts.grad_tol * opts.grad_tol * frob_dot(c12, c12);
    let fg = |y: &[f64], g: &mut [f64]| match energy_and_gradient(c_t0, c12, &unit, y) {
        Ok((e, gr)) => {
            g.copy_from_slice(&gr);
            e
        }
        Err(_) => f64::INFINITY,
    };
    let lopts = lbfgs::Options { max_iter: opts.max_iters, memory: opts.memory };
    let r = lbfgs::minimize(fg, vec![0.0; b], lopts, |st| {
        lbfgs::norm(st.g) <= opts.grad_tol * st.g0_norm.max(1.0) || st.f <= etol || st.decrease <= 1e-15 * st.f0
    });
    let (y, e0, e, iters, evals, converged) = (r.x, r.f0, r.f, r.n_iter, r.n_eval, r.converged);
    let a = y.iter().zip(&norms).map(|(v, &n)| if n > 0.0 { v / n } else { 0.0 }).collect();
    Ok(FlowFit { a, energy_init: e0, energy: e, iters, evals, converged })
}

/// `sum_i a_i V_i`.
pub fn combine_fields(basis: &[FaceField], a: &[f64]) -> FaceField {
    let m = basis.first().map_or(0, |f| f.len());
    let mut v = vec![[0.0; 3]; m];
    for (bi, &c) in basis.iter().zip(a) {
        for (x, y) in v.iter_mut().zip(bi) {
            for d in 0..3 {
                x[d] += c * y[d];
            }
        }
    }
    v
}

/// What [`flow_map`] does with the advected points before rounding them to vertices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refine {
    /// Nothing: the output vertex is the corner nearest to the advected point (Algorithm 4).
    None,
    /// Replace each point by the precise point of [`precise_points`] around its nearest vertex:
    /// the point of a face around it whose spectral embedding is nearest to y's.
    Precise,
}

/// Options of [`flow_map`].
#[derive(Debug, Clone)]
pub struct FlowOptions {
    /// Number B of basis fields (uses eigenfunctions 1..ceil(B/2) of shape 1).
    pub basis: usize,
    /// RK4 steps of the advection over t in [0, 1].
    pub steps: usize,
    pub refine: Refine,
    pub fit: FitOptions,
}

impl Default for FlowOptions {
    fn default() -> Self {
        FlowOptions { basis: 30, steps: 20, refine: Refine::Precise, fit: FitOptions::default() }
    }
}

/// `min ||sum_c b_c p_c - x||` over the simplex `b >= 0, sum b = 1` (rows `p` of dimension d):
/// the unconstrained minimiser in the plane of the three points if it lies inside, else the best
/// of the three clamped edge projections (the objective is convex, so a minimiser outside the
/// triangle puts the constrained one on its boundary). Returns (b, squared distance).
fn simplex_project(p: [&[f64]; 3], x: &[f64]) -> ([f64; 3], f64) {
    let d = x.len();
    let dist2 = |b: [f64; 3]| -> f64 { (0..d).map(|i| (b[0] * p[0][i] + b[1] * p[1][i] + b[2] * p[2][i] - x[i]).powi(2)).sum() };
    // b = (1 - s - t, s, t): A = [p1 - p0, p2 - p0], r = x - p0.
    let (mut g11, mut g12, mut g22, mut h1, mut h2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..d {
        let (a1, a2, r) = (p[1][i] - p[0][i], p[2][i] - p[0][i], x[i] - p[0][i]);
        g11 += a1 * a1;
        g12 += a1 * a2;
        g22 += a2 * a2;
        h1 += a1 * r;
        h2 += a2 * r;
    }
    let det = g11 * g22 - g12 * g12;
    if det > 1e-14 * (g11 * g22).max(f64::MIN_POSITIVE) {
        let s = (g22 * h1 - g12 * h2) / det;
        let t = (g11 * h2 - g12 * h1) / det;
        if s >= 0.0 && t >= 0.0 && s + t <= 1.0 {
            let b = [1.0 - s - t, s, t];
            return (b, dist2(b));
        }
    }
    let mut best = ([1.0, 0.0, 0.0], f64::INFINITY);
    for (i, j) in [(0, 1), (1, 2), (2, 0)] {
        let (mut dd, mut dr) = (0.0, 0.0);
        for c in 0..d {
            let e = p[j][c] - p[i][c];
            dd += e * e;
            dr += e * (x[c] - p[i][c]);
        }
        let s = if dd > 0.0 { (dr / dd).clamp(0.0, 1.0) } else { 0.0 };
        let mut b = [0.0; 3];
        b[i] = 1.0 - s;
        b[j] += s;
        let e2 = dist2(b);
        if e2 < best.1 {
            best = (b, e2);
        }
    }
    best
}

/// The precise image points of a vertex map (the continuous counterpart of fm-p2p's nearest
/// neighbour): with `e1 = Phi1[:, :k1] C12^T` (n1 x k2) and `e2 = Phi2[:, :k2]` (n2 x k2), for
/// each vertex y of shape 2 the point `sum_c b_c v_c` of a face around `t0[y]` whose embedding
/// `sum_c b_c e1[v_c]` is nearest to `e2[y]` (barycentric projection onto each face, the nearest
/// face wins, ties to the first face in mesh order). Since `t0[y]` itself is a candidate (b = a
/// corner), the embedding residual never exceeds the vertex map's. O(n2 deg k2).
pub fn precise_points(mesh1: &Mesh, e1: MatRef<'_, f64>, e2: MatRef<'_, f64>, t0: &[usize]) -> Result<Vec<SurfacePoint>> {
    let (n1, n2) = (mesh1.n_vertices(), e2.nrows());
    if e1.nrows() != n1 || e1.ncols() != e2.ncols() || t0.len() != n2 {
        return Err(FmError::input(format!(
            "embeddings {} x {} and {} x {} for meshes of {n1} and {} vertices",
            e1.nrows(),
            e1.ncols(),
            e2.nrows(),
            e2.ncols(),
            t0.len()
        )));
    }
    if let Some(&bad) = t0.iter().find(|&&v| v >= n1) {
        return Err(FmError::input(format!("point map entry {bad} out of range for shape 1 with {n1} vertices")));
    }
    let mut vf = vec![Vec::new(); n1];
    for (t, f) in mesh1.faces.iter().enumerate() {
        for &v in f {
            vf[v].push(t);
        }
    }
    let row = |m: MatRef<'_, f64>, i: usize| -> Vec<f64> { (0..m.ncols()).map(|j| m[(i, j)]).collect() };
    let rows1: Vec<Vec<f64>> = (0..n1).map(|i| row(e1, i)).collect();
    use rayon::prelude::*;
    (0..n2)
        .into_par_iter()
        .map(|y| {
            let v = t0[y];
            let x = row(e2, y);
            let mut best: Option<(f64, SurfacePoint)> = None;
            for &t in &vf[v] {
                let f = mesh1.faces[t];
                let (b, e) = simplex_project([&rows1[f[0]], &rows1[f[1]], &rows1[f[2]]], &x);
                if best.as_ref().is_none_or(|(be, _)| e < *be) {
                    best = Some((e, SurfacePoint { face: t, bary: b }));
                }
            }
            best.map(|(_, p)| p).ok_or_else(|| FmError::input(format!("vertex {v} of shape 1 is on no face")))
        })
        .collect()
}

/// The result of [`flow_map`].
pub struct FlowMap {
    pub fit: FlowFit,
    /// For each vertex of shape 2, the advected point `phi(T0(y))` (before [`Refine`]).
    pub advected: Vec<SurfacePoint>,
    /// The field V on shape 1 (m1 x 3).
    pub field: FaceField,
    /// For each vertex of shape 2, its image on shape 1 (refined).
    pub points: Vec<SurfacePoint>,
    /// Their positions (n2 x 3).
    pub positions: Vec<[f64; 3]>,
    /// The nearest vertex of shape 1 to each image (the new p2p_21).
    pub p2p_21: Vec<usize>,
    /// `||C_T - C12||_F^2` of the output vertex map T (what the advection realised of the fitted
    /// `E(a)`; the rest is lost to the spectral truncation of `exp(D_V)` and to rounding to
    /// vertices).
    pub energy_realised: f64,
    /// Seconds spent fitting and advecting.
    pub fit_seconds: f64,
    pub advect_seconds: f64,
}

/// Algorithm 4 (module docs). `mesh1` with its basis `phi1` (n1 x K1, M1-orthonormal, phi_0 the
/// constant first; K1 >= max(k1, 1 + ceil(B/2))), `phi2` (n2 x k2) and `mass2` of shape 2,
/// `c12` (k2 x k1), the initial map `t0` = p2p_21 (n2,).
pub fn flow_map(
    mesh1: &Mesh,
    phi1: MatRef<'_, f64>,
    phi2: MatRef<'_, f64>,
    mass2: &[f64],
    c12: MatRef<'_, f64>,
    t0: &[usize],
    opts: &FlowOptions,
) -> Result<FlowMap> {
    let (k2, k1) = c12.shape();
    if k1 > phi1.ncols() || k2 > phi2.ncols() {
        return Err(FmError::input(format!(
            "C12 is {k2} x {k1} but the bases have {} and {} functions",
            phi1.ncols(),
            phi2.ncols()
        )));
    }
    if opts.basis == 0 {
        return Err(FmError::usage("basis must be at least 1"));
    }
    let t_start = std::time::Instant::now();
    let geo = Geometry::new(mesh1);
    let c_t0 = super::convert::p2p_to_fmap(t0, phi1.subcols(0, k1), phi2.subcols(0, k2), mass2)?;
    let basis = vf::design_basis(&geo, phi1, opts.basis)?;
    let rb = ReducedBasis::new(&geo, phi1.subcols(0, k1))?;
    let ops: Vec<Mat<f64>> = basis.iter().map(|v| rb.operator(v)).collect::<Result<_>>()?;
    let fit = fit_flow(c_t0.as_ref(), c12, &ops, &opts.fit)?;
    let field = combine_fields(&basis, &fit.a);
    let fit_seconds = t_start.elapsed().as_secs_f64();
    let t_adv = std::time::Instant::now();
    let adv = Advector::new(&geo, &field)?;
    let advected = adv.advect_vertices(t0, 1.0, opts.steps)?;
    let points = match opts.refine {
        Refine::None => advected.clone(),
        Refine::Precise => {
            let near: Vec<usize> = advected.iter().map(|p| adv.nearest_vertex(p)).collect();
            let (e1, e2) = super::convert::embeddings(c12, phi1, phi2, false)?;
            precise_points(mesh1, e1.as_ref(), e2.as_ref(), &near)?
        }
    };
    let positions = points.iter().map(|p| adv.position(p)).collect();
    let p2p_21: Vec<usize> = points.iter().map(|p| adv.nearest_vertex(p)).collect();
    let advect_seconds = t_adv.elapsed().as_secs_f64();
    let c_t = super::convert::p2p_to_fmap(&p2p_21, phi1.subcols(0, k1), phi2.subcols(0, k2), mass2)?;
    let r = &c_t - c12;
    let energy_realised = frob_dot(r.as_ref(), r.as_ref());
    Ok(FlowMap { fit, advected, field, points, positions, p2p_21, energy_realised, fit_seconds, advect_seconds })
}

/// Edge stretch of a map from shape 2 (`mesh2`) given by image positions (n2 x 3): over the
/// edges (u, v) of shape 2, `|T(u) - T(v)| / |u - v|`; returns (mean, 95th percentile). A
/// continuous map keeps it bounded; a map that tears has a heavy tail.
pub fn edge_stretch(mesh2: &Mesh, images: &[[f64; 3]]) -> Result<(f64, f64)> {
    if images.len() != mesh2.n_vertices() {
        return Err(FmError::input(format!("{} images for {} vertices", images.len(), mesh2.n_vertices())));
    }
    let mut edges: Vec<(usize, usize)> = mesh2.faces.iter().flat_map(|f| (0..3).map(move |i| (f[i].min(f[(i + 1) % 3]), f[i].max(f[(i + 1) % 3])))).collect();
    edges.sort_unstable();
    edges.dedup();
    let mut r: Vec<f64> = edges
        .iter()
        .filter_map(|&(u, v)| {
            let l = norm(sub(mesh2.vertices[u], mesh2.vertices[v]));
            (l > 0.0).then(|| norm(sub(images[u], images[v])) / l)
        })
        .collect();
    if r.is_empty() {
        return Err(FmError::input("shape 2 has no edge of positive length"));
    }
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    r.sort_by(f64::total_cmp);
    let p95 = r[((r.len() - 1) as f64 * 0.95).round() as usize];
    Ok((mean, p95))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::laplacian::{laplacian, MassKind};
    use crate::shape::mesh::dot;
    use crate::shape::primitives::icosphere;
    use crate::spectral::eigs::{laplacian_eigs, EigsOptions};

    fn test_ops(k: usize, b: usize) -> Vec<Mat<f64>> {
        (0..b).map(|i| Mat::from_fn(k, k, |p, q| ((p * 5 + q * 3) as f64 * (0.37 + 0.23 * i as f64) + i as f64).sin() * 0.3)).collect()
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let (k2, k1, b) = (7, 6, 5);
        let ops = test_ops(k1, b);
        let c0 = Mat::from_fn(k2, k1, |i, j| ((i * 3 + j) as f64 * 0.71).cos());
        let c12 = Mat::from_fn(k2, k1, |i, j| ((i + 2 * j) as f64 * 0.53).sin());
        let a: Vec<f64> = (0..b).map(|i| 0.4 * (i as f64 * 1.3).cos()).collect();
        let (_, g) = energy_and_gradient(c0.as_ref(), c12.as_ref(), &ops, &a).unwrap();
        let h = 1e-6;
        let mut num = 0.0;
        let mut den = 0.0;
        for i in 0..b {
            let (mut ap, mut am) = (a.clone(), a.clone());
            ap[i] += h;
            am[i] -= h;
            let ep = energy_and_gradient(c0.as_ref(), c12.as_ref(), &ops, &ap).unwrap().0;
            let em = energy_and_gradient(c0.as_ref(), c12.as_ref(), &ops, &am).unwrap().0;
            let fd = (ep - em) / (2.0 * h);
            num += (fd - g[i]).powi(2);
            den += g[i] * g[i];
        }
        let rel = (num / den).sqrt();
        eprintln!("gradient vs central differences: relative error {rel:.2e}");
        assert!(rel < 1e-6, "{rel}");
        // The Frechet derivative itself, against central differences of expm.
        let am = combine(&ops, &a);
        let e = &ops[1];
        let l = vf::expm_frechet(am.as_ref(), e.as_ref()).unwrap();
        let plus = vf::expm((&am + faer::Scale(h) * e).as_ref()).unwrap();
        let minus = vf::expm((&am - faer::Scale(h) * e).as_ref()).unwrap();
        let fd = faer::Scale(0.5 / h) * (&plus - &minus);
        let rel = (&l - &fd).norm_l2() / l.norm_l2();
        assert!(rel < 1e-6, "{rel}");
    }

    #[test]
    fn fit_recovers_a_planted_flow_and_zero_when_already_there() {
        let (k, b) = (6, 4);
        let ops = test_ops(k, b);
        let c0 = Mat::<f64>::identity(k, k);
        let truth = [0.3, -0.2, 0.1, 0.25];
        let c12 = vf::expm(combine(&ops, &truth).as_ref()).unwrap();
        let fit = fit_flow(c0.as_ref(), c12.as_ref(), &ops, &FitOptions::default()).unwrap();
        eprintln!("planted: {:?} in {} iterations, energy {:.2e} -> {:.2e}", fit.a, fit.iters, fit.energy_init, fit.energy);
        assert!(fit.energy < 1e-12 * fit.energy_init, "{fit:?}");
        let err = fit.a.iter().zip(truth).map(|(a, t)| (a - t).abs()).fold(0.0, f64::max);
        assert!(err < 1e-5, "{err}");
        let fit = fit_flow(c12.as_ref(), c12.as_ref(), &ops, &FitOptions::default()).unwrap();
        assert!(fit.a.iter().all(|&x| x == 0.0) && fit.iters == 0, "{fit:?}");
    }

    #[test]
    fn precise_points_recover_points_inside_faces() {
        // Embedding = the plane coordinates of a flat grid: the precise point of a query is the
        // query itself whenever it lies in a face around its nearest vertex (exact truth), and the
        // nearest point of that one-ring otherwise.
        let m = crate::shape::primitives::grid(8, 8);
        let e1 = Mat::from_fn(m.n_vertices(), 2, |i, j| m.vertices[i][j]);
        let q: Vec<[f64; 2]> = (0..40).map(|i| [0.05 + 0.9 * ((i as f64 * 0.618) % 1.0), 0.05 + 0.9 * ((i as f64 * 0.377) % 1.0)]).collect();
        let e2 = Mat::from_fn(q.len(), 2, |i, j| q[i][j]);
        let near: Vec<usize> = q
            .iter()
            .map(|x| (0..m.n_vertices()).min_by(|&a, &b| {
                let d = |v: usize| (m.vertices[v][0] - x[0]).powi(2) + (m.vertices[v][1] - x[1]).powi(2);
                d(a).total_cmp(&d(b))
            }).unwrap())
            .collect();
        let pts = precise_points(&m, e1.as_ref(), e2.as_ref(), &near).unwrap();
        for (p, x) in pts.iter().zip(&q) {
            let f = m.faces[p.face];
            let y = [0, 1].map(|d| (0..3).map(|c| p.bary[c] * m.vertices[f[c]][d]).sum::<f64>());
            assert!(p.bary.iter().all(|&b| b >= 0.0) && (p.bary.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert!((y[0] - x[0]).abs() < 1e-12 && (y[1] - x[1]).abs() < 1e-12, "{x:?} -> {y:?}");
        }
        // Out-of-range vertices are an input error.
        assert!(precise_points(&m, e1.as_ref(), e2.as_ref(), &vec![m.n_vertices(); q.len()]).is_err());
    }

    #[test]
    fn rotation_of_the_sphere_is_recovered() {
        let m = icosphere(4);
        let lap = laplacian(&m, MassKind::Barycentric).unwrap();
        let e = laplacian_eigs(&lap, &EigsOptions::new(16), &mut |_| {}).unwrap();
        let mass = lap.mass.lumped();
        let n = m.n_vertices();
        let angle = std::f64::consts::PI / 6.0;
        let (c, s) = (angle.cos(), angle.sin());
        let rotated: Vec<[f64; 3]> = m.vertices.iter().map(|p| [c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]]).collect();
        let near = crate::knn::kdtree::nearest_kdtree3(&m.vertices, &rotated);
        let phi = e.evecs.as_ref();
        let c12 = super::super::convert::p2p_to_fmap(&near, phi, phi, &mass).unwrap();
        let id: Vec<usize> = (0..n).collect();
        let out = flow_map(&m, phi, phi, &mass, c12.as_ref(), &id, &FlowOptions::default()).unwrap();
        let mean_err = rotated.iter().zip(&out.positions).map(|(a, b)| norm(sub(*a, *b))).sum::<f64>() / n as f64;
        let sqrt_area = Geometry::new(&m).total_area().sqrt();
        // The field is the rotation e_z x x, scaled by the angle.
        let geo = Geometry::new(&m);
        let rot = vf::rotation_field(&geo, [0.0, 0.0, 1.0]).unwrap();
        let areas = geo.face_areas();
        let (mut vr, mut vv, mut rr) = (0.0, 0.0, 0.0);
        for ((v, r), a) in out.field.iter().zip(&rot).zip(areas) {
            vr += a * dot(*v, *r);
            vv += a * dot(*v, *v);
            rr += a * dot(*r, *r);
        }
        let cosine = vr / (vv * rr).sqrt();
        let speed = vr / rr;
        eprintln!(
            "sphere 30 degrees: energy {:.3e} -> {:.3e} in {} iterations, mean error {:.2e} = {:.2e} sqrt(area), cosine {cosine:.4}, angle {speed:.4} (want {angle:.4})",
            out.fit.energy_init,
            out.fit.energy,
            out.fit.iters,
            mean_err,
            mean_err / sqrt_area
        );
        assert!(mean_err < 0.01 * sqrt_area, "{mean_err}");
        assert!(cosine > 0.95, "{cosine}");
        // The vertex map: most vertices go to the nearest vertex of the rotated point.
        let agree = out.p2p_21.iter().zip(&near).filter(|(a, b)| a == b).count();
        assert!(agree as f64 > 0.9 * n as f64, "{agree} / {n}");
        let (st, _) = edge_stretch(&m, &out.positions).unwrap();
        assert!((st - 1.0).abs() < 0.05, "{st}");
    }
}
