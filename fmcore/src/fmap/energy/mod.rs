//! The terms of the functional map energy (course section 2.4; pyFM 1.3.1's `fit`), behind one
//! trait. Every term is a quadratic in C (k2 x k1):
//!
//! `E_t(C) = 1/2 <C, H_t C> - <R_t, C> + c_t`, gradient `G_t(C) = H_t C - R_t`,
//!
//! with `H_t C = C Q1 + Q2 C + mask o C - cross(C)`, `cross(C) = sum_i (Y_i^T C X_i + Y_i C X_i^T)`
//! (a [`Form`]). The solver ([`crate::fmap::solve`]) minimises `sum_t mu_t E_t` with
//! `mu_t = w_t / (sum of w) / tau_t`, `tau_t` pyFM's `canonical_taus` normaliser of the term.
//!
//! | term | file | `E_t(C)` |
//! |---|---|---|
//! | descriptor preservation | [`descriptor`] | `1/2 ||C A - B||^2`, `A = Phi1^T M1 D1`, `B = Phi2^T M2 D2` |
//! | Laplacian commutativity (mask) | [`laplacian_mask`] | `1/2 sum_ij mask_ij C_ij^2` |
//! | descriptor commutativity | [`commutativity`] | `1/2 sum_i ||C X_i - Y_i C||^2`, X, Y multiplication operators |
//! | orientation | [`orientation`] | the same with the orientation operators (Ren et al. 2018) |
//! | landmarks | [`landmarks`] | `1/2 ||C Phi1[l1]^T - Phi2[l2]^T||^2`: delta functions preserved |
//!
//! A new term is one file here implementing [`EnergyTerm`] and one line in [`build_terms`].
//! The shared inputs (descriptor coefficients, the recombined descriptor pairs) are computed
//! once, on request, by [`Inputs`].

pub mod commutativity;
pub mod descriptor;
pub mod landmarks;
pub mod laplacian_mask;
pub mod orientation;

use crate::error::{FmError, Result};
use crate::numerics::threads::par;
use crate::shape::mesh::Mesh;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par, Side};
use std::sync::OnceLock;

/// One term of the energy.
pub trait EnergyTerm: Send + Sync {
    /// Short name, as in fm-solve's report (`descr`, `lap`, `dcomm`, `orient`, `landmarks`).
    fn name(&self) -> &'static str;
    /// pyFM's normaliser `tau_t` (1 when the term has no natural scale).
    fn tau(&self) -> f64;
    /// The term as a quadratic form.
    fn form(&self) -> &Form;
    /// `E_t(C)` evaluated directly from its definition (not through the form).
    fn value(&self, c: MatRef<'_, f64>) -> f64;
    /// `G_t(C)`, (k2 x k1).
    fn gradient(&self, c: MatRef<'_, f64>) -> Mat<f64> {
        self.form().gradient(c)
    }
    /// Diagonal of the Hessian in the basis `E_ij = U2[:, i] U1[:, j]^T` (orthonormal U1 (k1 x k1),
    /// U2 (k2 x k2)); the identity bases give the plain diagonal.
    fn hessian_diagonal(&self, u1: MatRef<'_, f64>, u2: MatRef<'_, f64>) -> Mat<f64> {
        self.form().hessian_diagonal(u1, u2)
    }
    /// Number of operator pairs (the recombination rank), 0 for terms without operators.
    fn rank(&self) -> usize {
        self.form().pairs.as_ref().map_or(0, |p| p.x.len())
    }
}

/// Operator pairs `(X_i (k1 x k1), Y_i (k2 x k2))` of a commutativity term; `symmetric` when
/// every X_i, Y_i is symmetric (the cross term is then `2 Y C X`).
#[derive(Debug, Clone)]
pub struct OperatorPairs {
    pub x: Vec<Mat<f64>>,
    pub y: Vec<Mat<f64>>,
    pub symmetric: bool,
}

/// The pieces of a quadratic term (module docs); absent pieces are zero.
#[derive(Debug, Clone)]
pub struct Form {
    pub k1: usize,
    pub k2: usize,
    pub q1: Option<Mat<f64>>,
    pub q2: Option<Mat<f64>>,
    pub mask: Option<Mat<f64>>,
    pub r: Option<Mat<f64>>,
    pub c0: f64,
    pub pairs: Option<OperatorPairs>,
}

pub(crate) fn mm(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut c = Mat::<f64>::zeros(a.nrows(), b.ncols());
    matmul(c.as_mut(), Accum::Replace, a, b, 1.0, par_for(a.nrows(), a.ncols(), b.ncols()));
    c
}

/// Parallelism for an (m x k) (k x n) product: sequential below ~2M multiply-adds, where waking
/// the other threads costs more than it saves (the k x k products of the solver).
pub(crate) fn par_for(m: usize, k: usize, n: usize) -> Par {
    if m.saturating_mul(k).saturating_mul(n) < 1 << 21 {
        Par::Seq
    } else {
        par()
    }
}

pub(crate) fn fro2(a: MatRef<'_, f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            s += a[(i, j)] * a[(i, j)];
        }
    }
    s
}

