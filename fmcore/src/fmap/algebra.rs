//! Algebra of maps (course sections 2.5 and 5.2): composition of functional maps
//! (`C13 = C23 C12`) and of point maps (`p2p_31 = p2p_21[p2p_32]`), and inversion of a
//! functional map (its transpose when orthonormal, else the pseudo-inverse).

use crate::error::{check_finite, FmError, Result};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

/// `C13 = C23 C12`: C12 (k2, k1) then C23 (k3, k2) gives (k3, k1).
pub fn compose_fmaps(c12: MatRef<'_, f64>, c23: MatRef<'_, f64>) -> Result<Mat<f64>> {
    if c23.ncols() != c12.nrows() {
        return Err(FmError::input(format!(
            "cannot compose: the first map is {}x{} (k2 x k1) so the second must have {} columns, but it is {}x{}",
            c12.nrows(),
            c12.ncols(),
            c12.nrows(),
            c23.nrows(),
            c23.ncols()
        )));
    }
    let mut out = Mat::zeros(c23.nrows(), c12.ncols());
    matmul(out.as_mut(), Accum::Replace, c23, c12, 1.0, Par::Seq);
    Ok(out)
}

/// `p2p_31[i] = p2p_21[p2p_32[i]]` (`Pi31 = Pi32 Pi21`): vertex i of shape 3 goes to vertex
/// `p2p_32[i]` of shape 2, which goes to `p2p_21[p2p_32[i]]` of shape 1.
pub fn compose_p2p(p2p_21: &[usize], p2p_32: &[usize]) -> Result<Vec<usize>> {
    let n2 = p2p_21.len();
    p2p_32
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            if v >= n2 {
                Err(FmError::input(format!(
                    "cannot compose: the second map sends vertex {i} to {v}, but the first map has only {n2} entries (shape 2 has {n2} vertices)"
                )))
            } else {
                Ok(p2p_21[v])
            }
        })
        .collect()
}

/// How [`invert_fmap`] chooses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InvertMethod {
    /// Transpose when C is square and orthonormal within the tolerance, least squares otherwise.
    Auto,
    Transpose,
    LeastSquares,
}

/// What [`invert_fmap`] did.
#[derive(Debug, Clone)]
pub struct InvertReport {
    /// "transpose" or "least-squares".
    pub method: &'static str,
    /// `||C^T C - I||_F / sqrt(k1)`: 0 for an orthonormal (square) map.
    pub ortho_error: f64,
    /// Largest / smallest singular value (infinite when rank-deficient).
    pub cond: f64,
    /// Singular values kept by the pseudo-inverse (all of them unless rank-deficient).
    pub rank: usize,
    /// Whether the map is square.
    pub square: bool,
}

/// `||C^T C - I||_F / sqrt(k1)` for a (k2, k1) map.
pub fn orthonormality_error(c: MatRef<'_, f64>) -> f64 {
    let k1 = c.ncols();
    let mut g = Mat::zeros(k1, k1);
    matmul(g.as_mut(), Accum::Replace, c.transpose(), c, 1.0, Par::Seq);
    let mut s = 0.0;
    for j in 0..k1 {
        for i in 0..k1 {
            let d = g[(i, j)] - if i == j { 1.0 } else { 0.0 };
            s += d * d;
        }
    }
    (s / k1.max(1) as f64).sqrt()
}

/// `C21` from `C12` (k2, k1) -> (k1, k2). An orthonormal map (isometry with `Phi^T M Phi = I`,
/// course section 2.5) is inverted by its transpose; otherwise `C21 = pinv(C12)`, the least-squares
/// solution of `C21 C12 = I` (thin SVD, singular values below `max(k1, k2) * eps * s_max` dropped,
/// as `scipy.linalg.pinv`). `Auto` picks the transpose when the map is square and
/// `orthonormality_error <= tol`.
pub fn invert_fmap(c12: MatRef<'_, f64>, method: InvertMethod, tol: f64) -> Result<(Mat<f64>, InvertReport)> {
    let (k2, k1) = (c12.nrows(), c12.ncols());
    if k1 == 0 || k2 == 0 {
        return Err(FmError::input("the functional map is empty"));
    }
    let mut flat = Vec::with_capacity(k1 * k2);
    for j in 0..k1 {
        for i in 0..k2 {
            flat.push(c12[(i, j)]);
        }
    }
    check_finite(&flat, "the functional map")?;
    let ortho_error = orthonormality_error(c12);
    let svd = c12.thin_svd().map_err(|e| FmError::numeric(format!("SVD of the functional map failed ({e:?})")))?;
    let s = svd.S().column_vector();
    let smax = (0..s.nrows()).map(|i| s[i]).fold(0.0f64, f64::max);
    let smin = (0..s.nrows()).map(|i| s[i]).fold(f64::INFINITY, f64::min);
    let cutoff = k1.max(k2) as f64 * f64::EPSILON * smax;
    let rank = (0..s.nrows()).filter(|&i| s[i] > cutoff).count();
    let cond = if smin > 0.0 { smax / smin } else { f64::INFINITY };
    let square = k1 == k2;
    let use_transpose = match method {
        InvertMethod::Transpose => true,
        InvertMethod::LeastSquares => false,
        InvertMethod::Auto => square && ortho_error <= tol,
    };
    let c21 = if use_transpose {
        c12.transpose().to_owned()
    } else {
        // pinv = V diag(1/s) U^T over the kept singular values.
        let (u, v) = (svd.U(), svd.V());
        let mut vs = Mat::zeros(k1, s.nrows());
        for j in 0..s.nrows() {
            if s[j] > cutoff {
                let inv = 1.0 / s[j];
                for i in 0..k1 {
                    vs[(i, j)] = v[(i, j)] * inv;
                }
            }
        }
        let mut out = Mat::zeros(k1, k2);
        matmul(out.as_mut(), Accum::Replace, vs.as_ref(), u.transpose(), 1.0, Par::Seq);
        out
    };
    let report = InvertReport {
        method: if use_transpose { "transpose" } else { "least-squares" },
        ortho_error,
        cond,
        rank,
        square,
    };
    Ok((c21, report))
}

