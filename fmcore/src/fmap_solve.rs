//! The functional map solve (steps 2-4 of Algorithm 1 of the functional maps course; Ovsjanikov
//! et al. 2012), with the energy, weight normalisation, initialisation and fixed first column of
//! pyFM 1.3.1's `FunctionalMapping.fit`:
//!
//! `E(C) = mu_d/2 ||C A - B||^2 + mu_l/2 sum_ij mask_ij C_ij^2
//!        + mu_c/2 sum_i ||C X_i - Y_i C||^2 + mu_o/2 sum_i ||C O1_i - O2_i C||^2`
//!
//! * `A = Phi1^T M1 D1` (k1 x p), `B = Phi2^T M2 D2` (k2 x p): descriptors in the bases.
//! * `mask`: pyFM's resolvent mask (Ren et al. 2019) `|R(lambda1_j) - R(lambda2_i)|^2`,
//!   `R(x) = (x^g - i)^-1` on eigenvalues divided by the largest of both spectra, g = 0.5; i.e.
//!   `sum mask o C^2 = ||C R1 - R2 C||^2` with complex diagonal R (course section 2.4.4 with a
//!   bounded Laplacian function). Optionally the plain `(lambda1_j - lambda2_i)^2`.
//! * `X_i = Phi1^T M1 Diag(d1_i) Phi1`, `Y_i` likewise: the multiplication operators (course
//!   section 3.6); `O_i` the orientation operators of [`crate::orientation`].
//! * `mu_t = w_t / (sum of w) / tau_t`, with pyFM's `canonical_taus` normalisers.
//! * `C[:, 0]` is fixed to `sign(phi1[0,0] phi2[0,0]) sqrt(area2 / area1) e_0` (pyFM's x0; the
//!   gradient's first column is zeroed), the other entries start at 0 (or the identity).
//!
//! The energy is quadratic: its gradient is `G = C Q1 + Q2 C + Lw o C - R - cross(C)` with
//! `Q1 = mu_d A A^T + sum mu X_i X_i^T`, `Q2 = sum mu Y_i^T Y_i`, `R = mu_d B A^T`,
//! `cross(C) = sum mu (Y_i^T C X_i + Y_i C X_i^T)`; the cross sums are two stacked GEMMs.
//! Since `X(d)` and `O(d)` are linear in d, the descriptor pairs are first replaced by an
//! orthogonal recombination of rank r (the SVD of `[M1^1/2 D1; M2^1/2 D2]`, singular values below
//! `reduce_tol * s_max` dropped, a third of that for the orientation operators):
//! `sum_i ||L(d_i)||^2 = sum_j ||L(w_j)||^2` for any linear L, so the commutativity energies
//! change by about `(reduce_tol)^2` relative (see [`reduce_pairs`]).
//!
//! Solvers: with only the descriptor and Laplacian terms the problem splits by rows of C and is
//! solved in closed form (course section 2.4.4): row i solves
//! `(mu_d A' A'^T + Diag(Lw_i')) c_i'^T = mu_d A' (b_i - C_i0 a_0)^T` (primes: without index 0).
//! Otherwise L-BFGS ([`crate::lbfgs`]) with the analytic gradient, an exact line search (the energy
//! is quadratic) and a preconditioner diagonal in the eigenbases of Q1 and Q2 (the Sylvester part
//! `C -> C Q1 + Q2 C` exactly, the Laplacian and cross terms by their diagonals in that basis;
//! see [`eigenbasis_precond`]).

use crate::error::{FmError, Result};
use crate::lbfgs::{self, LineSearch};
use crate::mesh::Mesh;
use crate::orientation::reduced_orientation_ops;
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par, Side};

/// The four term weights (before pyFM's normalisation). Defaults: pyFM's `fit` defaults.
#[derive(Debug, Clone, Copy)]
pub struct Weights {
    pub descr: f64,
    pub lap: f64,
    pub dcomm: f64,
    pub orient: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Weights { descr: 1e-1, lap: 1e-3, dcomm: 1.0, orient: 0.0 }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Init {
    Zeros,
    Identity,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Closed form when only the descriptor and Laplacian terms are on, else L-BFGS.
    Auto,
    Lbfgs,
    ClosedForm,
}

#[derive(Debug, Clone)]
pub struct SolveOptions {
    pub weights: Weights,
    pub orient_reversing: bool,
    /// pyFM's `use_resolvent_laplacian` (default true) and `resolvent_gamma` (0.5).
    pub resolvent: bool,
    pub gamma: f64,
    pub init: Init,
    pub method: Method,
    /// L-BFGS stop: max |gradient| (pyFM/SciPy: 1e-5; ours tighter by default, see docs).
    pub pgtol: f64,
    /// L-BFGS stop on relative decrease, times machine epsilon (0 disables).
    pub factr: f64,
    pub max_iter: usize,
    /// Relative singular value below which descriptor combinations are dropped.
    pub reduce_tol: f64,
    pub precondition: bool,
    /// Initial C (k2 x k1) instead of `init`; its first column is replaced as pyFM's x0.
    pub init_c: Option<Mat<f64>>,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            weights: Weights::default(),
            orient_reversing: false,
            resolvent: true,
            gamma: 0.5,
            init: Init::Zeros,
            method: Method::Auto,
            pgtol: 1e-6,
            factr: 0.0,
            max_iter: 20000,
            reduce_tol: 3e-6,
            precondition: true,
            init_c: None,
        }
    }
}

/// One shape: its eigenpairs (at least k stored), lumped mass, descriptors (n x p) and, for the
/// orientation term, its mesh.
pub struct ShapeData<'a> {
    pub evals: &'a [f64],
    pub evecs: MatRef<'a, f64>,
    pub mass: &'a [f64],
    pub descr: MatRef<'a, f64>,
    pub mesh: Option<&'a Mesh>,
}

#[derive(Debug, Clone)]
pub struct Solution {
    /// C12, (k2 x k1).
    pub c: Mat<f64>,
    /// Total energy (pyFM's `energy_func_std` at C).
    pub energy: f64,
    /// The four unweighted terms `1/2 ||...||^2` (descr, lap, dcomm, orient) at C.
    pub terms: [f64; 4],
    /// The effective term weights mu = w / sum(w) / tau.
    pub mu: [f64; 4],
    /// Ranks of the recombined descriptor pairs used by the multiplication and the orientation
    /// operators (0 if the term is off).
    pub rank: usize,
    pub rank_orient: usize,
    pub method: &'static str,
    pub n_iter: usize,
    pub n_eval: usize,
    pub converged: bool,
    pub message: String,
    /// Wall time of the stages (seconds): projection+reduction, operators, setup, solve.
    pub timings: Vec<(&'static str, f64)>,
}

fn par() -> Par {
    faer::get_global_parallelism()
}

/// Parallelism for an (m x k) (k x n) product: sequential below ~2M multiply-adds, where waking
/// the other threads costs more than it saves (the k x k products of the solver).
fn par_for(m: usize, k: usize, n: usize) -> Par {
    if m.saturating_mul(k).saturating_mul(n) < 1 << 21 {
        Par::Seq
    } else {
        par()
    }
}

fn mm(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut c = Mat::<f64>::zeros(a.nrows(), b.ncols());
    matmul(c.as_mut(), Accum::Replace, a, b, 1.0, par_for(a.nrows(), a.ncols(), b.ncols()));
    c
}

fn fro2(a: MatRef<'_, f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            s += a[(i, j)] * a[(i, j)];
        }
    }
    s
}

