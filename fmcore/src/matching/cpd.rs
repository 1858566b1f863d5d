//! Regularized point map recovery by non-rigid Coherent Point Drift (course section 7.4;
//! Rodolà, Moeller, Cremers 2017 "Regularized pointwise map recovery from functional
//! correspondence"; CPD: Myronenko and Song 2010).
//!
//! Plain fmap -> p2p conversion matches each point of shape 2 to its nearest neighbour in the
//! transported embedding of shape 1, independently of its neighbours. CPD instead moves the
//! centroids `y_m` (rows of `Phi1 C12^T`, shape 1) coherently towards the data `x_n` (rows of
//! `Phi2`, shape 2) as a Gaussian mixture, and reads the map off the posteriors:
//!
//! - E-step: `P_mn = exp(-|x_n - t_m|^2 / 2 s^2) / (sum_m' exp(-|x_n - t_m'|^2 / 2 s^2) + c)` with
//!   `t_m = y_m + (G W)_m` the moved centroids and `c = (2 pi s^2)^(D/2) w / (1 - w) M / N` the
//!   uniform outlier component of weight `w` (the overlap prior of partial shapes).
//! - M-step: `(diag(P 1) G + lambda s^2 I) W = P X - diag(P 1) Y`, `G_ij = exp(-|y_i - y_j|^2 /
//!   2 beta^2)` the coherence kernel; then `s^2 = (sum_n (P^T 1)_n |x_n|^2 - 2 tr(T^T P X) +
//!   sum_m (P 1)_m |t_m|^2) / (N_P D)`, `N_P = 1^T P 1`. Stop when `s^2` changes by at most
//!   `tol` or after `iters` iterations.
//! - The map: `p2p_21[n] = argmax_m P_mn` of the final centroids, i.e. the nearest `t_m` to
//!   `x_n` (ties to the smallest index).
//!
//! Units: both point sets are divided by `s_0 = sqrt(s^2_0)`, the initial `s^2 = sum_mn |x_n -
//! y_m|^2 / (D M N)` (computed in O((M + N) D)), so that `beta`, `lambda` and `tol` do not depend
//! on the size of the shapes or the normalisation of the eigenvectors. In these units the
//! iteration is exactly pycpd's `DeformableRegistration(X / s_0, Y / s_0, alpha=lambda,
//! beta=beta, w=w, tolerance=tol, max_iterations=iters)`.
//!
//! Cost: the E-step is O(M N D) per iteration, computed in blocks of data points (a GEMM) without
//! storing P. The M-step is an M x M dense solve when M <= [`CpdParams::exact_max`]; above it, G
//! is replaced by its Nyström approximation `Z Z^T` of rank r on farthest-point landmarks and
//! the system is solved by the Woodbury identity,
//! `W = (B - diag(P 1) Z (lambda s^2 I_r + Z^T diag(P 1) Z)^-1 Z^T B) / (lambda s^2)`, in
//! O(M r (r + D)): no M x M matrix is formed.

use crate::error::{FmError, Result};
use crate::knn;
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par, Side};
use rayon::prelude::*;

/// Parameters of [`cpd`]; `beta`, `lambda` and `tol` are in the normalised units of the module
/// doc.
#[derive(Clone, Debug)]
pub struct CpdParams {
    /// Width of the coherence kernel G.
    pub beta: f64,
    /// Weight of the smoothness regulariser (pycpd's alpha).
    pub lambda: f64,
    /// Weight of the uniform outlier component, in [0, 1).
    pub w: f64,
    /// Largest number of EM iterations.
    pub iters: usize,
    /// Stop when s^2 changes by at most this much.
    pub tol: f64,
    /// Rank of the Nyström approximation of G when M > `exact_max`.
    pub rank: usize,
    /// Largest number of centroids for which G is used exactly (an M x M solve per iteration).
    pub exact_max: usize,
}

impl Default for CpdParams {
    fn default() -> Self {
        CpdParams { beta: 2.0, lambda: 2.0, w: 0.0, iters: 50, tol: 1e-6, rank: 300, exact_max: 2000 }
    }
}

