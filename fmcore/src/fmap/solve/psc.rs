//! Permuted sparse coding (Pokrass, Bronstein, Bronstein, Sprechmann, Sapiro 2013, "Sparse
//! modeling of intrinsic correspondences"; course section 3.3): a functional map from
//! corresponding functions given in an unknown order.
//!
//! `A = Phi1^T M1 F1` (k1 x q) and `B = Phi2^T M2 F2` (k2 x r) hold the coefficients of the
//! functions; column `i` of F1 corresponds to column `pi(i)` of F2, `pi` unknown. With `Pi`
//! (r x q), `Pi_ji = 1` iff `j = pi(i)`, and C = C12 (k2 x k1):
//!
//! `min_{C, Pi} 1/2 ||B Pi - C A||_F^2 + mu ||W o C||_1`                        (course 3.6-3.9)
//!
//! with W a funnel mask, 0 on the diagonal and growing away from it ([`funnel_mask`]:
//! `W_ij = |lambda1_j - lambda2_i| / max lambda`), which favours the near-diagonal C of nearly
//! isometric shapes. The robust version (course 3.10) adds a column-sparse outlier matrix O
//! (k2 x q):
//!
//! `min_{C, O, Pi} 1/2 ||B Pi - C A - O||_F^2 + mu ||W o C||_1 + mu_O ||O||_{1,2}`,
//!
//! `||O||_{1,2} = sum_i ||o_i||_2`; Pi is column-substochastic and row-substochastic here: each
//! column of F1 is matched to at most one column of F2 and each column of F2 is used at most
//! once, so F2 may have more columns than F1 (r > q: the extra ones stay unmatched). An
//! unmatched column of F1 has `(B Pi)_i = 0` (its term is then `1/2 ||C a_i + o_i||^2 +
//! mu_O ||o_i||`); without O every column of F1 is matched (q <= r).
//!
//! Block-coordinate descent, each step an exact (or monotone) minimisation, so the objective
//! never increases:
//!
//! * C-step (O, Pi fixed): the weighted lasso `min_C 1/2 ||Y - C A||^2 + mu ||W o C||_1`,
//!   `Y = B Pi - O`, by monotone FISTA (Beck and Teboulle 2009, MFISTA) warm-started at the
//!   current C: gradient `C (A A^T) - Y A^T`, step `1/L`, `L = lambda_max(A A^T)`, prox the soft
//!   threshold of entry `ij` by `mu W_ij / L`. Stops when `||C_t - C_{t-1}||_F <= tol max(1,
//!   ||C_t||_F)` or after `c_iters` iterations.
//! * (Pi, O)-step (C fixed), jointly exact: O is column-separable, and for a pair (i, j) the best
//!   `o_i` is the group shrinkage of the residual `rho = b_j - C a_i`,
//!   `o_i = rho max(0, 1 - mu_O / ||rho||)`, leaving the Huber cost
//!   `h(||rho||) = ||rho||^2 / 2` if `||rho|| <= mu_O`, else `mu_O ||rho|| - mu_O^2 / 2`
//!   (without O: `||rho||^2 / 2`). Pi is then the linear assignment of the (q x r) cost
//!   `h(||b_j - C a_i||)` (plus, with O, a "no match" option per row at cost `h(||C a_i||)`),
//!   padded square with zero rows and solved by [`crate::matching::assignment::solve_dense`].
//!
//! Init: C = 0, O = 0, and Pi from a linear assignment of sign-invariant column descriptors
//! (`|a_i| / ||a_i||` against `|b_j| / ||b_j||`, the absolute spectral coefficients, squared
//! distance), since an isometry maps eigenfunctions to eigenfunctions up to sign. Then
//! continuation: one C-step and one (Pi, O)-step at each of `mu * 100, 30, 10, 3` (the strong
//! funnel penalty keeps C near-diagonal, few degrees of freedom, so wrong initial pairs pull it
//! little); with O, the first of these C-steps fits only the half of the initial pairs with the
//! lowest descriptor cost. Only then the reported iterations at `mu` (monotone from the first
//! C-step's objective, `objective_init`). The outer loop stops after `iters` rounds, or when Pi
//! is unchanged and the objective decreased by less than 1e-9 relative. Column i of F1 is an
//! outlier when it is unmatched or `o_i != 0`.
//!
//! Measured (tests/psc.rs, FAUST 000 -> 001, k = 30, 60 landmark heat kernels): shuffled order
//! recovered on 60/60 columns, error equal to the known-order solve's; with 15 columns replaced
//! by unrelated functions and 15 appended, mu_O = 0.2: 14/15 flagged, 41/45 inliers right.
//! FISTA often reaches its 3000-iteration cap (A A^T is ill-conditioned for smooth functions).
//!
//! Cost per outer iteration: O(k^2 (k + q)) per FISTA iteration and one (r + q)^2-size dense
//! assignment; nothing scales with the number of vertices (the coefficients are computed once).

