//! Correspondence by matrix completion (Kovnatsky, Bronstein, Bresson, Vandergheynst 2015;
//! course section 3.5, eq. 3.16). The map is a low-rank product `C12 = P Q^T` (k' x k', P for
//! shape 2 and Q for shape 1 both k' x k, k <= k' the rank bound), minimising
//!
//! `1/2 (||P||^2 + ||Q||^2) + mu1 (tr(C^T L2 C) + tr(C L1 C^T)) + mu2 ||C A - B||^2 + mu3 ||Z||_1,w`
//!
//! with `A = Phi1^T M1 F1`, `B = Phi2^T M2 F2` (k' x q) the corresponding functions in the bases,
//! `L1, L2` the eigenvalues scaled by `area / (4 pi)` (by Weyl's law about 0, 1, 2, ..., so the
//! weights mean the same for any k' and any shape size), and `Z = Phi2 C Phi1^T` the map's
//! kernel. `1/2 (||P||^2 + ||Q||^2)` is the factorised nuclear norm: its minimum over the
//! factorisations of C is `||C||_*`, reached by balanced factors (`P^T P = Q^T Q`), which every
//! stationary point has.
//!
//! * `mu3 = 0`: one joint L-BFGS ([`crate::numerics::lbfgs`]) over (P, Q); everything is
//!   k' x k' or k' x q, independent of the number of vertices. Gradient with `G = dE/dC =
//!   2 mu1 (L2 C + C L1) + 2 mu2 (C A - B) A^T`: `dE/dP = P + G Q`, `dE/dQ = Q + G^T P`.
//! * `mu3 > 0`: the dense n2 x n1 kernel is never formed. The L1 term is evaluated on samples:
//!   s2 vertices of shape 2 and s1 of shape 1 (farthest point samples when the meshes are
//!   known, else every (n/s)-th vertex), `Z_s = Phi2[S2] C Phi1[S1]^T` (s2 x s1), each entry
//!   weighted by `w_ij = (A2 / s2)(A1 / s1)` (the area each sample stands for), i.e. a Monte
//!   Carlo estimate of the M-weighted `||Z||_1`. It is split off by ADMM: with `Y = Z_s`,
//!   the (P, Q)-step minimises the smooth energy plus `rho/2 ||Z_s(C) - Y + U||^2` by L-BFGS
//!   (warm started), the Y-step soft-thresholds `Z_s(C) + U` by `mu3 w / rho`, and
//!   `U += Z_s(C) - Y`; it stops when the primal and dual residuals fall below `admm_tol`
//!   times the size of `Z_s`, or after `admm_iters`. Cost per evaluation O(s1 s2 k').
//!
//! Start: the ridge solution `C0 = B A^T (A A^T + I)^-1`, factored by its SVD truncated to
//! rank k (`P = U S^1/2`, `Q = V S^1/2`; zero factors are a saddle point).

use crate::error::{FmError, Result};
use crate::fmap::energy::{fro2, mm};
use crate::numerics::lbfgs;
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par};

#[derive(Debug, Clone)]
pub struct McOptions {
    /// Rank bound k (the factors' width), at most k'.
    pub rank: usize,
    pub mu1: f64,
    pub mu2: f64,
    pub mu3: f64,
    /// ADMM penalty.
    pub rho: f64,
    pub admm_iters: usize,
    pub admm_tol: f64,
    /// Stop: max |gradient| of the smooth (sub)problem.
    pub gtol: f64,
    pub max_iter: usize,
}

impl Default for McOptions {
    fn default() -> Self {
        McOptions { rank: 20, mu1: 1e-3, mu2: 1e3, mu3: 0.0, rho: 1.0, admm_iters: 50, admm_tol: 1e-4, gtol: 1e-8, max_iter: 20000 }
    }
}

/// Sampled rows of both eigenbases for the L1 term: `phi2s` (s2 x k'), `phi1s` (s1 x k'), and
/// the weight of every entry of `Z_s`.
pub struct Samples {
    pub phi1s: Mat<f64>,
    pub phi2s: Mat<f64>,
    pub weight: f64,
}

#[derive(Debug, Clone)]
pub struct McSolution {
    /// C12 = P Q^T (k' x k').
    pub c: Mat<f64>,
    pub p: Mat<f64>,
    pub q: Mat<f64>,
    /// `1/2 (||P||^2 + ||Q||^2)`.
    pub factor_norm: f64,
    /// The Dirichlet, data and (sampled) L1 terms, unweighted.
    pub dirichlet: f64,
    pub data: f64,
    pub l1: f64,
    /// The total energy.
    pub energy: f64,
    pub n_iter: usize,
    pub admm_iters: usize,
    pub converged: bool,
}

struct Smooth<'a> {
    kp: usize,
    r: usize,
    a: MatRef<'a, f64>,
    b: MatRef<'a, f64>,
    aat: Mat<f64>,
    bat: Mat<f64>,
    l1: &'a [f64],
    l2: &'a [f64],
    mu1: f64,
    mu2: f64,
}

