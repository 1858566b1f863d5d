//! The functional map solve (steps 2-4 of Algorithm 1 of the course; Ovsjanikov et al. 2012),
//! with the energy, weight normalisation, initialisation and fixed first column of pyFM 1.3.1's
//! `FunctionalMapping.fit`:
//!
//! `E(C) = sum_t mu_t E_t(C)`, `mu_t = w_t / (sum of w) / tau_t`,
//!
//! over the terms of [`crate::fmap::energy`] (the driver knows none by name). `C[:, 0]` is fixed
//! to `sign(phi1[0,0] phi2[0,0]) sqrt(area2 / area1) e_0` (pyFM's x0; the gradient's first
//! column is zeroed), the other entries start at 0 (or the identity, or a given map).
//!
//! The energy is a convex quadratic in C, so it is minimised by the preconditioned conjugate
//! gradient ([`crate::numerics::pcg`]) with the preconditioner of [`precond`], or, when only
//! descriptor preservation and the Laplacian mask are on, in closed form row by row
//! ([`closed_form`], course section 2.4.4).
//!
//! [`coupled`]: both directions at once, `C12 C21 = I` (course section 3.4).
//! [`completion`]: the map as a low-rank matrix completion, `C12 = P Q^T` (course section 3.5).

mod closed_form;
pub mod completion;
pub mod coupled;
mod precond;
mod quadratic;
pub mod psc;

use crate::error::{FmError, Result};
use crate::fmap::energy::{self, EnergyTerm, Inputs, TermOptions, Weights};
use faer::{Mat, MatRef};
pub use energy::ShapeData;
use quadratic::{EvalBufs, Quadratic};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Init {
    Zeros,
    Identity,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Closed form when only the descriptor and Laplacian terms are on, else conjugate gradient.
    Auto,
    /// Preconditioned conjugate gradient.
    Cg,
    ClosedForm,
}

#[derive(Debug, Clone)]
pub struct SolveOptions {
    pub weights: Weights,
    pub terms: TermOptions,
    pub init: Init,
    pub method: Method,
    /// Stop: max |gradient| (pyFM/SciPy: 1e-5; ours tighter by default, see docs).
    pub pgtol: f64,
    pub max_iter: usize,
    pub precondition: bool,
    /// Initial C (k2 x k1) instead of `init`; its first column is replaced as pyFM's x0.
    pub init_c: Option<Mat<f64>>,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            weights: Weights::default(),
            terms: TermOptions::default(),
            init: Init::Zeros,
            method: Method::Auto,
            pgtol: 1e-6,
            max_iter: 20000,
            precondition: true,
            init_c: None,
        }
    }
}

/// One term at the solution.
#[derive(Debug, Clone)]
pub struct TermReport {
    pub name: &'static str,
    /// The weight as given, and the effective `mu = w / sum(w) / tau`.
    pub weight: f64,
    pub mu: f64,
    /// The unweighted `E_t(C)` at the solution.
    pub value: f64,
    /// Operator pairs (recombination rank), 0 for terms without operators.
    pub rank: usize,
}