use crate::error::{FmError, Result};
use crate::matching::assignment;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par, Side};

/// Options of [`psc`].
#[derive(Debug, Clone)]
pub struct PscOptions {
    /// Weight of the funnel-weighted l1 norm of C.
    pub mu: f64,
    /// Weight of `||O||_{1,2}` (None: no outlier matrix, every column of F1 matched).
    pub mu_outlier: Option<f64>,
    /// Outer iterations (C-step, then (Pi, O)-step).
    pub iters: usize,
    /// FISTA iterations per C-step, at most.
    pub c_iters: usize,
    /// FISTA stop: relative change of C.
    pub c_tol: f64,
    /// Initial assignment `pi(i)` (a column of B per column of A) instead of the descriptor LAP.
    pub init_perm: Option<Vec<usize>>,
    /// Keep the initial assignment (only C, and O, are solved): the known-order solve.
    pub fixed_perm: bool,
    /// Warm-up rounds at `mu * f` for each factor f (module docs), before the iterations at mu.
    pub continuation: Vec<f64>,
}

impl Default for PscOptions {
    fn default() -> Self {
        PscOptions { mu: 0.1, mu_outlier: None, iters: 10, c_iters: 3000, c_tol: 1e-9, init_perm: None, fixed_perm: false, continuation: vec![100.0, 30.0, 10.0, 3.0] }
    }
}

/// The result of [`psc`].
#[derive(Debug, Clone)]
pub struct PscResult {
    /// C12 (k2 x k1).
    pub c: Mat<f64>,
    /// The assignment: `assign[i] = Some(j)` when column i of A is matched to column j of B.
    pub assign: Vec<Option<usize>>,
    /// `perm[i] = j` for an inlier, -1 for an outlier (unmatched, or `o_i != 0`).
    pub perm: Vec<i64>,
    /// `||o_i||_2` per column of A (all 0 without O).
    pub outlier_norms: Vec<f64>,
    /// The objective after each outer iteration.
    pub objective: Vec<f64>,
    /// The objective after the first C-step (from the initial assignment, before any Pi-step).
    pub objective_init: f64,
    /// FISTA iterations of each C-step, and how many assignments changed at each Pi-step.
    pub fista_iters: Vec<usize>,
    pub changed: Vec<usize>,
    /// The initial assignment (given, or the descriptor LAP's; -1 unmatched).
    pub init_assign: Vec<i64>,
    /// Whether the outer loop stopped on its criterion (not on `iters`).
    pub converged: bool,
}

/// The funnel mask (k2 x k1): `W_ij = |lambda1_j - lambda2_i| / max_l |lambda_l|` over both
/// spectra (0 on the diagonal of isospectral shapes, up to 1 away from it).
pub fn funnel_mask(ev1: &[f64], ev2: &[f64]) -> Mat<f64> {
    let scale = ev1.iter().chain(ev2).fold(0.0f64, |m, v| m.max(v.abs()));
    let s = if scale > 0.0 { 1.0 / scale } else { 1.0 };
    Mat::from_fn(ev2.len(), ev1.len(), |i, j| (ev1[j] - ev2[i]).abs() * s)
}

