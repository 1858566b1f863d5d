//! The hierarchical subspace iteration for W phi = lambda M phi (Nasikun and Hildebrandt, "The
//! Hierarchical Subspace Iteration Method for Laplace-Beltrami Eigenproblems", TOG 2022), on the
//! nested coarse spaces of [`super::hierarchy`].
//!
//! 1. Levels: the fine problem is coarsened by smoothed aggregation while the coarse problem
//!    still has at least `COARSE_MIN_PER_VECTOR` vertices per wanted vector (q = k + extra); the
//!    coarsest Galerkin problem (W_c, M_c) is solved for q pairs by the Krylov solver.
//! 2. Level by level towards the fine mesh: the Ritz vectors are prolongated, X = P X_c, and
//!    refined by block subspace iterations with the sparse Cholesky of A = W + s M of that level:
//!    Y = A^-1 M X, Rayleigh-Ritz of (A, M) on span(Y) (M-orthonormalised through an
//!    eigendecomposition of Y^T M Y, so nearly dependent columns cannot break it). Intermediate
//!    levels get a fixed number of iterations, the finest iterates to the tolerance.
//! 3. Convergence is the Krylov solver's test, ||T x - theta x||_M <= tol theta with
//!    T = A^-1 M, theta = 1/(lambda + s): ||y - x / mu||_M mu <= tol for the Ritz pair (mu =
//!    lambda + s, x) and y = A^-1 M x. Converged leading pairs are locked: they are not solved
//!    again, and the active columns are kept M-orthogonal to them.
//!
//! Right-hand sides are solved in fixed chunks of `SOLVE_CHUNK` columns, in parallel over the
//! chunks; the products are the row-chunked ones of `numerics::tall`. The splits depend on the
//! sizes only, so the result does not depend on the thread count (up to the small dense
//! eigensolves, as in the Krylov path).

use super::eigs::{eigs, EigsOptions, EigsStats, Method};
use super::hierarchy::{coarsen, Level};
use crate::error::{FmError, Result};
use crate::numerics::cholesky::SparseCholesky;
use crate::numerics::tall::{gemm_rows, gemm_tn};
use crate::operators::laplacian::Mass;
use faer::sparse::linalg::matmul::sparse_dense_matmul;
use faer::sparse::SparseColMat;
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};
use std::time::Instant;

/// Columns per parallel solve (and sparse product) task.
const SOLVE_CHUNK: usize = 32;
/// A coarse level is used only if it has at least this many vertices per wanted vector.
pub const COARSE_MIN_PER_VECTOR: usize = 8;
/// Subspace iterations on each intermediate level.
const LEVEL_ITERS: usize = 3;
/// Iteration cap on the finest level.
const MAX_ITERS: usize = 400;

/// Run `f` on column chunks of x (SOLVE_CHUNK wide, split by halves), in parallel.
fn par_cols(x: MatMut<'_, f64>, f: &(dyn Fn(usize, MatMut<'_, f64>) + Sync)) {
    fn split(x: MatMut<'_, f64>, c0: usize, f: &(dyn Fn(usize, MatMut<'_, f64>) + Sync)) {
        let n = x.ncols();
        if n <= SOLVE_CHUNK {
            if n > 0 {
                f(c0, x);
            }
            return;
        }
        let mid = (n / 2).div_ceil(SOLVE_CHUNK) * SOLVE_CHUNK;
        let (l, r) = x.split_at_col_mut(mid);
        rayon::join(|| split(l, c0, f), || split(r, c0 + mid, f));
    }
    split(x, 0, f)
}

/// out = alpha S X (+ out when accumulating), in parallel over column chunks.
fn spmm_dense(mut out: MatMut<'_, f64>, accum: Accum, s: &SparseColMat<usize, f64>, x: MatRef<'_, f64>, alpha: f64) {
    par_cols(out.as_mut(), &|c0, o| {
        let w = o.ncols();
        sparse_dense_matmul(o, accum, s.as_ref(), x.subcols(c0, w), alpha, Par::Seq);
    });
}

/// What one level iterates with.
struct Problem<'a> {
    m: &'a SparseColMat<usize, f64>,
    chol: &'a SparseCholesky,
}

