//! MADMM: the manifold alternating direction method of multipliers (Kovnatsky, Glashoff and
//! Bronstein 2016, Algorithm 3) for
//!
//!   min_{X on the manifold} f(X) + g(A X)
//!
//! with f smooth (value and Euclidean gradient) and g convex with a proximal operator
//! ([`super::prox`]). Splitting Z = A X (scaled multiplier U):
//!
//! 1. X-step: a few Riemannian CG iterations ([`super::conjugate_gradient`], warm-started at the
//!    current X) on f(X) + rho/2 ‖A X - Z + U‖_F^2;
//! 2. Z-step: Z = prox_{g / rho}(A X + U);
//! 3. U += A X - Z.
//!
//! Start: Z = A X_0, U = 0. Stop when the primal residual ‖A X - Z‖_F and the dual residual
//! rho ‖A^T (Z - Z_prev)‖_F are both at most their tolerances, or after `max_iter` iterations.
//! On the Euclidean manifold with f convex this is the classic ADMM, which converges to the
//! global minimum.

use super::prox::Prox;
use super::solvers::{conjugate_gradient, SolverOptions};
use super::spaces::Manifold;
use super::{axpy, frob};
use faer::{Mat, MatRef};

/// The linear map A of the splitting Z = A X.
#[derive(Debug, Clone)]
pub enum LinearMap {
    Identity,
    /// Left multiplication X -> A X.
    Left(Mat<f64>),
}

impl LinearMap {
    fn apply(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        match self {
            LinearMap::Identity => x.to_owned(),
            LinearMap::Left(a) => a * x,
        }
    }
    fn adjoint(&self, z: MatRef<'_, f64>) -> Mat<f64> {
        match self {
            LinearMap::Identity => z.to_owned(),
            LinearMap::Left(a) => a.transpose() * z,
        }
    }
}

/// Penalty, iteration limits and tolerances of [`madmm`].
#[derive(Debug, Clone, Copy)]
pub struct MadmmOptions {
    pub rho: f64,
    pub max_iter: usize,
    /// The X-step solver (its `max_iter` is the number of inner iterations).
    pub inner: SolverOptions,
    pub tol_primal: f64,
    pub tol_dual: f64,
}

impl Default for MadmmOptions {
    fn default() -> Self {
        MadmmOptions {
            rho: 1.0,
            max_iter: 500,
            inner: SolverOptions { max_iter: 10, gtol: 1e-10, ..SolverOptions::default() },
            tol_primal: 1e-8,
            tol_dual: 1e-8,
        }
    }
}

/// Outcome of [`madmm`].
#[derive(Debug, Clone)]
pub struct MadmmReport {
    pub x: Mat<f64>,
    pub z: Mat<f64>,
    /// f(X) + g(A X).
    pub objective: f64,
    pub f: f64,
    pub g: f64,
    pub n_iter: usize,
    /// Inner (X-step) iterations in all.
    pub inner_iter: usize,
    pub primal_residual: f64,
    pub dual_residual: f64,
    pub converged: bool,
}

/// MADMM from `x0` (module docs); `f` returns the value and Euclidean gradient of the smooth part.
pub fn madmm<M: Manifold + ?Sized>(
    m: &M,
    mut f: impl FnMut(MatRef<'_, f64>) -> (f64, Mat<f64>),
    g: &dyn Prox,
    a: &LinearMap,
    x0: Mat<f64>,
    opts: &MadmmOptions,
) -> MadmmReport {
    let rho = opts.rho;
    let mut x = x0;
    let mut z = a.apply(x.as_ref());
    let mut u = Mat::<f64>::zeros(z.nrows(), z.ncols());
    let (mut primal, mut dual) = (f64::INFINITY, f64::INFINITY);
    let mut inner_iter = 0;
    let mut n_iter = 0;
    let mut converged = false;
    for it in 0..opts.max_iter {
        n_iter = it + 1;
        // X-step.
        let (zr, ur) = (z.as_ref(), u.as_ref());
        let aug = |xx: MatRef<'_, f64>| {
            let (fv, mut eg) = f(xx);
            let r = axpy((a.apply(xx) - zr).as_ref(), 1.0, ur);
            let gr = a.adjoint(r.as_ref());
            eg = axpy(eg.as_ref(), rho, gr.as_ref());
            (fv + 0.5 * rho * frob(r.as_ref(), r.as_ref()), eg)
        };
        let rep = conjugate_gradient(m, aug, x, &opts.inner);
        inner_iter += rep.n_iter;
        x = rep.x;
        // Z-step and multiplier.
        let ax = a.apply(x.as_ref());
        let z_new = g.prox(axpy(ax.as_ref(), 1.0, u.as_ref()).as_ref(), 1.0 / rho);
        let r = &ax - &z_new;
        u = axpy(u.as_ref(), 1.0, r.as_ref());
        let dz = a.adjoint((&z_new - &z).as_ref());
        primal = frob(r.as_ref(), r.as_ref()).sqrt();
        dual = rho * frob(dz.as_ref(), dz.as_ref()).sqrt();
        z = z_new;
        if primal <= opts.tol_primal && dual <= opts.tol_dual {
            converged = true;
            break;
        }
    }
    let fv = f(x.as_ref()).0;
    let gv = g.value(a.apply(x.as_ref()).as_ref());
    MadmmReport { x, z, objective: fv + gv, f: fv, g: gv, n_iter, inner_iter, primal_residual: primal, dual_residual: dual, converged }
}
