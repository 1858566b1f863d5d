//! Multiplication operators in a reduced basis (course sections 2.4.3 and 3.6): for a function
//! w on a shape with basis Phi (M-orthonormal), `X_w = Phi^T M Diag(w) Phi` (k x k, symmetric)
//! is multiplication by w acting on spectral coefficients. Descriptor commutativity
//! (`C X_{d1} = X_{d2} C`) and shape differences are built from them.

use crate::numerics::threads::par;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef};

/// Multiplication operators `X_j = Phi^T M Diag(w_j) Phi` (k x k) for the columns of `w`,
/// through the products `phi_a phi_b` (a <= b), accumulated over blocks of vertices.
pub fn multiplication_ops(phi: MatRef<'_, f64>, mass: &[f64], w: MatRef<'_, f64>) -> Vec<Mat<f64>> {
    let (n, k, r) = (phi.nrows(), phi.ncols(), w.ncols());
    let nk = k * (k + 1) / 2;
    let mut q = Mat::<f64>::zeros(nk, r);
    // Rows per chunk: the chunk of products (block x k(k+1)/2, 650 KB at k = 50) stays in the
    // 2 MB L2 (fm-solve on FAUST_r 002-007, pyFM's weights, median of 20 interleaved runs:
    // 56 ms with 64 rows, 60 with 128, 61 with 256, 68 with 512; 32 to 96 rows within noise).
    let block = 64;
    let mut start = 0;
    let mut pbuf = Mat::<f64>::zeros(block.min(n), nk);
    while start < n {
        let len = block.min(n - start);
        let p = &mut pbuf;
        let mut col = 0;
        for a in 0..k {
            let pa = phi.col(a).subrows(start, len);
            for b in a..k {
                let pb = phi.col(b).subrows(start, len);
                let dst = &mut p.col_as_slice_mut(col)[..len];
                for i in 0..len {
                    dst[i] = pa[i] * pb[i];
                }
                col += 1;
            }
        }
        let mw = Mat::from_fn(len, r, |i, j| mass[start + i] * w[(start + i, j)]);
        matmul(q.as_mut(), Accum::Add, p.as_ref().subrows(0, len).transpose(), mw.as_ref(), 1.0, par());
        start += len;
    }
    (0..r)
        .map(|j| {
            let mut x = Mat::<f64>::zeros(k, k);
            let mut col = 0;
            for a in 0..k {
                for b in a..k {
                    x[(a, b)] = q[(col, j)];
                    x[(b, a)] = q[(col, j)];
                    col += 1;
                }
            }
            x
        })
        .collect()
}