pub(crate) fn trace(a: &Mat<f64>) -> f64 {
    (0..a.nrows().min(a.ncols())).map(|i| a[(i, i)]).sum()
}

impl Form {
    /// An all-zero form on (k2 x k1) maps.
    pub fn zero(k1: usize, k2: usize) -> Form {
        Form { k1, k2, q1: None, q2: None, mask: None, r: None, c0: 0.0, pairs: None }
    }

    /// A commutativity form `1/2 sum_i ||C X_i - Y_i C||^2`: Q1 = sum X X^T, Q2 = sum Y^T Y.
    pub fn commutativity(k1: usize, k2: usize, pairs: OperatorPairs) -> Form {
        let mut q1 = Mat::<f64>::zeros(k1, k1);
        let mut q2 = Mat::<f64>::zeros(k2, k2);
        for (x, y) in pairs.x.iter().zip(&pairs.y) {
            matmul(q1.as_mut(), Accum::Add, x.as_ref(), x.transpose(), 1.0, par_for(k1, k1, k1));
            matmul(q2.as_mut(), Accum::Add, y.transpose(), y.as_ref(), 1.0, par_for(k2, k2, k2));
        }
        Form { q1: Some(q1), q2: Some(q2), pairs: Some(pairs), ..Form::zero(k1, k2) }
    }

    /// `H C - R` (the gradient at C).
    pub fn gradient(&self, c: MatRef<'_, f64>) -> Mat<f64> {
        let (k2, k1) = (self.k2, self.k1);
        let mut g = Mat::<f64>::zeros(k2, k1);
        if let Some(q1) = &self.q1 {
            matmul(g.as_mut(), Accum::Add, c, q1.as_ref(), 1.0, Par::Seq);
        }
        if let Some(q2) = &self.q2 {
            matmul(g.as_mut(), Accum::Add, q2.as_ref(), c, 1.0, Par::Seq);
        }
        if let Some(m) = &self.mask {
            g += Mat::from_fn(k2, k1, |i, j| m[(i, j)] * c[(i, j)]);
        }
        if let Some(r) = &self.r {
            g -= r;
        }
        if let Some(p) = &self.pairs {
            for (x, y) in p.x.iter().zip(&p.y) {
                let s = if p.symmetric { 2.0 } else { 1.0 };
                let yc = mm(y.as_ref(), c);
                matmul(g.as_mut(), Accum::Add, yc.as_ref(), x.transpose(), -s, Par::Seq);
                if !p.symmetric {
                    let ytc = mm(y.transpose(), c);
                    matmul(g.as_mut(), Accum::Add, ytc.as_ref(), x.as_ref(), -1.0, Par::Seq);
                }
            }
        }
        g
    }

    /// The value `1/2 <C, G(C) - R> + c0`.
    pub fn value(&self, c: MatRef<'_, f64>) -> f64 {
        let g = self.gradient(c);
        let mut e = 0.0;
        for j in 0..self.k1 {
            for i in 0..self.k2 {
                e += c[(i, j)] * (g[(i, j)] - self.r.as_ref().map_or(0.0, |r| r[(i, j)]));
            }
        }
        0.5 * e + self.c0
    }