impl CpdParams {
    pub fn check(&self) -> Result<()> {
        let bad = |m: &str| Err(FmError::usage(m.to_string()));
        if !(self.beta > 0.0 && self.beta.is_finite()) {
            return bad("beta must be a positive number");
        }
        if !(self.lambda > 0.0 && self.lambda.is_finite()) {
            return bad("lambda must be a positive number");
        }
        if !(0.0..1.0).contains(&self.w) {
            return bad("w must be in [0, 1)");
        }
        if !(self.tol >= 0.0 && self.tol.is_finite()) {
            return bad("tol must be a non-negative number");
        }
        if self.rank == 0 {
            return bad("rank must be at least 1");
        }
        Ok(())
    }
}

/// What [`cpd`] did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CpdReport {
    /// EM iterations run.
    pub iterations: usize,
    /// Final s^2 in normalised units.
    pub sigma2: f64,
    /// The scale s_0 the point sets were divided by.
    pub scale: f64,
    /// Rank of G used: M when exact, else the Nyström rank.
    pub kernel_rank: usize,
    /// Whether the stopping tolerance was reached.
    pub converged: bool,
}

/// The coherence kernel: exact G, or its Nyström factor Z (G ~ Z Z^T).
enum Kernel {
    Exact(Mat<f64>),
    LowRank(Mat<f64>),
}

impl Kernel {
    fn rank(&self) -> usize {
        match self {
            Kernel::Exact(g) => g.nrows(),
            Kernel::LowRank(z) => z.ncols(),
        }
    }

    /// G w.
    fn apply(&self, w: MatRef<'_, f64>) -> Mat<f64> {
        match self {
            Kernel::Exact(g) => g * w,
            Kernel::LowRank(z) => z * (z.transpose() * w),
        }
    }
}

fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

fn row(m: MatRef<'_, f64>, i: usize) -> Vec<f64> {
    (0..m.ncols()).map(|j| m[(i, j)]).collect()
}

fn gaussian(d2: f64, beta: f64) -> f64 {
    (-d2 / (2.0 * beta * beta)).exp()
}

/// Farthest-point samples of the rows of `y` (the first is row 0; ties to the smallest index).
fn farthest_points(y: MatRef<'_, f64>, r: usize) -> Vec<usize> {
    let m = y.nrows();
    let rows: Vec<Vec<f64>> = (0..m).map(|i| row(y, i)).collect();
    let mut d = vec![f64::INFINITY; m];
    let mut picked = vec![0usize];
    while picked.len() < r.min(m) {
        let last = &rows[*picked.last().unwrap()];
        d.par_iter_mut().zip(&rows).for_each(|(di, yi)| *di = di.min(sq_dist(yi, last)));
        let (mut best, mut bd) = (0, -1.0);
        for (i, &di) in d.iter().enumerate() {
            if di > bd {
                (best, bd) = (i, di);
            }
        }
        if bd <= 0.0 {
            break; // every point is a landmark already (duplicates)
        }
        picked.push(best);
    }
    picked
}

fn build_kernel(y: MatRef<'_, f64>, p: &CpdParams) -> Result<Kernel> {
    let m = y.nrows();
    if m <= p.exact_max || p.rank >= m {
        let rows: Vec<Vec<f64>> = (0..m).map(|i| row(y, i)).collect();
        let mut g = Mat::<f64>::zeros(m, m);
        let cols: Vec<Vec<f64>> =
            (0..m).into_par_iter().map(|j| rows.iter().map(|yi| gaussian(sq_dist(yi, &rows[j]), p.beta)).collect()).collect();
        for (j, c) in cols.iter().enumerate() {
            for (i, &x) in c.iter().enumerate() {
                g[(i, j)] = x;
            }
        }
        return Ok(Kernel::Exact(g));
    }
    // Nyström: C = G[:, L], G_LL = U S U^T, Z = C U S^-1/2 over the eigenvalues kept.
    let l = farthest_points(y, p.rank);
    let r = l.len();
    let rows: Vec<Vec<f64>> = (0..m).map(|i| row(y, i)).collect();
    let c = Mat::<f64>::from_fn(m, r, |i, j| gaussian(sq_dist(&rows[i], &rows[l[j]]), p.beta));
    let gll = Mat::<f64>::from_fn(r, r, |i, j| c[(l[i], j)]);
    let e = gll.self_adjoint_eigen(Side::Lower).map_err(|e| FmError::numeric(format!("CPD kernel landmarks: {e:?}")))?;
    let s = e.S().column_vector();
    let smax = (0..r).map(|i| s[i]).fold(0.0, f64::max);
    let keep: Vec<usize> = (0..r).filter(|&i| s[i] > 1e-10 * smax).collect();
    let u = Mat::<f64>::from_fn(r, keep.len(), |i, j| e.U()[(i, keep[j])] / s[keep[j]].sqrt());
    Ok(Kernel::LowRank(&c * &u))
}

