//! The k smallest eigenpairs of the generalized problem W phi = lambda M phi (cotan stiffness W,
//! mass M; course section 2.3), by shift-invert block Krylov-Schur (thick-restart block Lanczos
//! with full re-orthogonalisation; Stewart 2001, Zhou and Saad 2008 for the block form).
//!
//! Method.
//! 1. Vertices with zero mass (isolated vertices, vertices only on degenerate faces) are removed
//!    from the problem before anything is factorised, so M is never singular; their eigenvector
//!    entries are 0 in the output.
//! 2. A = W + s M (s > 0, default s = 0.01 / area, so s M does not depend on the mesh scale;
//!    scipy/pyFM's `sigma=-0.01` is s = 0.01) is factored once by sparse Cholesky (AMD).
//! 3. The operator whose largest eigenvalues theta = 1/(lambda + s) are wanted:
//!    - diagonal (lumped) M = D^2: the symmetric standard form T = D A^-1 D in the Euclidean inner
//!      product, psi = D phi;
//!    - full M: T = A^-1 M, self-adjoint in the M inner product <x, y> = x^T M y (all
//!      orthogonalisation is done in that inner product; no factorisation of M is needed).
//! 4. Block Krylov-Schur: a B-orthonormal basis V (B = I or M) grown block by block, T V_j is
//!    orthogonalised against the last two blocks (local pass), then against the whole basis by
//!    block classical Gram-Schmidt (GEMM, a second full pass only when the DGKS test asks for it)
//!    and orthonormalised by an eigen-decomposition of its Gram matrix (rank-revealing: lost
//!    directions are replaced by random vectors) followed by Cholesky-QR. The coefficients give the
//!    projected matrix H = V^T B T V, with T V = V H + V_next R E^T. Rayleigh-Ritz on H; a Ritz pair
//!    (theta, x = V y) has residual ||T x - theta x||_B = ||R E^T y|| and converges when that is
//!    <= tol * theta (ARPACK's criterion for the inverted operator). Since
//!    T x - theta x = -theta A^-1 (W - lambda M) x, this bounds the residual of W phi = lambda M phi
//!    in the smoothing norm ||A^-1 r||_M: ||A^-1 (W phi - lambda M phi)||_M <= tol ||phi||_M,
//!    roughly ||W phi - lambda M phi||_{M^-1} <= tol (lambda + s) for smooth residuals. (The plain
//!    M^-1-norm residual has a rounding floor of about eps lambda_max / lambda, which grows with the
//!    mesh resolution, so it cannot serve as a stopping test; it is reported in the statistics.)
//!    When the basis is full (cap `max_basis`, memory O(n k)) it is restarted with the converged
//!    Ritz vectors (locked: their coupling to the rest is dropped, and they are no longer updated)
//!    and the best unconverged ones (thick restart), the coupling block becomes R E^T Y.
//! 5. lambda = 1/theta - s, ascending; phi = D^-1 psi (diagonal M).
//!
//! Tiny problems (at most `max(3k, 200)` vertices) are solved densely instead (Cholesky of M and a
//! dense symmetric eigensolve); never an n x n dense problem otherwise.
//!
//! Sign convention: each eigenvector is flipped so that its entry of largest absolute value (the
//! first one in vertex order on exact ties) is positive. Within a cluster of (numerically)
//! repeated eigenvalues the basis itself is arbitrary (it depends on the seeded start block),
//! only the spanned subspace is determined.

use crate::numerics::cholesky::SparseCholesky;
use crate::error::{FmError, Result};
use crate::operators::laplacian::{Laplacian, Mass};
use crate::numerics::tall::{for_row_chunks, gemm_rows, gemm_tn};
use faer::linalg::matmul::matmul;
use faer::sparse::linalg::matmul::sparse_dense_matmul;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};
use std::time::Instant;

/// Options of [`eigs`].
#[derive(Debug, Clone)]
pub struct EigsOptions {
    /// Number of eigenpairs.
    pub k: usize,
    /// Residual tolerance: ||T x - theta x||_B <= tol theta for every pair (see the module docs).
    pub tol: f64,
    /// Block size (0 = automatic: 16, at most k). Should be at least the largest expected
    /// multiplicity.
    pub block: usize,
    /// Basis cap in vectors (0 = automatic: max(2k, k + 4 block)).
    pub max_basis: usize,
    /// Shift s of A = W + s M (None = 0.01 / total area).
    pub shift: Option<f64>,
    /// Seed of the random start block.
    pub seed: u64,
    /// Maximum number of restarts before giving up.
    pub max_restarts: usize,
    /// Also measure the result: [`EigsStats::max_residual`] and [`EigsStats::max_orth_error`]
    /// (products with W and M and a k x k Gram matrix, about 5 % of the solve at 5k vertices;
    /// NaN when off).
    pub check: bool,
    /// Krylov, hierarchical subspace iteration, or chosen by size ([`Method`]).
    pub method: Method,
    /// Hierarchical method: guard vectors beyond k (0 = automatic: max(k, 16)).
    pub extra: usize,
    /// Hierarchical method: stop coarsening at this many vertices (0 = as coarse as the
    /// subspace allows).
    pub coarse_size: usize,
    /// Krylov: solve the blocks with [`SparseCholesky::solve_interleaved`] (default) rather
    /// than faer's solve (the two agree to rounding; the hierarchical method's coarsest solve
    /// keeps faer's, see `subspace.rs`).
    pub interleaved_solve: bool,
}

/// Which eigensolver runs on problems too large for the dense path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Shift-invert block Krylov-Schur (this module).
    Krylov,
    /// Hierarchical subspace iteration ([`super::subspace`]).
    Hierarchical,
    /// By size: see [`Method::resolve`].
    Auto,
}