    /// Hessian diagonal in the basis `E_ij = u2_i u1_j^T`:
    /// `u1_j^T Q1 u1_j + u2_i^T Q2 u2_i + sum_ab mask_ab U2_ai^2 U1_bj^2
    /// - 2 sum_m (u2_i^T Y_m u2_i)(u1_j^T X_m u1_j)` (for non-symmetric pairs `Y C X^T + Y^T C X`
    /// has the same diagonal as `2 Y C X^T`).
    pub fn hessian_diagonal(&self, u1: MatRef<'_, f64>, u2: MatRef<'_, f64>) -> Mat<f64> {
        let (k2, k1) = (self.k2, self.k1);
        let quad_forms = |a: &Mat<f64>, u: MatRef<'_, f64>| {
            let au = mm(a.as_ref(), u);
            (0..u.ncols()).map(|i| (0..u.nrows()).map(|r| u[(r, i)] * au[(r, i)]).sum::<f64>()).collect::<Vec<f64>>()
        };
        let mut d = Mat::<f64>::zeros(k2, k1);
        if let Some(q1) = &self.q1 {
            let l1 = quad_forms(q1, u1);
            d += Mat::from_fn(k2, k1, |_, j| l1[j]);
        }
        if let Some(q2) = &self.q2 {
            let l2 = quad_forms(q2, u2);
            d += Mat::from_fn(k2, k1, |i, _| l2[i]);
        }
        if let Some(m) = &self.mask {
            let sq1 = Mat::from_fn(k1, k1, |a, j| u1[(a, j)] * u1[(a, j)]);
            let sq2 = Mat::from_fn(k2, k2, |a, i| u2[(a, i)] * u2[(a, i)]);
            d += mm(mm(sq2.transpose(), m.as_ref()).as_ref(), sq1.as_ref());
        }
        if let Some(p) = &self.pairs {
            for (x, y) in p.x.iter().zip(&p.y) {
                let (xq, yq) = (quad_forms(x, u1), quad_forms(y, u2));
                d -= Mat::from_fn(k2, k1, |i, j| 2.0 * yq[i] * xq[j]);
            }
        }
        d
    }
}

/// One shape of the solve: its eigenpairs (at least k stored), lumped mass, descriptors (n x p)
/// and, for the orientation term, its mesh.
pub struct ShapeData<'a> {
    pub evals: &'a [f64],
    pub evecs: MatRef<'a, f64>,
    pub mass: &'a [f64],
    pub descr: MatRef<'a, f64>,
    pub mesh: Option<&'a Mesh>,
}

/// The recombined descriptor pairs (see [`reduce_pairs`]): `W_s = D_s V` for both shapes, the
/// columns in decreasing order of their relative singular values `rel`.
pub struct Reduced {
    pub w1: Mat<f64>,
    pub w2: Mat<f64>,
    pub rel: Vec<f64>,
}

impl Reduced {
    /// Columns with a relative singular value above `tol` (a leading block).
    pub fn rank(&self, tol: f64) -> usize {
        self.rel.iter().filter(|&&x| x > tol).count()
    }
}

/// What the terms are built from, computed once: both shapes, the sizes, the descriptors in the
/// bases `A = Phi1^T M1 D1` (k1 x p) and `B` (k2 x p), their Gram matrices `D^T M D`, pyFM's
/// `effective_p`, and on request the recombined descriptor pairs.
pub struct Inputs<'a> {
    pub s1: &'a ShapeData<'a>,
    pub s2: &'a ShapeData<'a>,
    pub k1: usize,
    pub k2: usize,
    pub phi1: MatRef<'a, f64>,
    pub phi2: MatRef<'a, f64>,
    pub a: Mat<f64>,
    pub b: Mat<f64>,
    g1: Mat<f64>,
    g2: Mat<f64>,
    pub p_eff: f64,
    /// Smallest relative singular value any term keeps (the orientation term's `reduce_tol / 3`).
    reduce_floor: f64,
    reduced: OnceLock<std::result::Result<Reduced, FmError>>,
}