/// Sufficient statistics of one E-step: P 1 (M), P^T 1 (N), P X (M x D).
struct EStep {
    p1: Vec<f64>,
    pt1: Vec<f64>,
    px: Mat<f64>,
}

const BLOCK: usize = 256;

fn e_step(x: MatRef<'_, f64>, t: MatRef<'_, f64>, sigma2: f64, w: f64) -> EStep {
    let (n, d) = x.shape();
    let m = t.nrows();
    let c = (2.0 * std::f64::consts::PI * sigma2).powf(d as f64 / 2.0) * w / (1.0 - w) * m as f64 / n as f64;
    let tn: Vec<f64> = (0..m).map(|i| (0..d).map(|j| t[(i, j)] * t[(i, j)]).sum()).collect();
    let blocks: Vec<usize> = (0..n).step_by(BLOCK).collect();
    // One partial (P1, Pt1 of the block, PX) per block of data points, summed in block order so
    // that the result does not depend on the number of threads.
    let parts: Vec<(Vec<f64>, Vec<f64>, Mat<f64>)> = blocks
        .par_iter()
        .map(|&b0| {
            let nb = BLOCK.min(n - b0);
            let xb = x.subrows(b0, nb);
            let mut dot = Mat::<f64>::zeros(m, nb);
            matmul(dot.as_mut(), Accum::Replace, t, xb.transpose(), 1.0, Par::Seq);
            let mut p = dot; // overwritten by the posteriors, column by column
            let mut pt1 = vec![0.0; nb];
            for (jn, pt) in pt1.iter_mut().enumerate() {
                let xn2: f64 = (0..d).map(|j| xb[(jn, j)] * xb[(jn, j)]).sum();
                let col = p.col_mut(jn);
                let col = col.try_as_col_major_mut().unwrap().as_slice_mut();
                let mut den = 0.0;
                for (i, v) in col.iter_mut().enumerate() {
                    let d2 = (xn2 + tn[i] - 2.0 * *v).max(0.0);
                    *v = (-d2 / (2.0 * sigma2)).exp();
                    den += *v;
                }
                if den == 0.0 {
                    den = f64::EPSILON;
                }
                den += c;
                let mut s = 0.0;
                for v in col.iter_mut() {
                    *v /= den;
                    s += *v;
                }
                *pt = s;
            }
            let p1: Vec<f64> = (0..m).map(|i| (0..nb).map(|jn| p[(i, jn)]).sum()).collect();
            let mut px = Mat::<f64>::zeros(m, d);
            matmul(px.as_mut(), Accum::Replace, p.as_ref(), xb, 1.0, Par::Seq);
            (p1, pt1, px)
        })
        .collect();
    let mut out = EStep { p1: vec![0.0; m], pt1: Vec::with_capacity(n), px: Mat::zeros(m, d) };
    for (p1, pt1, px) in parts {
        for (a, b) in out.p1.iter_mut().zip(&p1) {
            *a += b;
        }
        out.pt1.extend(pt1);
        out.px += px;
    }
    out
}

/// Solve the M-step for W (M x D).
fn m_step(kernel: &Kernel, e: &EStep, y: MatRef<'_, f64>, lambda: f64, sigma2: f64) -> Result<Mat<f64>> {
    let (m, d) = y.shape();
    // B = P X - diag(P1) Y
    let b = Mat::<f64>::from_fn(m, d, |i, j| e.px[(i, j)] - e.p1[i] * y[(i, j)]);
    let ls2 = lambda * sigma2;
    match kernel {
        Kernel::Exact(g) => {
            let a = Mat::<f64>::from_fn(m, m, |i, j| e.p1[i] * g[(i, j)] + if i == j { ls2 } else { 0.0 });
            let w = a.partial_piv_lu().solve(&b);
            Ok(w)
        }
        Kernel::LowRank(z) => {
            let r = z.ncols();
            let dz = Mat::<f64>::from_fn(m, r, |i, j| e.p1[i] * z[(i, j)]);
            let mut k = z.transpose() * &dz;
            for i in 0..r {
                k[(i, i)] += ls2;
            }
            let ztb = z.transpose() * &b;
            let sol = match k.llt(Side::Lower) {
                Ok(ch) => ch.solve(&ztb),
                Err(_) => k.partial_piv_lu().solve(&ztb),
            };
            let mut w = b - &dz * &sol;
            w *= faer::Scale(1.0 / ls2);
            Ok(w)
        }
    }
}

