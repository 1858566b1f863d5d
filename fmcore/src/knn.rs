//! Exact nearest neighbours: for every query row q, the index of the data row x minimising
//! ||q - x||^2 (the squared distances summed directly in f64; ties go to the smallest index).
//!
//! Three engines:
//! - [`nearest_brute`], for any dimension (the 20-300-D spectral embeddings of fm-p2p, ICP and
//!   ZoomOut): blocked GEMM. With both sets centred on the data mean,
//!   ||q - x||^2 = ||q||^2 + (||x||^2 - 2 q.x), and ||q||^2 does not change the argmin, so every
//!   block of scores s(x) = ||x||^2 - 2 q.x is one matrix product X_b Q_b^T plus a rank-1 term.
//!   The product runs in f32 (twice the f64 GEMM rate) as a *screen* only: with the rigorous
//!   rounding bound |s32 - s| <= E(q) every x with s32(x) <= min s32 + 2E(q) is kept as a
//!   candidate (the true argmin always is one), and the candidates are then compared with the
//!   exact f64 distance. Rayon parallelises over blocks of queries; each GEMM is sequential.
//! - [`nearest_kdtree3`], for 3-D points: kiddo's `ImmutableKdTree` (the one place kiddo is
//!   used). kd-trees win only in low dimension (rust-stack notes, section 4).
//!
//! - [`crate::knn_clustered`], for large embeddings and for search loops (ICP, ZoomOut): the
//!   brute engine's screen and exact check on the few candidates that cluster bounds leave.
//!
//! [`nearest`] picks the engine from the dimension and the size.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

/// Queries per parallel task (columns of the score block).
const QUERY_BLOCK: usize = 256;
/// Data points per GEMM (rows of the score block): 512 x 256 f32 = 512 KiB, well inside L2
/// (measured: 512 beat 256 and 1024 by 5-10 % on ZoomOut at 5k).
const DATA_BLOCK: usize = 512;
/// More candidates than this within the rounding window (only with massively duplicated
/// points): stop collecting and fall back to an exact scan for that query. Dense sampling
/// (60k-vertex meshes) routinely gives tens to a few hundred candidates, which are cheap to check.
pub(crate) const MAX_CANDIDATES: usize = 4096;
/// Unit roundoff of f32.
pub(crate) const U32: f64 = f32::EPSILON as f64 * 0.5;

/// Nearest data row for every query row (`data` is (n, d), `queries` (m, d), n >= 1).
/// kiddo for d = 3 (and enough points), cluster-pruned GEMM ([`crate::knn_clustered`]) for
/// large sets, blocked GEMM otherwise.
pub fn nearest(data: MatRef<'_, f64>, queries: MatRef<'_, f64>) -> Vec<usize> {
    assert_eq!(data.ncols(), queries.ncols(), "nearest: dimension mismatch");
    if data.ncols() == 3 && data.nrows() >= 64 {
        let d: Vec<[f64; 3]> = (0..data.nrows()).map(|i| [data[(i, 0)], data[(i, 1)], data[(i, 2)]]).collect();
        let q: Vec<[f64; 3]> = (0..queries.nrows()).map(|i| [queries[(i, 0)], queries[(i, 1)], queries[(i, 2)]]).collect();
        nearest_kdtree3(&d, &q)
    } else if data.nrows() >= crate::knn_clustered::MIN_POINTS_ONE_OFF {
        crate::knn_clustered::nearest_clustered(data, queries)
    } else {
        nearest_brute(data, queries)
    }
}