/// The interleaved solve is used from this many vertices on: below, faer's solve keeps the
/// outputs of tests/golden (FAUST 6890, C12 to 1e-12; the interleaved solve moved it by 2e-12).
pub const INTERLEAVED_MIN_VERTICES: usize = 20_000;

/// `auto` uses the hierarchical method from this many vertices on (measured, docs/eigs.md).
pub const AUTO_HIERARCHICAL_MIN_VERTICES: usize = usize::MAX;

impl Method {
    /// The method `auto` picks for a problem of n vertices.
    pub fn resolve(self, n: usize) -> Method {
        match self {
            Method::Auto if n >= AUTO_HIERARCHICAL_MIN_VERTICES => Method::Hierarchical,
            Method::Auto => Method::Krylov,
            m => m,
        }
    }
}

impl std::str::FromStr for Method {
    type Err = FmError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "krylov" => Ok(Method::Krylov),
            "hierarchical" => Ok(Method::Hierarchical),
            "auto" => Ok(Method::Auto),
            _ => Err(FmError::usage(format!("unknown method '{s}' (krylov, hierarchical or auto)"))),
        }
    }
}

impl EigsOptions {
    pub fn new(k: usize) -> Self {
        EigsOptions {
            k,
            tol: 1e-12,
            block: 0,
            max_basis: 0,
            shift: None,
            seed: 0x5eed_f00d,
            max_restarts: 500,
            check: false,
            method: Method::Auto,
            extra: 0,
            coarse_size: 0,
            interleaved_solve: true,
        }
    }
}

/// What the solver did.
#[derive(Debug, Clone, Default)]
pub struct EigsStats {
    /// Vertices in the problem (non-zero mass).
    pub n_active: usize,
    /// Zero-mass vertices removed from the problem (their eigenvector entries are 0).
    pub removed_vertices: usize,
    /// The shift s used in A = W + s M.
    pub shift: f64,
    /// True when the small problem was solved densely.
    pub dense: bool,
    pub block: usize,
    pub max_basis: usize,
    /// Right-hand sides solved with the Cholesky factor.
    pub solves: usize,
    pub restarts: usize,
    /// Stored values of the Cholesky factor.
    pub nnz_factor: usize,
    /// max_i ||W phi_i - lambda_i M phi_i||_{Ml^-1} / (lambda_k + s), Ml the lumped mass
    /// (NaN unless [`EigsOptions::check`]).
    pub max_residual: f64,
    /// max |Phi^T M Phi - I| (NaN unless [`EigsOptions::check`]).
    pub max_orth_error: f64,
    pub t_factor: f64,
    pub t_solve: f64,
    pub t_orth: f64,
    pub t_rr: f64,
    pub t_restart: f64,
    pub t_total: f64,
    /// The method that ran: "dense", "krylov" or "hierarchical".
    pub method: String,
    /// Hierarchical: vertices per level, finest first.
    pub levels: Vec<usize>,
    /// Hierarchical: subspace iterations per level, finest first.
    pub level_iters: Vec<usize>,
    /// Hierarchical: solves of the Krylov solve on the coarsest level.
    pub solves_coarse: usize,
    /// Hierarchical: the largest residual of the last finest-level test.
    pub last_residual: f64,
    /// Hierarchical: time to build the levels, and of the coarsest solve.
    pub t_hierarchy: f64,
    pub t_coarse: f64,
}

/// The result: `evals` ascending, `evecs` (n x k) with Phi^T M Phi = I.
#[derive(Debug, Clone)]
pub struct Eigen {
    pub evals: Vec<f64>,
    pub evecs: Mat<f64>,
    pub stats: EigsStats,
}

/// Eigenpairs of a Laplacian (see [`eigs`]).
pub fn laplacian_eigs(lap: &Laplacian, opts: &EigsOptions, progress: &mut dyn FnMut(&str)) -> Result<Eigen> {
    eigs(&lap.stiffness, &lap.mass, opts, progress)
}

/// Deterministic pseudo-random numbers (splitmix64), uniform in [-1, 1).
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    fn fill(&mut self, mut x: MatMut<'_, f64>) {
        for j in 0..x.ncols() {
            for i in 0..x.nrows() {
                x[(i, j)] = self.uniform();
            }
        }
    }
}

/// The inner product of the Krylov basis: Euclidean, or x^T M y for a sparse M.
enum Metric<'a> {
    Identity,
    Sparse(&'a SparseColMat<usize, f64>),
}

impl Metric<'_> {
    /// B x (None for the identity: use x itself).
    fn apply(&self, x: MatRef<'_, f64>) -> Option<Mat<f64>> {
        match self {
            Metric::Identity => None,
            Metric::Sparse(m) => {
                let mut y = Mat::zeros(x.nrows(), x.ncols());
                sparse_dense_matmul(y.as_mut(), Accum::Replace, m.as_ref(), x, 1.0, Par::Seq);
                Some(y)
            }
        }
    }
    /// Gram matrix X^T B X.
    fn gram(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        let bx = self.apply(x);
        let bx = bx.as_ref().map(|m| m.as_ref()).unwrap_or(x);
        gemm_tn(x, bx)
    }
}

/// Number of connected components of the graph of the nonzero off-diagonal entries of `w`.
fn pattern_components(w: &SparseColMat<usize, f64>) -> usize {
    let n = w.nrows();
    let mut d = crate::shape::topology::Dsu::new(n);
    let (cp, ri, v) = (w.symbolic().col_ptr(), w.symbolic().row_idx(), w.val());
    for j in 0..n {
        for p in cp[j]..cp[j + 1] {
            if ri[p] != j && v[p] != 0.0 {
                d.union(ri[p], j);
            }
        }
    }
    (0..n).filter(|&i| d.find(i) == i).count()
}

