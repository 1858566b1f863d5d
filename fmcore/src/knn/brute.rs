//! Blocked-GEMM exact nearest neighbours in any dimension (the f32 screen of [`super::screen`]
//! verified in f64); see [`super`] for the method.

use super::screen::*;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

/// Queries per parallel task (columns of the score block).
const QUERY_BLOCK: usize = 256;
/// Data points per GEMM (rows of the score block): 512 x 256 f32 = 512 KiB, well inside L2
/// (measured: 512 beat 256 and 1024 by 5-10 % on ZoomOut at 5k).
const DATA_BLOCK: usize = 512;

/// Exact nearest neighbours by blocked f32 GEMM screening and f64 verification (module docs).
/// `data` (n, d) with n >= 1, `queries` (m, d). Deterministic: the result does not depend on the
/// number of threads.
pub fn nearest_brute(data: MatRef<'_, f64>, queries: MatRef<'_, f64>) -> Vec<usize> {
    let (n, d) = data.shape();
    let m = queries.nrows();
    assert_eq!(queries.ncols(), d, "nearest_brute: dimension mismatch");
    assert!(n > 0 || m == 0, "nearest_brute: no data points");
    if m == 0 {
        return Vec::new();
    }
    if d == 0 || n == 1 {
        return vec![0; m];
    }
    // Centre both sets on the data mean: distances are unchanged, norms (and so the rounding
    // window, which scales with them) become as small as possible.
    let mu = col_means(data);
    // Augmented so that one product gives the scores: X' = [X, ||x||^2], Q' = [-2 Q, 1] and
    // X' Q'^T = ||x||^2 - 2 X Q^T (the scaling by -2 is exact in binary floating point).
    let mut xf = Mat::<f32>::zeros(n, d + 1);
    let mut qf = Mat::<f32>::zeros(m, d + 1);
    for (k, &mk) in mu.iter().enumerate() {
        let (xc, qc) = (data.col(k), queries.col(k));
        for (o, v) in xf.col_as_slice_mut(k).iter_mut().zip(xc.iter()) {
            *o = (v - mk) as f32;
        }
        for (o, v) in qf.col_as_slice_mut(k).iter_mut().zip(qc.iter()) {
            *o = (v - mk) as f32;
        }
    }
    let mut xn64 = vec![0.0f64; n];
    for k in 0..d {
        for (i, &v) in xf.col_as_slice(k).iter().enumerate() {
            xn64[i] += v as f64 * v as f64;
        }
    }
    let mut qn64 = vec![0.0f64; m];
    for k in 0..d {
        for (i, &v) in qf.col_as_slice(k).iter().enumerate() {
            qn64[i] += v as f64 * v as f64;
        }
    }
    if xn64.iter().chain(qn64.iter()).any(|v| !v.is_finite() || *v > 1e30) {
        // Outside the f32 range: no screening.
        return nearest_naive(data, queries);
    }
    for (o, &v) in xf.col_as_slice_mut(d).iter_mut().zip(&xn64) {
        *o = v as f32;
    }
    for k in 0..d {
        for o in qf.col_as_slice_mut(k) {
            *o *= -2.0;
        }
    }
    qf.col_as_slice_mut(d).fill(1.0);
    let r = xn64.iter().cloned().fold(0.0, f64::max).sqrt();
    let window = |qn: f64| -> f32 { rounding_window(d, r, qn) };

    let (xr, qr) = (row_major(data), row_major(queries));
    let starts: Vec<usize> = (0..m).step_by(QUERY_BLOCK).collect();
    let parts: Vec<Vec<usize>> = starts
        .par_iter()
        .map(|&q0| {
            let qb = QUERY_BLOCK.min(m - q0);
            let qblk = qf.as_ref().subrows(q0, qb);
            let mut g = Mat::<f32>::zeros(DATA_BLOCK.min(n), qb);
            let mut st: Vec<QueryState> = (0..qb)
                .map(|i| QueryState::new(window(qn64[q0 + i])))
                .collect();
            let mut mins = vec![0.0f32; DATA_BLOCK.div_ceil(CHUNK)];
            let mut d0 = 0;
            while d0 < n {
                let db = DATA_BLOCK.min(n - d0);
                // g = X'_b Q'_b^T: column i holds the scores of query i against the block.
                matmul(g.as_mut().subrows_mut(0, db), Accum::Replace, xf.as_ref().subrows(d0, db), qblk.transpose(), 1.0f32, Par::Seq);
                for (i, s) in st.iter_mut().enumerate() {
                    s.scan(&g.col_as_slice(i)[..db], d0, &mut mins);
                }
                d0 += db;
            }
            st.iter()
                .enumerate()
                .map(|(i, s)| s.exact_best(&qr[(q0 + i) * d..(q0 + i + 1) * d], &xr, d, n, |j| j as usize))
                .collect()
        })
        .collect();
    parts.concat()
}

/// Reference implementation: a plain double loop (for tests and pathological fall-backs).
pub fn nearest_naive(data: MatRef<'_, f64>, queries: MatRef<'_, f64>) -> Vec<usize> {
    let d = data.ncols();
    let (xr, qr) = (row_major(data), row_major(queries));
    (0..queries.nrows())
        .into_par_iter()
        .map(|i| exact_argmin(&qr[i * d..(i + 1) * d], &xr, d, 0..data.nrows()))
        .collect()
}