/// Rayleigh-Ritz of (A, M) on span(Y), Y = A^-1 M X: returns mu ascending and Z with
/// (Y Z)^T M (Y Z) = I. Y^T A Y is formed as Y^T (M X) (Bathe's subspace iteration), never
/// with W: then the Ritz value of a near-zero eigenvalue (mu ~ s) keeps full relative accuracy
/// (y^T W y would carry an error of eps lambda_max). Directions of Y that are (numerically)
/// dependent are dropped; `buf` is n x a scratch.
fn rayleigh_ritz(pb: &Problem, y: MatRef<'_, f64>, x: MatRef<'_, f64>, mut buf: MatMut<'_, f64>) -> Result<(Vec<f64>, Mat<f64>)> {
    let a = y.ncols();
    spmm_dense(buf.as_mut(), Accum::Replace, pb.m, x, 1.0);
    let ka = sym(&gemm_tn(y, buf.as_ref()));
    spmm_dense(buf.as_mut(), Accum::Replace, pb.m, y, 1.0);
    let ma = sym(&gemm_tn(y, buf.as_ref()));
    // Jacobi scaling: the columns of Y have M-norms from about 1/s (constant functions) down to
    // 1/(lambda_q + s), and an eigendecomposition of the unscaled Gram matrix would lose
    // eps (lambda_q / s)^2 of relative accuracy on the small ones (residuals stalled at 5e-9 on
    // two unit spheres). Y D^-1 has unit columns and a Gram matrix near the identity.
    let d: Vec<f64> = (0..a).map(|i| ma[(i, i)].max(f64::MIN_POSITIVE).sqrt()).collect();
    let ma = Mat::from_fn(a, a, |i, j| ma[(i, j)] / (d[i] * d[j]));
    let ka = Mat::from_fn(a, a, |i, j| ka[(i, j)] / (d[i] * d[j]));
    let evd = ma.self_adjoint_eigen(Side::Lower).map_err(|_| FmError::numeric("hierarchical eigensolver: Gram eigendecomposition failed"))?;
    let (s, u) = (evd.S().column_vector(), evd.U());
    let smax = (0..a).map(|i| s[i]).fold(0.0, f64::max);
    let keep: Vec<usize> = (0..a).filter(|&i| s[i] > 1e-24 * smax && s[i] > 0.0).collect();
    let r = keep.len();
    let b = Mat::from_fn(a, r, |i, j| u[(i, keep[j])] / s[keep[j]].sqrt());
    let bt = b.transpose().to_owned();
    let c = sym(&(&(&bt * &ka) * &b));
    let evd = c.self_adjoint_eigen(Side::Lower).map_err(|_| FmError::numeric("hierarchical eigensolver: Rayleigh-Ritz eigendecomposition failed"))?;
    let mu: Vec<f64> = (0..r).map(|i| evd.S().column_vector()[i]).collect();
    let mut z = &b * &evd.U().to_owned();
    // Back from the scaled columns: Z = D^-1 B V.
    for j in 0..z.ncols() {
        for i in 0..a {
            z[(i, j)] /= d[i];
        }
    }
    Ok((mu, z))
}

fn sym(g: &Mat<f64>) -> Mat<f64> {
    let a = g.nrows();
    Mat::from_fn(a, a, |i, j| 0.5 * (g[(i, j)] + g[(j, i)]))
}

/// ||r_j||_M for the columns of R, in parallel over column chunks.
fn m_norms(m: &SparseColMat<usize, f64>, r: MatRef<'_, f64>) -> Vec<f64> {
    use rayon::prelude::*;
    let (n, a) = r.shape();
    let chunks = a.div_ceil(SOLVE_CHUNK);
    let parts: Vec<Vec<f64>> = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let c0 = c * SOLVE_CHUNK;
            let w = SOLVE_CHUNK.min(a - c0);
            let rc = r.subcols(c0, w);
            let mut mr = Mat::<f64>::zeros(n, w);
            sparse_dense_matmul(mr.as_mut(), Accum::Replace, m.as_ref(), rc, 1.0, Par::Seq);
            (0..w).map(|j| (0..n).map(|i| rc[(i, j)] * mr[(i, j)]).sum::<f64>().max(0.0).sqrt()).collect()
        })
        .collect();
    parts.concat()
}