/// Column `k` of `a` as a slice (copied when the column is strided).
pub(crate) fn col(a: MatRef<'_, f64>, k: usize) -> std::borrow::Cow<'_, [f64]> {
    match a.col(k).try_as_col_major() {
        Some(c) => std::borrow::Cow::Borrowed(c.as_slice()),
        None => std::borrow::Cow::Owned(a.col(k).iter().copied().collect()),
    }
}

/// Mean of each column of `a`.
pub(crate) fn col_means(a: MatRef<'_, f64>) -> Vec<f64> {
    (0..a.ncols()).map(|k| col(a, k).iter().sum::<f64>() / a.nrows().max(1) as f64).collect()
}

/// Row-major copy of `a` (rows contiguous), by row blocks so the writes stay in cache.
pub(crate) fn row_major(a: MatRef<'_, f64>) -> Vec<f64> {
    let (n, d) = a.shape();
    let mut out = vec![0.0; n * d];
    let cols: Vec<_> = (0..d).map(|k| col(a, k)).collect();
    for i0 in (0..n).step_by(256) {
        let i1 = (i0 + 256).min(n);
        for (k, c) in cols.iter().enumerate() {
            for i in i0..i1 {
                out[i * d + k] = c[i];
            }
        }
    }
    out
}

/// Squared distance summed directly, in f64, in coordinate order.
#[inline]
pub(crate) fn sqdist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Smallest-distance index among `cands` (ties: smallest index).
pub(crate) fn exact_argmin(q: &[f64], xr: &[f64], d: usize, cands: impl Iterator<Item = usize>) -> usize {
    let mut best = (f64::INFINITY, usize::MAX);
    for j in cands {
        let v = sqdist(q, &xr[j * d..(j + 1) * d]);
        if v < best.0 || (v == best.0 && j < best.1) {
            best = (v, j);
        }
    }
    best.1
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

/// Screening state of one query.
pub(crate) struct QueryState {
    /// Smallest f32 score seen.
    best: f32,
    /// best + window: scores above this cannot be the argmin.
    thresh: f32,
    /// 2 E(q), the rounding window.
    window: f32,
    cands: Vec<(f32, u32)>,
    overflow: bool,
}

/// Scores per chunk in [`chunk_mins`]: 8 AVX-512 vectors.
pub(crate) const CHUNK: usize = 128;

/// Minimum of every `CHUNK`-long piece of `g` (the last one may be shorter) into `out`.
#[inline(always)]
fn chunk_mins_body(g: &[f32], out: &mut [f32]) {
    const L: usize = 16;
    for (ch, o) in g.chunks(CHUNK).zip(out.iter_mut()) {
        let mut lanes = [f32::INFINITY; L];
        let mut it = ch.chunks_exact(L);
        for v in &mut it {
            for l in 0..L {
                lanes[l] = if v[l] < lanes[l] { v[l] } else { lanes[l] };
            }
        }
        let mut m = lanes.iter().fold(f32::INFINITY, |a, &b| if b < a { b } else { a });
        for &v in it.remainder() {
            m = if v < m { v } else { m };
        }
        *o = m;
    }
}

/// `pub(crate) fn $name($args)`: `$body` (an `#[inline(always)]` function) compiled for the widest
/// vector unit the CPU has, chosen at run time (AVX-512, AVX2, else the build's baseline). The
/// code and its floating-point operations are the same in every version (no FMA contraction),
/// so the result is too.
macro_rules! widest_simd {
    ($name:ident, $body:ident, ($($arg:ident: $ty:ty),*)) => {
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512($($arg: $ty),*) {
                    $body($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) {
                    $body($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU supports the feature (checked just above).
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: as above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}
pub(crate) use widest_simd;

widest_simd!(chunk_mins, chunk_mins_body, (g: &[f32], out: &mut [f32]));

impl QueryState {
    /// A query with rounding window `window` (2 E(q)) and no scores seen yet.
    pub(crate) fn new(window: f32) -> Self {
        QueryState { best: f32::INFINITY, thresh: f32::INFINITY, window, cands: Vec::with_capacity(8), overflow: false }
    }

    /// The exact answer after the scans: the f64 argmin over the candidates (`data_row` maps a
    /// scanned position to its row of `xr`), or over all `n` rows when none were kept or they
    /// overflowed.
    pub(crate) fn exact_best(&self, q: &[f64], xr: &[f64], d: usize, n: usize, data_row: impl Fn(u32) -> usize) -> usize {
        if self.overflow || self.cands.is_empty() {
            exact_argmin(q, xr, d, 0..n)
        } else if let [only] = self.cands[..] {
            // The argmin is always among the candidates: a single one is the answer.
            data_row(only.1)
        } else {
            exact_argmin(q, xr, d, self.cands.iter().map(|c| data_row(c.1)))
        }
    }

    /// Scan one block of f32 scores (s = ||x||^2 - 2 q.x for the data rows offset..);
    /// `mins` is scratch for the chunk minima.
    #[inline]
    pub(crate) fn scan(&mut self, g: &[f32], offset: usize, mins: &mut [f32]) {
        let nch = g.len().div_ceil(CHUNK);
        let mins = &mut mins[..nch];
        chunk_mins(g, mins);
        let bmin = mins.iter().fold(f32::INFINITY, |a, &b| if b < a { b } else { a });
        if bmin > self.thresh {
            return;
        }
        if bmin < self.best {
            self.best = bmin;
            self.thresh = bmin + self.window;
            let t = self.thresh;
            self.cands.retain(|c| c.0 <= t);
        }
        // Collect the (few) scores within the window from the chunks that hold any.
        let t = self.thresh;
        for (c, &m) in mins.iter().enumerate() {
            if m > t {
                continue;
            }
            let start = c * CHUNK;
            for (k, &v) in g[start..(start + CHUNK).min(g.len())].iter().enumerate() {
                if v <= t {
                    if self.cands.len() >= MAX_CANDIDATES {
                        self.overflow = true;
                    } else {
                        self.cands.push((v, (offset + start + k) as u32));
                    }
                }
            }
        }
    }
}

/// Rounding window of the f32 scores s32 = ||x||^2 - 2 q.x for a query with ||q||^2 = `qn`
/// against data rows of norm at most `r`, in dimension `d`. Rounding bound (Higham, Thm 3.5,
/// with the f32 conversions of q and x and the final additions):
/// |s32 - s| <= E = (d + 4) u (||x||^2 + 2 ||q|| ||x||). The window is 2E, doubled again for
/// safety (it also covers the f64 rounding of the exact comparison), so it bounds |s32 - s| 4x over.
pub(crate) fn rounding_window(d: usize, r: f64, qn: f64) -> f32 {
    (4.0 * (d as f64 + 4.0) * U32 * (r * r + 2.0 * qn.sqrt() * r) * 1.01) as f32
}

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

/// Exact nearest neighbours of 3-D points with a kiddo kd-tree. Exactly duplicated data points
/// are merged first, keeping the smallest index, so duplicated vertices resolve to the first.
pub fn nearest_kdtree3(data: &[[f64; 3]], queries: &[[f64; 3]]) -> Vec<usize> {
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    assert!(!data.is_empty() || queries.is_empty(), "nearest_kdtree3: no data points");
    if queries.is_empty() {
        return Vec::new();
    }
    let mut order: Vec<usize> = (0..data.len()).collect();
    let key = |p: &[f64; 3]| [p[0].to_bits(), p[1].to_bits(), p[2].to_bits()];
    order.sort_by(|&a, &b| {
        let (pa, pb) = (&data[a], &data[b]);
        pa[0].total_cmp(&pb[0]).then(pa[1].total_cmp(&pb[1])).then(pa[2].total_cmp(&pb[2])).then(a.cmp(&b))
    });
    let mut pts = Vec::with_capacity(data.len());
    let mut idx = Vec::with_capacity(data.len());
    for (t, &o) in order.iter().enumerate() {
        if t > 0 && key(&data[order[t - 1]]) == key(&data[o]) {
            continue;
        }
        pts.push(data[o]);
        idx.push(o);
    }
    let tree = match ImmutableKdTree::<f64, 3>::new_from_slice(&pts) {
        Ok(t) => t,
        Err(_) => {
            let dm = Mat::from_fn(data.len(), 3, |i, k| data[i][k]);
            let qm = Mat::from_fn(queries.len(), 3, |i, k| queries[i][k]);
            return nearest_naive(dm.as_ref(), qm.as_ref());
        }
    };
    let res = tree.query_batch(queries).nearest_one::<SquaredEuclidean<f64>>().execute();
    res.iter().map(|r| idx[r.item as usize]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic uniform numbers in [-1/2, 1/2) (splitmix64).
    fn rand_mat(n: usize, d: usize, seed: u64) -> Mat<f64> {
        let mut s = seed;
        Mat::from_fn(n, d, |_, _| {
            s = s.wrapping_add(0x9E3779B97F4A7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        })
    }

    #[test]
    fn brute_matches_naive_50d() {
        let x = rand_mat(3000, 50, 1);
        let q = rand_mat(700, 50, 2);
        assert_eq!(nearest_brute(x.as_ref(), q.as_ref()), nearest_naive(x.as_ref(), q.as_ref()));
    }

    #[test]
    fn brute_matches_naive_offset_and_small_dims() {
        // Far from the origin (centring matters) and odd sizes around the block edges.
        for (n, m, d) in [(1025, 257, 7), (300, 513, 1), (2049, 100, 120)] {
            let mut x = rand_mat(n, d, 3 + d as u64);
            let mut q = rand_mat(m, d, 4 + d as u64);
            for k in 0..d {
                for i in 0..n {
                    x[(i, k)] += 1e3;
                }
                for i in 0..m {
                    q[(i, k)] = q[(i, k)] * 1.5 + 1e3;
                }
            }
            assert_eq!(nearest_brute(x.as_ref(), q.as_ref()), nearest_naive(x.as_ref(), q.as_ref()), "n={n} m={m} d={d}");
        }
    }

    #[test]
    fn queries_on_data_find_themselves() {
        let x = rand_mat(2000, 30, 5);
        let p: Vec<usize> = (0..2000).map(|i| (i * 7919) % 2000).collect();
        let q = Mat::from_fn(2000, 30, |i, k| x[(p[i], k)]);
        assert_eq!(nearest_brute(x.as_ref(), q.as_ref()), p);
    }

    #[test]
    fn ties_go_to_smallest_index() {
        // Data: 0, 1, 1 (dup), 2 on a line, then duplicates of everything; queries at midpoints.
        let vals = [0.0, 1.0, 1.0, 2.0, 0.0, 2.0];
        let x = Mat::from_fn(6, 2, |i, k| if k == 0 { vals[i] } else { 0.0 });
        let q = Mat::from_fn(3, 2, |i, k| if k == 0 { [0.5, 1.0, 1.5][i] } else { 0.0 });
        assert_eq!(nearest_brute(x.as_ref(), q.as_ref()), vec![0, 1, 1]);
        assert_eq!(nearest_naive(x.as_ref(), q.as_ref()), vec![0, 1, 1]);
        // Many identical points: the candidate list overflows, the exact fall-back decides.
        let x = Mat::from_fn(5000, 4, |_, _| 0.25);
        let q = rand_mat(10, 4, 9);
        assert_eq!(nearest_brute(x.as_ref(), q.as_ref()), vec![0; 10]);
    }

    #[test]
    fn kdtree_matches_brute_3d() {
        let x = rand_mat(20000, 3, 11);
        let q = rand_mat(5000, 3, 12);
        let xs: Vec<[f64; 3]> = (0..x.nrows()).map(|i| [x[(i, 0)], x[(i, 1)], x[(i, 2)]]).collect();
        let qs: Vec<[f64; 3]> = (0..q.nrows()).map(|i| [q[(i, 0)], q[(i, 1)], q[(i, 2)]]).collect();
        let tree = nearest_kdtree3(&xs, &qs);
        assert_eq!(tree, nearest_brute(x.as_ref(), q.as_ref()));
        assert_eq!(tree, nearest_naive(x.as_ref(), q.as_ref()));
        assert_eq!(nearest(x.as_ref(), q.as_ref()), tree);
    }

    #[test]
    fn kdtree_duplicates_resolve_to_first() {
        let mut xs: Vec<[f64; 3]> = (0..200).map(|i| [i as f64, 0.0, 0.0]).collect();
        xs.push([5.0, 0.0, 0.0]);
        xs.insert(0, [7.0, 0.0, 0.0]);
        let qs = vec![[5.1, 0.0, 0.0], [7.0, 0.1, 0.0]];
        // data index 0 is the inserted 7, index 8 is the original 7; 5 is at index 6 (and 201).
        assert_eq!(nearest_kdtree3(&xs, &qs), vec![6, 0]);
    }
}

#[cfg(test)]
mod bench {
    use super::*;

    /// Throughput of the brute engine at d = 100 on random data (run with
    /// `cargo test --release -p fmcore --lib knn::bench -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn throughput_100d() {
        for &(n, d) in &[(5000usize, 100usize), (20000, 100)] {
            let mut s = 7u64;
            let mut r = || {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            };
            let x = Mat::from_fn(n, d, |_, _| r());
            let q = Mat::from_fn(n, d, |_, _| r());
            let mut best = f64::INFINITY;
            for _ in 0..3 {
                let t = std::time::Instant::now();
                let p = nearest_brute(x.as_ref(), q.as_ref());
                best = best.min(t.elapsed().as_secs_f64());
                assert_eq!(p.len(), n);
            }
            println!(
                "n = m = {n}, d = {d}, threads = {}: {best:.3} s, {:.0} queries/s, {:.3e} distances/s",
                rayon::current_num_threads(),
                n as f64 / best,
                (n * n) as f64 / best
            );
        }
    }
}
