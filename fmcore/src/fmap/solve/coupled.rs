//! Coupled functional maps (Eynard, Rodolà, Glashoff, Bronstein 2016; course section 3.4, eq.
//! 3.14): both directions at once, tied by `C12 C21 = I` (k1 = k2 = k),
//!
//! `min E12(C12) + E21(C21)  s.t.  C12 C21 = I`,
//!
//! where `E12` is fm-solve's energy ([`super::solve`]: the terms of [`crate::fmap::energy`],
//! weighed and normalised as pyFM) and `E21` the same energy built with the shapes swapped. With
//! the descriptor and mask terms on this is the course's
//! `||C12 A - B||^2 + ||A - C21 B||^2 + mu (||W o C12||^2 + ||W^T o C21||^2)` (the mask of the
//! swapped shapes is the transpose); the other terms (descriptor commutativity, orientation) may be
//! added the same way in both directions.
//!
//! The constraint is enforced by penalty continuation with multipliers (the augmented Lagrangian):
//! with `R = C12 C21 - I`, each outer iteration minimises
//!
//! `E12(C12) + E21(C21) + <Lambda, R> + mu_c / 2 ||R||_F^2`
//!
//! over both maps by L-BFGS ([`crate::numerics::lbfgs`]), then `Lambda += mu_c R`, and `mu_c` is
//! multiplied by 10 whenever `||R||_F` fell by less than a factor 4. It stops when
//! `||R||_F < tol` (default 1e-6). The multipliers let the residual reach 1e-6 with a moderate
//! `mu_c` (a pure penalty needs `mu_c ~ 1 / tol`, and L-BFGS then crawls on an ill-conditioned
//! energy); at exit the pair is feasible to `tol` and stationary for the Lagrangian.
//!
//! As in fm-solve, the first columns are fixed: `C12[:, 0] = s sqrt(area2/area1) e_0` and
//! `C21[:, 0] = s sqrt(area1/area2) e_0` (their product's first column is then exactly `e_0`).
//! The start is the pair of one-sided solves. Everything is k x k: O(k^3) per evaluation,
//! independent of the number of vertices.

use super::quadratic::{EvalBufs, Quadratic};
use super::{solve_terms, Solution, SolveOptions, TermReport};
use crate::error::{FmError, Result};
use crate::fmap::energy::{self, EnergyTerm, Inputs, ShapeData};
use crate::numerics::lbfgs;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

/// Options of the coupled solve (the terms, weights and inner tolerance come from
/// [`SolveOptions`]).
#[derive(Debug, Clone)]
pub struct CoupledOptions {
    /// Initial coupling weight mu_c.
    pub mu_coup: f64,
    /// Stop when `||C12 C21 - I||_F < tol`.
    pub tol: f64,
    /// Outer iterations (multiplier updates) at most.
    pub max_outer: usize,
    /// L-BFGS iterations per outer iteration at most.
    pub inner_iter: usize,
}

impl Default for CoupledOptions {
    fn default() -> Self {
        CoupledOptions { mu_coup: 0.1, tol: 1e-6, max_outer: 40, inner_iter: 5000 }
    }
}

/// One outer iteration.
#[derive(Debug, Clone)]
pub struct OuterStep {
    pub mu_c: f64,
    /// `||C12 C21 - I||_F` after the inner minimisation.
    pub residual: f64,
    /// `E12 + E21` (without the coupling).
    pub energy: f64,
    pub iterations: usize,
}

#[derive(Debug, Clone)]
pub struct CoupledSolution {
    /// C12 (k x k) and C21 (k x k).
    pub c12: Mat<f64>,
    pub c21: Mat<f64>,
    /// `E12(C12) + E21(C21)`.
    pub energy: f64,
    /// The terms of each direction at the solution.
    pub terms12: Vec<TermReport>,
    pub terms21: Vec<TermReport>,
    /// `||C12 C21 - I||_F` at exit.
    pub residual: f64,
    pub outer: Vec<OuterStep>,
    pub n_iter: usize,
    pub n_eval: usize,
    pub converged: bool,
    /// The one-sided solves the coupled one started from.
    pub init12: Solution,
    pub init21: Solution,
}