/// Subspace iterations from X (n x q, any basis of the start space). With `tol` = None, `iters`
/// iterations; otherwise until the first k Ritz pairs meet the tolerance. Returns mu = lambda + s
/// (ascending) and the M-orthonormal Ritz vectors, and the number of iterations.
fn iterate(pb: &Problem, x0: Mat<f64>, k: usize, tol: Option<f64>, iters: usize, stats: &mut EigsStats) -> Result<(Vec<f64>, Mat<f64>, usize)> {
    let n = x0.nrows();
    let q = x0.ncols();
    let mut x = x0;
    let mut mu: Vec<f64> = Vec::new(); // Ritz values of x (empty: x is not yet a Ritz basis)
    let mut locked = 0usize;
    let mut buf = Mat::<f64>::zeros(n, q);
    let mut y = Mat::<f64>::zeros(n, q);
    let mut it = 0usize;
    loop {
        if tol.is_none() && it >= iters {
            return Ok((mu, x, it));
        }
        let a = x.ncols() - locked;
        // Y = A^-1 M X on the active columns.
        let ts = Instant::now();
        let mut ya = y.as_mut().subcols_mut(0, a);
        spmm_dense(ya.as_mut(), Accum::Replace, pb.m, x.as_ref().subcols(locked, a), 1.0);
        let chol = pb.chol;
        par_cols(ya.as_mut(), &|_, c| chol.solve_in_place_par(c, Par::Seq));
        stats.solves += a;
        stats.t_solve += ts.elapsed().as_secs_f64();
        if let (Some(tol), false) = (tol, mu.is_empty()) {
            // Residuals of the active Ritz pairs: ||y - x / mu||_M mu.
            let to = Instant::now();
            let xa = x.as_ref().subcols(locked, a);
            let mua = &mu[locked..];
            {
                let ya = y.as_ref().subcols(0, a);
                let mut r = buf.as_mut().subcols_mut(0, a);
                for j in 0..a {
                    for i in 0..n {
                        r[(i, j)] = ya[(i, j)] - xa[(i, j)] / mua[j];
                    }
                }
            }
            let res: Vec<f64> = m_norms(pb.m, buf.as_ref().subcols(0, a)).iter().zip(mua).map(|(r, m)| r * m).collect();
            stats.t_orth += to.elapsed().as_secs_f64();
            let want = k - locked;
            let worst = res[..want].iter().fold(0.0f64, |a, &b| a.max(b));
            stats.last_residual = worst;
            if std::env::var_os("FM_EIGS_TRACE").is_some() {
                eprintln!("iteration {it}: locked {locked}, active {a}, worst residual {worst:.3e}, t_solve {:.2} t_rr {:.2}", stats.t_solve, stats.t_rr);
            }
            if worst <= tol {
                // Ascending: the locked pairs were taken out of order.
                let mut order: Vec<usize> = (0..k).collect();
                order.sort_by(|&i, &j| mu[i].total_cmp(&mu[j]));
                let xs = Mat::from_fn(n, k, |i, j| x[(i, order[j])]);
                return Ok((order.iter().map(|&j| mu[j]).collect(), xs, it));
            }
            // Lock converged pairs: their solves are dropped, and the active vectors are kept
            // M-orthogonal to them. A locked vector's error e_i (about its residual) enters an
            // active vector j and is amplified by theta_i / theta_j in its residual (a factor of
            // (lambda_k + s) / s for the constant functions), so a pair is locked only once
            // res_i mu_k / mu_i <= 0.1 tol: otherwise the residuals stall above tol (FAUST 6890,
            // k = 20: at 1.3e-10 with plain locking).
            let mu_k = mu[k - 1];
            let lock: Vec<bool> = (0..a).map(|j| j < want && res[j] * mu_k / mua[j] <= 0.1 * tol).collect();
            let newly = lock.iter().filter(|&&l| l).count();
            if newly > 0 {
                let perm: Vec<usize> = (0..a).filter(|&j| lock[j]).chain((0..a).filter(|&j| !lock[j])).collect();
                let xa = x.as_ref().subcols(locked, a).to_owned();
                let ya = y.as_ref().subcols(0, a).to_owned();
                let mua: Vec<f64> = mu[locked..].to_vec();
                for (jn, &jo) in perm.iter().enumerate() {
                    x.as_mut().col_mut(locked + jn).copy_from(xa.col(jo));
                    mu[locked + jn] = mua[jo];
                }
                // The locked pairs' solves are dropped: the remaining active Y columns first.
                for (jn, &jo) in perm[newly..].iter().enumerate() {
                    y.as_mut().col_mut(jn).copy_from(ya.col(jo));
                }
                locked += newly;
            }
            if it >= MAX_ITERS {
                return Err(FmError::numeric(format!(
                    "hierarchical eigensolver did not converge: {locked} of {k} eigenpairs after {MAX_ITERS} iterations (try --method krylov)"
                )));
            }
        }
        let tr = Instant::now();
        let a = x.ncols() - locked;
        // M-orthogonalise the active Y against the locked vectors (twice).
        if locked > 0 {
            let xl = x.as_ref().subcols(0, locked);
            for _ in 0..2 {
                let mut by = buf.as_mut().subcols_mut(0, a);
                spmm_dense(by.as_mut(), Accum::Replace, pb.m, y.as_ref().subcols(0, a), 1.0);
                let c = gemm_tn(buf.as_ref().subcols(0, a), xl).transpose().to_owned();
                gemm_rows(y.as_mut().subcols_mut(0, a), Accum::Add, xl, c.as_ref(), -1.0);
            }
        }
        let (mu_a, z) = rayleigh_ritz(pb, y.as_ref().subcols(0, a), x.as_ref().subcols(locked, a), buf.as_mut().subcols_mut(0, a))?;
        let r = z.ncols();
        let mut xn = Mat::<f64>::zeros(n, locked + r);
        xn.as_mut().subcols_mut(0, locked).copy_from(x.as_ref().subcols(0, locked));
        gemm_rows(xn.as_mut().subcols_mut(locked, r), Accum::Replace, y.as_ref().subcols(0, a), z.as_ref(), 1.0);
        if locked + r < k {
            return Err(FmError::numeric("hierarchical eigensolver: the subspace lost rank (try --method krylov)"));
        }
        x = xn;
        mu.truncate(locked);
        mu.extend(mu_a);
        it += 1;
        stats.t_rr += tr.elapsed().as_secs_f64();
    }
}

