//! The C-step energy of partial functional maps (course section 4.1):
//!
//! `E(C) = w ||C A - B||_{2,1} + mu1 ||C o W||_F^2 + mu2 ||C^T C - diag(d)||_F^2`
//!
//! with C (k x k) mapping the part's coefficients to the full shape's (rows = full index), A the
//! part's descriptors projected on its basis, B the full shape's descriptors masked by the soft
//! indicator and projected, W the slanted-diagonal mask ([`super::rank::slanted_mask`]) and
//! `d = (1_r, 0)`. The last term is the paper's `sum_{i != j} (C^T C)_ij^2 + sum_i ((C^T C)_ii -
//! d_i)^2` written as one norm. The L2,1 norm (sum over descriptors of the column norms) is
//! smoothed, `||x|| ~ sqrt(||x||^2 + eps^2)`, so that the energy is differentiable.
//!
//! Gradient: `w Rhat A^T + 2 mu1 W o W o C + 4 mu2 C (C^T C - diag(d))`, `Rhat_j = R_j /
//! sqrt(||R_j||^2 + eps^2)`, `R = C A - B`. Cost per evaluation O(k^2 p + k^3).

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

/// The C-step energy; C is passed column-major as a (k*k) slice.
pub struct CEnergy {
    pub a: Mat<f64>,
    pub b: Mat<f64>,
    /// W o W.
    pub w2: Mat<f64>,
    pub d: Vec<f64>,
    pub w_data: f64,
    pub mu1: f64,
    pub mu2: f64,
    pub eps: f64,
}

/// The terms of one evaluation (unweighted except `total`).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct CTerms {
    pub data: f64,
    pub mask: f64,
    pub orth: f64,
    pub total: f64,
}

/// sum_j sqrt(||R_j||^2 + eps^2) and R scaled in place to Rhat.
pub(crate) fn l21_smooth(r: &mut Mat<f64>, eps: f64) -> f64 {
    let mut s = 0.0;
    for j in 0..r.ncols() {
        let mut q = eps * eps;
        for i in 0..r.nrows() {
            q += r[(i, j)] * r[(i, j)];
        }
        let n = q.sqrt();
        s += n;
        for i in 0..r.nrows() {
            r[(i, j)] /= n;
        }
    }
    s
}

impl CEnergy {
    pub fn k(&self) -> usize {
        self.a.nrows()
    }

    /// Energy and its terms at C; when `grad` is given, the gradient (column-major) into it.
    pub fn eval(&self, c: &[f64], grad: Option<&mut [f64]>) -> CTerms {
        let k = self.k();
        let cm = MatRef::from_column_major_slice(c, k, k);
        // R = C A - B.
        let mut r = Mat::from_fn(k, self.b.ncols(), |i, j| -self.b[(i, j)]);
        matmul(r.as_mut(), Accum::Add, cm, self.a.as_ref(), 1.0, Par::Seq);
        let data = l21_smooth(&mut r, self.eps);
        let mut mask = 0.0;
        for j in 0..k {
            for i in 0..k {
                mask += self.w2[(i, j)] * c[i + j * k] * c[i + j * k];
            }
        }
        let mut q = Mat::<f64>::zeros(k, k);
        matmul(q.as_mut(), Accum::Replace, cm.transpose(), cm, 1.0, Par::Seq);
        for i in 0..k {
            q[(i, i)] -= self.d[i];
        }
        let orth: f64 = (0..k).flat_map(|j| (0..k).map(move |i| (i, j))).map(|(i, j)| q[(i, j)] * q[(i, j)]).sum();
        let total = self.w_data * data + self.mu1 * mask + self.mu2 * orth;
        if let Some(g) = grad {
            let mut gm = Mat::<f64>::zeros(k, k);
            matmul(gm.as_mut(), Accum::Replace, r.as_ref(), self.a.transpose(), self.w_data, Par::Seq);
            matmul(gm.as_mut(), Accum::Add, cm, q.as_ref(), 4.0 * self.mu2, Par::Seq);
            for j in 0..k {
                for i in 0..k {
                    g[i + j * k] = gm[(i, j)] + 2.0 * self.mu1 * self.w2[(i, j)] * c[i + j * k];
                }
            }
        }
        CTerms { data, mask, orth, total }
    }
}