impl<'a> Inputs<'a> {
    /// Check the shapes and compute the moments of both shapes' descriptors side by side.
    /// `reduce_tol` is the relative singular value below which recombined pairs are dropped.
    pub fn new(s1: &'a ShapeData<'a>, s2: &'a ShapeData<'a>, k1: usize, k2: usize, reduce_tol: f64) -> Result<Inputs<'a>> {
        for (name, s, k) in [("shape 1", s1, k1), ("shape 2", s2, k2)] {
            if k < 2 {
                return Err(FmError::usage(format!("{name}: k must be at least 2")));
            }
            if k > s.evecs.ncols() || k > s.evals.len() {
                return Err(FmError::input(format!("{name}: k = {k} but only {} eigenpairs are stored", s.evals.len())));
            }
            if s.descr.nrows() != s.evecs.nrows() {
                return Err(FmError::input(format!(
                    "{name}: descriptors have {} rows but the shape has {} vertices",
                    s.descr.nrows(),
                    s.evecs.nrows()
                )));
            }
        }
        if s1.descr.ncols() != s2.descr.ncols() {
            return Err(FmError::input(format!("the descriptors have {} and {} columns", s1.descr.ncols(), s2.descr.ncols())));
        }
        let phi1 = s1.evecs.subcols(0, k1);
        let phi2 = s2.evecs.subcols(0, k2);
        let ((a, g1), (b, g2)) =
            rayon::join(|| descriptor_moments(phi1, s1.mass, s1.descr, true), || descriptor_moments(phi2, s2.mass, s2.descr, true));
        let p_eff = effective_p(a.as_ref(), b.as_ref()).max(1e-12);
        Ok(Inputs { s1, s2, k1, k2, phi1, phi2, a, b, g1, g2, p_eff, reduce_floor: reduce_tol / 3.0, reduced: OnceLock::new() })
    }

    /// The recombined descriptor pairs, down to the smallest tolerance any term uses.
    pub fn reduced(&self) -> Result<&Reduced> {
        let r = self.reduced.get_or_init(|| {
            let (v, rel) = reduce_pairs(&self.g1, &self.g2, self.reduce_floor)?;
            let (w1, w2) = rayon::join(|| mm(self.s1.descr, v.as_ref()), || mm(self.s2.descr, v.as_ref()));
            Ok(Reduced { w1, w2, rel })
        });
        r.as_ref().map_err(|e| e.clone())
    }
}

/// The term weights (before pyFM's normalisation). Defaults: pyFM's `fit` defaults, landmarks off.
#[derive(Debug, Clone, Copy)]
pub struct Weights {
    pub descr: f64,
    pub lap: f64,
    pub dcomm: f64,
    pub orient: f64,
    pub landmarks: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Weights { descr: 1e-1, lap: 1e-3, dcomm: 1.0, orient: 0.0, landmarks: 0.0 }
    }
}

/// Options of the terms themselves.
#[derive(Debug, Clone)]
pub struct TermOptions {
    /// pyFM's `use_resolvent_laplacian` (default true) and `resolvent_gamma` (0.5).
    pub resolvent: bool,
    pub gamma: f64,
    /// Orientation-reversing operators (for maps between mirrored shapes).
    pub orient_reversing: bool,
    /// Relative singular value below which recombined descriptor pairs are dropped.
    pub reduce_tol: f64,
    /// Landmark vertex pairs for the landmark term: (on shape 1, on shape 2).
    pub landmarks: Option<(Vec<usize>, Vec<usize>)>,
}

impl Default for TermOptions {
    fn default() -> Self {
        TermOptions { resolvent: true, gamma: 0.5, orient_reversing: false, reduce_tol: 3e-6, landmarks: None }
    }
}

/// The list of terms: every term with a positive weight, built from the shared inputs. This is
/// the one place that names them.
pub fn build_terms(inp: &Inputs<'_>, w: &Weights, opts: &TermOptions) -> Result<Vec<(f64, Box<dyn EnergyTerm>)>> {
    for v in [w.descr, w.lap, w.dcomm, w.orient, w.landmarks] {
        if !(v >= 0.0) || !v.is_finite() {
            return Err(FmError::usage("weights must be finite and non-negative"));
        }
    }
    let mut terms: Vec<(f64, Box<dyn EnergyTerm>)> = Vec::new();
    if w.descr > 0.0 {
        terms.push((w.descr, Box::new(descriptor::DescriptorPreservation::new(inp))));
    }
    if w.lap > 0.0 {
        terms.push((w.lap, Box::new(laplacian_mask::LaplacianMask::new(inp, opts.resolvent, opts.gamma))));
    }
    if w.dcomm > 0.0 {
        terms.push((w.dcomm, Box::new(commutativity::DescriptorCommutativity::new(inp, opts.reduce_tol)?)));
    }
    if w.orient > 0.0 {
        terms.push((w.orient, Box::new(orientation::Orientation::new(inp, opts.reduce_tol / 3.0, opts.orient_reversing)?)));
    }
    if w.landmarks > 0.0 {
        let (l1, l2) = opts.landmarks.as_ref().ok_or_else(|| FmError::usage("the landmark term needs landmark pairs"))?;
        terms.push((w.landmarks, Box::new(landmarks::Landmarks::new(inp, l1, l2)?)));
    }
    Ok(terms)
}