/// The hierarchical solver on the active problem (zero-mass vertices already removed). Returns
/// None when the mesh is too small to have a useful coarse level (the caller uses Krylov), else
/// lambda ascending and M-orthonormal phi (n x k).
#[allow(clippy::too_many_arguments)]
pub(crate) fn hierarchical(
    w: &SparseColMat<usize, f64>,
    m: &SparseColMat<usize, f64>,
    chol: &SparseCholesky,
    shift: f64,
    opts: &EigsOptions,
    stats: &mut EigsStats,
    progress: &mut dyn FnMut(&str),
) -> Result<Option<(Vec<f64>, Mat<f64>)>> {
    let k = opts.k;
    let n = w.nrows();
    let extra = if opts.extra == 0 { k.max(16) } else { opts.extra };
    let q = (k + extra).min(n / COARSE_MIN_PER_VECTOR);
    if q < k + k.min(8) {
        return Ok(None);
    }
    // 1. Levels.
    let th = Instant::now();
    let mut levels: Vec<Level> = Vec::new();
    loop {
        let (cw, cm) = match levels.last() {
            Some(l) => (&l.w, &l.m),
            None => (w, m),
        };
        let nc_before = cw.nrows();
        if nc_before <= opts.coarse_size.max(COARSE_MIN_PER_VECTOR * q) {
            break;
        }
        let lv = coarsen(cw, cm, shift);
        let nc = lv.w.nrows();
        if nc < COARSE_MIN_PER_VECTOR * q || nc * 10 > nc_before * 9 {
            break;
        }
        levels.push(lv);
    }
    stats.t_hierarchy = th.elapsed().as_secs_f64();
    if levels.is_empty() {
        return Ok(None);
    }
    stats.levels = std::iter::once(n).chain(levels.iter().map(|l| l.w.nrows())).collect();
    // 2. The coarsest problem by Krylov.
    let tc = Instant::now();
    let coarsest = levels.last().unwrap();
    progress(&format!("coarsest level: {} vertices, {q} eigenpairs", coarsest.w.nrows()));
    // faer's solve here: with the interleaved one (equal to rounding) the finest level of two
    // spheres plus an isolated vertex (tests/eigs_hierarchical.rs) stalled at 3 of 8 pairs.
    let copts = EigsOptions {
        k: q,
        tol: 1e-10,
        shift: Some(shift),
        method: Method::Krylov,
        check: false,
        interleaved_solve: false,
        ..opts.clone()
    };
    let ce = eigs(&coarsest.w, &Mass::Full(coarsest.m.clone()), &copts, &mut |_| {})?;
    stats.solves_coarse = ce.stats.solves;
    let mut x = ce.evecs;
    stats.t_coarse = tc.elapsed().as_secs_f64();
    // 3. Down the levels.
    let mut level_iters = Vec::new();
    for li in (0..levels.len()).rev() {
        let lv = &levels[li];
        let (fw, fm) = if li == 0 { (w, m) } else { (&levels[li - 1].w, &levels[li - 1].m) };
        let mut xf = Mat::<f64>::zeros(fw.nrows(), x.ncols());
        spmm_dense(xf.as_mut(), Accum::Replace, &lv.p, x.as_ref(), 1.0);
        if li == 0 {
            progress(&format!("finest level: {n} vertices, {q} vectors"));
            let pb = Problem { m, chol };
            let (mu, phi, its) = iterate(&pb, xf, k, Some(opts.tol), 0, stats)?;
            level_iters.push(its);
            stats.level_iters = level_iters.into_iter().rev().collect();
            return Ok(Some((mu.iter().map(|&v| v - shift).collect(), phi)));
        }
        let tf = Instant::now();
        let a = super::eigs::shifted(fw, fm, shift);
        let lchol = SparseCholesky::factor(&a)?;
        stats.t_factor += tf.elapsed().as_secs_f64();
        progress(&format!("level {li}: {} vertices", fw.nrows()));
        let pb = Problem { m: fm, chol: &lchol };
        let (_, xl, its) = iterate(&pb, xf, k, None, LEVEL_ITERS, stats)?;
        level_iters.push(its);
        x = xl;
    }
    unreachable!("the finest level returns")
}