fn scale(m: &mut Mat<f64>, s: f64) {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            m[(i, j)] *= s;
        }
    }
}

fn sub_assign(m: &mut Mat<f64>, b: MatRef<'_, f64>) {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            m[(i, j)] -= b[(i, j)];
        }
    }
}

fn all_finite(m: &Mat<f64>) -> bool {
    (0..m.ncols()).all(|j| (0..m.nrows()).all(|i| m[(i, j)].is_finite()))
}

fn trace(a: &Mat<f64>) -> f64 {
    (0..a.nrows().min(a.ncols())).map(|i| a[(i, i)]).sum()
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

/// `Phi^T (M D)`: functions projected on the first k eigenvectors, (k x p).
pub fn project(phi: MatRef<'_, f64>, mass: &[f64], d: MatRef<'_, f64>) -> Mat<f64> {
    descriptor_moments(phi, mass, d, false).0
}

/// pyFM's `resolvent_mask(evals1, evals2, gamma)`: (k2 x k1).
pub fn resolvent_mask(ev1: &[f64], ev2: &[f64], gamma: f64) -> Mat<f64> {
    let scale = ev1.iter().chain(ev2).fold(0.0f64, |m, v| m.max(v.abs()));
    let f = |x: f64| {
        let lg = (x.abs() / scale).powf(gamma);
        let d = lg * lg + 1.0;
        (lg / d, 1.0 / d)
    };
    let r1: Vec<(f64, f64)> = ev1.iter().map(|&x| f(x)).collect();
    let r2: Vec<(f64, f64)> = ev2.iter().map(|&x| f(x)).collect();
    Mat::from_fn(ev2.len(), ev1.len(), |i, j| (r1[j].0 - r2[i].0).powi(2) + (r1[j].1 - r2[i].1).powi(2))
}

/// The plain Laplacian mask `(lambda1_j - lambda2_i)^2`: (k2 x k1).
pub fn sqdiff_mask(ev1: &[f64], ev2: &[f64]) -> Mat<f64> {
    Mat::from_fn(ev2.len(), ev1.len(), |i, j| (ev1[j] - ev2[i]).powi(2))
}

/// Multiplication operators `X_j = Phi^T M Diag(w_j) Phi` (k x k) for the columns of `w`,
/// through the products `phi_a phi_b` (a <= b), accumulated over blocks of vertices.
pub fn multiplication_ops(phi: MatRef<'_, f64>, mass: &[f64], w: MatRef<'_, f64>) -> Vec<Mat<f64>> {
    let (n, k, r) = (phi.nrows(), phi.ncols(), w.ncols());
    let nk = k * (k + 1) / 2;
    let mut q = Mat::<f64>::zeros(nk, r);
    // Rows per chunk: the chunk of products (block x k(k+1)/2, 650 KB at k = 50) stays in the
    // 2 MB L2 (fm-solve on FAUST_r 002-007, pyFM's weights, median of 20 interleaved runs:
    // 56 ms with 64 rows, 60 with 128, 61 with 256, 68 with 512; 32 to 96 rows within noise).
    let block = 64;
    let mut start = 0;
    let mut pbuf = Mat::<f64>::zeros(block.min(n), nk);
    while start < n {
        let len = block.min(n - start);
        let p = &mut pbuf;
        let mut col = 0;
        for a in 0..k {
            let pa = phi.col(a).subrows(start, len);
            for b in a..k {
                let pb = phi.col(b).subrows(start, len);
                let dst = &mut p.col_as_slice_mut(col)[..len];
                for i in 0..len {
                    dst[i] = pa[i] * pb[i];
                }
                col += 1;
            }
        }
        let mw = Mat::from_fn(len, r, |i, j| mass[start + i] * w[(start + i, j)]);
        matmul(q.as_mut(), Accum::Add, p.as_ref().subrows(0, len).transpose(), mw.as_ref(), 1.0, par());
        start += len;
    }
    (0..r)
        .map(|j| {
            let mut x = Mat::<f64>::zeros(k, k);
            let mut col = 0;
            for a in 0..k {
                for b in a..k {
                    x[(a, b)] = q[(col, j)];
                    x[(b, a)] = q[(col, j)];
                    col += 1;
                }
            }
            x
        })
        .collect()
}

/// The recombination of the descriptor pairs: `V_r`, the leading right singular vectors of
/// `[M1^1/2 D1; M2^1/2 D2]` (relative singular value > tol), as the eigenvectors of its Gram
/// matrix `G = G1 + G2` (`Gs = Ds^T Ms Ds`, lower triangles, from [`descriptor_moments`]), in
/// decreasing order, and their relative singular values. The pairs are then replaced by
/// `W = D V_r`; a larger tolerance keeps a leading part of the same columns.
pub fn reduce_pairs(g1: &Mat<f64>, g2: &Mat<f64>, tol: f64) -> Result<(Mat<f64>, Vec<f64>)> {
    let p = g1.nrows();
    // Dropping directions with s^2 <= tol^2 s_max^2 changes the operator energies by about that
    // fraction (plus rounding, eps * s_max^2). The minimiser moves far less: on FAUST_r 002-007
    // (README weights) the full-rank energy at the minimiser for tol = 1e-5 (rank 21 of 100)
    // equals the one for tol = 1e-7 (rank 29) to 1e-15 relative; the reduced energy itself is
    // 1.7e-9 relative below.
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

/// `sum_i k2 ||X_i||^2 + k1 ||Y_i||^2 (- 2 tr X_i tr Y_i unless skew)`, clamped at 0, and the
/// positive part (pyFM's `_oplist_trace`).
fn oplist_trace(x: &[Mat<f64>], y: &[Mat<f64>], k1: usize, k2: usize, skew: bool) -> (f64, f64) {
    let (mut total, mut positive) = (0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        let pos = k2 as f64 * fro2(a.as_ref()) + k1 as f64 * fro2(b.as_ref());
        positive += pos;
        total += if skew { pos } else { pos - 2.0 * trace(a) * trace(b) };
    }
    (total.max(0.0), positive)
}

/// pyFM's `canonical_taus`: (tau_descr, tau_lap, tau_dcomm, tau_orient).
pub fn canonical_taus(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    dops: (&[Mat<f64>], &[Mat<f64>]),
    oops: (&[Mat<f64>], &[Mat<f64>]),
    mask: MatRef<'_, f64>,
) -> [f64; 4] {
    let (k1, k2) = (a.nrows(), b.nrows());
    let m = k1.min(k2) as f64;
    let p_eff = effective_p(a, b).max(1e-12);
    let guard = |v: f64| if v > 0.0 { v } else { 1.0 };
    let optau = |x: &[Mat<f64>], y: &[Mat<f64>], skew: bool| {
        let (total, positive) = oplist_trace(x, y, k1, k2, skew);
        if total <= 1e-12 * positive { 1.0 } else { total * m / (k1 * k2) as f64 / p_eff }
    };
    let mut msum = 0.0;
    for j in 0..mask.ncols() {
        for i in 0..mask.nrows() {
            msum += mask[(i, j)];
        }
    }
    [
        guard(m * fro2(a.subrows(1, k1 - 1)) / k1 as f64 / p_eff),
        guard(m * msum / (k1 * k2) as f64),
        optau(dops.0, dops.1, false),
        optau(oops.0, oops.1, true),
    ]
}

/// One family of operator pairs, stacked for the cross term, weight folded in.
struct Family {
    r: usize,
    symmetric: bool,
    /// [mu Y_1; ...; mu Y_r] (r k2 x k2) and [mu Y_1^T; ...] (general case).
    ys: Mat<f64>,
    yts: Mat<f64>,
    /// [X_1^T; ...; X_r^T] (r k1 x k1) and [X_1; ...; X_r].
    xts: Mat<f64>,
    xs: Mat<f64>,
    /// Unweighted pairs, for the energy report.
    x: Vec<Mat<f64>>,
    y: Vec<Mat<f64>>,
}

fn vstack(ms: &[Mat<f64>], scale: f64, transpose: bool) -> Mat<f64> {
    let (k, r) = (ms.first().map_or(0, |m| m.nrows()), ms.len());
    Mat::from_fn(r * k, k, |i, j| {
        let (b, ii) = (i / k, i % k);
        scale * if transpose { ms[b][(j, ii)] } else { ms[b][(ii, j)] }
    })
}

impl Family {
    fn new(x: Vec<Mat<f64>>, y: Vec<Mat<f64>>, mu: f64, symmetric: bool) -> Family {
        Family {
            r: x.len(),
            symmetric,
            ys: vstack(&y, mu, false),
            yts: if symmetric { Mat::zeros(0, 0) } else { vstack(&y, mu, true) },
            xts: vstack(&x, 1.0, true),
            xs: if symmetric { Mat::zeros(0, 0) } else { vstack(&x, 1.0, false) },
            x,
            y,
        }
    }

    /// out += alpha * sum_{j in blocks} (mu Y_j) C X_j^T  (or with Y^T, X when `t`).
    fn cross_into(&self, c: MatRef<'_, f64>, out: &mut Mat<f64>, alpha: f64, t: bool, blocks: std::ops::Range<usize>, zbuf: &mut Mat<f64>, zh: &mut Mat<f64>) {
        let (k2, k1) = (c.nrows(), c.ncols());
        let (j0, nb) = (blocks.start, blocks.len());
        if nb == 0 {
            return;
        }
        let (ys, xs) = if t { (&self.yts, &self.xs) } else { (&self.ys, &self.xts) };
        // Z = Ys C: block j = mu Y_j C (k2 x k1).
        matmul(zbuf.as_mut().subrows_mut(0, nb * k2), Accum::Replace, ys.as_ref().subrows(j0 * k2, nb * k2), c, 1.0, Par::Seq);
        // Zh = [Z_1 ... Z_nb] (k2 x nb k1).
        for j in 0..nb {
            zh.as_mut().subcols_mut(j * k1, k1).copy_from(zbuf.as_ref().subrows(j * k2, k2));
        }
        matmul(out.as_mut(), Accum::Add, zh.as_ref().subcols(0, nb * k1), xs.as_ref().subrows(j0 * k1, nb * k1), alpha, Par::Seq);
    }
}

/// Per family, Z (r k2 x k1) and its horizontal restack (k2 x r k1), for [`Quadratic::cross_half`].
type CrossBufs = Vec<(Mat<f64>, Mat<f64>)>;

/// A message to the [`CrossHelper`]: C and the buffer for its half of the cross terms.
type CrossJob = (Mat<f64>, Mat<f64>);

/// The second thread of an L-BFGS run: it computes the second half of the cross terms of each
/// evaluation, polling its channel in between (yielding, so a busy machine's other work still
/// runs) instead of sleeping on it. With one thread against two, the iterations took 42.5 against
/// 27.8 ms (FAUST_r 002-007, README weights, medians of 12); the same split through `rayon::join`,
/// whose workers go to sleep between the evaluations, had shown no gain. Dropping the sender
/// ends it.
struct CrossHelper {
    to: std::sync::mpsc::Sender<CrossJob>,
    from: std::sync::mpsc::Receiver<CrossJob>,
    /// C's copy and the output buffer, while no job is out.
    idle: Option<CrossJob>,
}

/// Scratch for [`Quadratic::eval`]: the buffers of the first half of the cross terms, and of the
/// second half with its output when this thread computes that half too (no helper thread; a
/// helper holds its own).
#[derive(Default)]
struct EvalBufs {
    first: CrossBufs,
    second: Option<(CrossBufs, Mat<f64>)>,
    helper: Option<CrossHelper>,
}

/// The quadratic energy in C, ready for evaluation.
struct Quadratic {
    k1: usize,
    k2: usize,
    q1: Mat<f64>,
    q2: Mat<f64>,
    lw: Mat<f64>,
    r: Mat<f64>,
    c0: f64,
    fams: Vec<Family>,
}

/// Operator families of the commutativity terms: (X_i on shape 1, Y_i on shape 2).
type OpPairs = (Vec<Mat<f64>>, Vec<Mat<f64>>);

impl Quadratic {
    /// Assemble the energy mu0/2 ||C A - B||^2 + 1/2 ||Lw o C||^2 + mu2/2 sum ||C X_i - Y_i C||^2
    /// + mu3/2 sum ||C O1_i - O2_i C||^2 (A (k1, p), B (k2, p), `mask` (k2, k1), Lw = mu1 mask):
    /// Q1 = mu0 A A^T + sum m X X^T, Q2 = sum m Y^T Y, R = mu0 B A^T, c0 = mu0/2 ||B||^2. Families
    /// with a zero weight or no operators are left out.
    fn assemble(a: MatRef<'_, f64>, b: MatRef<'_, f64>, mask: MatRef<'_, f64>, mu: [f64; 4], dcomm: OpPairs, orient: OpPairs) -> Quadratic {
        let (k1, k2) = (a.nrows(), b.nrows());
        let lw = Mat::from_fn(k2, k1, |i, j| if mu[1] > 0.0 { mu[1] * mask[(i, j)] } else { 0.0 });
        let mut q1 = mm(a, a.transpose());
        scale(&mut q1, mu[0]);
        let mut q2 = Mat::<f64>::zeros(k2, k2);
        let mut fams = Vec::new();
        for ((x, y), m, sym) in [(dcomm, mu[2], true), (orient, mu[3], false)] {
            if m > 0.0 && !x.is_empty() {
                for (xi, yi) in x.iter().zip(&y) {
                    matmul(q1.as_mut(), Accum::Add, xi.as_ref(), xi.transpose(), m, par_for(xi.nrows(), xi.ncols(), xi.nrows()));
                    matmul(q2.as_mut(), Accum::Add, yi.transpose(), yi.as_ref(), m, par_for(yi.ncols(), yi.nrows(), yi.ncols()));
                }
                fams.push(Family::new(x, y, m, sym));
            }
        }
        let mut r = mm(b, a.transpose());
        scale(&mut r, mu[0]);
        Quadratic { k1, k2, q1, q2, lw, r, c0: 0.5 * mu[0] * fro2(b), fams }
    }

    /// Energy and full gradient (column 0 included) at C.
    fn eval(&self, c: MatRef<'_, f64>, g: &mut Mat<f64>, bufs: &mut EvalBufs) -> f64 {
        let (k1, k2) = (self.k1, self.k2);
        matmul(g.as_mut(), Accum::Replace, c, self.q1.as_ref(), 1.0, Par::Seq);
        matmul(g.as_mut(), Accum::Add, self.q2.as_ref(), c, 1.0, Par::Seq);
        for j in 0..k1 {
            for i in 0..k2 {
                g[(i, j)] += self.lw[(i, j)] * c[(i, j)] - self.r[(i, j)];
            }
        }
        if bufs.first.len() != self.fams.len() {
            bufs.first = self.cross_bufs();
        }
        // The cross terms: the first half of each family's blocks into g, the second into its own
        // output, by the helper thread when there is one. The split depends only on the sizes, so the
        // sums are the same on any number of threads.
        match bufs.helper.as_mut().and_then(|h| h.idle.take().map(|job| (h, job))) {
            Some((h, (mut cc, out))) => {
                cc.copy_from(c);
                h.to.send((cc, out)).expect("the cross-term helper is alive while its sender is");
                self.cross_half(0, c, g, &mut bufs.first);
                let done = loop {
                    match h.from.try_recv() {
                        Ok(job) => break job,
                        Err(std::sync::mpsc::TryRecvError::Empty) => std::thread::yield_now(),
                        Err(e) => panic!("the cross-term helper stopped: {e}"),
                    }
                };
                *g += done.1.as_ref();
                h.idle = Some(done);
            }
            None => {
                self.cross_half(0, c, g, &mut bufs.first);
                let (half, out2) = bufs.second.get_or_insert_with(|| (self.cross_bufs(), Mat::zeros(k2, k1)));
                out2.fill(0.0);
                self.cross_half(1, c, out2, half);
                *g += out2.as_ref();
            }
        }
        // E = 1/2 <C, G - R> + c0 (quadratic: G = H C - R).
        let mut e = 0.0;
        for j in 0..k1 {
            for i in 0..k2 {
                e += c[(i, j)] * (g[(i, j)] - self.r[(i, j)]);
            }
        }
        0.5 * e + self.c0
    }

    fn cross_bufs(&self) -> CrossBufs {
        self.fams.iter().map(|f| (Mat::zeros(f.r * self.k2, self.k1), Mat::zeros(self.k2, f.r * self.k1))).collect()
    }

    /// out += half h (0: the first r/2 blocks of each family, 1: the others) of `-cross(C)`.
    fn cross_half(&self, h: usize, c: MatRef<'_, f64>, out: &mut Mat<f64>, bufs: &mut CrossBufs) {
        for (f, (zb, zh)) in self.fams.iter().zip(bufs.iter_mut()) {
            let blocks = if h == 0 { 0..f.r / 2 } else { f.r / 2..f.r };
            if f.symmetric {
                f.cross_into(c, out, -2.0, false, blocks, zb, zh);
            } else {
                f.cross_into(c, out, -1.0, false, blocks.clone(), zb, zh);
                f.cross_into(c, out, -1.0, true, blocks, zb, zh);
            }
        }
    }

    /// Multiply-adds of one evaluation's cross terms (about 2 r k1 k2 (k1 + k2) per family and
    /// direction).
    fn cross_work(&self) -> usize {
        self.fams.iter().map(|f| f.r * self.k1 * self.k2 * (self.k1 + self.k2) * if f.symmetric { 1 } else { 2 }).sum()
    }

    /// Run `body` with `bufs` given a [`CrossHelper`] on a scoped thread when there are several
    /// threads and the cross terms are worth splitting (above ~2M multiply-adds).
    fn with_helper<R>(&self, bufs: &mut EvalBufs, body: impl FnOnce(&mut EvalBufs) -> R) -> R {
        if rayon::current_num_threads() < 2 || self.cross_work() < 1 << 21 {
            return body(bufs);
        }
        let (to_helper, jobs) = std::sync::mpsc::channel::<CrossJob>();
        let (results, from_helper) = std::sync::mpsc::channel::<CrossJob>();
        std::thread::scope(|scope| {
            scope.spawn(move || {
                let mut own = self.cross_bufs();
                loop {
                    match jobs.try_recv() {
                        Ok((cc, mut out)) => {
                            out.fill(0.0);
                            self.cross_half(1, cc.as_ref(), &mut out, &mut own);
                            if results.send((cc, out)).is_err() {
                                return;
                            }
                        }
                        Err(std::sync::mpsc::TryRecvError::Empty) => std::thread::yield_now(),
                        Err(std::sync::mpsc::TryRecvError::Disconnected) => return,
                    }
                }
            });
            let idle = Some((Mat::zeros(self.k2, self.k1), Mat::zeros(self.k2, self.k1)));
            bufs.helper = Some(CrossHelper { to: to_helper, from: from_helper, idle });
            let r = body(bufs);
            // Dropping the sender stops the helper; the scope then joins it.
            bufs.helper = None;
            r
        })
    }

    /// Diagonal of the Hessian (a Jacobi preconditioner; the solver uses the eigenbasis one).
    #[cfg(test)]
    fn hess_diag(&self) -> Mat<f64> {
        let (k1, k2) = (self.k1, self.k2);
        let mut d = Mat::from_fn(k2, k1, |i, j| self.q1[(j, j)] + self.q2[(i, i)] + self.lw[(i, j)]);
        for f in &self.fams {
            // sum_l Y_l[i,i] X_l[j,j] (weights inside ys): 2 x for Y C X^T + Y^T C X.
            for l in 0..f.r {
                for j in 0..k1 {
                    let xjj = f.x[l][(j, j)];
                    for i in 0..k2 {
                        d[(i, j)] -= 2.0 * f.ys[(l * k2 + i, i)] * xjj;
                    }
                }
            }
        }
        d
    }
}

/// Eigenbases of Q1, Q2 and the denominators of the preconditioner: the diagonal of the Hessian
/// in the basis `C = U2 T U1^T` (`Q1 = U1 L1 U1^T`, `Q2 = U2 L2 U2^T`),
/// `den_ij = l2_i + l1_j + sum_ab Lw_ab U2_ai^2 U1_bj^2 - 2 sum_m (u2_i^T mu Y_m u2_i)(u1_j^T X_m u1_j)`
/// (the Sylvester part exactly, the Laplacian and cross terms by their diagonals; for the
/// orientation pairs `Y C X^T + Y^T C X` has the same diagonal). With `mean(Lw)` in place of the
/// last two terms, FAUST_r 002-007 at k = 50 took 43 and 52 L-BFGS iterations (pyFM's weights,
/// the README's); with them 23 and 38, to the same energy within 2e-8 relative.
fn eigenbasis_precond(q: &Quadratic) -> Option<EigenbasisPrecond> {
    let (k1, k2) = (q.k1, q.k2);
    let e1 = q.q1.self_adjoint_eigen(Side::Lower).ok()?;
    let e2 = q.q2.self_adjoint_eigen(Side::Lower).ok()?;
    let (l1, l2) = (e1.S().column_vector(), e2.S().column_vector());
    let (u1, u2) = (e1.U(), e2.U());
    let sq1 = Mat::from_fn(k1, k1, |a, j| u1[(a, j)] * u1[(a, j)]);
    let sq2 = Mat::from_fn(k2, k2, |a, i| u2[(a, i)] * u2[(a, i)]);
    let mut den = mm(mm(sq2.transpose(), q.lw.as_ref()).as_ref(), sq1.as_ref());
    for j in 0..k1 {
        for i in 0..k2 {
            den[(i, j)] += l2[i] + l1[j];
        }
    }
    for f in &q.fams {
        // Quadratic forms u^T A u of every operator, from the stacked (r k x k) blocks.
        let forms = |stack: &Mat<f64>, u: MatRef<'_, f64>, k: usize| {
            let au = mm(stack.as_ref(), u);
            Mat::from_fn(f.r, k, |m, i| (0..k).map(|a| u[(a, i)] * au[(m * k + a, i)]).sum::<f64>())
        };
        let (yq, xq) = (forms(&f.ys, u2, k2), forms(&f.xts, u1, k1));
        matmul(den.as_mut(), Accum::Add, yq.transpose(), xq.as_ref(), -2.0, Par::Seq);
    }
    let lmax = (0..k1).flat_map(|j| (0..k2).map(move |i| (i, j))).fold(0.0f64, |m, (i, j)| m.max(den[(i, j)]));
    if !(lmax > 0.0) || !lmax.is_finite() {
        return None;
    }
    // The Hessian is positive semi-definite, so is its diagonal; guard against rounding.
    for j in 0..k1 {
        for i in 0..k2 {
            den[(i, j)] = den[(i, j)].max(1e-10 * lmax);
        }
    }
    Some(EigenbasisPrecond { u1: u1.to_owned(), u2: u2.to_owned(), den })
}

/// The preconditioner of [`eigenbasis_precond`]: `Q1 = U1 L1 U1^T`, `Q2 = U2 L2 U2^T` and the
/// denominators (k2 x k1).
struct EigenbasisPrecond {
    u1: Mat<f64>,
    u2: Mat<f64>,
    den: Mat<f64>,
}

impl EigenbasisPrecond {
    /// `out = P^-1 r = U2 [(U2^T R U1) ./ den] U1^T` for R the (k2 x k1) column-major `r`, first
    /// column kept at 0 (the fixed column of C).
    fn apply(&self, r: &[f64], out: &mut [f64]) {
        let (k2, k1) = self.den.shape();
        let rm = Mat::from_fn(k2, k1, |i, j| if j == 0 { 0.0 } else { r[j * k2 + i] });
        let mut t = mm(mm(self.u2.transpose(), rm.as_ref()).as_ref(), self.u1.as_ref());
        for j in 0..k1 {
            for i in 0..k2 {
                t[(i, j)] /= self.den[(i, j)];
            }
        }
        let z = mm(mm(self.u2.as_ref(), t.as_ref()).as_ref(), self.u1.transpose());
        for j in 0..k1 {
            for i in 0..k2 {
                out[j * k2 + i] = if j == 0 { 0.0 } else { z[(i, j)] };
            }
        }
    }
}

fn op_term(c: MatRef<'_, f64>, x: &[Mat<f64>], y: &[Mat<f64>]) -> f64 {
    let mut e = 0.0;
    for (a, b) in x.iter().zip(y) {
        let mut d = mm(c, a.as_ref());
        matmul(d.as_mut(), Accum::Add, b.as_ref(), c, -1.0, par_for(b.nrows(), b.ncols(), c.ncols()));
        e += 0.5 * fro2(d.as_ref());
    }
    e
}

/// Closed form for the descriptor + Laplacian energy, row by row (see the module docs).
/// None when a row system is not positive definite.
fn closed_form(a: MatRef<'_, f64>, b: MatRef<'_, f64>, lw: &Mat<f64>, mu_d: f64, x0: &Mat<f64>) -> Option<Mat<f64>> {
    let (k1, k2) = (a.nrows(), b.nrows());
    let a1 = a.subrows(1, k1 - 1);
    let gram = {
        let mut g = mm(a1, a1.transpose());
        scale(&mut g, mu_d);
        g
    };
    let mut c = x0.clone();
    for i in 0..k2 {
        let mut h = gram.clone();
        for j in 0..k1 - 1 {
            h[(j, j)] += lw[(i, j + 1)];
        }
        let c0 = x0[(i, 0)];
        // rhs = mu_d A' (b_i - c0 a_0)^T
        let resid = Mat::from_fn(a.ncols(), 1, |q, _| b[(i, q)] - c0 * a[(0, q)]);
        let mut rhs = mm(a1, resid.as_ref());
        scale(&mut rhs, mu_d);
        let sol = match h.llt(Side::Lower) {
            Ok(llt) => llt.solve(&rhs),
            Err(_) => {
                // Singular row system (e.g. w_lap = 0 with fewer descriptors than k1 - 1): the
                // minimum-norm minimiser through the eigendecomposition (pseudo-inverse).
                let eig = h.self_adjoint_eigen(Side::Lower).ok()?;
                let (u, sv) = (eig.U(), eig.S().column_vector());
                let smax = (0..sv.nrows()).fold(0.0f64, |m, i| m.max(sv[i]));
                let mut utb = mm(u.transpose(), rhs.as_ref());
                for q in 0..sv.nrows() {
                    utb[(q, 0)] = if sv[q] > 1e-12 * smax { utb[(q, 0)] / sv[q] } else { 0.0 };
                }
                mm(u, utb.as_ref())
            }
        };
        for j in 0..k1 - 1 {
            if !sol[(j, 0)].is_finite() {
                return None;
            }
            c[(i, j + 1)] = sol[(j, 0)];
        }
    }
    Some(c)
}

/// Compute C12 (k2 x k1) from two shapes.
pub fn solve(s1: &ShapeData<'_>, s2: &ShapeData<'_>, k1: usize, k2: usize, opts: &SolveOptions) -> Result<Solution> {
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
        return Err(FmError::input(format!(
            "the descriptors have {} and {} columns",
            s1.descr.ncols(),
            s2.descr.ncols()
        )));
    }
    let w = opts.weights;
    for v in [w.descr, w.lap, w.dcomm, w.orient] {
        if !(v >= 0.0) || !v.is_finite() {
            return Err(FmError::usage("weights must be finite and non-negative"));
        }
    }
    let wt = w.descr + w.lap + w.dcomm + w.orient;
    if !(wt > 0.0) {
        return Err(FmError::usage("at least one of the weights must be positive"));
    }
    let (wd, wl, wc, wo) = (w.descr / wt, w.lap / wt, w.dcomm / wt, w.orient / wt);
    let clock = std::time::Instant::now();
    let mut timings = Vec::new();
    let lap = |name: &'static str, t: &mut Vec<(&'static str, f64)>| t.push((name, clock.elapsed().as_secs_f64()));
    let phi1 = s1.evecs.subcols(0, k1);
    let phi2 = s2.evecs.subcols(0, k2);
    let ops = wc > 0.0 || wo > 0.0;
    let ((a, g1), (b, g2)) =
        rayon::join(|| descriptor_moments(phi1, s1.mass, s1.descr, ops), || descriptor_moments(phi2, s2.mass, s2.descr, ops));

    // Operators on the recombined descriptor pairs. The orientation operators involve gradients,
    // which amplify the dropped combinations: they keep singular values down to a third of it.
    let (mut rank, mut rank_orient) = (0, 0);
    let (mut dx, mut dy, mut ox, mut oy) = (vec![], vec![], vec![], vec![]);
    if ops {
        let tol_orient = opts.reduce_tol / 3.0;
        let (vr, rel) = reduce_pairs(&g1, &g2, if wo > 0.0 { tol_orient } else { opts.reduce_tol })?;
        lap("reduce", &mut timings);
        let meshes = match (s1.mesh, s2.mesh) {
            (Some(a), Some(b)) => Some((a, b)),
            _ if wo > 0.0 => return Err(FmError::usage("the orientation term needs both meshes")),
            _ => None,
        };
        if wc > 0.0 {
            rank = rel.iter().filter(|&&x| x > opts.reduce_tol).count();
        }
        if wo > 0.0 {
            rank_orient = vr.ncols();
        }
        let sign2 = if opts.orient_reversing { -1.0 } else { 1.0 };
        // Each shape's operators in one task (one wake-up of the other thread for the phase):
        // W = D V_r, its multiplication operators (first `rank` columns) and orientation ones.
        let shape_ops = |s: &ShapeData<'_>, phi: MatRef<'_, f64>, mesh: Option<&Mesh>, sign: f64| {
            let w = mm(s.descr, vr.as_ref());
            let x = if rank > 0 { multiplication_ops(phi, s.mass, w.as_ref().subcols(0, rank)) } else { vec![] };
            let o = match mesh {
                Some(m) if rank_orient > 0 => reduced_orientation_ops(m, phi, w.as_ref(), sign),
                _ => vec![],
            };
            (x, o)
        };
        let ((x1, o1), (x2, o2)) = rayon::join(
            || shape_ops(s1, phi1, meshes.map(|m| m.0), 1.0),
            || shape_ops(s2, phi2, meshes.map(|m| m.1), sign2),
        );
        (dx, dy, ox, oy) = (x1, x2, o1, o2);
        lap("operators", &mut timings);
    }
    let mask = if opts.resolvent {
        resolvent_mask(&s1.evals[..k1], &s2.evals[..k2], opts.gamma)
    } else {
        sqdiff_mask(&s1.evals[..k1], &s2.evals[..k2])
    };
    let taus = canonical_taus(a.as_ref(), b.as_ref(), (&dx, &dy), (&ox, &oy), mask.as_ref());
    let mu = [wd / taus[0], wl / taus[1], wc / taus[2], wo / taus[3]];

    // pyFM's x0: zeros or identity, column 0 = sign * sqrt(area2/area1) e_0.
    let mut x0 = match (&opts.init_c, opts.init) {
        (Some(c), _) => {
            if c.nrows() != k2 || c.ncols() != k1 {
                return Err(FmError::input(format!("initial map is {}x{}, expected k2 x k1 = {k2}x{k1}", c.nrows(), c.ncols())));
            }
            c.clone()
        }
        (None, Init::Zeros) => Mat::<f64>::zeros(k2, k1),
        (None, Init::Identity) => Mat::from_fn(k2, k1, |i, j| if i == j { 1.0 } else { 0.0 }),
    };
    let area1: f64 = s1.mass.iter().sum();
    let area2: f64 = s2.mass.iter().sum();
    let sign = (s1.evecs[(0, 0)] * s2.evecs[(0, 0)]).signum();
    for i in 0..k2 {
        x0[(i, 0)] = 0.0;
    }
    x0[(0, 0)] = sign * (area2 / area1).sqrt();

    let quad = Quadratic::assemble(a.as_ref(), b.as_ref(), mask.as_ref(), mu, (dx, dy), (ox, oy));

    lap("setup", &mut timings);
    let only_dl = quad.fams.is_empty();
    let want_closed = match opts.method {
        Method::ClosedForm => {
            if !only_dl {
                return Err(FmError::usage("the closed form needs w_dcomm = 0 and w_orient = 0"));
            }
            true
        }
        Method::Auto => only_dl && mu[0] > 0.0,
        Method::Lbfgs => false,
    };
    let mut bufs = EvalBufs::default();
    let mut g = Mat::<f64>::zeros(k2, k1);
    let (c, method, n_iter, n_eval, converged, message) = match if want_closed { closed_form(a.as_ref(), b.as_ref(), &quad.lw, mu[0], &x0) } else { None } {
        Some(c) => (c, "closed-form", 0, 0, true, "row-wise normal equations".to_string()),
        None => {
            if opts.method == Method::ClosedForm {
                return Err(FmError::numeric("closed form: a row system is singular (w_lap = 0 with too few descriptors?); use L-BFGS"));
            }
            let n = k1 * k2;
            // Preconditioner: the Hessian's diagonal in the eigenbases of Q1, Q2
            // (Q1 = U1 L1 U1^T, Q2 = U2 L2 U2^T): P^-1 R = U2 [(U2^T R U1) ./ den] U1^T, first
            // column kept at 0.
            let pc = if opts.precondition { eigenbasis_precond(&quad) } else { None };
            let apply = |r: &[f64], out: &mut [f64]| pc.as_ref().expect("only passed when built").apply(r, out);
            let pre: Option<lbfgs::Precond<'_>> = if pc.is_some() { Some(&apply) } else { None };
            let lopts = lbfgs::Options {
                m: 10,
                pgtol: opts.pgtol,
                factr: opts.factr,
                max_iter: opts.max_iter,
                max_eval: 2 * opts.max_iter + 10,
                line_search: LineSearch::ExactQuadratic,
                refresh: 50,
            };
            let x0v: Vec<f64> = (0..n).map(|t| x0[(t % k2, t / k2)]).collect();
            let rep = quad.with_helper(&mut bufs, |bufs| {
                let fg = |x: &[f64], gr: &mut [f64]| -> f64 {
                    let cm = MatRef::from_column_major_slice(x, k2, k1);
                    let e = quad.eval(cm, &mut g, bufs);
                    for j in 0..k1 {
                        for i in 0..k2 {
                            gr[j * k2 + i] = if j == 0 { 0.0 } else { g[(i, j)] };
                        }
                    }
                    e
                };
                lbfgs::minimize(fg, x0v, pre, &lopts)
            });
            let c = Mat::from_fn(k2, k1, |i, j| rep.x[j * k2 + i]);
            (c, "l-bfgs", rep.n_iter, rep.n_eval, rep.converged, rep.message.to_string())
        }
    };
    lap("solve", &mut timings);
    if !all_finite(&c) {
        return Err(FmError::numeric("the solve produced non-finite values"));
    }
    // Report the terms directly (not through the quadratic form).
    let mut ca = mm(c.as_ref(), a.as_ref());
    sub_assign(&mut ca, b.as_ref());
    let t_descr = 0.5 * fro2(ca.as_ref());
    let mut t_lap = 0.0;
    for j in 0..k1 {
        for i in 0..k2 {
            t_lap += 0.5 * mask[(i, j)] * c[(i, j)] * c[(i, j)];
        }
    }
    let mut t_ops = [0.0; 2];
    for f in &quad.fams {
        let e = op_term(c.as_ref(), &f.x, &f.y);
        if f.symmetric { t_ops[0] = e } else { t_ops[1] = e }
    }
    let terms = [t_descr, t_lap, t_ops[0], t_ops[1]];
    let energy = (0..4).map(|t| if mu[t] > 0.0 { mu[t] * terms[t] } else { 0.0 }).sum();
    Ok(Solution { c, energy, terms, mu, rank, rank_orient, method, n_iter, n_eval, converged, message, timings })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rnd(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }

    fn rmat(r: usize, c: usize, seed: &mut u64) -> Mat<f64> {
        Mat::from_fn(r, c, |_, _| rnd(seed))
    }

    /// A synthetic problem with all four families (random symmetric X/Y, general O).
    fn problem(seed: &mut u64, k1: usize, k2: usize, with_ops: bool) -> Quadratic {
        let p = 7;
        let a = rmat(k1, p, seed);
        let b = rmat(k2, p, seed);
        let mu = [0.7, 0.2, 0.5, 0.3];
        let ev1: Vec<f64> = (0..k1).map(|i| i as f64 * 1.3).collect();
        let ev2: Vec<f64> = (0..k2).map(|i| i as f64 * 1.1 + 0.05).collect();
        let mask = resolvent_mask(&ev1, &ev2, 0.5);
        let none = || (Vec::new(), Vec::new());
        let (dcomm, orient) = if with_ops {
            let sym = |m: Mat<f64>| Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)] + m[(j, i)]);
            let dx: Vec<Mat<f64>> = (0..3).map(|_| sym(rmat(k1, k1, seed))).collect();
            let dy: Vec<Mat<f64>> = (0..3).map(|_| sym(rmat(k2, k2, seed))).collect();
            let ox: Vec<Mat<f64>> = (0..2).map(|_| rmat(k1, k1, seed)).collect();
            let oy: Vec<Mat<f64>> = (0..2).map(|_| rmat(k2, k2, seed)).collect();
            ((dx, dy), (ox, oy))
        } else {
            (none(), none())
        };
        Quadratic::assemble(a.as_ref(), b.as_ref(), mask.as_ref(), mu, dcomm, orient)
    }

    #[test]
    fn gradient_matches_finite_differences_and_direct_energy() {
        let mut seed = 42;
        let (k1, k2) = (6, 5);
        let p = 7;
        // Rebuild with known A, B to compare against the direct formula.
        let a = rmat(k1, p, &mut seed);
        let b = rmat(k2, p, &mut seed);
        let ev1: Vec<f64> = (0..k1).map(|i| i as f64 * 1.3).collect();
        let ev2: Vec<f64> = (0..k2).map(|i| i as f64 * 1.1 + 0.05).collect();
        let mask = resolvent_mask(&ev1, &ev2, 0.5);
        let sym = |m: Mat<f64>| Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)] + m[(j, i)]);
        let dx: Vec<Mat<f64>> = (0..3).map(|_| sym(rmat(k1, k1, &mut seed))).collect();
        let dy: Vec<Mat<f64>> = (0..3).map(|_| sym(rmat(k2, k2, &mut seed))).collect();
        let ox: Vec<Mat<f64>> = (0..2).map(|_| rmat(k1, k1, &mut seed)).collect();
        let oy: Vec<Mat<f64>> = (0..2).map(|_| rmat(k2, k2, &mut seed)).collect();
        let c = rmat(k2, k1, &mut seed);
        // Each term alone, then all together.
        for term in 0..5 {
            let mut mu = [0.0; 4];
            if term < 4 { mu[term] = 0.9 } else { mu = [0.7, 0.2, 0.5, 0.3] }
            let q = Quadratic::assemble(a.as_ref(), b.as_ref(), mask.as_ref(), mu, (dx.clone(), dy.clone()), (ox.clone(), oy.clone()));
            let direct = |c: &Mat<f64>| -> f64 {
                let mut ca = mm(c.as_ref(), a.as_ref());
                sub_assign(&mut ca, b.as_ref());
                let mut e = 0.5 * mu[0] * fro2(ca.as_ref());
                for j in 0..k1 {
                    for i in 0..k2 {
                        e += 0.5 * mu[1] * mask[(i, j)] * c[(i, j)].powi(2);
                    }
                }
                e + mu[2] * op_term(c.as_ref(), &dx, &dy) + mu[3] * op_term(c.as_ref(), &ox, &oy)
            };
            let mut g = Mat::zeros(k2, k1);
            let mut bufs = EvalBufs::default();
            let e = q.eval(c.as_ref(), &mut g, &mut bufs);
            let ed = direct(&c);
            assert!((e - ed).abs() < 1e-12 * ed.abs().max(1.0), "term {term}: {e} vs {ed}");
            let h = 1e-6;
            for j in 0..k1 {
                for i in 0..k2 {
                    let (mut cp, mut cm) = (c.clone(), c.clone());
                    cp[(i, j)] += h;
                    cm[(i, j)] -= h;
                    let fd = (direct(&cp) - direct(&cm)) / (2.0 * h);
                    assert!((fd - g[(i, j)]).abs() < 1e-7 * (1.0 + fd.abs()), "term {term} ({i},{j}): {fd} vs {}", g[(i, j)]);
                }
            }
            // The Hessian diagonal: E(C + h e_ij) - 2E(C) + E(C - h e_ij) = h^2 H_ij,ij.
            let d = q.hess_diag();
            for (i, j) in [(0, 0), (2, 3), (4, 5)] {
                let (mut cp, mut cm) = (c.clone(), c.clone());
                cp[(i, j)] += 1e-3;
                cm[(i, j)] -= 1e-3;
                let fd = (direct(&cp) - 2.0 * ed + direct(&cm)) / 1e-6;
                assert!((fd - d[(i, j)]).abs() < 1e-5 * (1.0 + fd.abs()), "diag {term}: {fd} vs {}", d[(i, j)]);
            }
        }
    }

    #[test]
    fn closed_form_equals_lbfgs_optimum() {
        let mut seed = 7;
        let (k1, k2) = (8, 6);
        let q = problem(&mut seed, k1, k2, false);
        // Recover A from Q1 is not possible: build the closed form from the same random A, B.
        let mut seed2 = 7;
        let p = 7;
        let a = rmat(k1, p, &mut seed2);
        let b = rmat(k2, p, &mut seed2);
        let mut x0 = Mat::<f64>::zeros(k2, k1);
        x0[(0, 0)] = 0.8;
        let cf = closed_form(a.as_ref(), b.as_ref(), &q.lw, 0.7, &x0).unwrap();
        let mut g = Mat::zeros(k2, k1);
        let mut bufs = EvalBufs::default();
        let fg = |x: &[f64], gr: &mut [f64]| -> f64 {
            let e = q.eval(MatRef::from_column_major_slice(x, k2, k1), &mut g, &mut bufs);
            for j in 0..k1 {
                for i in 0..k2 {
                    gr[j * k2 + i] = if j == 0 { 0.0 } else { g[(i, j)] };
                }
            }
            e
        };
        let x0v: Vec<f64> = (0..k1 * k2).map(|t| x0[(t % k2, t / k2)]).collect();
        let opts = lbfgs::Options { pgtol: 1e-12, factr: 0.0, line_search: LineSearch::ExactQuadratic, ..Default::default() };
        let rep = lbfgs::minimize(fg, x0v, None, &opts);
        assert!(rep.converged, "{}", rep.message);
        for j in 0..k1 {
            for i in 0..k2 {
                assert!((rep.x[j * k2 + i] - cf[(i, j)]).abs() < 1e-9, "({i},{j})");
            }
        }
        assert_eq!(cf[(0, 0)], 0.8);
        assert_eq!(cf[(3, 0)], 0.0);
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

    /// The preconditioner's denominators are the Hessian's diagonal in the eigenbases of Q1, Q2:
    /// `<E, H E>` for `E = u2_i u1_j^T`, from the gradient (H E = G(E) - G(0)).
    #[test]
    fn preconditioner_is_the_hessian_diagonal_in_the_eigenbasis() {
        let mut seed = 5;
        let (k1, k2) = (7, 6);
        let q = problem(&mut seed, k1, k2, true);
        let EigenbasisPrecond { u1, u2, den } = eigenbasis_precond(&q).unwrap();
        let (mut g0, mut g1) = (Mat::zeros(k2, k1), Mat::zeros(k2, k1));
        let mut bufs = EvalBufs::default();
        q.eval(Mat::<f64>::zeros(k2, k1).as_ref(), &mut g0, &mut bufs);
        for (i, j) in [(0, 0), (2, 3), (5, 6), (4, 1)] {
            let e = Mat::from_fn(k2, k1, |a, b| u2[(a, i)] * u1[(b, j)]);
            q.eval(e.as_ref(), &mut g1, &mut bufs);
            let mut he = 0.0;
            for b in 0..k1 {
                for a in 0..k2 {
                    he += e[(a, b)] * (g1[(a, b)] - g0[(a, b)]);
                }
            }
            assert!((he - den[(i, j)]).abs() < 1e-10 * (1.0 + he.abs()), "({i},{j}): {he} vs {}", den[(i, j)]);
        }
    }

    /// The eigenbasis-preconditioned L-BFGS reaches the same minimiser as the plain one on a
    /// problem with all four families, in fewer iterations.
    #[test]
    fn eigenbasis_preconditioner_same_optimum() {
        let mut seed = 11;
        let (k1, k2) = (7, 6);
        let q = problem(&mut seed, k1, k2, true);
        let pc = eigenbasis_precond(&q).unwrap();
        let mut g = Mat::zeros(k2, k1);
        let mut bufs = EvalBufs::default();
        let mut run = |pre: bool| {
            let fg = |x: &[f64], gr: &mut [f64]| -> f64 {
                let e = q.eval(MatRef::from_column_major_slice(x, k2, k1), &mut g, &mut bufs);
                for j in 0..k1 {
                    for i in 0..k2 {
                        gr[j * k2 + i] = if j == 0 { 0.0 } else { g[(i, j)] };
                    }
                }
                e
            };
            let apply = |r: &[f64], out: &mut [f64]| pc.apply(r, out);
            let opts = lbfgs::Options { pgtol: 1e-11, factr: 0.0, line_search: LineSearch::ExactQuadratic, ..Default::default() };
            let mut x0 = vec![0.0; k1 * k2];
            x0[0] = 0.5;
            let p: Option<lbfgs::Precond<'_>> = if pre { Some(&apply) } else { None };
            lbfgs::minimize(fg, x0, p, &opts)
        };
        let (a, b) = (run(false), run(true));
        assert!(a.converged && b.converged);
        for (x, y) in a.x.iter().zip(&b.x) {
            assert!((x - y).abs() < 1e-8, "{x} vs {y}");
        }
        assert_eq!(a.x[1], 0.0);
        assert_eq!(b.x[0], 0.5);
    }

    #[test]
    fn multiplication_by_constant_is_identity_and_ops_are_linear() {
        // Orthonormal basis for the mass M: phi = M^-1/2 Q with Q orthonormal.
        let (n, k) = (40, 6);
        let mut seed = 3;
        let mass: Vec<f64> = (0..n).map(|i| 0.5 + (i % 7) as f64 * 0.1).collect();
        let raw = rmat(n, k, &mut seed);
        let qr = raw.qr();
        let qm = qr.compute_thin_Q();
        let phi = Mat::from_fn(n, k, |i, j| qm[(i, j)] / mass[i].sqrt());
        let w = Mat::from_fn(n, 3, |_i, j| if j == 0 { 1.0 } else { rnd(&mut seed) + j as f64 });
        let ops = multiplication_ops(phi.as_ref(), &mass, w.as_ref());
        for a in 0..k {
            for b in 0..k {
                let want = if a == b { 1.0 } else { 0.0 };
                assert!((ops[0][(a, b)] - want).abs() < 1e-12);
                let direct: f64 = (0..n).map(|i| mass[i] * w[(i, 1)] * phi[(i, a)] * phi[(i, b)]).sum();
                assert!((ops[1][(a, b)] - direct).abs() < 1e-12);
            }
        }
        // Recombination keeps sum_i ||X_i||^2 and sum_i tr X_i tr Y_i (used by the taus).
        let d1 = Mat::from_fn(n, 4, |i, j| ((i * (j + 1)) as f64 * 0.3).sin());
        let d2 = Mat::from_fn(n, 4, |i, j| ((i * (j + 1)) as f64 * 0.31).cos());
        let full1 = multiplication_ops(phi.as_ref(), &mass, d1.as_ref());
        let full2 = multiplication_ops(phi.as_ref(), &mass, d2.as_ref());
        let (_, g1) = descriptor_moments(phi.as_ref(), &mass, d1.as_ref(), true);
        let (_, g2) = descriptor_moments(phi.as_ref(), &mass, d2.as_ref(), true);
        let (vr, rel) = reduce_pairs(&g1, &g2, 1e-12).unwrap();
        assert!(rel[0] == 1.0 && rel.windows(2).all(|w| w[0] >= w[1]));
        let (w1, w2) = (mm(d1.as_ref(), vr.as_ref()), mm(d2.as_ref(), vr.as_ref()));
        let red1 = multiplication_ops(phi.as_ref(), &mass, w1.as_ref());
        let red2 = multiplication_ops(phi.as_ref(), &mass, w2.as_ref());
        let (t_full, _) = oplist_trace(&full1, &full2, k, k, false);
        let (t_red, _) = oplist_trace(&red1, &red2, k, k, false);
        assert!((t_full - t_red).abs() < 1e-10 * t_full.abs());
        let c = rmat(k, k, &mut seed);
        let e_full = op_term(c.as_ref(), &full1, &full2);
        let e_red = op_term(c.as_ref(), &red1, &red2);
        assert!((e_full - e_red).abs() < 1e-10 * e_full, "{e_full} vs {e_red}");
    }
}