/// The coupled energy of one outer iteration, over `x = [vec C12; vec C21]` (column-major).
pub struct CoupledEnergy<'a> {
    k: usize,
    terms12: Vec<(f64, &'a dyn EnergyTerm)>,
    terms21: Vec<(f64, &'a dyn EnergyTerm)>,
    q12: Quadratic,
    q21: Quadratic,
    /// Whether the first columns are fixed (their gradient is zeroed).
    fixed_first: bool,
    pub mu_c: f64,
    /// The multipliers Lambda (k x k).
    pub lambda: Mat<f64>,
}

impl<'a> CoupledEnergy<'a> {
    /// From the weighted terms of both directions (weights already normalised: `mu_t`).
    pub fn new(k: usize, terms12: &[(f64, &'a dyn EnergyTerm)], terms21: &[(f64, &'a dyn EnergyTerm)], fixed_first: bool, mu_c: f64) -> CoupledEnergy<'a> {
        CoupledEnergy {
            k,
            terms12: terms12.to_vec(),
            terms21: terms21.to_vec(),
            q12: Quadratic::assemble(k, k, terms12),
            q21: Quadratic::assemble(k, k, terms21),
            fixed_first,
            mu_c,
            lambda: Mat::zeros(k, k),
        }
    }

    /// `E12 + E21` and `C12 C21 - I` at x.
    pub fn parts(&self, x: &[f64]) -> (f64, Mat<f64>) {
        let k = self.k;
        let (c12, c21) = split(x, k);
        (self.direct(c12, c21), residual(c12, c21))
    }

    /// `E12 + E21` from the terms' own values: the assembled form's `1/2 <C, G - R> + c0`
    /// cancels to about 1e-16 of `c0`, which would stop the line search ~1e-8 short of the
    /// minimiser when the energy there is near 0.
    fn direct(&self, c12: MatRef<'_, f64>, c21: MatRef<'_, f64>) -> f64 {
        self.terms12.iter().map(|(mu, t)| mu * t.value(c12)).sum::<f64>() + self.terms21.iter().map(|(mu, t)| mu * t.value(c21)).sum::<f64>()
    }

    /// The augmented Lagrangian at x; its gradient into `grad`.
    pub fn eval(&self, x: &[f64], grad: &mut [f64]) -> f64 {
        let k = self.k;
        let (c12, c21) = split(x, k);
        let (g12s, g21s) = grad.split_at_mut(k * k);
        let mut g12 = Mat::zeros(k, k);
        let mut g21 = Mat::zeros(k, k);
        let mut bufs = EvalBufs::default();
        self.q12.eval(c12, &mut g12, &mut bufs);
        self.q21.eval(c21, &mut g21, &mut bufs);
        let mut e = self.direct(c12, c21);
        let r = residual(c12, c21);
        // d/dR of <Lambda, R> + mu/2 ||R||^2 is S = Lambda + mu R; dR = dC12 C21 + C12 dC21.
        let mut s = Mat::zeros(k, k);
        for j in 0..k {
            for i in 0..k {
                let rij = r[(i, j)];
                e += self.lambda[(i, j)] * rij + 0.5 * self.mu_c * rij * rij;
                s[(i, j)] = self.lambda[(i, j)] + self.mu_c * rij;
            }
        }
        matmul(g12.as_mut(), Accum::Add, s.as_ref(), c21.transpose(), 1.0, Par::Seq);
        matmul(g21.as_mut(), Accum::Add, c12.transpose(), s.as_ref(), 1.0, Par::Seq);
        for j in 0..k {
            for i in 0..k {
                let fixed = self.fixed_first && j == 0;
                g12s[j * k + i] = if fixed { 0.0 } else { g12[(i, j)] };
                g21s[j * k + i] = if fixed { 0.0 } else { g21[(i, j)] };
            }
        }
        e
    }
}

fn split(x: &[f64], k: usize) -> (MatRef<'_, f64>, MatRef<'_, f64>) {
    let (a, b) = x.split_at(k * k);
    (MatRef::from_column_major_slice(a, k, k), MatRef::from_column_major_slice(b, k, k))
}

/// `C12 C21 - I`.
pub fn residual(c12: MatRef<'_, f64>, c21: MatRef<'_, f64>) -> Mat<f64> {
    let (m, n) = (c12.nrows(), c21.ncols());
    let mut r = Mat::from_fn(m, n, |i, j| if i == j { -1.0 } else { 0.0 });
    matmul(r.as_mut(), Accum::Add, c12, c21, 1.0, Par::Seq);
    r
}

fn weighted(t: &[(f64, Box<dyn EnergyTerm>)], total: f64) -> Vec<(f64, &dyn EnergyTerm)> {
    t.iter().map(|(w, t)| (w / total / t.tau(), t.as_ref())).collect()
}

fn fro(m: &Mat<f64>) -> f64 {
    energy::fro2(m.as_ref()).sqrt()
}

