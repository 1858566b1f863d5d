//! Riemannian conjugate gradient and Riemannian L-BFGS (Absil et al. 2008, ch. 4 and 8; Ring
//! and Wirth 2012), both with a backtracking Armijo line search along the retraction curve
//! t -> R_X(t D): accept t when f(R_X(t D)) <= f(X) + c1 t <grad f(X), D>, else halve t.
//!
//! Conjugate gradient: D_0 = -grad f, D_{k+1} = -grad f(X_{k+1}) + beta_k T(D_k) with T the
//! vector transport and beta Polak-Ribiere+ (default), Hestenes-Stiefel+ or Fletcher-Reeves; a
//! direction that is not a descent direction restarts from steepest descent. The first trial
//! step is 1 / ‖D‖, later ones 2 (f_k - f_{k-1}) / <grad f, D> (Nocedal and Wright (3.60), as
//! pymanopt's backtracking line search).
//!
//! L-BFGS: the two-loop recursion in the metric of the manifold, with the stored pairs
//! (s, y) transported to the current point at each step; a pair is stored only when it meets
//! the curvature condition <s, y> > 0 (the Wolfe condition's role), and the memory is cleared
//! when the recursion does not give a descent direction. Trial step 1 (1 / ‖grad‖ with an empty
//! memory).
//!
//! Both stop when ‖grad f‖ <= `gtol` (converged), after `max_iter` iterations, or when the line
//! search finds no decrease (round-off level).

use super::axpy;
use super::spaces::Manifold;
use faer::{Mat, MatRef};

/// The conjugate-gradient update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Beta {
    PolakRibierePlus,
    HestenesStiefelPlus,
    FletcherReeves,
}

/// Iteration limits and tolerances of [`conjugate_gradient`] and [`lbfgs`].
#[derive(Debug, Clone, Copy)]
pub struct SolverOptions {
    pub max_iter: usize,
    /// Stop when the Riemannian gradient norm is at most this.
    pub gtol: f64,
    pub beta: Beta,
    /// L-BFGS memory.
    pub memory: usize,
    /// Armijo constant.
    pub c1: f64,
    /// Halvings of the step before the line search gives up.
    pub max_backtracks: usize,
}

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions { max_iter: 2000, gtol: 1e-6, beta: Beta::PolakRibierePlus, memory: 10, c1: 1e-4, max_backtracks: 40 }
    }
}

/// Outcome of a solve.
#[derive(Debug, Clone)]
pub struct SolverReport {
    pub x: Mat<f64>,
    pub f: f64,
    /// f at the initial point.
    pub f0: f64,
    /// Riemannian gradient norm at x.
    pub grad_norm: f64,
    pub n_iter: usize,
    /// Cost evaluations, line-search trials included.
    pub n_eval: usize,
    /// Whether the gradient tolerance was met.
    pub converged: bool,
    pub message: &'static str,
}

struct Evaluated {
    x: Mat<f64>,
    f: f64,
    g: Mat<f64>,
}