/// The Huber cost of a residual norm (the O-eliminated cost of a column; plain `rho^2 / 2`
/// without O).
fn huber(rho: f64, mu_o: Option<f64>) -> f64 {
    match mu_o {
        Some(m) if rho > m => m * rho - 0.5 * m * m,
        _ => 0.5 * rho * rho,
    }
}

/// A dense linear assignment of a (q x m) cost, q <= m: `out[i]` = the column of row i.
/// Padded square with zero rows.
fn rect_assign(cost: MatRef<'_, f64>) -> Result<Vec<usize>> {
    let (q, m) = cost.shape();
    debug_assert!(q <= m);
    let sq = Mat::from_fn(m, m, |i, j| if i < q { cost[(i, j)] } else { 0.0 });
    let a = assignment::solve_dense(sq.as_ref())?;
    Ok(a[..q].to_vec())
}

/// The initial assignment: a LAP on the squared distances between the sign-invariant column
/// descriptors `|a_i| / ||a_i||` and `|b_j| / ||b_j||` (k1 = k2 entries compared, the shorter
/// length of both).
/// Returns the assignment and the cost of each pair. When B has fewer columns than A (only with
/// O), `q - r` columns of A stay unmatched (None, cost +inf).
pub fn descriptor_assignment(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Result<(Vec<Option<usize>>, Vec<f64>)> {
    let k = a.nrows().min(b.nrows());
    let desc = |m: MatRef<'_, f64>, j: usize| -> Vec<f64> {
        let n = (0..k).map(|l| m[(l, j)] * m[(l, j)]).sum::<f64>().sqrt();
        let s = if n > 0.0 { 1.0 / n } else { 0.0 };
        (0..k).map(|l| m[(l, j)].abs() * s).collect()
    };
    let da: Vec<Vec<f64>> = (0..a.ncols()).map(|i| desc(a, i)).collect();
    let db: Vec<Vec<f64>> = (0..b.ncols()).map(|j| desc(b, j)).collect();
    let (q, r) = (a.ncols(), b.ncols());
    // Descriptor distances are at most 4: a "no match" column costs more than any pair.
    let cost = Mat::from_fn(q, r.max(q), |i, j| if j < r { da[i].iter().zip(&db[j]).map(|(x, y)| (x - y) * (x - y)).sum() } else { 1e3 });
    let raw = rect_assign(cost.as_ref())?;
    let assign: Vec<Option<usize>> = raw.iter().map(|&j| (j < r).then_some(j)).collect();
    let costs = assign.iter().enumerate().map(|(i, j)| j.map_or(f64::INFINITY, |j| cost[(i, j)])).collect();
    Ok((assign, costs))
}

/// The (Pi, O)-step: for C fixed, the jointly optimal assignment (None = unmatched, only with
/// O) and O (k2 x q). Returns `(assign, O)`.
pub fn assignment_step(a: MatRef<'_, f64>, b: MatRef<'_, f64>, c: MatRef<'_, f64>, mu_o: Option<f64>) -> Result<(Vec<Option<usize>>, Mat<f64>)> {
    let (q, r, k2) = (a.ncols(), b.ncols(), b.nrows());
    let ca = mul(c, a);
    let cost_of = |i: usize, j: Option<usize>| -> f64 {
        let rho2: f64 = (0..k2).map(|l| (j.map_or(0.0, |j| b[(l, j)]) - ca[(l, i)]).powi(2)).sum();
        huber(rho2.sqrt(), mu_o)
    };
    // Columns: the r columns of B, then (with O) q "no match" options.
    let extra = if mu_o.is_some() { q } else { 0 };
    let cost = Mat::from_fn(q, r + extra, |i, j| if j < r { cost_of(i, Some(j)) } else { cost_of(i, None) });
    let raw = rect_assign(cost.as_ref())?;
    let assign: Vec<Option<usize>> = raw.iter().map(|&j| if j < r { Some(j) } else { None }).collect();
    let o = outlier_step(b, ca.as_ref(), &assign, mu_o);
    Ok((assign, o))
}

