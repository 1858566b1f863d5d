//! The f32 screen shared by the exact engines ([`super::brute`], [`super::clustered`]): score
//! blocks s32 = ||x||^2 - 2 q.x, their rounding window, per-query candidate collection and the
//! exact f64 check (see the module docs of [`super`]).

use faer::MatRef;

/// More candidates than this within the rounding window (only with massively duplicated
/// points): stop collecting and fall back to an exact scan for that query. Dense sampling
/// (60k-vertex meshes) routinely gives tens to a few hundred candidates, which are cheap to check.
pub(crate) const MAX_CANDIDATES: usize = 4096;
/// Unit roundoff of f32.
pub(crate) const U32: f64 = f32::EPSILON as f64 * 0.5;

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

use crate::numerics::simd::widest_simd;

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