fn evaluate<M: Manifold + ?Sized>(m: &M, cost: &mut impl FnMut(MatRef<'_, f64>) -> (f64, Mat<f64>), x: Mat<f64>) -> Evaluated {
    let (f, eg) = cost(x.as_ref());
    let g = m.egrad_to_rgrad(x.as_ref(), eg.as_ref());
    Evaluated { x, f, g }
}

/// Backtracking Armijo search from `t0` along D; None when no trial decreases f.
fn line_search<M: Manifold + ?Sized>(
    m: &M,
    cost: &mut impl FnMut(MatRef<'_, f64>) -> (f64, Mat<f64>),
    cur: &Evaluated,
    d: MatRef<'_, f64>,
    df0: f64,
    t0: f64,
    opts: &SolverOptions,
    n_eval: &mut usize,
) -> Option<(Evaluated, f64)> {
    let mut t = t0;
    let mut best: Option<(Evaluated, f64)> = None;
    for _ in 0..=opts.max_backtracks {
        let xn = m.retract(cur.x.as_ref(), axpy(Mat::<f64>::zeros(d.nrows(), d.ncols()).as_ref(), t, d).as_ref());
        let e = evaluate(m, cost, xn);
        *n_eval += 1;
        if e.f.is_finite() && e.f <= cur.f + opts.c1 * t * df0 {
            return Some((e, t));
        }
        if e.f.is_finite() && e.f < cur.f && best.as_ref().is_none_or(|b| e.f < b.0.f) {
            best = Some((e, t));
        }
        t *= 0.5;
    }
    best
}

fn report(e: Evaluated, gn: f64, f0: f64, n_iter: usize, n_eval: usize, converged: bool, message: &'static str) -> SolverReport {
    SolverReport { x: e.x, f: e.f, f0, grad_norm: gn, n_iter, n_eval, converged, message }
}

/// Riemannian conjugate gradient from `x0` (a point of `m`); `cost` returns f and its
/// Euclidean gradient.
pub fn conjugate_gradient<M: Manifold + ?Sized>(
    m: &M,
    mut cost: impl FnMut(MatRef<'_, f64>) -> (f64, Mat<f64>),
    x0: Mat<f64>,
    opts: &SolverOptions,
) -> SolverReport {
    let mut cur = evaluate(m, &mut cost, x0);
    let f0 = cur.f;
    let mut n_eval = 1;
    let mut gg = m.inner(cur.x.as_ref(), cur.g.as_ref(), cur.g.as_ref());
    let mut d = -&cur.g;
    let mut f_prev: Option<f64> = None;
    for iter in 0..opts.max_iter {
        let gn = gg.max(0.0).sqrt();
        if !cur.f.is_finite() {
            return report(cur, gn, f0, iter, n_eval, false, "non-finite cost");
        }
        if gn <= opts.gtol {
            return report(cur, gn, f0, iter, n_eval, true, "gradient tolerance");
        }
        let mut df0 = m.inner(cur.x.as_ref(), cur.g.as_ref(), d.as_ref());
        if df0 >= 0.0 {
            d = -&cur.g;
            df0 = -gg;
        }
        let dn = m.norm(cur.x.as_ref(), d.as_ref());
        let t0 = match f_prev {
            Some(fp) if fp > cur.f => 2.0 * (cur.f - fp) / df0,
            _ => 1.0 / dn,
        };
        let t0 = if t0.is_finite() && t0 > 0.0 { t0 } else { 1.0 / dn };
        let Some((next, _t)) = line_search(m, &mut cost, &cur, d.as_ref(), df0, t0, opts, &mut n_eval) else {
            return report(cur, gn, f0, iter, n_eval, false, "line search found no decrease");
        };
        let (xo, xn) = (cur.x.as_ref(), next.x.as_ref());
        let gt = m.transport(xo, xn, cur.g.as_ref());
        let dt = m.transport(xo, xn, d.as_ref());
        let gg_new = m.inner(xn, next.g.as_ref(), next.g.as_ref());
        let beta = match opts.beta {
            Beta::FletcherReeves => gg_new / gg,
            Beta::PolakRibierePlus => ((gg_new - m.inner(xn, next.g.as_ref(), gt.as_ref())) / gg).max(0.0),
            Beta::HestenesStiefelPlus => {
                let y = &next.g - &gt;
                let den = m.inner(xn, dt.as_ref(), y.as_ref());
                if den.abs() > 0.0 {
                    (m.inner(xn, next.g.as_ref(), y.as_ref()) / den).max(0.0)
                } else {
                    0.0
                }
            }
        };
        d = axpy((-&next.g).as_ref(), beta, dt.as_ref());
        f_prev = Some(cur.f);
        cur = next;
        gg = gg_new;
    }
    let gn = gg.max(0.0).sqrt();
    let conv = gn <= opts.gtol;
    report(cur, gn, f0, opts.max_iter, n_eval, conv, "iteration limit")
}

/// Riemannian L-BFGS from `x0` (module docs).
pub fn lbfgs<M: Manifold + ?Sized>(
    m: &M,
    mut cost: impl FnMut(MatRef<'_, f64>) -> (f64, Mat<f64>),
    x0: Mat<f64>,
    opts: &SolverOptions,
) -> SolverReport {
    let mut cur = evaluate(m, &mut cost, x0);
    let f0 = cur.f;
    let mut n_eval = 1;
    let mut mem: Vec<(Mat<f64>, Mat<f64>, f64)> = Vec::new();
    for iter in 0..opts.max_iter {
        let x = cur.x.as_ref();
        let gn = m.norm(x, cur.g.as_ref());
        if !cur.f.is_finite() {
            return report(cur, gn, f0, iter, n_eval, false, "non-finite cost");
        }
        if gn <= opts.gtol {
            return report(cur, gn, f0, iter, n_eval, true, "gradient tolerance");
        }
        // Two-loop recursion.
        let mut q = cur.g.clone();
        let mut alphas = vec![0.0; mem.len()];
        for (i, (s, y, rho)) in mem.iter().enumerate().rev() {
            alphas[i] = rho * m.inner(x, s.as_ref(), q.as_ref());
            q = axpy(q.as_ref(), -alphas[i], y.as_ref());
        }
        if let Some((s, y, _)) = mem.last() {
            let gamma = m.inner(x, s.as_ref(), y.as_ref()) / m.inner(x, y.as_ref(), y.as_ref());
            q = super::scaled(q.as_ref(), gamma);
        }
        for (i, (s, y, rho)) in mem.iter().enumerate() {
            let b = rho * m.inner(x, y.as_ref(), q.as_ref());
            q = axpy(q.as_ref(), alphas[i] - b, s.as_ref());
        }
        let mut d = -&q;
        let mut df0 = m.inner(x, cur.g.as_ref(), d.as_ref());
        if !(df0 < 0.0) {
            mem.clear();
            d = -&cur.g;
            df0 = -gn * gn;
        }
        let t0 = if mem.is_empty() { 1.0 / gn } else { 1.0 };
        let Some((next, t)) = line_search(m, &mut cost, &cur, d.as_ref(), df0, t0, opts, &mut n_eval) else {
            return report(cur, gn, f0, iter, n_eval, false, "line search found no decrease");
        };
        let (xo, xn) = (cur.x.as_ref(), next.x.as_ref());
        let s = m.transport(xo, xn, super::scaled(d.as_ref(), t).as_ref());
        let y = &next.g - m.transport(xo, xn, cur.g.as_ref());
        for (ps, py, _) in mem.iter_mut() {
            *ps = m.transport(xo, xn, ps.as_ref());
            *py = m.transport(xo, xn, py.as_ref());
        }
        let sy = m.inner(xn, s.as_ref(), y.as_ref());
        if sy > 1e-12 * m.norm(xn, s.as_ref()) * m.norm(xn, y.as_ref()) && sy > 0.0 {
            if mem.len() == opts.memory.max(1) {
                mem.remove(0);
            }
            mem.push((s, y, 1.0 / sy));
        }
        cur = next;
    }
    let gn = m.norm(cur.x.as_ref(), cur.g.as_ref());
    let conv = gn <= opts.gtol;
    report(cur, gn, f0, opts.max_iter, n_eval, conv, "iteration limit")
}