/// `(B Pi)` (k2 x q): column i is `b_{pi(i)}`, or 0 when unmatched.
pub fn matched(b: MatRef<'_, f64>, assign: &[Option<usize>]) -> Mat<f64> {
    Mat::from_fn(b.nrows(), assign.len(), |l, i| assign[i].map_or(0.0, |j| b[(l, j)]))
}

/// The O-step: the column group shrinkage of `B Pi - C A` by `mu_O` (zero without O).
fn outlier_step(b: MatRef<'_, f64>, ca: MatRef<'_, f64>, assign: &[Option<usize>], mu_o: Option<f64>) -> Mat<f64> {
    let (k2, q) = (b.nrows(), assign.len());
    let mut o = Mat::<f64>::zeros(k2, q);
    let Some(m) = mu_o else { return o };
    for i in 0..q {
        let res: Vec<f64> = (0..k2).map(|l| assign[i].map_or(0.0, |j| b[(l, j)]) - ca[(l, i)]).collect();
        let n = res.iter().map(|x| x * x).sum::<f64>().sqrt();
        if n > m {
            let s = 1.0 - m / n;
            for l in 0..k2 {
                o[(l, i)] = s * res[l];
            }
        }
    }
    o
}

/// The objective `1/2 ||B Pi - C A - O||^2 + mu ||W o C||_1 + mu_O ||O||_{1,2}`.
pub fn objective(a: MatRef<'_, f64>, b: MatRef<'_, f64>, w: MatRef<'_, f64>, c: MatRef<'_, f64>, o: MatRef<'_, f64>, assign: &[Option<usize>], mu: f64, mu_o: Option<f64>) -> f64 {
    let ca = mul(c, a);
    let bp = matched(b, assign);
    let mut fit = 0.0;
    let mut group = 0.0;
    for i in 0..assign.len() {
        let mut on = 0.0;
        for l in 0..b.nrows() {
            fit += (bp[(l, i)] - ca[(l, i)] - o[(l, i)]).powi(2);
            on += o[(l, i)] * o[(l, i)];
        }
        group += on.sqrt();
    }
    0.5 * fit + mu * l1w(w, c) + mu_o.unwrap_or(0.0) * group
}

fn l1w(w: MatRef<'_, f64>, c: MatRef<'_, f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..c.ncols() {
        for i in 0..c.nrows() {
            s += w[(i, j)] * c[(i, j)].abs();
        }
    }
    s
}

fn mul(x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(x.nrows(), y.ncols());
    matmul(out.as_mut(), Accum::Replace, x, y, 1.0, Par::Seq);
    out
}