impl Smooth<'_> {
    /// The smooth energy at x = [vec P; vec Q] and dE/dC into `gc`; returns (total, dirichlet, data).
    fn eval_c(&self, c: MatRef<'_, f64>, gc: &mut Mat<f64>) -> (f64, f64) {
        let kp = self.kp;
        let mut dir = 0.0;
        for j in 0..kp {
            for i in 0..kp {
                dir += (self.l2[i] + self.l1[j]) * c[(i, j)] * c[(i, j)];
            }
        }
        // ||C A - B||^2 directly (no cancellation) and its gradient 2 (C A A^T - B A^T).
        let mut res = mm(c, self.a);
        res -= self.b;
        let data = fro2(res.as_ref());
        matmul(gc.as_mut(), Accum::Replace, c, self.aat.as_ref(), 2.0 * self.mu2, Par::Seq);
        for j in 0..kp {
            for i in 0..kp {
                gc[(i, j)] += 2.0 * self.mu1 * (self.l2[i] + self.l1[j]) * c[(i, j)] - 2.0 * self.mu2 * self.bat[(i, j)];
            }
        }
        (dir, data)
    }
}

fn split(x: &[f64], kp: usize, r: usize) -> (MatRef<'_, f64>, MatRef<'_, f64>) {
    let (p, q) = x.split_at(kp * r);
    (MatRef::from_column_major_slice(p, kp, r), MatRef::from_column_major_slice(q, kp, r))
}

