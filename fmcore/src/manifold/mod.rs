//! Optimisation on matrix manifolds (course section 3.2; Absil, Mahony and Sepulchre 2008, and
//! the MADMM of Kovnatsky, Glashoff and Bronstein 2016).
//!
//! A small library in four parts:
//!
//! | file | what |
//! |---|---|
//! | [`spaces`] | the [`Manifold`] trait and its manifolds: [`Euclidean`], [`Sphere`], [`Stiefel`] (X^T X = I, with the orthogonal group as the square case), [`GeneralizedStiefel`] (X^T M X = I, M diagonal or sparse SPD) and [`Product`] |
//! | [`solvers`] | Riemannian conjugate gradient ([`conjugate_gradient`]; PR+, HS+ or FR with restarts) and Riemannian L-BFGS ([`lbfgs`]), both with a backtracking Armijo line search on the retraction curve |
//! | [`prox`] | proximal operators: soft threshold (l1), row/column group shrinkage (l2,1), weighted l1 |
//! | [`madmm`] | MADMM (Algorithm 3 of Kovnatsky et al.): min f(X) + g(A X) over a manifold |
//!
//! **Points** are faer `Mat<f64>`; a tangent vector at X is a matrix of the same shape. A point
//! of a [`Product`] is its components stacked vertically (they share their column count), so
//! that St(k', k) x St(k', k) is a (2k' x k) matrix [P; Q].
//!
//! **Costs** are closures `FnMut(MatRef) -> (f64, Mat<f64>)` returning the value and the
//! *Euclidean* gradient; the manifold turns it into the Riemannian one
//! ([`Manifold::egrad_to_rgrad`]: the tangent projection, or for the M-metric of the
//! generalised Stiefel manifold the projection of M^{-1} G).
//!
//! ```
//! use fmcore::manifold::{conjugate_gradient, Manifold, SolverOptions, Stiefel};
//! use faer::Mat;
//! // min tr(X^T L X) over St(4, 2) with L = diag(1, 2, 3, 4): the sum of the two smallest.
//! let l = [1.0, 2.0, 3.0, 4.0];
//! let st = Stiefel::new(4, 2);
//! let x0 = Mat::from_fn(4, 2, |i, j| if i == j + 2 { 1.0 } else if i == j { 0.1 } else { 0.0 });
//! let x0 = st.retract(x0.as_ref(), Mat::<f64>::zeros(4, 2).as_ref());
//! let cost = |x: faer::MatRef<'_, f64>| {
//!     let g = Mat::from_fn(4, 2, |i, j| 2.0 * l[i] * x[(i, j)]);
//!     let f = (0..4).map(|i| (0..2).map(|j| l[i] * x[(i, j)] * x[(i, j)]).sum::<f64>()).sum();
//!     (f, g)
//! };
//! let r = conjugate_gradient(&st, cost, x0, &SolverOptions::default());
//! assert!((r.f - 3.0).abs() < 1e-10);
//! ```

pub mod madmm;
pub mod prox;
pub mod solvers;
pub mod spaces;

pub use madmm::{madmm, LinearMap, MadmmOptions, MadmmReport};
pub use prox::{Groups, Prox, L1, L21, WeightedL1, Zero};
pub use solvers::{conjugate_gradient, lbfgs, Beta, SolverOptions, SolverReport};
pub use spaces::{Euclidean, GeneralizedStiefel, Manifold, Metric, Product, Retraction, Sphere, Stiefel};

use faer::{Mat, MatRef};

/// Frobenius inner product tr(A^T B).
pub fn frob(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    debug_assert_eq!(a.shape(), b.shape());
    let mut s = 0.0;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            s += a[(i, j)] * b[(i, j)];
        }
    }
    s
}

/// (A + A^T) / 2 of a square matrix.
pub fn sym(a: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(a.nrows(), a.ncols(), |i, j| 0.5 * (a[(i, j)] + a[(j, i)]))
}

/// A + t B.
pub fn axpy(a: MatRef<'_, f64>, t: f64, b: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(a.nrows(), a.ncols(), |i, j| a[(i, j)] + t * b[(i, j)])
}

/// t A.
pub fn scaled(a: MatRef<'_, f64>, t: f64) -> Mat<f64> {
    Mat::from_fn(a.nrows(), a.ncols(), |i, j| t * a[(i, j)])
}