/// Run non-rigid CPD of the centroids `y` (M x D) onto the data `x` (N x D). Returns the moved
/// centroids (in the input's units) and the report. `on_iter(iteration, sigma2)` after each
/// iteration.
pub fn cpd(y: MatRef<'_, f64>, x: MatRef<'_, f64>, p: &CpdParams, on_iter: &mut dyn FnMut(usize, f64)) -> Result<(Mat<f64>, CpdReport)> {
    p.check()?;
    let (m, d) = y.shape();
    let n = x.nrows();
    if x.ncols() != d {
        return Err(FmError::input(format!("CPD: the point sets have {d} and {} coordinates", x.ncols())));
    }
    if m == 0 || n == 0 || d == 0 {
        return Err(FmError::input("CPD: empty point set".to_string()));
    }
    if y.col_iter().chain(x.col_iter()).any(|c| c.iter().any(|v| !v.is_finite())) {
        return Err(FmError::input("CPD: non-finite coordinates".to_string()));
    }
    // s^2_0 = sum_mn |x_n - y_m|^2 / (D M N) = (N sum|y|^2 + M sum|x|^2 - 2 (sum x).(sum y)) / (D M N)
    let sum_sq = |a: MatRef<'_, f64>| a.col_iter().map(|c| c.iter().map(|v| v * v).sum::<f64>()).sum::<f64>();
    let col_sums = |a: MatRef<'_, f64>| a.col_iter().map(|c| c.iter().sum::<f64>()).collect::<Vec<f64>>();
    let (sx, sy) = (col_sums(x), col_sums(y));
    let cross: f64 = sx.iter().zip(&sy).map(|(a, b)| a * b).sum();
    let s0 = ((n as f64 * sum_sq(y) + m as f64 * sum_sq(x) - 2.0 * cross) / (d * m * n) as f64).max(0.0);
    if s0 == 0.0 {
        // Every point is the same: nothing to register.
        let report = CpdReport { iterations: 0, sigma2: 0.0, scale: 0.0, kernel_rank: 0, converged: true };
        return Ok((y.to_owned(), report));
    }
    let scale = s0.sqrt();
    let inv = faer::Scale(1.0 / scale);
    let xs = x * inv;
    let ys = y * inv;
    let kernel = build_kernel(ys.as_ref(), p)?;
    let mut t = ys.clone();
    let mut sigma2 = 1.0;
    let (mut it, mut converged) = (0, false);
    while it < p.iters {
        let e = e_step(xs.as_ref(), t.as_ref(), sigma2, p.w);
        let w = m_step(&kernel, &e, ys.as_ref(), p.lambda, sigma2)?;
        t = &ys + kernel.apply(w.as_ref());
        let np: f64 = e.p1.iter().sum();
        let xpx: f64 = (0..n).map(|i| e.pt1[i] * (0..d).map(|j| xs[(i, j)] * xs[(i, j)]).sum::<f64>()).sum();
        let ypy: f64 = (0..m).map(|i| e.p1[i] * (0..d).map(|j| t[(i, j)] * t[(i, j)]).sum::<f64>()).sum();
        let tr: f64 = (0..d).map(|j| (0..m).map(|i| t[(i, j)] * e.px[(i, j)]).sum::<f64>()).sum();
        let prev = sigma2;
        sigma2 = (xpx - 2.0 * tr + ypy) / (np * d as f64);
        if !(sigma2 > 0.0) {
            sigma2 = p.tol / 10.0;
        }
        if !sigma2.is_finite() {
            return Err(FmError::numeric(format!("CPD: the variance became {sigma2} at iteration {}", it + 1)));
        }
        it += 1;
        on_iter(it, sigma2);
        if (sigma2 - prev).abs() <= p.tol {
            converged = true;
            break;
        }
    }
    let report = CpdReport { iterations: it, sigma2, scale, kernel_rank: kernel.rank(), converged };
    Ok((t * faer::Scale(scale), report))
}

