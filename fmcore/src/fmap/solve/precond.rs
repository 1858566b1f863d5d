//! The preconditioner of the iterative solve: the Hessian's diagonal in the eigenbases of the
//! assembled Sylvester part. With `Q1 = U1 L1 U1^T`, `Q2 = U2 L2 U2^T` (summed over the terms),
//! every term gives its Hessian diagonal in the basis `E_ij = U2[:, i] U1[:, j]^T`
//! ([`EnergyTerm::hessian_diagonal`]); the weighted sum `den` is exact for the Sylvester part
//! `C -> C Q1 + Q2 C` and a diagonal approximation of the mask and cross terms, and
//! `P^-1 R = U2 [(U2^T R U1) ./ den] U1^T`. On FAUST_r 002-007 at k = 50 (pyFM's weights) it cut
//! the iterations from 43 and 52 (with `mean(Lw)` for the last two parts) to 23 and 38.

use super::quadratic::Quadratic;
use crate::fmap::energy::{mm, EnergyTerm};
use faer::{Mat, Side};

/// `Q1 = U1 L1 U1^T`, `Q2 = U2 L2 U2^T` and the denominators (k2 x k1).
pub(crate) struct EigenbasisPrecond {
    pub(crate) u1: Mat<f64>,
    pub(crate) u2: Mat<f64>,
    pub(crate) den: Mat<f64>,
}

/// The preconditioner of `q`, assembled from `terms` (None when an eigendecomposition fails or
/// the Hessian's diagonal vanishes).
pub(crate) fn eigenbasis_precond(q: &Quadratic, terms: &[(f64, &dyn EnergyTerm)]) -> Option<EigenbasisPrecond> {
    let (k1, k2) = (q.k1, q.k2);
    let e1 = q.q1.self_adjoint_eigen(Side::Lower).ok()?;
    let e2 = q.q2.self_adjoint_eigen(Side::Lower).ok()?;
    let (u1, u2) = (e1.U().to_owned(), e2.U().to_owned());
    let mut den = Mat::<f64>::zeros(k2, k1);
    for &(mu, t) in terms {
        if mu > 0.0 {
            let d = t.hessian_diagonal(u1.as_ref(), u2.as_ref());
            den += Mat::from_fn(k2, k1, |i, j| mu * d[(i, j)]);
        }
    }
    let lmax = (0..k1).flat_map(|j| (0..k2).map(move |i| (i, j))).fold(0.0f64, |m, (i, j)| m.max(den[(i, j)]));
    if !(lmax > 0.0) || !lmax.is_finite() {
        return None;
    }
    // The Hessian is positive semi-definite, so is its diagonal; guard against rounding.
    for j in 0..k1 {
        for i in 0..k2 {
            den[(i, j)] = den[(i, j)].max(1e-10 * lmax);
        }
    }
    Some(EigenbasisPrecond { u1, u2, den })
}

impl EigenbasisPrecond {
    /// `out = P^-1 r = U2 [(U2^T R U1) ./ den] U1^T` for R the (k2 x k1) column-major `r`, first
    /// column kept at 0 (the fixed column of C).
    pub(crate) fn apply(&self, r: &[f64], out: &mut [f64]) {
        let (k2, k1) = self.den.shape();
        let rm = Mat::from_fn(k2, k1, |i, j| if j == 0 { 0.0 } else { r[j * k2 + i] });
        let mut t = mm(mm(self.u2.transpose(), rm.as_ref()).as_ref(), self.u1.as_ref());
        for j in 0..k1 {
            for i in 0..k2 {
                t[(i, j)] /= self.den[(i, j)];
            }
        }
        let z = mm(mm(self.u2.as_ref(), t.as_ref()).as_ref(), self.u1.transpose());
        for j in 0..k1 {
            for i in 0..k2 {
                out[j * k2 + i] = if j == 0 { 0.0 } else { z[(i, j)] };
            }
        }
    }
}