/// Minimise the coupled energy from `(c12, c21)` over weighted terms of both directions
/// (`mu_t` already normalised). `fixed_first`: keep the first columns as given.
pub fn solve_coupled_terms(
    terms12: &[(f64, &dyn EnergyTerm)],
    terms21: &[(f64, &dyn EnergyTerm)],
    c12: Mat<f64>,
    c21: Mat<f64>,
    fixed_first: bool,
    pgtol: f64,
    copts: &CoupledOptions,
) -> Result<(Mat<f64>, Mat<f64>, Vec<OuterStep>, usize, usize, bool)> {
    let k = c12.nrows();
    if c12.ncols() != k || c21.nrows() != k || c21.ncols() != k {
        return Err(FmError::usage(format!("coupled maps need k1 = k2 (got {}x{} and {}x{})", c12.nrows(), c12.ncols(), c21.nrows(), c21.ncols())));
    }
    if !(copts.mu_coup > 0.0) || !copts.mu_coup.is_finite() {
        return Err(FmError::usage("--mu-coup must be positive and finite"));
    }
    let mut en = CoupledEnergy::new(k, terms12, terms21, fixed_first, copts.mu_coup);
    let mut x: Vec<f64> = (0..k * k).map(|t| c12[(t % k, t / k)]).chain((0..k * k).map(|t| c21[(t % k, t / k)])).collect();
    let mut steps = Vec::new();
    let (mut n_iter, mut n_eval, mut converged) = (0, 0, false);
    let mut prev = f64::INFINITY;
    for _ in 0..copts.max_outer.max(1) {
        let rep = lbfgs::minimize(
            |x, g| en.eval(x, g),
            x,
            lbfgs::Options { max_iter: copts.inner_iter, memory: 20 },
            |s| s.g.iter().fold(0.0f64, |m, v| m.max(v.abs())) <= pgtol,
        );
        x = rep.x;
        n_iter += rep.n_iter;
        n_eval += rep.n_eval;
        let (e, r) = en.parts(&x);
        let res = fro(&r);
        steps.push(OuterStep { mu_c: en.mu_c, residual: res, energy: e, iterations: rep.n_iter });
        if !res.is_finite() || !e.is_finite() {
            return Err(FmError::numeric("the coupled solve produced non-finite values"));
        }
        if res < copts.tol {
            converged = true;
            break;
        }
        en.lambda += Mat::from_fn(k, k, |i, j| en.mu_c * r[(i, j)]);
        if res > 0.25 * prev {
            en.mu_c *= 10.0;
        }
        prev = res;
    }
    let (a, b) = split(&x, k);
    Ok((a.to_owned(), b.to_owned(), steps, n_iter, n_eval, converged))
}

/// Coupled C12 and C21 from two shapes (k1 = k2 = k), with fm-solve's terms and weights in both
/// directions.
pub fn solve_coupled(s1: &ShapeData<'_>, s2: &ShapeData<'_>, k: usize, opts: &SolveOptions, copts: &CoupledOptions) -> Result<CoupledSolution> {
    let w = opts.weights;
    let inp12 = Inputs::new(s1, s2, k, k, opts.terms.reduce_tol)?;
    let inp21 = Inputs::new(s2, s1, k, k, opts.terms.reduce_tol)?;
    let mut topts21 = opts.terms.clone();
    topts21.landmarks = opts.terms.landmarks.clone().map(|(a, b)| (b, a));
    let terms12 = energy::build_terms(&inp12, &w, &opts.terms)?;
    let terms21 = energy::build_terms(&inp21, &w, &topts21)?;
    let total = w.descr + w.lap + w.dcomm + w.orient + w.landmarks;
    let area1: f64 = s1.mass.iter().sum();
    let area2: f64 = s2.mass.iter().sum();
    let sign = (s1.evecs[(0, 0)] * s2.evecs[(0, 0)]).signum();
    let init12 = solve_terms(&terms12, total, k, k, sign * (area2 / area1).sqrt(), opts)?;
    let opts21 = SolveOptions { init_c: opts.init_c.as_ref().map(|c| c.transpose().to_owned()), ..opts.clone() };
    let init21 = solve_terms(&terms21, total, k, k, sign * (area1 / area2).sqrt(), &opts21)?;
    let (w12, w21) = (weighted(&terms12, total), weighted(&terms21, total));
    let (c12, c21, outer, n_iter, n_eval, converged) =
        solve_coupled_terms(&w12, &w21, init12.c.clone(), init21.c.clone(), true, opts.pgtol, copts)?;
    let report = |w: &[(f64, &dyn EnergyTerm)], c: &Mat<f64>| -> Vec<TermReport> {
        w.iter()
            .zip(terms12.iter().map(|t| t.0))
            .map(|((mu, t), weight)| TermReport { name: t.name(), weight, mu: *mu, value: t.value(c.as_ref()), rank: t.rank() })
            .collect()
    };
    let (terms12r, terms21r) = (report(&w12, &c12), report(&w21, &c21));
    let energy = terms12r.iter().chain(&terms21r).map(|t| t.mu * t.value).sum();
    let residual = fro(&residual(c12.as_ref(), c21.as_ref()));
    Ok(CoupledSolution { c12, c21, energy, terms12: terms12r, terms21: terms21r, residual, outer, n_iter, n_eval, converged, init12, init21 })
}