#[derive(Debug, Clone)]
pub struct Solution {
    /// C12, (k2 x k1).
    pub c: Mat<f64>,
    /// Total energy (pyFM's `energy_func_std` at C).
    pub energy: f64,
    /// Every term with a positive weight, in the order of [`energy::build_terms`].
    pub terms: Vec<TermReport>,
    pub method: &'static str,
    pub n_iter: usize,
    pub n_eval: usize,
    pub converged: bool,
    pub message: String,
    /// Wall time of the stages (seconds): terms, setup, solve.
    pub timings: Vec<(&'static str, f64)>,
}

impl Solution {
    /// The report of the term called `name`, if it was on.
    pub fn term(&self, name: &str) -> Option<&TermReport> {
        self.terms.iter().find(|t| t.name == name)
    }
}

/// Compute C12 (k2 x k1) from two shapes with the standard terms ([`energy::build_terms`]).
pub fn solve(s1: &ShapeData<'_>, s2: &ShapeData<'_>, k1: usize, k2: usize, opts: &SolveOptions) -> Result<Solution> {
    let clock = std::time::Instant::now();
    let w = opts.weights;
    let inp = Inputs::new(s1, s2, k1, k2, opts.terms.reduce_tol)?;
    let terms = energy::build_terms(&inp, &w, &opts.terms)?;
    let t_terms = clock.elapsed().as_secs_f64();
    // pyFM's x0: column 0 = sign * sqrt(area2/area1) e_0.
    let area1: f64 = s1.mass.iter().sum();
    let area2: f64 = s2.mass.iter().sum();
    let sign = (s1.evecs[(0, 0)] * s2.evecs[(0, 0)]).signum();
    let total = w.descr + w.lap + w.dcomm + w.orient + w.landmarks;
    let mut sol = solve_terms(&terms, total, k1, k2, sign * (area2 / area1).sqrt(), opts)?;
    sol.timings.insert(0, ("terms", t_terms));
    Ok(sol)
}

/// Minimise `sum_t w_t / total / tau_t E_t(C)` over C (k2 x k1) with `C[:, 0] = c00 e_0` fixed.
/// `total` is the sum of all weights (including terms left out with weight 0).
pub fn solve_terms(terms: &[(f64, Box<dyn EnergyTerm>)], total: f64, k1: usize, k2: usize, c00: f64, opts: &SolveOptions) -> Result<Solution> {
    if !(total > 0.0) || terms.is_empty() {
        return Err(FmError::usage("at least one of the weights must be positive"));
    }
    let clock = std::time::Instant::now();
    let weighted: Vec<(f64, &dyn EnergyTerm)> = terms.iter().map(|(w, t)| (w / total / t.tau(), t.as_ref())).collect();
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
    for i in 0..k2 {
        x0[(i, 0)] = 0.0;
    }
    x0[(0, 0)] = c00;
    let quad = Quadratic::assemble(k1, k2, &weighted);
    let mut timings = vec![("setup", clock.elapsed().as_secs_f64())];

    let closed_ok = closed_form::applies(&quad);
    let want_closed = match opts.method {
        Method::ClosedForm => {
            if !closed_ok {
                return Err(FmError::usage("the closed form needs w_dcomm = 0 and w_orient = 0"));
            }
            true
        }
        Method::Auto => closed_ok,
        Method::Cg => false,
    };
    let closed = if want_closed { closed_form::closed_form(&quad, &x0) } else { None };
    let mut bufs = EvalBufs::default();
    let mut g = Mat::<f64>::zeros(k2, k1);
    let (c, method, n_iter, n_eval, converged, message) = match closed {
        Some(c) => (c, "closed-form", 0, 0, true, "row-wise normal equations".to_string()),
        None => {
            if opts.method == Method::ClosedForm {
                return Err(FmError::numeric("closed form: a row system is singular (w_lap = 0 with too few descriptors?); use cg"));
            }
            let n = k1 * k2;
            let pc = if opts.precondition { precond::eigenbasis_precond(&quad, &weighted) } else { None };
            let apply = |r: &[f64], out: &mut [f64]| pc.as_ref().expect("only passed when built").apply(r, out);
            let pre: Option<&dyn Fn(&[f64], &mut [f64])> = if pc.is_some() { Some(&apply) } else { None };
            let x0v: Vec<f64> = (0..n).map(|t| x0[(t % k2, t / k2)]).collect();
            let rep = quad.with_helper(&mut bufs, |bufs| {
                let grad = |x: &[f64], gr: &mut [f64]| {
                    let cm = MatRef::from_column_major_slice(x, k2, k1);
                    quad.eval(cm, &mut g, bufs);
                    for j in 0..k1 {
                        for i in 0..k2 {
                            gr[j * k2 + i] = if j == 0 { 0.0 } else { g[(i, j)] };
                        }
                    }
                };
                crate::numerics::pcg::minimize(grad, x0v, pre, opts.pgtol, opts.max_iter, 50)
            });
            let c = Mat::from_fn(k2, k1, |i, j| rep.x[j * k2 + i]);
            (c, "cg", rep.n_iter, rep.n_eval, rep.converged, rep.message.to_string())
        }
    };
    timings.push(("solve", clock.elapsed().as_secs_f64()));
    if !(0..k1).all(|j| (0..k2).all(|i| c[(i, j)].is_finite())) {
        return Err(FmError::numeric("the solve produced non-finite values"));
    }
    // Report the terms directly (not through the quadratic form).
    let reports: Vec<TermReport> = terms
        .iter()
        .zip(&weighted)
        .map(|((w, t), (mu, _))| TermReport { name: t.name(), weight: *w, mu: *mu, value: t.value(c.as_ref()), rank: t.rank() })
        .collect();
    let energy = reports.iter().map(|t| t.mu * t.value).sum();
    Ok(Solution { c, energy, terms: reports, method, n_iter, n_eval, converged, message, timings })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fmap::energy::descriptor::DescriptorPreservation;
    use crate::fmap::energy::commutativity::OperatorCommutativity;
    use crate::fmap::energy::laplacian_mask::{resolvent_mask, LaplacianMask};
    use crate::fmap::energy::tests::rmat;
    use crate::fmap::energy::OperatorPairs;

    /// A synthetic problem with all four kinds of terms (random symmetric X/Y, general O).
    fn problem(seed: &mut u64, k1: usize, k2: usize, with_ops: bool) -> Vec<(f64, Box<dyn EnergyTerm>)> {
        let p = 7;
        let a = rmat(k1, p, seed);
        let b = rmat(k2, p, seed);
        let ev1: Vec<f64> = (0..k1).map(|i| i as f64 * 1.3).collect();
        let ev2: Vec<f64> = (0..k2).map(|i| i as f64 * 1.1 + 0.05).collect();
        let mut t: Vec<(f64, Box<dyn EnergyTerm>)> = vec![
            (0.7, Box::new(DescriptorPreservation::from_coefficients(a, b, 2.0))),
            (0.2, Box::new(LaplacianMask::from_mask(resolvent_mask(&ev1, &ev2, 0.5)))),
        ];
        if with_ops {
            let sym = |m: Mat<f64>| Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)] + m[(j, i)]);
            let dx: Vec<Mat<f64>> = (0..3).map(|_| sym(rmat(k1, k1, seed))).collect();
            let dy: Vec<Mat<f64>> = (0..3).map(|_| sym(rmat(k2, k2, seed))).collect();
            let ox: Vec<Mat<f64>> = (0..2).map(|_| rmat(k1, k1, seed)).collect();
            let oy: Vec<Mat<f64>> = (0..2).map(|_| rmat(k2, k2, seed)).collect();
            t.push((0.5, Box::new(OperatorCommutativity::new("dcomm", OperatorPairs { x: dx, y: dy, symmetric: true }, k1, k2, 2.0, false))));
            t.push((0.3, Box::new(OperatorCommutativity::new("orient", OperatorPairs { x: ox, y: oy, symmetric: false }, k1, k2, 2.0, true))));
        }
        t
    }

    fn weighted(t: &[(f64, Box<dyn EnergyTerm>)]) -> Vec<(f64, &dyn EnergyTerm)> {
        t.iter().map(|(w, t)| (*w, t.as_ref())).collect()
    }

    /// The assembled quadratic's energy and gradient equal the sum of the terms' own.
    #[test]
    fn assembled_quadratic_equals_the_sum_of_its_terms() {
        let mut seed = 42;
        let (k1, k2) = (6, 5);
        let terms = problem(&mut seed, k1, k2, true);
        let w = weighted(&terms);
        let q = Quadratic::assemble(k1, k2, &w);
        let c = rmat(k2, k1, &mut seed);
        let mut g = Mat::zeros(k2, k1);
        let e = q.eval(c.as_ref(), &mut g, &mut EvalBufs::default());
        let ed: f64 = w.iter().map(|(mu, t)| mu * t.value(c.as_ref())).sum();
        assert!((e - ed).abs() < 1e-12 * ed.abs().max(1.0), "{e} vs {ed}");
        let mut gd = Mat::<f64>::zeros(k2, k1);
        for (mu, t) in &w {
            gd += Mat::from_fn(k2, k1, |i, j| mu * t.gradient(c.as_ref())[(i, j)]);
        }
        for j in 0..k1 {
            for i in 0..k2 {
                assert!((g[(i, j)] - gd[(i, j)]).abs() < 1e-12 * (1.0 + gd[(i, j)].abs()));
            }
        }
    }

    /// The preconditioner's denominators are the Hessian's diagonal in the eigenbases of Q1, Q2:
    /// `<E, H E>` for `E = u2_i u1_j^T`, from the gradient (H E = G(E) - G(0)).
    #[test]
    fn preconditioner_is_the_hessian_diagonal_in_the_eigenbasis() {
        let mut seed = 5;
        let (k1, k2) = (7, 6);
        let terms = problem(&mut seed, k1, k2, true);
        let w = weighted(&terms);
        let q = Quadratic::assemble(k1, k2, &w);
        let precond::EigenbasisPrecond { u1, u2, den } = precond::eigenbasis_precond(&q, &w).unwrap();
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

    /// CG with and without the preconditioner, and the closed form, reach the same minimiser,
    /// where the gradient vanishes (column 0 fixed).
    #[test]
    fn cg_closed_form_and_preconditioner_agree() {
        let mut seed = 11;
        let (k1, k2) = (8, 6);
        for with_ops in [false, true] {
            let terms = problem(&mut seed, k1, k2, with_ops);
            let total: f64 = terms.iter().map(|t| t.0).sum();
            let run = |method: Method, precondition: bool| {
                let opts = SolveOptions { method, precondition, pgtol: 1e-11, ..SolveOptions::default() };
                solve_terms(&terms, total, k1, k2, 0.8, &opts).unwrap()
            };
            let (a, b) = (run(Method::Cg, false), run(Method::Cg, true));
            assert!(a.converged && b.converged && a.method == "cg");
            assert!(b.n_iter <= a.n_iter, "{} vs {}", b.n_iter, a.n_iter);
            for j in 0..k1 {
                for i in 0..k2 {
                    assert!((a.c[(i, j)] - b.c[(i, j)]).abs() < 1e-8);
                }
            }
            assert_eq!(b.c[(0, 0)], 0.8);
            assert_eq!(b.c[(3, 0)], 0.0);
            if !with_ops {
                let cf = run(Method::ClosedForm, true);
                assert_eq!(cf.method, "closed-form");
                for j in 0..k1 {
                    for i in 0..k2 {
                        assert!((cf.c[(i, j)] - b.c[(i, j)]).abs() < 1e-8, "({i},{j})");
                    }
                }
            } else {
                assert!(solve_terms(&terms, total, k1, k2, 0.8, &SolveOptions { method: Method::ClosedForm, ..SolveOptions::default() }).is_err());
            }
        }
    }
}
