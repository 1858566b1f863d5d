//! The closed form of an energy without a `Q2 C` part nor operator pairs (descriptor
//! preservation and masks, course section 2.4.4): the gradient `C Q1 + Lw o C - R` vanishes row
//! by row, so row i of C (without the fixed column 0) solves
//! `(Q1' + Diag(Lw_i')) c_i'^T = R_i'^T - C_i0 Q1[1:, 0]` (primes: without index 0; with
//! descriptor preservation alone `Q1 = mu_d A A^T`, `R = mu_d B A^T`).

use super::quadratic::Quadratic;
use crate::fmap::energy::mm;
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

/// Whether `q` has the structure the closed form needs (no Q2, no pairs, a nonzero Q1).
pub(crate) fn applies(q: &Quadratic) -> bool {
    let zero = |m: &Mat<f64>| (0..m.ncols()).all(|j| (0..m.nrows()).all(|i| m[(i, j)] == 0.0));
    q.fams.is_empty() && zero(&q.q2) && !zero(&q.q1)
}

/// The minimiser row by row (module docs), the first column kept from `x0`. None when a row
/// system cannot be solved to finite values.
pub(crate) fn closed_form(q: &Quadratic, x0: &Mat<f64>) -> Option<Mat<f64>> {
    let (k1, k2) = (q.k1, q.k2);
    let lw = &q.lw;
    let gram = Mat::from_fn(k1 - 1, k1 - 1, |i, j| q.q1[(i + 1, j + 1)]);
    let mut c = x0.clone();
    for i in 0..k2 {
        let mut h = gram.clone();
        for j in 0..k1 - 1 {
            h[(j, j)] += lw[(i, j + 1)];
        }
        let c0 = x0[(i, 0)];
        let rhs = Mat::from_fn(k1 - 1, 1, |j, _| q.r[(i, j + 1)] - c0 * q.q1[(j + 1, 0)]);
        let sol = match h.llt(Side::Lower) {
            Ok(llt) => llt.solve(&rhs),
            Err(_) => {
                // Singular row system (e.g. w_lap = 0 with fewer descriptors than k1 - 1): the
                // minimum-norm minimiser through the eigendecomposition (pseudo-inverse).
                let eig = h.self_adjoint_eigen(Side::Lower).ok()?;
                let (u, sv) = (eig.U(), eig.S().column_vector());
                let smax = (0..sv.nrows()).fold(0.0f64, |m, i| m.max(sv[i]));
                let mut utb = mm(u.transpose(), rhs.as_ref());
                for q in 0..sv.nrows() {
                    utb[(q, 0)] = if sv[q] > 1e-12 * smax { utb[(q, 0)] / sv[q] } else { 0.0 };
                }
                mm(u, utb.as_ref())
            }
        };
        for j in 0..k1 - 1 {
            if !sol[(j, 0)].is_finite() {
                return None;
            }
            c[(i, j + 1)] = sol[(j, 0)];
        }
    }
    Some(c)
}

