//! The [`Manifold`] trait and the matrix manifolds of course section 3.2.
//!
//! | manifold | points | tangent space at X | retraction | dim |
//! |---|---|---|---|---|
//! | [`Euclidean`] | any (r x c) | everything | X + U | r c |
//! | [`Sphere`] | ‖X‖_F = 1 | <X, U> = 0 | (X + U) / ‖X + U‖ | r c - 1 |
//! | [`Stiefel`] St(n, p) | X^T X = I_p | sym(X^T U) = 0 | QR (R with positive diagonal) or polar | n p - p(p+1)/2 |
//! | [`Stiefel::orthogonal`] O(n) | X^T X = I_n | X^T U skew | as Stiefel | n(n-1)/2 |
//! | [`GeneralizedStiefel`] | X^T M X = I_p | sym(X^T M U) = 0 | Y (Y^T M Y)^{-1/2}, Y = X + U | n p - p(p+1)/2 |
//! | [`Product`] | blocks stacked vertically | blockwise | blockwise | sum |
//!
//! All but the generalised Stiefel manifold carry the Frobenius metric, so the Riemannian
//! gradient is the orthogonal projection of the Euclidean one onto the tangent space,
//! U - X sym(X^T U) on Stiefel. The generalised Stiefel manifold carries the M-metric
//! tr(U^T M V) (as manopt's `stiefelgeneralizedfactory`): its Riemannian gradient is the
//! M-orthogonal projection U - X sym(X^T M U) of M^{-1} G. Vector transport is the projection
//! onto the tangent space at the new point.

use super::{axpy, frob, scaled, sym};
use crate::error::Result;
use crate::numerics::cholesky::SparseCholesky;
use faer::sparse::SparseColMat;
use faer::{Accum, Mat, MatRef, Par, Side};