/// One pass of block classical Gram-Schmidt: C = V^T B W, W -= V C. Returns C (m x b).
/// The product is formed as (B W)^T V (b x m), the fast orientation for skinny W.
fn gs_pass(v: MatRef<'_, f64>, mut w: MatMut<'_, f64>, metric: &Metric) -> Mat<f64> {
    let (m, b) = (v.ncols(), w.ncols());
    if m == 0 {
        return Mat::zeros(m, b);
    }
    let c = {
        let bw = metric.apply(w.as_ref());
        let bw = bw.as_ref().map(|x| x.as_ref()).unwrap_or(w.as_ref());
        // (B W)^T V (b x m) is the fast orientation for skinny W.
        gemm_tn(bw, v).transpose().to_owned()
    };
    gemm_rows(w.as_mut(), Accum::Add, v, c.as_ref(), -1.0);
    c
}

/// X <- X R^-1 for an upper-triangular R (b x b).
fn right_solve_upper(x: &mut Mat<f64>, r: MatRef<'_, f64>) {
    let b = r.nrows();
    let mut rinv = Mat::<f64>::identity(b, b);
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(r, rinv.as_mut(), Par::Seq);
    let mut out = Mat::zeros(x.nrows(), b);
    gemm_rows(out.as_mut(), Accum::Replace, x.as_ref(), rinv.as_ref(), 1.0);
    *x = out;
}

/// Cholesky-QR in the B inner product: X <- X R^-1 with X^T B X = R^T R. Returns R.
fn chol_qr(x: &mut Mat<f64>, metric: &Metric) -> Result<Mat<f64>> {
    let g = metric.gram(x.as_ref());
    let llt = g
        .llt(Side::Lower)
        .map_err(|_| FmError::numeric("eigensolver: block orthonormalisation failed (rank-deficient block)"))?;
    let r = llt.L().transpose().to_owned();
    right_solve_upper(x, r.as_ref());
    Ok(r)
}