/// The descriptors' moments in one pass over the rows: `A = Phi^T M D` (k x p, the descriptors in
/// the basis) and, when `gram`, the lower triangle of `G = D^T M D` (p x p, upper part zero).
/// `d` may have any strides (a row-major view of an `.npy` file, say): each block of rows is
/// weighted by M into a small buffer that stays in cache.
pub fn descriptor_moments(phi: MatRef<'_, f64>, mass: &[f64], d: MatRef<'_, f64>, gram: bool) -> (Mat<f64>, Mat<f64>) {
    use faer::linalg::matmul::triangular::{self, BlockStructure};
    const BLOCK: usize = 256;
    let (n, k, p) = (d.nrows(), phi.ncols(), d.ncols());
    let mut a = Mat::<f64>::zeros(k, p);
    let mut g = Mat::<f64>::zeros(if gram { p } else { 0 }, if gram { p } else { 0 });
    let mut md = Mat::<f64>::zeros(BLOCK.min(n), p);
    let mut start = 0;
    while start < n {
        let len = BLOCK.min(n - start);
        let db = d.subrows(start, len);
        for j in 0..p {
            let col = &mut md.col_as_slice_mut(j)[..len];
            for (i, x) in col.iter_mut().enumerate() {
                *x = mass[start + i] * db[(i, j)];
            }
        }
        let mdb = md.as_ref().subrows(0, len);
        matmul(a.as_mut(), Accum::Add, phi.subrows(start, len).transpose(), mdb, 1.0, Par::Seq);
        if gram {
            triangular::matmul(
                g.as_mut(),
                BlockStructure::TriangularLower,
                Accum::Add,
                db.transpose(),
                BlockStructure::Rectangular,
                mdb,
                BlockStructure::Rectangular,
                1.0,
                Par::Seq,
            );
        }
        start += len;
    }
    (a, g)
}

/// The recombination of the descriptor pairs: `V_r`, the leading right singular vectors of
/// `[M1^1/2 D1; M2^1/2 D2]` (relative singular value > tol), as the eigenvectors of its Gram
/// matrix `G = G1 + G2` (`Gs = Ds^T Ms Ds`, lower triangles, from [`descriptor_moments`]), in
/// decreasing order, and their relative singular values. Since the multiplication and
/// orientation operators are linear in the descriptor, `sum_i ||L(d_i)||^2 = sum_j ||L(w_j)||^2`
/// for the pairs `W = D V` and any linear L: dropping directions with `s^2 <= tol^2 s_max^2`
/// changes the commutativity energies by about that fraction. On FAUST_r 002-007 (README
/// weights) the full-rank energy at the minimiser for tol = 1e-5 (rank 21 of 100) equals the one
/// for tol = 1e-7 (rank 29) to 1e-15 relative.
pub fn reduce_pairs(g1: &Mat<f64>, g2: &Mat<f64>, tol: f64) -> Result<(Mat<f64>, Vec<f64>)> {
    let p = g1.nrows();
    let g = Mat::from_fn(p, p, |i, j| g1[(i, j)] + g2[(i, j)]);
    let eig = g.self_adjoint_eigen(Side::Lower).map_err(|e| FmError::numeric(format!("eigendecomposition of the descriptor Gram matrix failed: {e:?}")))?;
    let s = eig.S().column_vector();
    let smax = (0..s.nrows()).fold(0.0f64, |m, i| m.max(s[i]));
    if !(smax > 0.0) {
        return Err(FmError::input("the descriptors are all zero"));
    }
    let mut keep: Vec<usize> = (0..s.nrows()).filter(|&i| s[i] > tol * tol * smax).collect();
    keep.sort_by(|&a, &b| s[b].total_cmp(&s[a]));
    let v = eig.U();
    Ok((Mat::from_fn(p, keep.len(), |i, j| v[(i, keep[j])]), keep.iter().map(|&i| (s[i] / smax).sqrt()).collect()))
}