/// The C-step: `min_C 1/2 ||Y - C A||^2 + mu ||W o C||_1` by MFISTA from `c0`, with
/// `aat = A A^T` and its largest eigenvalue `lip`. Returns C and the iterations run.
pub fn lasso_fista(aat: MatRef<'_, f64>, lip: f64, a: MatRef<'_, f64>, y: MatRef<'_, f64>, w: MatRef<'_, f64>, mu: f64, c0: MatRef<'_, f64>, max_iter: usize, tol: f64) -> (Mat<f64>, usize) {
    let (k2, k1) = c0.shape();
    let yat = mul(y, a.transpose());
    let y2: f64 = (0..y.ncols()).map(|j| (0..y.nrows()).map(|i| y[(i, j)] * y[(i, j)]).sum::<f64>()).sum();
    // F(C) = 1/2 tr(C AAt C^T) - tr(C YAt^T) + 1/2 ||Y||^2 + mu ||W o C||_1, with P = C AAt given.
    let value = |c: MatRef<'_, f64>, p: MatRef<'_, f64>| -> f64 {
        let mut s = 0.0;
        for j in 0..k1 {
            for i in 0..k2 {
                s += c[(i, j)] * (0.5 * p[(i, j)] - yat[(i, j)]);
            }
        }
        s + 0.5 * y2 + mu * l1w(w, c)
    };
    let mut x = c0.to_owned();
    let mut px = mul(x.as_ref(), aat);
    let mut fx = value(x.as_ref(), px.as_ref());
    let mut z_mom = x.clone(); // the momentum point
    let mut pz = px.clone();
    let mut t = 1.0f64;
    let inv = 1.0 / lip;
    let mut n_iter = 0;
    for _ in 0..max_iter {
        n_iter += 1;
        // Proximal gradient step from the momentum point.
        let cand = Mat::from_fn(k2, k1, |i, j| {
            let v = z_mom[(i, j)] - inv * (pz[(i, j)] - yat[(i, j)]);
            let th = inv * mu * w[(i, j)];
            v.signum() * (v.abs() - th).max(0.0)
        });
        let pc = mul(cand.as_ref(), aat);
        let fc = value(cand.as_ref(), pc.as_ref());
        let t_new = 0.5 * (1.0 + (1.0 + 4.0 * t * t).sqrt());
        let (x_new, px_new, f_new) = if fc <= fx { (cand.clone(), pc.clone(), fc) } else { (x.clone(), px.clone(), fx) };
        // MFISTA momentum: y = x_new + t/t_new (cand - x_new) + (t - 1)/t_new (x_new - x_old).
        let (a1, a2) = (t / t_new, (t - 1.0) / t_new);
        z_mom = Mat::from_fn(k2, k1, |i, j| x_new[(i, j)] + a1 * (cand[(i, j)] - x_new[(i, j)]) + a2 * (x_new[(i, j)] - x[(i, j)]));
        pz = Mat::from_fn(k2, k1, |i, j| px_new[(i, j)] + a1 * (pc[(i, j)] - px_new[(i, j)]) + a2 * (px_new[(i, j)] - px[(i, j)]));
        let mut dn = 0.0;
        let mut xn = 0.0;
        for j in 0..k1 {
            for i in 0..k2 {
                dn += (x_new[(i, j)] - x[(i, j)]).powi(2);
                xn += x_new[(i, j)].powi(2);
            }
        }
        let stalled = fc > fx;
        x = x_new;
        px = px_new;
        fx = f_new;
        t = t_new;
        if !stalled && dn.sqrt() <= tol * xn.sqrt().max(1.0) {
            break;
        }
    }
    (x, n_iter)
}