/// fmap -> p2p by CPD (course 7.4): centroids `Phi1[:, :k1] C12^T`, data `Phi2[:, :k2]`;
/// `p2p_21[n]` = the centroid nearest to data point n after the registration.
pub fn cpd_p2p(
    c12: MatRef<'_, f64>,
    phi1: MatRef<'_, f64>,
    phi2: MatRef<'_, f64>,
    p: &CpdParams,
    on_iter: &mut dyn FnMut(usize, f64),
) -> Result<(Vec<usize>, CpdReport)> {
    let (y, x) = crate::fmap::convert::embeddings(c12, phi1, phi2, false)?;
    let (t, report) = cpd(y.as_ref(), x.as_ref(), p, on_iter)?;
    Ok((knn::nearest(t.as_ref(), x.as_ref()), report))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize, d: usize, seed: u64) -> Mat<f64> {
        let mut s = seed;
        Mat::from_fn(n, d, |_, _| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        })
    }

    #[test]
    fn same_points_give_the_identity() {
        let x = cloud(300, 5, 1);
        let (t, r) = cpd(x.as_ref(), x.as_ref(), &CpdParams::default(), &mut |_, _| {}).unwrap();
        assert_eq!(knn::nearest(t.as_ref(), x.as_ref()), (0..300).collect::<Vec<_>>());
        assert!(r.sigma2 < 1e-3, "{r:?}");
    }

    #[test]
    fn a_smooth_deformation_is_recovered_where_nearest_neighbours_fail() {
        // x_n = y_n + a smooth displacement larger than the spacing: NN confuses points, CPD
        // follows the coherent motion. Also: the result does not depend on the scale.
        let y = cloud(400, 2, 7);
        let x = Mat::from_fn(400, 2, |i, j| y[(i, j)] + 0.15 * (3.0 * y[(i, 1 - j)]).sin());
        let nn = knn::nearest(y.as_ref(), x.as_ref());
        let nn_ok = nn.iter().enumerate().filter(|(i, &j)| *i == j).count();
        let p = CpdParams { iters: 200, ..CpdParams::default() };
        let (t, _) = cpd(y.as_ref(), x.as_ref(), &p, &mut |_, _| {}).unwrap();
        let got = knn::nearest(t.as_ref(), x.as_ref());
        let ok = got.iter().enumerate().filter(|(i, &j)| *i == j).count();
        eprintln!("cpd {ok} vs nn {nn_ok} of 400");
        assert!(ok > nn_ok + 40 && ok >= 380, "cpd {ok} vs nn {nn_ok} of 400");
        let (t10, _) = cpd((&y * faer::Scale(10.0)).as_ref(), (&x * faer::Scale(10.0)).as_ref(), &p, &mut |_, _| {}).unwrap();
        assert_eq!(knn::nearest(t10.as_ref(), (&x * faer::Scale(10.0)).as_ref()), got);
    }

    #[test]
    fn low_rank_kernel_agrees_with_the_exact_one() {
        let y = cloud(600, 3, 3);
        let x = Mat::from_fn(600, 3, |i, j| y[(i, j)] + 0.05 * (2.0 * y[(i, (j + 1) % 3)]).cos());
        let p = CpdParams { iters: 30, ..CpdParams::default() };
        let (te, _) = cpd(y.as_ref(), x.as_ref(), &p, &mut |_, _| {}).unwrap();
        let pl = CpdParams { exact_max: 100, rank: 200, ..p };
        let (tl, rl) = cpd(y.as_ref(), x.as_ref(), &pl, &mut |_, _| {}).unwrap();
        assert!(rl.kernel_rank <= 200 && rl.kernel_rank > 10, "{rl:?}");
        let diff = (&te - &tl).norm_max();
        let spread = y.norm_max();
        eprintln!("exact vs low rank {diff}, rank {}", rl.kernel_rank);
        assert!(diff < 1e-3 * spread, "exact vs low rank: {diff}");
    }

    #[test]
    fn bad_parameters_are_refused() {
        let x = cloud(10, 2, 1);
        for p in [CpdParams { w: 1.0, ..Default::default() }, CpdParams { beta: 0.0, ..Default::default() }] {
            assert!(cpd(x.as_ref(), x.as_ref(), &p, &mut |_, _| {}).is_err());
        }
        let mut bad = x.clone();
        bad[(3, 1)] = f64::NAN;
        assert!(cpd(bad.as_ref(), x.as_ref(), &CpdParams::default(), &mut |_, _| {}).is_err());
    }
}