/// pyFM's `effective_p`: mean over A, B of `(tr G)^2 / ||G||_F^2`, `G = F[1:]^T F[1:]`.
pub fn effective_p(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    let one = |f: MatRef<'_, f64>| {
        let f1 = f.subrows(1, f.nrows() - 1);
        // ||F^T F||_F = ||F F^T||_F: use the smaller Gram.
        let g = if f1.nrows() <= f1.ncols() { mm(f1, f1.transpose()) } else { mm(f1.transpose(), f1) };
        let denom = fro2(g.as_ref());
        if denom > 0.0 { trace(&g).powi(2) / denom } else { 1.0 }
    };
    0.5 * (one(a) + one(b))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn rnd(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }

    pub(crate) fn rmat(r: usize, c: usize, seed: &mut u64) -> Mat<f64> {
        Mat::from_fn(r, c, |_, _| rnd(seed))
    }

    /// Check a term's gradient and Hessian diagonal against finite differences of its direct
    /// value, and the form's value against the direct one.
    pub(crate) fn check_term(t: &dyn EnergyTerm, seed: &mut u64) {
        let f = t.form();
        let (k1, k2) = (f.k1, f.k2);
        let c = rmat(k2, k1, seed);
        let e = t.value(c.as_ref());
        assert!((f.value(c.as_ref()) - e).abs() < 1e-10 * e.abs().max(1.0), "{}: form {} vs direct {e}", t.name(), f.value(c.as_ref()));
        let g = t.gradient(c.as_ref());
        let h = 1e-6;
        for j in 0..k1 {
            for i in 0..k2 {
                let (mut cp, mut cm) = (c.clone(), c.clone());
                cp[(i, j)] += h;
                cm[(i, j)] -= h;
                let fd = (t.value(cp.as_ref()) - t.value(cm.as_ref())) / (2.0 * h);
                assert!((fd - g[(i, j)]).abs() < 1e-6 * (1.0 + fd.abs()), "{} grad ({i},{j}): {fd} vs {}", t.name(), g[(i, j)]);
            }
        }
        // Diagonal in a random orthonormal basis: <E, H E> = E(C + E) + E(C - E) - 2 E(C).
        let u1 = rmat(k1, k1, seed).qr().compute_thin_Q();
        let u2 = rmat(k2, k2, seed).qr().compute_thin_Q();
        let d = t.hessian_diagonal(u1.as_ref(), u2.as_ref());
        for (i, j) in [(0, 0), (k2 - 1, k1 - 1), (1, 2.min(k1 - 1))] {
            let eij = Mat::from_fn(k2, k1, |a, b| u2[(a, i)] * u1[(b, j)]);
            let fd = t.value((&c + &eij).as_ref()) + t.value((&c - &eij).as_ref()) - 2.0 * e;
            assert!((fd - d[(i, j)]).abs() < 1e-8 * (1.0 + fd.abs()), "{} diag ({i},{j}): {fd} vs {}", t.name(), d[(i, j)]);
        }
    }

    /// The moments from blocks of rows (600 rows: two full blocks and a partial one) equal the
    /// direct sums, for a row-major view too; the Gram's upper part is left zero.
    #[test]
    fn descriptor_moments_equal_direct_sums() {
        let mut seed = 9;
        let (n, k, p) = (600, 5, 7);
        let phi = rmat(n, k, &mut seed);
        let mass: Vec<f64> = (0..n).map(|i| 0.5 + (i % 5) as f64 * 0.1).collect();
        let rows: Vec<f64> = (0..n * p).map(|_| rnd(&mut seed)).collect();
        let d = MatRef::from_row_major_slice(&rows, n, p);
        let (a, g) = descriptor_moments(phi.as_ref(), &mass, d, true);
        for j in 0..p {
            for c in 0..k {
                let want: f64 = (0..n).map(|i| phi[(i, c)] * mass[i] * d[(i, j)]).sum();
                assert!((a[(c, j)] - want).abs() < 1e-12 * (1.0 + want.abs()));
            }
            for i in 0..p {
                let want: f64 = if i >= j { (0..n).map(|v| d[(v, i)] * mass[v] * d[(v, j)]).sum() } else { 0.0 };
                assert!((g[(i, j)] - want).abs() < 1e-12 * (1.0 + want.abs()), "({i},{j})");
            }
        }
        assert_eq!(descriptor_moments(phi.as_ref(), &mass, d, false).1.nrows(), 0);
    }
}