/// Permuted sparse coding (module docs): `a` (k1 x q), `b` (k2 x r), `w` (k2 x k1).
pub fn psc(a: MatRef<'_, f64>, b: MatRef<'_, f64>, w: MatRef<'_, f64>, opts: &PscOptions) -> Result<PscResult> {
    let (k1, q) = a.shape();
    let (k2, r) = b.shape();
    if w.shape() != (k2, k1) {
        return Err(FmError::input(format!("psc: mask is {}x{}, expected k2 x k1 = {k2}x{k1}", w.nrows(), w.ncols())));
    }
    if q == 0 || k1 == 0 || k2 == 0 {
        return Err(FmError::input("psc: no functions or an empty basis"));
    }
    if r < q && opts.mu_outlier.is_none() {
        return Err(FmError::input(format!(
            "psc: shape 2 has fewer functions ({r}) than shape 1 ({q}); this needs the outlier model (mu_outlier)"
        )));
    }
    if !(opts.mu >= 0.0 && opts.mu.is_finite()) {
        return Err(FmError::usage(format!("psc: mu must be finite and >= 0, got {}", opts.mu)));
    }
    if let Some(m) = opts.mu_outlier {
        if !(m > 0.0 && m.is_finite()) {
            return Err(FmError::usage(format!("psc: mu_outlier must be finite and > 0, got {m}")));
        }
    }
    for (m, what) in [(a, "A"), (b, "B")] {
        for j in 0..m.ncols() {
            for i in 0..m.nrows() {
                if !m[(i, j)].is_finite() {
                    return Err(FmError::input(format!("psc: {what} ({i}, {j}) is {}", m[(i, j)])));
                }
            }
        }
    }
    let mu_o = opts.mu_outlier;
    let aat = mul(a, a.transpose());
    let lip = {
        let e = aat.self_adjoint_eigen(Side::Lower).map_err(|e| FmError::numeric(format!("psc: eigenvalues of A A^T: {e:?}")))?;
        let s = e.S();
        let mut mx = 0.0f64;
        for i in 0..s.dim() {
            mx = mx.max(s[i]);
        }
        mx
    };
    if !(lip > 0.0) {
        return Err(FmError::numeric("psc: the functions of shape 1 have no component in the basis (A = 0)"));
    }
    let lip = lip * (1.0 + 1e-10);
    // With O, the first warm-up C-step fits only the half of the initial pairs with the lowest
    // descriptor cost (the pairs of outlier columns would pull C away before O can take them).
    let mut trimmed: Option<Vec<usize>> = None;
    let init: Vec<Option<usize>> = match &opts.init_perm {
        Some(p) => {
            if p.len() != q {
                return Err(FmError::input(format!("psc: the initial assignment has {} entries, expected {q}", p.len())));
            }
            let mut used = vec![false; r];
            for &j in p {
                if j >= r || used[j] {
                    return Err(FmError::input(format!("psc: the initial assignment is not injective into 0..{r} (entry {j})")));
                }
                used[j] = true;
            }
            p.iter().map(|&j| Some(j)).collect()
        }
        None => {
            let (p, costs) = descriptor_assignment(a, b)?;
            if mu_o.is_some() {
                let mut sorted = costs.clone();
                sorted.sort_by(f64::total_cmp);
                let med = sorted[(q - 1) / 2];
                trimmed = Some((0..q).filter(|&i| costs[i] <= med).collect());
            }
            p
        }
    };
    let init_assign: Vec<i64> = init.iter().map(|j| j.map_or(-1, |j| j as i64)).collect();
    let mut assign = init;
    let mut c = Mat::<f64>::zeros(k2, k1);
    let mut o = Mat::<f64>::zeros(k2, q);
    // Continuation (warm-up rounds, not reported): a C-step and a (Pi, O)-step at each weight
    // mu * f of `opts.continuation`, where the strong funnel penalty keeps C near-diagonal and so
    // robust to the wrong pairs of the initial order.
    if !opts.fixed_perm {
        for (round, &f) in opts.continuation.iter().enumerate() {
            let y = Mat::from_fn(k2, q, |l, i| assign[i].map_or(0.0, |j| b[(l, j)]) - o[(l, i)]);
            c = match (&trimmed, round) {
                (Some(cols), 0) => {
                    let a_t = Mat::from_fn(k1, cols.len(), |l, t| a[(l, cols[t])]);
                    let y_t = Mat::from_fn(k2, cols.len(), |l, t| y[(l, cols[t])]);
                    // lambda_max(A_t A_t^T) <= lambda_max(A A^T): the full step stays safe.
                    lasso_fista(mul(a_t.as_ref(), a_t.transpose()).as_ref(), lip, a_t.as_ref(), y_t.as_ref(), w, opts.mu * f, c.as_ref(), opts.c_iters, opts.c_tol).0
                }
                _ => lasso_fista(aat.as_ref(), lip, a, y.as_ref(), w, opts.mu * f, c.as_ref(), opts.c_iters, opts.c_tol).0,
            };
            let (new_assign, new_o) = assignment_step(a, b, c.as_ref(), mu_o)?;
            assign = new_assign;
            o = new_o;
        }
    }
    let mut objective_hist = Vec::new();
    let mut fista_iters = Vec::new();
    let mut changed_hist = Vec::new();
    let mut objective_init = f64::NAN;
    let mut converged = false;
    let mut prev = f64::INFINITY;
    for it in 0..opts.iters.max(1) {
        let y = Mat::from_fn(k2, q, |l, i| assign[i].map_or(0.0, |j| b[(l, j)]) - o[(l, i)]);
        let (c_new, n) = lasso_fista(aat.as_ref(), lip, a, y.as_ref(), w, opts.mu, c.as_ref(), opts.c_iters, opts.c_tol);
        c = c_new;
        fista_iters.push(n);
        if it == 0 {
            objective_init = objective(a, b, w, c.as_ref(), o.as_ref(), &assign, opts.mu, mu_o);
        }
        let changed;
        if opts.fixed_perm {
            o = outlier_step(b, mul(c.as_ref(), a).as_ref(), &assign, mu_o);
            changed = 0;
        } else {
            let (new_assign, new_o) = assignment_step(a, b, c.as_ref(), mu_o)?;
            changed = new_assign.iter().zip(&assign).filter(|(x, y)| x != y).count();
            assign = new_assign;
            o = new_o;
        }
        changed_hist.push(changed);
        let obj = objective(a, b, w, c.as_ref(), o.as_ref(), &assign, opts.mu, mu_o);
        objective_hist.push(obj);
        if changed == 0 && prev - obj <= 1e-9 * obj.abs().max(1e-300) {
            converged = true;
            break;
        }
        prev = obj;
    }
    if !(0..k1).all(|j| (0..k2).all(|i| c[(i, j)].is_finite())) {
        return Err(FmError::numeric("psc: the solve produced non-finite values"));
    }
    let outlier_norms: Vec<f64> = (0..q).map(|i| (0..k2).map(|l| o[(l, i)] * o[(l, i)]).sum::<f64>().sqrt()).collect();
    let perm = (0..q).map(|i| match assign[i] {
        Some(j) if outlier_norms[i] == 0.0 => j as i64,
        _ => -1,
    }).collect();
    Ok(PscResult { c, assign, perm, outlier_norms, objective: objective_hist, objective_init, fista_iters, changed: changed_hist, init_assign, converged })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force over all injections of q rows into m columns.
    fn brute(cost: MatRef<'_, f64>) -> f64 {
        fn rec(cost: MatRef<'_, f64>, i: usize, used: &mut Vec<bool>) -> f64 {
            if i == cost.nrows() {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for j in 0..cost.ncols() {
                if !used[j] {
                    used[j] = true;
                    best = best.min(cost[(i, j)] + rec(cost, i + 1, used));
                    used[j] = false;
                }
            }
            best
        }
        rec(cost, 0, &mut vec![false; cost.ncols()])
    }

    #[test]
    fn rectangular_assignment_is_optimal() {
        let mut s = 7u64;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for (q, m) in [(3, 3), (4, 6), (6, 6), (5, 7)] {
            let cost = Mat::from_fn(q, m, |_, _| rnd());
            let a = rect_assign(cost.as_ref()).unwrap();
            let tot: f64 = a.iter().enumerate().map(|(i, &j)| cost[(i, j)]).sum();
            assert!((tot - brute(cost.as_ref())).abs() < 1e-12);
        }
    }

    #[test]
    fn huber_is_the_shrinkage_minimum() {
        // min_o 1/2 (rho - o)^2 + m |o| over o in R (a 1-D group).
        for (rho, m) in [(0.3, 0.5), (2.0, 0.5), (0.5, 0.5), (3.0, 1.0)] {
            let mut best = f64::INFINITY;
            for t in 0..=30000 {
                let o = t as f64 * 1e-4;
                best = best.min(0.5 * (rho - o) * (rho - o) + m * o);
            }
            assert!((huber(rho, Some(m)) - best).abs() < 1e-7, "{rho} {m}");
        }
    }
}