/// Make W (n x b) B-orthogonal to the B-orthonormal V (n x m) and B-orthonormal itself.
/// Returns (C, R) with W_in = V C + Q R (Q the new W); directions of W_in that lie in span(V)
/// (rank deficiency, an exhausted Krylov space) get R rows of zero and random replacements.
fn orthonormalize(
    v: MatRef<'_, f64>,
    w: &mut Mat<f64>,
    metric: &Metric,
    rng: &mut Rng,
    locked: usize,
) -> Result<(Mat<f64>, Mat<f64>)> {
    let b = w.ncols();
    let n = w.nrows();
    let g0 = metric.gram(w.as_ref());
    let scale2 = (0..b).map(|i| g0[(i, i)]).fold(0.0, f64::max);
    // Local pass first: in exact arithmetic T V_j lies in the span of the last two blocks and the
    // next one (the block three-term recurrence), so projecting out the last two blocks (2b
    // columns, cheap) leaves only rounding-level components along the rest of the basis. The full
    // pass after it then barely shrinks W, which lets the DGKS test below skip the second full
    // pass: the basis is read twice per block instead of four times. After a restart the new
    // block is coupled to every kept vector, the full pass shrinks W, and the second pass runs.
    let nv = v.ncols();
    let nloc = (2 * b).min(nv);
    let mut c = Mat::<f64>::zeros(nv, b);
    let g_before = if nloc < nv {
        let cl = gs_pass(v.subcols(nv - nloc, nloc), w.as_mut(), metric);
        c.as_mut().subrows_mut(nv - nloc, nloc).copy_from(&cl);
        metric.gram(w.as_ref())
    } else {
        g0.clone()
    };
    if nv > 0 {
        c += gs_pass(v, w.as_mut(), metric);
    }

    // Rank-revealing orthonormalisation: G = W^T B W = U S U^T, Q = W U S^-1/2, R1 = S^1/2 U^T.
    let g1 = metric.gram(w.as_ref());
    let evd = g1.self_adjoint_eigen(Side::Lower).map_err(|_| FmError::numeric("eigensolver: eigen-decomposition of a Gram matrix failed"))?;
    let s = evd.S().column_vector();
    let u = evd.U();
    let smax = (0..b).map(|i| s[i]).fold(0.0, f64::max);
    let thresh = 1e-20 * scale2.max(f64::MIN_POSITIVE);
    let mut scaled_u = u.to_owned();
    let mut r1 = Mat::<f64>::zeros(b, b);
    let mut deflated = Vec::new();
    for i in 0..b {
        if s[i] > thresh && s[i] > 1e-28 * smax {
            let sq = s[i].sqrt();
            for j in 0..b {
                scaled_u[(j, i)] = u[(j, i)] / sq;
                r1[(i, j)] = sq * u[(j, i)];
            }
        } else {
            deflated.push(i);
        }
    }
    let mut q = Mat::zeros(n, b);
    gemm_rows(q.as_mut(), Accum::Replace, w.as_ref(), scaled_u.as_ref(), 1.0);
    for &i in &deflated {
        rng.fill(q.as_mut().subcols_mut(i, 1));
        // r1 row i stays 0: this direction of W_in is dropped (it is numerically in span(V)).
    }

    // Second Gram-Schmidt pass on Q: Q = V C2 + Q2 ("twice is enough", Giraud et al. 2005).
    // It is skipped when no column lost more than half its squared norm in the first pass (then
    // one pass already leaves orthogonality at rounding level: the DGKS criterion), and done twice
    // when random vectors came in.
    let min_ratio = (0..b).map(|i| g1[(i, i)] / g_before[(i, i)].max(f64::MIN_POSITIVE)).fold(f64::INFINITY, f64::min);
    let passes = if !deflated.is_empty() { 2 } else if min_ratio > 0.5 { 0 } else { 1 };
    // The leading `locked` columns of V are converged eigenvectors of T: T V_j is orthogonal to
    // them up to their residuals (u^T T v = theta u^T v + r_u^T v), so one pass against them is
    // enough and the second pass runs over the active columns only (unless random vectors came in).
    let skip = if deflated.is_empty() { locked.min(v.ncols()) } else { 0 };
    let va = v.subcols(skip, v.ncols() - skip);
    for _ in 0..passes {
        let c2 = gs_pass(va, q.as_mut(), metric);
        // W_in = V (C1 + C2 R1) + Q2 R1
        if va.ncols() > 0 {
            let rows = va.ncols();
            matmul(c.as_mut().subrows_mut(skip, rows), Accum::Add, c2.as_ref(), r1.as_ref(), 1.0, Par::Seq);
        }
    }
    // Q2 = Q3 R2 (Cholesky-QR, twice if not yet orthonormal to rounding).
    let r2 = chol_qr(&mut q, metric)?;
    let mut r = &r2 * &r1;
    let g3 = metric.gram(q.as_ref());
    let mut err = 0.0f64;
    for j in 0..b {
        for i in 0..b {
            err = err.max((g3[(i, j)] - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    if err > 1e-14 {
        let r3 = chol_qr(&mut q, metric)?;
        r = &r3 * &r;
    }
    *w = q;
    Ok((c, r))
}

/// Restrict a square CSC matrix to the kept indices (map: old -> new).
fn restrict(a: &SparseColMat<usize, f64>, map: &[Option<usize>], n_new: usize) -> SparseColMat<usize, f64> {
    let cp = a.symbolic().col_ptr();
    let ri = a.symbolic().row_idx();
    let v = a.val();
    let mut t = Vec::with_capacity(v.len());
    for j in 0..a.ncols() {
        if let Some(jn) = map[j] {
            for p in cp[j]..cp[j + 1] {
                if let Some(i_n) = map[ri[p]] {
                    t.push(Triplet::new(i_n, jn, v[p]));
                }
            }
        }
    }
    SparseColMat::try_new_from_triplets(n_new, n_new, &t).expect("valid triplets")
}

fn to_triplets(a: &SparseColMat<usize, f64>, scale: f64, out: &mut Vec<Triplet<usize, usize, f64>>) {
    let cp = a.symbolic().col_ptr();
    let ri = a.symbolic().row_idx();
    for j in 0..a.ncols() {
        for p in cp[j]..cp[j + 1] {
            out.push(Triplet::new(ri[p], j, scale * a.val()[p]));
        }
    }
}

/// A = W + s M (CSC).
pub(crate) fn shifted(w: &SparseColMat<usize, f64>, m: &SparseColMat<usize, f64>, shift: f64) -> SparseColMat<usize, f64> {
    let mut t = Vec::with_capacity(w.val().len() + m.val().len());
    to_triplets(w, 1.0, &mut t);
    to_triplets(m, shift, &mut t);
    SparseColMat::try_new_from_triplets(w.nrows(), w.ncols(), &t).expect("valid triplets")
}

/// Dense generalized eigensolve for tiny problems: M = L L^T, C = L^-1 W L^-T, phi = L^-T y.
fn dense_eigs(w: &SparseColMat<usize, f64>, m: &SparseColMat<usize, f64>, k: usize) -> Result<(Vec<f64>, Mat<f64>)> {
    let n = w.nrows();
    let dense = |a: &SparseColMat<usize, f64>| {
        let mut d = Mat::<f64>::zeros(n, n);
        let cp = a.symbolic().col_ptr();
        let ri = a.symbolic().row_idx();
        for j in 0..n {
            for p in cp[j]..cp[j + 1] {
                d[(ri[p], j)] += a.val()[p];
            }
        }
        d
    };
    let wd = dense(w);
    let md = dense(m);
    let llt = md.llt(Side::Lower).map_err(|_| FmError::numeric("mass matrix is not positive definite"))?;
    let l = llt.L().to_owned();
    let mut x = wd;
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(l.as_ref(), x.as_mut(), Par::Seq);
    let mut c = x.transpose().to_owned();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(l.as_ref(), c.as_mut(), Par::Seq);
    let c = Mat::from_fn(n, n, |i, j| 0.5 * (c[(i, j)] + c[(j, i)]));
    let evd = c.self_adjoint_eigen(Side::Lower).map_err(|_| FmError::numeric("dense eigensolve failed"))?;
    let s = evd.S().column_vector();
    let evals: Vec<f64> = (0..k).map(|i| s[i]).collect();
    let mut phi = evd.U().subcols(0, k).to_owned();
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(l.transpose(), phi.as_mut(), Par::Seq);
    Ok((evals, phi))
}

/// Flip each column so that its entry of largest |value| (first on ties) is positive.
pub fn fix_signs(mut x: MatMut<'_, f64>) {
    for j in 0..x.ncols() {
        let mut best = 0usize;
        let mut bv = -1.0;
        for i in 0..x.nrows() {
            let a = x[(i, j)].abs();
            if a > bv {
                bv = a;
                best = i;
            }
        }
        if x[(best, j)] < 0.0 {
            for i in 0..x.nrows() {
                x[(i, j)] = -x[(i, j)];
            }
        }
    }
}

/// The k smallest eigenpairs of W phi = lambda M phi (see the module documentation).
pub fn eigs(w_full: &SparseColMat<usize, f64>, mass: &Mass, opts: &EigsOptions, progress: &mut dyn FnMut(&str)) -> Result<Eigen> {
    let t0 = Instant::now();
    let n = w_full.nrows();
    if w_full.ncols() != n || mass.n() != n {
        return Err(FmError::input(format!(
            "stiffness is {} x {} but the mass has {} entries",
            w_full.nrows(),
            w_full.ncols(),
            mass.n()
        )));
    }
    let k = opts.k;
    if k == 0 {
        return Err(FmError::usage("k must be at least 1"));
    }
    if !(opts.tol > 0.0 && opts.tol < 1.0) {
        return Err(FmError::usage(format!("tol = {} must be in (0, 1)", opts.tol)));
    }
    let lumped = mass.lumped();
    // 1. Remove zero-mass vertices.
    let mut map = vec![None; n];
    let mut active = Vec::with_capacity(n);
    for i in 0..n {
        if lumped[i] > 0.0 && lumped[i].is_finite() {
            map[i] = Some(active.len());
            active.push(i);
        }
    }
    let na = active.len();
    let removed = n - na;
    if k >= na {
        let extra = if removed > 0 { format!(", after removing {removed} zero-mass vertices") } else { String::new() };
        return Err(FmError::input(format!("k = {k} must be smaller than the number of vertices ({na}{extra})")));
    }
    let w = if removed > 0 { restrict(w_full, &map, na) } else { w_full.clone() };
    let m_sparse = match mass {
        Mass::Diagonal(d) => {
            let t: Vec<_> = active.iter().enumerate().map(|(i, &o)| Triplet::new(i, i, d[o])).collect();
            SparseColMat::try_new_from_triplets(na, na, &t).expect("valid triplets")
        }
        Mass::Full(m) => {
            if removed > 0 {
                restrict(m, &map, na)
            } else {
                m.clone()
            }
        }
    };
    let area: f64 = active.iter().map(|&i| lumped[i]).sum();
    let shift = opts.shift.unwrap_or(0.01 / area);
    if !(shift > 0.0 && shift.is_finite()) {
        return Err(FmError::usage(format!("shift = {shift} must be positive")));
    }
    let mut stats = EigsStats { n_active: na, removed_vertices: removed, shift, ..Default::default() };

    // Block size: 8 is fastest on connected meshes (FAUST k = 100: 0.36 s vs 0.44 s with 16);
    // a block Krylov method resolves exact multiplicities up to about the block size, and a mesh
    // with c components has the eigenvalue 0 (and, for c copies of one shape, every eigenvalue)
    // c times, so disconnected meshes get a block of at least min(c, 64) (and at least 16).
    let b = if opts.block == 0 {
        let c = pattern_components(&w);
        let b = if c <= 1 { 8 } else { c.clamp(16, 64) };
        b.min(k.max(4))
    } else {
        opts.block
    };
    // Basis cap: 2k. Measured (bench/results/2026-12-21-eigs-interleaved.md): at k = 100 a cap
    // of 250 takes 392 solves and 2 restarts against 440 and 5 (0.86x at 110k), but it moves
    // the eigenvectors at the tolerance level and tests/golden (C12 to 1e-12) would need new
    // reference outputs, so it is not the default yet.
    let mut mmax = if opts.max_basis == 0 {
        (2 * k).max(k + 4 * b)
    } else {
        opts.max_basis.max(k + 2 * b)
    };
    stats.block = b;

    let (evals, evecs_a) = if na <= (3 * k).max(200) || mmax + 2 * b > na {
        // Tiny problem: dense.
        stats.dense = true;
        stats.method = "dense".into();
        let (ev, phi) = dense_eigs(&w, &m_sparse, k)?;
        (ev, phi)
    } else {
        mmax = mmax.min(na - 2 * b);
        stats.max_basis = mmax;
        // 2. A = W + s M and its Cholesky factor.
        let tf = Instant::now();
        let a = shifted(&w, &m_sparse, shift);
        progress(&format!("factoring {na} x {na}"));
        let chol = SparseCholesky::factor(&a).map_err(|e| {
            FmError::numeric(format!("W + {shift:.3e} M: {} (is W positive semi-definite?)", e.msg))
        })?;
        stats.nnz_factor = chol.nnz_factor();
        stats.t_factor = tf.elapsed().as_secs_f64();
        let hier = if opts.method.resolve(na) == Method::Hierarchical {
            super::subspace::hierarchical(&w, &m_sparse, &chol, shift, opts, &mut stats, progress)?
        } else {
            None
        };
        match hier {
            Some(r) => {
                stats.method = "hierarchical".into();
                r
            }
            None => {
                stats.method = "krylov".into();
                let d: Option<Vec<f64>> = match mass {
                    Mass::Diagonal(dm) => Some(active.iter().map(|&i| dm[i].sqrt()).collect()),
                    Mass::Full(_) => None,
                };
                let metric = match d {
                    Some(_) => Metric::Identity,
                    None => Metric::Sparse(&m_sparse),
                };
                let ops = Ops { chol: &chol, d: d.as_deref(), m: &m_sparse, metric: &metric, interleaved: opts.interleaved_solve && na >= INTERLEAVED_MIN_VERTICES };
                let (theta, mut x) = krylov_schur(&ops, k, b, mmax, opts, &mut stats, progress)?;
                if let Some(d) = &d {
                    for j in 0..k {
                        for i in 0..na {
                            x[(i, j)] /= d[i];
                        }
                    }
                }
                let ev: Vec<f64> = theta.iter().map(|&t| 1.0 / t - shift).collect();
                (ev, x)
            }
        }
    };

    let mut evecs_a = evecs_a;
    fix_signs(evecs_a.as_mut());
    (stats.max_residual, stats.max_orth_error) =
        if opts.check { result_errors(&w, &m_sparse, &evals, evecs_a.as_ref(), &active, &lumped, shift) } else { (f64::NAN, f64::NAN) };

    // Back to all vertices (0 on removed ones).
    let evecs = if removed == 0 {
        evecs_a
    } else {
        let mut e = Mat::zeros(n, k);
        for j in 0..k {
            for (ia, &i) in active.iter().enumerate() {
                e[(i, j)] = evecs_a[(ia, j)];
            }
        }
        e
    };
    stats.t_total = t0.elapsed().as_secs_f64();
    Ok(Eigen { evals, evecs, stats })
}

/// Residual and M-orthonormality of the eigenpairs of the active problem (see [`EigsStats`]).
fn result_errors(
    w: &SparseColMat<usize, f64>,
    m_sparse: &SparseColMat<usize, f64>,
    evals: &[f64],
    evecs_a: MatRef<'_, f64>,
    active: &[usize],
    lumped: &[f64],
    shift: f64,
) -> (f64, f64) {
    let (na, k) = evecs_a.shape();
    let mut wx = Mat::zeros(na, k);
    sparse_dense_matmul(wx.as_mut(), Accum::Replace, w.as_ref(), evecs_a.as_ref(), 1.0, Par::Seq);
    let mut mx = Mat::zeros(na, k);
    sparse_dense_matmul(mx.as_mut(), Accum::Replace, m_sparse.as_ref(), evecs_a.as_ref(), 1.0, Par::Seq);
    let mut max_res = 0.0f64;
    let window = evals[k - 1].abs() + shift;
    for j in 0..k {
        let mut r2 = 0.0;
        for (i, &o) in active.iter().enumerate() {
            let r = wx[(i, j)] - evals[j] * mx[(i, j)];
            r2 += r * r / lumped[o];
        }
        max_res = max_res.max(r2.sqrt() / window);
    }
    let g = gemm_tn(evecs_a.as_ref(), mx.as_ref());
    let mut orth = 0.0f64;
    for j in 0..k {
        for i in 0..k {
            orth = orth.max((g[(i, j)] - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    (max_res, orth)
}

/// Lock a Ritz pair when its residual is below LOCK_FACTOR * tol.
const LOCK_FACTOR: f64 = 0.1;

/// What the Krylov iteration needs.
struct Ops<'a> {
    chol: &'a SparseCholesky,
    /// sqrt of the diagonal mass (standard form), None for the full mass.
    d: Option<&'a [f64]>,
    m: &'a SparseColMat<usize, f64>,
    metric: &'a Metric<'a>,
    interleaved: bool,
}

/// Apply the shift-inverted operator in place: T X = D A^-1 D X (diagonal M) or A^-1 M X.
/// The block is solved in one interleaved sweep over the factor
/// ([`SparseCholesky::solve_interleaved`]): measured at 110k vertices (loaded machine), 5.4-6.3
/// ms per column against 11.5-13.9 ms for faer's solve in two parallel halves of 4 columns.
fn apply_op(ops: &Ops, x: &mut Mat<f64>) {
    let (chol, m) = (ops.chol, ops.m);
    let solve = |y: MatMut<'_, f64>| {
        if ops.interleaved {
            chol.solve_interleaved(y)
        } else {
            chol.solve_in_place_par(y, Par::Seq)
        }
    };
    match ops.d {
        Some(d) => {
            for j in 0..x.ncols() {
                for i in 0..x.nrows() {
                    x[(i, j)] *= d[i];
                }
            }
            solve(x.as_mut());
            for j in 0..x.ncols() {
                for i in 0..x.nrows() {
                    x[(i, j)] *= d[i];
                }
            }
        }
        None => {
            let mut y = Mat::zeros(x.nrows(), x.ncols());
            sparse_dense_matmul(y.as_mut(), Accum::Replace, m.as_ref(), x.as_ref(), 1.0, Par::Seq);
            solve(y.as_mut());
            *x = y;
        }
    }
}

/// Block Krylov-Schur for the k largest eigenvalues of T. Returns theta (descending) and the
/// B-orthonormal eigenvectors of T (n x k).
#[allow(clippy::too_many_arguments)]
fn krylov_schur(
    ops: &Ops,
    k: usize,
    b: usize,
    mmax: usize,
    opts: &EigsOptions,
    stats: &mut EigsStats,
    progress: &mut dyn FnMut(&str),
) -> Result<(Vec<f64>, Mat<f64>)> {
    let n = ops.chol.n();
    let metric = ops.metric;
    let mut rng = Rng(opts.seed);
    let mut v = Mat::<f64>::zeros(n, mmax + b);
    let mut h = Mat::<f64>::zeros(mmax + b, mmax + b);
    let mut w = Mat::<f64>::zeros(n, b);
    rng.fill(w.as_mut());
    orthonormalize(v.as_ref().subcols(0, 0), &mut w, metric, &mut rng, 0)?;
    v.as_mut().subcols_mut(0, b).copy_from(&w);
    // Columns 0..l locked, l..m active (expanded), m..m+b the pending block.
    let (mut l, mut m) = (0usize, 0usize);
    let mut locked_theta: Vec<f64> = Vec::new();
    // Kept basis size after a restart.
    let keep_total = ((k + mmax) / 2).max(k + b).min(mmax - b);

    loop {
        // Expand block by block until the basis is full; Rayleigh-Ritz only then (as ARPACK:
        // checking every second block found convergence at most 16 solves earlier but cost 3x
        // the dense eigensolves; FAUST 6890: k = 100 0.41 -> 0.33 s, k = 200 0.89 -> 0.67 s).
        while m + b <= mmax {
            let ts = Instant::now();
            w.copy_from(v.as_ref().subcols(m, b));
            apply_op(ops, &mut w);
            stats.solves += b;
            stats.t_solve += ts.elapsed().as_secs_f64();
            let to = Instant::now();
            let (c, r) = orthonormalize(v.as_ref().subcols(0, m + b), &mut w, metric, &mut rng, l)?;
            h.as_mut().submatrix_mut(0, m, m + b, b).copy_from(&c);
            h.as_mut().submatrix_mut(m + b, m, b, b).copy_from(&r);
            v.as_mut().subcols_mut(m + b, b).copy_from(&w);
            m += b;
            stats.t_orth += to.elapsed().as_secs_f64();
        }
        // Rayleigh-Ritz on the active part.
        let tr = Instant::now();
        let kw = k - l;
        let nact = m - l;
        let ha = h.as_ref().submatrix(l, l, nact, nact);
        let hs = Mat::from_fn(nact, nact, |i, j| 0.5 * (ha[(i, j)] + ha[(j, i)]));
        let evd = hs.self_adjoint_eigen(Side::Lower).map_err(|_| FmError::numeric("eigensolver: Rayleigh-Ritz eigen-decomposition failed"))?;
        let sv = evd.S().column_vector();
        // Descending order of theta.
        let order: Vec<usize> = (0..nact).rev().collect();
        let theta: Vec<f64> = order.iter().map(|&i| sv[i]).collect();
        let y = Mat::from_fn(nact, nact, |i, j| evd.U()[(i, order[j])]);
        // Residuals ||E y|| with E the coupling rows of the pending block.
        let e = h.as_ref().submatrix(m, l, b, nact);
        let mut ey = Mat::zeros(b, nact);
        matmul(ey.as_mut(), Accum::Replace, e, y.as_ref(), 1.0, Par::Seq);
        // ||T x - theta x||_B / theta = ||E y|| / theta, with x = V y B-normalised.
        let resid: Vec<f64> = (0..nact).map(|j| ey.col(j).norm_l2() / theta[j]).collect();
        let conv: Vec<bool> = (0..kw).map(|j| resid[j] <= opts.tol).collect();
        let nconv = conv.iter().filter(|&&c| c).count();
        // Locking drops the coupling of a locked vector to the rest of the basis (its residual),
        // which then enters the residuals of the active Ritz vectors unaccounted: lock only pairs
        // converged ten times tighter than asked.
        let lock: Vec<bool> = (0..kw).map(|j| resid[j] <= LOCK_FACTOR * opts.tol).collect();
        stats.t_rr += tr.elapsed().as_secs_f64();
        progress(&format!(
            "{} of {k} eigenpairs converged, {} solves, {} restarts",
            l + nconv,
            stats.solves,
            stats.restarts
        ));
        if nconv == kw {
            // Done: locked vectors plus the top kw Ritz vectors.
            let mut x = Mat::<f64>::zeros(n, k);
            x.as_mut().subcols_mut(0, l).copy_from(v.as_ref().subcols(0, l));
            gemm_rows(x.as_mut().subcols_mut(l, kw), Accum::Replace, v.as_ref().subcols(l, nact), y.as_ref().subcols(0, kw), 1.0);
            let mut all: Vec<(f64, usize)> = locked_theta.iter().copied().chain(theta[..kw].iter().copied()).zip(0..k).collect();
            all.sort_by(|a, b| b.0.total_cmp(&a.0));
            let th: Vec<f64> = all.iter().map(|p| p.0).collect();
            let xs = Mat::from_fn(n, k, |i, j| x[(i, all[j].1)]);
            return Ok((th, xs));
        }
        // Thick restart.
        stats.restarts += 1;
        if stats.restarts > opts.max_restarts {
            return Err(FmError::numeric(format!(
                "eigensolver did not converge: {} of {k} eigenpairs after {} restarts (try a larger tolerance)",
                l + nconv,
                opts.max_restarts
            )));
        }
        let tt = Instant::now();
        let nlock = lock.iter().filter(|&&c| c).count();
        let mut sel: Vec<usize> = (0..kw).filter(|&j| lock[j]).collect();
        let n_unconv = keep_total - l - nlock;
        sel.extend((0..nact).filter(|&j| j >= kw || !lock[j]).take(n_unconv));
        let a = sel.len();
        let ysel = Mat::from_fn(nact, a, |i, j| y[(i, sel[j])]);
        // V[:, l..l+a] = V[:, l..m] Ysel, by row chunks in parallel (no n x a temporary).
        for_row_chunks(v.as_mut(), &|_, rows_v| {
            let mut tmp = Mat::<f64>::zeros(rows_v.nrows(), a);
            matmul(tmp.as_mut(), Accum::Replace, rows_v.as_ref().subcols(l, nact), ysel.as_ref(), 1.0, Par::Seq);
            rows_v.subcols_mut(l, a).copy_from(&tmp);
        });
        // The pending block moves to l + a.
        let pending = v.as_ref().subcols(m, b).to_owned();
        v.as_mut().subcols_mut(l + a, b).copy_from(&pending);
        // New coupling S = E Ysel, zero for the locked (converged) columns.
        let mut s = Mat::zeros(b, a);
        matmul(s.as_mut(), Accum::Replace, e, ysel.as_ref(), 1.0, Par::Seq);
        for j in 0..nlock {
            for i in 0..b {
                s[(i, j)] = 0.0;
            }
        }
        let hn = h.nrows();
        h.as_mut().submatrix_mut(l, l, hn - l, hn - l).fill(0.0);
        for (j, &sj) in sel.iter().enumerate() {
            h[(l + j, l + j)] = theta[sj];
        }
        h.as_mut().submatrix_mut(l + a, l, b, a).copy_from(&s);
        locked_theta.extend(sel[..nlock].iter().map(|&j| theta[j]));
        m = l + a;
        l += nlock;
        stats.t_restart += tt.elapsed().as_secs_f64();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::laplacian::{laplacian, MassKind};
    use crate::shape::primitives::{grid, icosphere, two_spheres};
    use crate::Mesh;

    fn run(mesh: &Mesh, k: usize, kind: MassKind) -> Eigen {
        let lap = laplacian(mesh, kind).unwrap();
        let e = laplacian_eigs(&lap, &EigsOptions { check: true, ..EigsOptions::new(k) }, &mut |_| {}).unwrap();
        assert!(e.stats.max_orth_error < 1e-10, "orth {}", e.stats.max_orth_error);
        assert!(e.stats.max_residual < 1e-8, "residual {}", e.stats.max_residual);
        for w in e.evals.windows(2) {
            assert!(w[0] <= w[1], "ascending");
        }
        e
    }

    /// Eigenvalue groups l = 0..=lmax of a unit sphere: members 2l+1, max relative error.
    fn sphere_error(e: &Eigen, lmax: usize) -> f64 {
        let mut i = 0;
        let mut err: f64 = e.evals[0].abs();
        for l in 1..=lmax {
            let exact = (l * (l + 1)) as f64;
            for _ in 0..(2 * l + 1) {
                i += 1;
                err = err.max((e.evals[i] - exact).abs() / exact);
            }
            // The group is separated from the next one.
            if i + 1 < e.evals.len() {
                assert!(e.evals[i + 1] - e.evals[i] > 0.5 * (l + 1) as f64, "group {l} not separated: {:?}", &e.evals[..i + 2]);
            }
        }
        err
    }

    #[test]
    fn icosphere_multiplicities_and_convergence() {
        let k = 49; // l = 0..=6
        let fine = run(&icosphere(4), k, MassKind::Barycentric);
        assert!(!fine.stats.dense);
        let ef = sphere_error(&fine, 6);
        let coarse = run(&icosphere(3), k, MassKind::Barycentric);
        let ec = sphere_error(&coarse, 6);
        assert!(ef < 0.02, "fine error {ef}");
        assert!(ef < 0.5 * ec, "error must shrink: coarse {ec}, fine {ef}");
        // Full mass matrix: same structure.
        let full = run(&icosphere(4), k, MassKind::Full);
        assert!(sphere_error(&full, 6) < 0.02);
    }

    #[test]
    fn unit_square_neumann() {
        let e = run(&grid(40, 40), 12, MassKind::Barycentric);
        let mut exact: Vec<f64> = (0..6).flat_map(|a| (0..6).map(move |b| (a * a + b * b) as f64)).collect();
        exact.sort_by(f64::total_cmp);
        let pi2 = std::f64::consts::PI.powi(2);
        assert!(e.evals[0].abs() < 1e-8);
        for i in 1..12 {
            let x = exact[i] * pi2;
            assert!((e.evals[i] - x).abs() / x < 0.02, "{i}: {} vs {x}", e.evals[i]);
        }
    }

    #[test]
    fn disconnected_and_scaling() {
        let mesh = two_spheres(3);
        let e = run(&mesh, 10, MassKind::Barycentric);
        assert!(e.evals[0].abs() < 1e-8 && e.evals[1].abs() < 1e-8, "{:?}", e.evals);
        assert!(e.evals[2] > 1.5);
        // Each zero-eigenvalue eigenvector is constant per component.
        let s = 2.5;
        let es = run(&mesh.scaled(s), 10, MassKind::Barycentric);
        for i in 2..10 {
            assert!((es.evals[i] * s * s - e.evals[i]).abs() < 1e-8 * e.evals[i], "{i}");
        }
    }

    #[test]
    fn more_components_than_the_block_size() {
        // 20 separate spheres: the zero eigenvalue has multiplicity 20 > block 16.
        let parts: Vec<Mesh> = (0..20).map(|i| crate::shape::primitives::translated(&icosphere(1), [3.0 * i as f64, 0.0, 0.0])).collect();
        let mesh = crate::shape::primitives::disjoint_union(&parts); // 840 vertices
        let e = run(&mesh, 26, MassKind::Barycentric);
        assert!(!e.stats.dense);
        assert!(e.evals[..20].iter().all(|v| v.abs() < 1e-8), "{:?}", &e.evals[..21]);
        assert!(e.evals[20] > 1.0, "{:?}", &e.evals[..21]);
        // Sign convention: the entry of largest |value| is positive.
        for j in 0..26 {
            let col: Vec<f64> = (0..e.evecs.nrows()).map(|i| e.evecs[(i, j)]).collect();
            let imax = (0..col.len()).max_by(|&a, &b| col[a].abs().total_cmp(&col[b].abs())).unwrap();
            assert!(col[imax] > 0.0);
        }
    }

    #[test]
    fn isolated_vertex_and_small_dense() {
        let mut mesh = icosphere(2); // 162 vertices: dense path
        mesh.vertices.push([5.0, 5.0, 5.0]);
        let e = run(&mesh, 10, MassKind::Barycentric);
        assert!(e.stats.dense);
        assert_eq!(e.stats.removed_vertices, 1);
        assert_eq!(e.evecs.nrows(), 163);
        assert!((0..10).all(|j| e.evecs[(162, j)] == 0.0));
        let err = laplacian_eigs(&laplacian(&mesh, MassKind::Barycentric).unwrap(), &EigsOptions::new(162), &mut |_| {})
            .unwrap_err();
        assert!(err.msg.contains("k = 162 must be smaller than the number of vertices (162"), "{}", err.msg);
        // Iterative and dense agree.
        let mut mesh = icosphere(3);
        mesh.vertices.push([5.0, 5.0, 5.0]);
        let it = run(&mesh, 30, MassKind::Barycentric);
        assert!(!it.stats.dense);
        let lap = laplacian(&mesh, MassKind::Barycentric).unwrap();
        let n = mesh.n_vertices();
        let mut map = vec![Some(0); n];
        for (i, m) in map.iter_mut().enumerate() {
            *m = if i < n - 1 { Some(i) } else { None };
        }
        let w = restrict(&lap.stiffness, &map, n - 1);
        let md: Vec<_> = (0..n - 1).map(|i| Triplet::new(i, i, lap.mass.lumped()[i])).collect();
        let mm = SparseColMat::try_new_from_triplets(n - 1, n - 1, &md).unwrap();
        let (de, _) = dense_eigs(&w, &mm, 30).unwrap();
        for i in 0..30 {
            assert!((de[i] - it.evals[i]).abs() < 1e-9 * (1.0 + de[i]), "{i}: {} vs {}", de[i], it.evals[i]);
        }
    }
}