/// Minimise the energy of the module docs. `a` (k' x q) and `b` (k' x q) are the functions in
/// the bases, `l1`, `l2` the scaled eigenvalues (k' each); `samples` is needed when mu3 > 0.
pub fn complete(a: MatRef<'_, f64>, b: MatRef<'_, f64>, l1: &[f64], l2: &[f64], samples: Option<&Samples>, opts: &McOptions) -> Result<McSolution> {
    let (kp, nq) = (a.nrows(), a.ncols());
    let r = opts.rank;
    if b.nrows() != kp || l1.len() != kp || l2.len() != kp {
        return Err(FmError::usage("completion: A, B and the eigenvalues must have k' rows"));
    }
    if b.ncols() != nq {
        return Err(FmError::input(format!("the functions have {} and {} columns", nq, b.ncols())));
    }
    if r < 1 || r > kp {
        return Err(FmError::usage(format!("the rank k = {r} must be between 1 and k' = {kp}")));
    }
    for (name, v) in [("mu1", opts.mu1), ("mu2", opts.mu2), ("mu3", opts.mu3)] {
        if !(v >= 0.0 && v.is_finite()) {
            return Err(FmError::usage(format!("--{name} must be finite and non-negative")));
        }
    }
    if !(opts.mu2 > 0.0) {
        return Err(FmError::usage("--mu2 (the data term) must be positive"));
    }
    if !(0..nq).all(|j| (0..kp).all(|i| a[(i, j)].is_finite() && b[(i, j)].is_finite())) {
        return Err(FmError::input("the functions are not finite"));
    }
    let sm = Smooth { kp, r, a, b, aat: mm(a, a.transpose()), bat: mm(b, a.transpose()), l1, l2, mu1: opts.mu1, mu2: opts.mu2 };
    // Start: the ridge solution, truncated SVD.
    let mut reg = sm.aat.clone();
    for i in 0..kp {
        reg[(i, i)] += 1.0;
    }
    let c0 = reg.partial_piv_lu().solve(sm.bat.transpose()).transpose().to_owned();
    let svd = c0.as_ref().svd().map_err(|e| FmError::numeric(format!("SVD of the initial map failed: {e:?}")))?;
    let (u, s, v) = (svd.U(), svd.S().column_vector(), svd.V());
    let mut x = vec![0.0; 2 * kp * r];
    for t in 0..r {
        let sq = s[t].max(1e-6).sqrt();
        for i in 0..kp {
            x[t * kp + i] = u[(i, t)] * sq;
            x[kp * r + t * kp + i] = v[(i, t)] * sq;
        }
    }
    let use_l1 = opts.mu3 > 0.0;
    let smp = if use_l1 { Some(samples.ok_or_else(|| FmError::usage("the L1 term (mu3 > 0) needs vertex samples"))?) } else { None };
    // ADMM state on the samples: Y, U (s2 x s1).
    // Y starts at the initial map's kernel (Y = 0 would pull the first (P, Q)-step to zero).
    let rho = opts.rho;
    let zs = |c: MatRef<'_, f64>, s: &Samples| mm(mm(s.phi2s.as_ref(), c).as_ref(), s.phi1s.transpose());
    let (mut y, mut uu) = match smp {
        Some(s) => {
            let (p, q) = split(&x, kp, r);
            (zs(mm(p, q.transpose()).as_ref(), s), Mat::<f64>::zeros(s.phi2s.nrows(), s.phi1s.nrows()))
        }
        None => (Mat::zeros(0, 0), Mat::zeros(0, 0)),
    };
    let mut gc = Mat::<f64>::zeros(kp, kp);
    let mut n_iter = 0;
    let mut converged;
    let mut admm_done = 0;
    loop {
        let fg = |x: &[f64], g: &mut [f64]| -> f64 {
            let (p, q) = split(x, kp, r);
            let c = mm(p, q.transpose());
            let (dir, data) = sm.eval_c(c.as_ref(), &mut gc);
            let mut e = 0.5 * (fro2(p) + fro2(q)) + opts.mu1 * dir + opts.mu2 * data;
            if let Some(s) = smp {
                // rho/2 ||Z_s - Y + U||^2, gradient Phi2s^T (rho D) Phi1s into dE/dC.
                let mut d = zs(c.as_ref(), s);
                d -= &y;
                d += &uu;
                e += 0.5 * rho * fro2(d.as_ref());
                let t = mm(s.phi2s.transpose(), d.as_ref());
                matmul(gc.as_mut(), Accum::Add, t.as_ref(), s.phi1s.as_ref(), rho, Par::Seq);
            }
            let (gp, gq) = g.split_at_mut(kp * r);
            let gpm = mm(gc.as_ref(), q);
            let gqm = mm(gc.transpose(), p);
            for t in 0..r {
                for i in 0..kp {
                    gp[t * kp + i] = p[(i, t)] + gpm[(i, t)];
                    gq[t * kp + i] = q[(i, t)] + gqm[(i, t)];
                }
            }
            e
        };
        let rep = lbfgs::minimize(fg, x, lbfgs::Options { max_iter: opts.max_iter, memory: 20 }, |s| s.g.iter().fold(0.0f64, |m, v| m.max(v.abs())) <= opts.gtol);
        x = rep.x;
        n_iter += rep.n_iter;
        converged = rep.converged;
        let Some(s) = smp else { break };
        // Y-step and multiplier update.
        let (p, q) = split(&x, kp, r);
        let z = zs(mm(p, q.transpose()).as_ref(), s);
        let thr = opts.mu3 * s.weight / rho;
        let y_old = y.clone();
        y = Mat::from_fn(z.nrows(), z.ncols(), |i, j| {
            let v = z[(i, j)] + uu[(i, j)];
            v.signum() * (v.abs() - thr).max(0.0)
        });
        let prim = (&z - &y).norm_l2();
        let dual = rho * (&y - &y_old).norm_l2();
        uu += &z - &y;
        admm_done += 1;
        let scale = z.norm_l2().max(1e-300);
        if (prim <= opts.admm_tol * scale && dual <= opts.admm_tol * scale) || admm_done >= opts.admm_iters {
            converged = converged && prim <= opts.admm_tol * scale && dual <= opts.admm_tol * scale;
            break;
        }
    }
    let (p, q) = split(&x, kp, r);
    let c = mm(p, q.transpose());
    let (dirichlet, data) = sm.eval_c(c.as_ref(), &mut gc);
    // The sampled L1 norm is reported whenever samples are given (mu3 = 0 included).
    let l1v = match samples {
        Some(s) => {
            let z = zs(c.as_ref(), s);
            let mut t = 0.0;
            for j in 0..z.ncols() {
                for i in 0..z.nrows() {
                    t += z[(i, j)].abs();
                }
            }
            t * s.weight
        }
        None => 0.0,
    };
    let factor_norm = 0.5 * (fro2(p) + fro2(q));
    if !(factor_norm.is_finite() && data.is_finite()) {
        return Err(FmError::numeric("the completion produced non-finite values"));
    }
    let energy = factor_norm + opts.mu1 * dirichlet + opts.mu2 * data + opts.mu3 * l1v;
    let _ = sm.r;
    Ok(McSolution { c, p: p.to_owned(), q: q.to_owned(), factor_norm, dirichlet, data, l1: l1v, energy, n_iter, admm_iters: admm_done, converged })
}

/// Eigenvalues scaled by `area / (4 pi)` (Weyl's law: about 0, 1, 2, ...).
pub fn scaled_eigenvalues(evals: &[f64], mass: &[f64]) -> Vec<f64> {
    let area: f64 = mass.iter().sum();
    evals.iter().map(|&l| l * area / (4.0 * std::f64::consts::PI)).collect()
}

/// Sample `s` rows of a basis: the given vertex indices, and the weight per sample `area / s`.
pub fn sample_rows(phi: MatRef<'_, f64>, idx: &[usize]) -> Mat<f64> {
    Mat::from_fn(idx.len(), phi.ncols(), |i, j| phi[(idx[i], j)])
}

/// Every (n/s)-th vertex (when the mesh is unknown).
pub fn stride_samples(n: usize, s: usize) -> Vec<usize> {
    let s = s.clamp(1, n.max(1));
    (0..s).map(|i| i * n / s).collect()
}