/// A Riemannian manifold of (rows x cols) matrices, embedded in R^{rows x cols}.
pub trait Manifold {
    /// The shape of a point (and of a tangent vector).
    fn shape(&self) -> (usize, usize);
    /// The dimension of the manifold.
    fn dim(&self) -> usize;
    /// The Riemannian metric <U, V>_X.
    fn inner(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>, v: MatRef<'_, f64>) -> f64;
    /// ‖U‖_X.
    fn norm(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> f64 {
        self.inner(x, u, u).max(0.0).sqrt()
    }
    /// The orthogonal projection (in the metric) of an ambient matrix onto the tangent space at X.
    fn project(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64>;
    /// The Riemannian gradient from the Euclidean one (default: [`Manifold::project`]).
    fn egrad_to_rgrad(&self, x: MatRef<'_, f64>, g: MatRef<'_, f64>) -> Mat<f64> {
        self.project(x, g)
    }
    /// A retraction R_X(U): a point of the manifold, R_X(0) = X, first order along U.
    fn retract(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64>;
    /// Transport of the tangent vector U at X to the tangent space at Y (default: projection).
    fn transport(&self, _x: MatRef<'_, f64>, y: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
        self.project(y, u)
    }
    /// How far X is from the manifold (0 on it): e.g. ‖X^T X - I‖_F on Stiefel.
    fn violation(&self, x: MatRef<'_, f64>) -> f64;
}

/// R^{rows x cols}.
#[derive(Debug, Clone, Copy)]
pub struct Euclidean {
    pub rows: usize,
    pub cols: usize,
}

impl Euclidean {
    pub fn new(rows: usize, cols: usize) -> Self {
        Euclidean { rows, cols }
    }
}

impl Manifold for Euclidean {
    fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }
    fn dim(&self) -> usize {
        self.rows * self.cols
    }
    fn inner(&self, _x: MatRef<'_, f64>, u: MatRef<'_, f64>, v: MatRef<'_, f64>) -> f64 {
        frob(u, v)
    }
    fn project(&self, _x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
        u.to_owned()
    }
    fn retract(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
        axpy(x, 1.0, u)
    }
    fn violation(&self, _x: MatRef<'_, f64>) -> f64 {
        0.0
    }
}

/// The unit Frobenius sphere of (rows x cols) matrices.
#[derive(Debug, Clone, Copy)]
pub struct Sphere {
    pub rows: usize,
    pub cols: usize,
}

impl Sphere {
    pub fn new(rows: usize, cols: usize) -> Self {
        Sphere { rows, cols }
    }
}

impl Manifold for Sphere {
    fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }
    fn dim(&self) -> usize {
        self.rows * self.cols - 1
    }
    fn inner(&self, _x: MatRef<'_, f64>, u: MatRef<'_, f64>, v: MatRef<'_, f64>) -> f64 {
        frob(u, v)
    }
    fn project(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
        axpy(u, -frob(x, u), x)
    }
    fn retract(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
        let y = axpy(x, 1.0, u);
        let n = frob(y.as_ref(), y.as_ref()).sqrt();
        scaled(y.as_ref(), 1.0 / n)
    }
    fn violation(&self, x: MatRef<'_, f64>) -> f64 {
        (frob(x, x).sqrt() - 1.0).abs()
    }
}

/// Which retraction a Stiefel manifold uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Retraction {
    /// Q of the thin QR decomposition of X + U, with R's diagonal made positive.
    Qr,
    /// The polar factor (X + U)(I + U^T U)^{-1/2} = A B^T from the thin SVD A S B^T of X + U.
    Polar,
}

/// The Stiefel manifold St(n, p) = {X in R^{n x p}: X^T X = I_p}; the orthogonal group when n = p.
#[derive(Debug, Clone, Copy)]
pub struct Stiefel {
    pub n: usize,
    pub p: usize,
    pub retraction: Retraction,
}

impl Stiefel {
    /// St(n, p) with the QR retraction (p <= n).
    pub fn new(n: usize, p: usize) -> Self {
        assert!(p <= n, "Stiefel: p = {p} > n = {n}");
        Stiefel { n, p, retraction: Retraction::Qr }
    }
    /// The orthogonal group O(n) = St(n, n).
    pub fn orthogonal(n: usize) -> Self {
        Stiefel::new(n, n)
    }
    pub fn with_retraction(mut self, r: Retraction) -> Self {
        self.retraction = r;
        self
    }
}

/// The Q factor of a thin QR with the signs fixed so that R has a non-negative diagonal.
pub fn qr_q(y: MatRef<'_, f64>) -> Mat<f64> {
    let qr = y.qr();
    let mut q = qr.compute_thin_Q();
    let r = qr.thin_R();
    for j in 0..q.ncols() {
        if r[(j, j)] < 0.0 {
            for i in 0..q.nrows() {
                q[(i, j)] = -q[(i, j)];
            }
        }
    }
    q
}

/// The polar factor A B^T of Y = A S B^T (thin SVD).
pub fn polar(y: MatRef<'_, f64>) -> Mat<f64> {
    match y.thin_svd() {
        Ok(svd) => svd.U() * svd.V().transpose(),
        Err(_) => Mat::from_fn(y.nrows(), y.ncols(), |_, _| f64::NAN),
    }
}

impl Manifold for Stiefel {
    fn shape(&self) -> (usize, usize) {
        (self.n, self.p)
    }
    fn dim(&self) -> usize {
        self.n * self.p - self.p * (self.p + 1) / 2
    }
    fn inner(&self, _x: MatRef<'_, f64>, u: MatRef<'_, f64>, v: MatRef<'_, f64>) -> f64 {
        frob(u, v)
    }
    fn project(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
        let s = sym((x.transpose() * u).as_ref());
        u - x * &s
    }
    fn retract(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
        let y = axpy(x, 1.0, u);
        match self.retraction {
            Retraction::Qr => qr_q(y.as_ref()),
            Retraction::Polar => polar(y.as_ref()),
        }
    }
    fn violation(&self, x: MatRef<'_, f64>) -> f64 {
        off_identity(x.transpose() * x)
    }
}

/// `||G - I||_F` of a square Gram matrix (the constraint violation of both Stiefel manifolds).
fn off_identity(g: Mat<f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..g.ncols() {
        for i in 0..g.nrows() {
            let d = g[(i, j)] - if i == j { 1.0 } else { 0.0 };
            s += d * d;
        }
    }
    s.sqrt()
}

/// The SPD matrix M of a generalised Stiefel manifold: diagonal (a lumped mass) or sparse.
pub enum Metric {
    Diagonal(Vec<f64>),
    Sparse { m: SparseColMat<usize, f64>, chol: SparseCholesky },
}

impl Metric {
    /// A sparse SPD M, factored once (for M^{-1} in the Riemannian gradient).
    pub fn sparse(m: SparseColMat<usize, f64>) -> Result<Metric> {
        let chol = SparseCholesky::factor(&m)?;
        Ok(Metric::Sparse { m, chol })
    }
    /// M U.
    pub fn apply(&self, u: MatRef<'_, f64>) -> Mat<f64> {
        match self {
            Metric::Diagonal(d) => Mat::from_fn(u.nrows(), u.ncols(), |i, j| d[i] * u[(i, j)]),
            Metric::Sparse { m, .. } => {
                let mut out = Mat::zeros(u.nrows(), u.ncols());
                faer::sparse::linalg::matmul::sparse_dense_matmul(out.as_mut(), Accum::Replace, m.as_ref(), u, 1.0, Par::Seq);
                out
            }
        }
    }
    /// M^{-1} U.
    pub fn solve(&self, u: MatRef<'_, f64>) -> Mat<f64> {
        match self {
            Metric::Diagonal(d) => Mat::from_fn(u.nrows(), u.ncols(), |i, j| u[(i, j)] / d[i]),
            Metric::Sparse { chol, .. } => {
                let mut out = u.to_owned();
                chol.solve_in_place(out.as_mut());
                out
            }
        }
    }
    fn n(&self) -> usize {
        match self {
            Metric::Diagonal(d) => d.len(),
            Metric::Sparse { m, .. } => m.nrows(),
        }
    }
}

/// The generalised Stiefel manifold {X in R^{n x p}: X^T M X = I_p} with the M-metric
/// (e.g. M the mass matrix of a mesh: M-orthonormal bases of functions).
pub struct GeneralizedStiefel {
    pub p: usize,
    pub metric: Metric,
}

impl GeneralizedStiefel {
    pub fn new(metric: Metric, p: usize) -> Self {
        assert!(p <= metric.n(), "GeneralizedStiefel: p = {p} > n = {}", metric.n());
        GeneralizedStiefel { p, metric }
    }
}

/// Y S^{-1/2} for S = Y^T M Y (SPD): the polar retraction in the M-metric.
fn m_orthonormalize(y: MatRef<'_, f64>, my: MatRef<'_, f64>) -> Mat<f64> {
    let s = sym((y.transpose() * my).as_ref());
    let p = s.nrows();
    match s.self_adjoint_eigen(Side::Lower) {
        Ok(e) => {
            let (v, d) = (e.U(), e.S().column_vector());
            let w = Mat::from_fn(p, p, |i, j| v[(i, j)] / d[j].max(f64::MIN_POSITIVE).sqrt());
            let inv_sqrt = &w * v.transpose();
            y * &inv_sqrt
        }
        Err(_) => Mat::from_fn(y.nrows(), y.ncols(), |_, _| f64::NAN),
    }
}

impl Manifold for GeneralizedStiefel {
    fn shape(&self) -> (usize, usize) {
        (self.metric.n(), self.p)
    }
    fn dim(&self) -> usize {
        self.metric.n() * self.p - self.p * (self.p + 1) / 2
    }
    fn inner(&self, _x: MatRef<'_, f64>, u: MatRef<'_, f64>, v: MatRef<'_, f64>) -> f64 {
        frob(u, self.metric.apply(v).as_ref())
    }
    fn project(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
        let mu = self.metric.apply(u);
        let s = sym((x.transpose() * &mu).as_ref());
        u - x * &s
    }
    fn egrad_to_rgrad(&self, x: MatRef<'_, f64>, g: MatRef<'_, f64>) -> Mat<f64> {
        let h = self.metric.solve(g);
        self.project(x, h.as_ref())
    }
    fn retract(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
        let y = axpy(x, 1.0, u);
        let my = self.metric.apply(y.as_ref());
        m_orthonormalize(y.as_ref(), my.as_ref())
    }
    fn violation(&self, x: MatRef<'_, f64>) -> f64 {
        off_identity(x.transpose() * self.metric.apply(x))
    }
}

/// The product of manifolds whose points share their column count; a point is the components
/// stacked vertically (component i in rows offset(i) .. offset(i) + rows_i).
pub struct Product {
    parts: Vec<Box<dyn Manifold>>,
    offsets: Vec<usize>,
    cols: usize,
}

impl Product {
    pub fn new(parts: Vec<Box<dyn Manifold>>) -> Self {
        assert!(!parts.is_empty(), "Product: no components");
        let cols = parts[0].shape().1;
        let mut offsets = vec![0];
        for p in &parts {
            assert_eq!(p.shape().1, cols, "Product: components must share their column count");
            offsets.push(offsets.last().unwrap() + p.shape().0);
        }
        Product { parts, offsets, cols }
    }
    /// Number of components.
    pub fn len(&self) -> usize {
        self.parts.len()
    }
    pub fn is_empty(&self) -> bool {
        self.parts.is_empty()
    }
    /// Component i of a point (or tangent vector).
    pub fn block<'a>(&self, x: MatRef<'a, f64>, i: usize) -> MatRef<'a, f64> {
        x.subrows(self.offsets[i], self.offsets[i + 1] - self.offsets[i])
    }
    /// Stack components into a point.
    pub fn stack(&self, blocks: &[MatRef<'_, f64>]) -> Mat<f64> {
        assert_eq!(blocks.len(), self.parts.len());
        let mut out = Mat::zeros(*self.offsets.last().unwrap(), self.cols);
        for (i, b) in blocks.iter().enumerate() {
            out.as_mut().subrows_mut(self.offsets[i], b.nrows()).copy_from(b);
        }
        out
    }
    fn map(&self, f: impl Fn(&dyn Manifold, usize) -> Mat<f64>) -> Mat<f64> {
        let blocks: Vec<Mat<f64>> = self.parts.iter().enumerate().map(|(i, p)| f(p.as_ref(), i)).collect();
        let refs: Vec<MatRef<'_, f64>> = blocks.iter().map(|b| b.as_ref()).collect();
        self.stack(&refs)
    }
}

impl Manifold for Product {
    fn shape(&self) -> (usize, usize) {
        (*self.offsets.last().unwrap(), self.cols)
    }
    fn dim(&self) -> usize {
        self.parts.iter().map(|p| p.dim()).sum()
    }
    fn inner(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>, v: MatRef<'_, f64>) -> f64 {
        (0..self.parts.len()).map(|i| self.parts[i].inner(self.block(x, i), self.block(u, i), self.block(v, i))).sum()
    }
    fn project(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
        self.map(|p, i| p.project(self.block(x, i), self.block(u, i)))
    }
    fn egrad_to_rgrad(&self, x: MatRef<'_, f64>, g: MatRef<'_, f64>) -> Mat<f64> {
        self.map(|p, i| p.egrad_to_rgrad(self.block(x, i), self.block(g, i)))
    }
    fn retract(&self, x: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
        self.map(|p, i| p.retract(self.block(x, i), self.block(u, i)))
    }
    fn transport(&self, x: MatRef<'_, f64>, y: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
        self.map(|p, i| p.transport(self.block(x, i), self.block(y, i), self.block(u, i)))
    }
    fn violation(&self, x: MatRef<'_, f64>) -> f64 {
        (0..self.parts.len()).map(|i| self.parts[i].violation(self.block(x, i)).powi(2)).sum::<f64>().sqrt()
    }
}
