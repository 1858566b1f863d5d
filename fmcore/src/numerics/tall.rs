//! Products of tall-skinny matrices (n rows, a few hundred columns at most) on the rayon pool,
//! split by row chunks. faer's parallel GEMM splits the output, which here is small (k x k) or
//! thin, and never the long inner dimension; these helpers split the rows instead. The chunks
//! depend on n only, never on the number of threads, and partial sums are added in chunk order,
//! so results are the same on any number of threads.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};

/// Rows per chunk of the row-split products (module docs).
pub const ROW_CHUNK: usize = 2048;

/// X^T Y (a x b) for tall X (n x a), Y (n x b): partial products over row chunks, computed in
/// parallel and summed in chunk order. faer's own parallel GEMM does not split the inner
/// dimension, which is the only long one here.
pub fn gemm_tn(x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Mat<f64> {
    use rayon::prelude::*;
    let n = x.nrows();
    // A power of two of chunks, so that they spread evenly over 2, 4, ... threads (5000 rows: 4
    // chunks of 1250 rather than 3 of 1667, two of them on one of 2 threads).
    let chunks = n.div_ceil(ROW_CHUNK).max(1).next_power_of_two();
    let parts: Vec<Mat<f64>> = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let r0 = c * n / chunks;
            let rows = (c + 1) * n / chunks - r0;
            let mut p = Mat::zeros(x.ncols(), y.ncols());
            matmul(p.as_mut(), Accum::Replace, x.subrows(r0, rows).transpose(), y.subrows(r0, rows), 1.0, Par::Seq);
            p
        })
        .collect();
    let mut parts = parts.into_iter();
    let mut sum = parts.next().unwrap_or_else(|| Mat::zeros(x.ncols(), y.ncols()));
    for p in parts {
        sum += p;
    }
    sum
}

/// Run `f(first row, rows of x)` over row chunks of x in parallel (at most ROW_CHUNK rows each).
pub fn for_row_chunks(x: MatMut<'_, f64>, f: &(dyn Fn(usize, MatMut<'_, f64>) + Sync)) {
    fn split(x: MatMut<'_, f64>, row0: usize, f: &(dyn Fn(usize, MatMut<'_, f64>) + Sync)) {
        let n = x.nrows();
        if n <= ROW_CHUNK {
            f(row0, x);
            return;
        }
        let mid = n / 2;
        let (top, bottom) = x.split_at_row_mut(mid);
        rayon::join(|| split(top, row0, f), || split(bottom, row0 + mid, f));
    }
    split(x, 0, f)
}

/// Out (accum)= alpha X C for tall X (n x m) and small C (m x b), over row chunks in parallel.
pub fn gemm_rows(out: MatMut<'_, f64>, accum: Accum, x: MatRef<'_, f64>, c: MatRef<'_, f64>, alpha: f64) {
    for_row_chunks(out, &|r0, part| {
        let rows = part.nrows();
        matmul(part, accum, x.subrows(r0, rows), c, alpha, Par::Seq);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mat(n: usize, k: usize, seed: u64) -> Mat<f64> {
        Mat::from_fn(n, k, |i, j| (((i * 31 + j * 17) as u64 ^ seed) % 97) as f64 / 97.0 - 0.5)
    }

    #[test]
    fn row_split_products_equal_the_plain_ones() {
        // 5000 rows: four chunks of the inner dimension; 700: one.
        for n in [5000, 700] {
            let (x, y, c) = (mat(n, 7, 1), mat(n, 5, 2), mat(7, 5, 3));
            let plain = x.transpose() * &y;
            let split = gemm_tn(x.as_ref(), y.as_ref());
            assert!((&plain - &split).norm_max() < 1e-12 * n as f64);
            let mut out = mat(n, 5, 4);
            let expect = &out - &x * &c * 2.0;
            gemm_rows(out.as_mut(), Accum::Add, x.as_ref(), c.as_ref(), -2.0);
            assert!((&expect - &out).norm_max() < 1e-12);
        }
    }

    #[test]
    fn row_chunks_cover_every_row_once() {
        let mut x = Mat::<f64>::zeros(5000, 2);
        for_row_chunks(x.as_mut(), &|r0, mut part| {
            assert!(part.nrows() <= ROW_CHUNK);
            for i in 0..part.nrows() {
                part[(i, 0)] += 1.0;
                part[(i, 1)] = (r0 + i) as f64;
            }
        });
        for i in 0..5000 {
            assert_eq!((x[(i, 0)], x[(i, 1)]), (1.0, i as f64));
        }
    }
}
