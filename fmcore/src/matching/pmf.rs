//! Product Manifold Filter (Vestner, Litman, Rodola, Bronstein, Cremers, CVPR 2017; course
//! section 7.5): denoise a point-to-point map into a bijection by kernel density estimation on
//! the product manifold X x Y, solved as a sequence of linear assignment problems.
//!
//! With the current map as an (n2 x n1) 0/1 matrix Pi (Pi[y, P(y)] = 1) and Gaussian geodesic
//! kernels `K_X(x, x') = exp(-d_X(x, x')^2 / (2 sigma_X^2))` (same on Y), one iteration is
//!
//! ```text
//!   S = K_Y Pi K_X            S[y, x] = sum_{y'} K_Y(y, y') K_X(P(y'), x)
//!   Pi_new = argmax_{Pi permutation} trace(Pi^T S)        (a linear assignment problem)
//! ```
//!
//! i.e. maximise trace(K_X Pi^T K_Y Pi_new) over permutations, and sigma shrinks between
//! iterations (`sigma_k = sigma_0 * decay^k`): wide kernels first fix outliers and large errors,
//! narrow ones then sharpen the map. sigma is given relative to sqrt(area) of each shape
//! (`sigma_X = sigma * sqrt(area_X)`), so the method is scale invariant.
//!
//! Sparse evaluation (never a dense n x n matrix):
//! * geodesic distances ([`crate::geodesic::HeatGeodesic`], computed in batches of sources) are
//!   kept only below `truncate * sigma_0` and for at most `max_neighbours` nearest vertices per
//!   vertex, as f32 (the kernel is a truncated Gaussian, and a k-nearest-neighbour kernel when the
//!   cap binds);
//! * S is accumulated row by row over `y' in N(y)`, `x in N(P(y'))` ([`score_rows`]) and column
//!   by column over the transposed lists ([`score_cols`], exactly the same entries); the
//!   `candidates` best columns of each row and the `candidates` best rows of each column are kept,
//!   plus the previous permutation (so the LAP is always feasible). The column side matters: rows
//!   alone leave columns (vertices of shape 1 that the map misses) without candidates. The LAP is
//!   [`crate::matching::assignment::solve_sparse`] on `max_x S[y,x] - S[y,x]`. With every neighbour and
//!   candidate kept this is exactly the dense PMF (tests/python/test_pmf.py checks it against
//!   SciPy's `linear_sum_assignment` on the dense S).
//! * When the input map is not a bijection (first iteration), a feasible fallback matching is
//!   added with score 0: greedy on the candidate scores, then each left-over row to the nearest
//!   (Euclidean) left-over column from its current image. The LAP uses those edges only when the
//!   candidates alone have no perfect matching.
//!
//! Modes: `full` (n1 == n2, not larger than `full_max` and no sample count asked) runs on all
//! vertices and returns a permutation. Otherwise `samples`: farthest-point samples (edge-graph
//! distances, [`crate::geodesic::farthest_point_sampling`]) on both shapes, the same number on
//! each, PMF on the samples (the input map is brought to the samples by sending each sample of
//! shape 2 to the sample of shape 1 nearest its image), then the extension to all vertices of
//! shape 2 by one more kernel density step: `P(y) = argmax_x sum_j K_Y(y, q2_j) K_X(q1_pi(j), x)`
//! over the samples j near y, with `sigma_ext = max(sigma_last, sqrt(area / samples))` (nearest
//! sample's match when no sample is within reach). The result is then a map, not a bijection.
//!
//! Disconnected meshes (several components, [`crate::geodesic::components`]) are rejected with
//! an input error: the kernels would be zero across components.

use crate::matching::assignment::{is_permutation, solve_sparse, SparseCost};
use crate::error::{FmError, Result};
use crate::geodesic::{farthest_point_sampling, EdgeGraph, HeatGeodesic};
use crate::shape::topology::components;
use crate::shape::mesh::{norm, sub, Mesh};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// Parameters (see the module documentation).
#[derive(Debug, Clone, Serialize)]
pub struct PmfParams {
    /// Initial kernel width, relative to sqrt(area).
    pub sigma: f64,
    /// sigma multiplier per iteration (< 1 shrinks).
    pub sigma_decay: f64,
    pub iters: usize,
    /// Kernel cut-off, in sigmas.
    pub truncate: f64,
    /// Cap on the neighbours kept per vertex.
    pub max_neighbours: usize,
    /// Candidate columns kept per row of S.
    pub candidates: usize,
    /// Run on this many farthest-point samples (None: automatic, see `full_max`).
    pub samples: Option<usize>,
    /// Largest n run on all vertices in automatic mode (n1 == n2 required).
    pub full_max: usize,
    /// Samples used in automatic mode when the full mode does not apply.
    pub auto_samples: usize,
}

impl Default for PmfParams {
    fn default() -> Self {
        PmfParams {
            sigma: 0.1,
            sigma_decay: 0.8,
            iters: 10,
            truncate: 3.0,
            max_neighbours: 256,
            candidates: 32,
            samples: None,
            full_max: 12000,
            auto_samples: 2000,
        }
    }
}

impl PmfParams {
    pub fn check(&self) -> Result<()> {
        if !(self.sigma > 0.0 && self.sigma.is_finite()) {
            return Err(FmError::usage(format!("sigma must be positive, got {}", self.sigma)));
        }
        if !(self.sigma_decay > 0.0 && self.sigma_decay <= 1.0) {
            return Err(FmError::usage(format!("sigma_decay must be in (0, 1], got {}", self.sigma_decay)));
        }
        if self.iters == 0 {
            return Err(FmError::usage("iters must be at least 1"));
        }
        if !(self.truncate > 0.0 && self.truncate.is_finite()) {
            return Err(FmError::usage(format!("truncate must be positive, got {}", self.truncate)));
        }
        if self.max_neighbours < 1 || self.candidates < 1 {
            return Err(FmError::usage("max_neighbours and candidates must be at least 1"));
        }
        if self.samples == Some(0) {
            return Err(FmError::usage("samples must be at least 1"));
        }
        Ok(())
    }
}

/// One PMF iteration, for the report.
#[derive(Debug, Clone, Serialize)]
pub struct IterReport {
    /// Relative sigma of this iteration.
    pub sigma: f64,
    /// Objective sum_y S[y, P(y)] of the new map.
    pub score: f64,
    /// Entries that changed from the previous map.
    pub changed: usize,
    /// Kept candidate entries of S (all rows).
    pub candidates: usize,
    /// Rows matched through a fallback edge (score 0): only possible in the first iteration.
    pub fallback_rows: usize,
    pub seconds: f64,
    /// Of which in the assignment solver.
    pub seconds_lap: f64,
}

/// What was run, for the JSON sidecar.
#[derive(Debug, Clone, Serialize)]
pub struct PmfReport {
    /// "full" (all vertices, output is a permutation) or "samples".
    pub mode: String,
    /// True when the output is a permutation.
    pub bijective: bool,
    pub n1: usize,
    pub n2: usize,
    /// Number of points PMF ran on (n in full mode).
    pub points: usize,
    pub sqrt_area1: f64,
    pub sqrt_area2: f64,
    /// Whether the input map was a bijection.
    pub input_bijective: bool,
    pub iterations: Vec<IterReport>,
    /// Relative sigma of the extension step (samples mode).
    pub sigma_extension: Option<f64>,
    /// Mean neighbours kept per point on each shape (after truncation and cap).
    pub mean_neighbours: [f64; 2],
    pub seconds_geodesic: f64,
    pub seconds_pmf: f64,
    pub seconds_extension: f64,
    pub params: PmfParams,
}

/// Truncated, sorted neighbour lists (CSR), distances as f32.
#[derive(Debug, Clone, Default)]
pub struct Neighbours {
    ptr: Vec<usize>,
    idx: Vec<u32>,
    dist: Vec<f32>,
}

impl Neighbours {
    fn from_rows(rows: Vec<Vec<(u32, f32)>>) -> Self {
        let mut nb = Neighbours { ptr: vec![0], ..Default::default() };
        for r in rows {
            for (i, d) in r {
                nb.idx.push(i);
                nb.dist.push(d);
            }
            nb.ptr.push(nb.idx.len());
        }
        nb
    }
    pub fn len(&self) -> usize {
        self.ptr.len() - 1
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn row(&self, i: usize) -> (&[u32], &[f32]) {
        let r = self.ptr[i]..self.ptr[i + 1];
        (&self.idx[r.clone()], &self.dist[r])
    }
    /// The transposed lists: row t holds the sources whose list contains t, sorted by distance.
    /// (Heat-method distances are not exactly symmetric; the column-side scores use the
    /// transposes so that both sides evaluate exactly the same S.)
    fn transpose(&self) -> Neighbours {
        let n = self.len();
        let mut ptr = vec![0usize; n + 1];
        for &t in &self.idx {
            ptr[t as usize + 1] += 1;
        }
        for i in 0..n {
            ptr[i + 1] += ptr[i];
        }
        let mut fill = ptr.clone();
        let mut idx = vec![0u32; self.idx.len()];
        let mut dist = vec![0f32; self.idx.len()];
        for s in 0..n {
            for p in self.ptr[s]..self.ptr[s + 1] {
                let t = self.idx[p] as usize;
                idx[fill[t]] = s as u32;
                dist[fill[t]] = self.dist[p];
                fill[t] += 1;
            }
        }
        for t in 0..n {
            let r = ptr[t]..ptr[t + 1];
            let mut e: Vec<(u32, f32)> = idx[r.clone()].iter().copied().zip(dist[r.clone()].iter().copied()).collect();
            e.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            for (k, (i, d)) in e.into_iter().enumerate() {
                idx[ptr[t] + k] = i;
                dist[ptr[t] + k] = d;
            }
        }
        Neighbours { ptr, idx, dist }
    }
    fn mean_len(&self) -> f64 {
        self.idx.len() as f64 / self.len().max(1) as f64
    }
    /// Kernel values exp(-d^2 / (2 s^2)) for d <= cut, and the used length of each row
    /// (rows are sorted, so the kernel support is a prefix).
    fn kernel(&self, s: f64, cut: f64) -> (Vec<f32>, Vec<usize>) {
        let mut k = vec![0f32; self.dist.len()];
        let mut end = vec![0usize; self.len()];
        let inv = 1.0 / (2.0 * s * s);
        for i in 0..self.len() {
            let mut e = self.ptr[i];
            for p in self.ptr[i]..self.ptr[i + 1] {
                let d = self.dist[p] as f64;
                if d > cut {
                    break;
                }
                k[p] = (-d * d * inv).exp() as f32;
                e = p + 1;
            }
            end[i] = e;
        }
        (k, end)
    }
}

/// Heat-method distances from `sources` in batches; `visit(k, column)` sees the distances from
/// `sources[k]` to every vertex.
fn for_each_distance_column(hg: &HeatGeodesic, sources: &[usize], mut visit: impl FnMut(usize, &[f64])) {
    let b = (hg.batch * 4).max(1);
    for (c, chunk) in sources.chunks(b).enumerate() {
        let d = hg.distances(chunk);
        for j in 0..chunk.len() {
            visit(c * b + j, d.col_as_slice(j));
        }
    }
}

/// Keep `(target, d)` for the targets with d <= rmax, sorted by distance, at most `cap`.
fn truncate_row(col: &[f64], targets: &[usize], rmax: f64, cap: usize) -> Vec<(u32, f32)> {
    let mut r: Vec<(u32, f32)> = targets
        .iter()
        .enumerate()
        .filter_map(|(t, &v)| {
            let d = col[v];
            (d <= rmax).then_some((t as u32, d as f32))
        })
        .collect();
    r.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    r.truncate(cap);
    r
}

/// One PMF space: neighbour lists over `points` (vertex ids) of one shape.
struct Space {
    /// Row i: the points j with their distance d(i -> j) (from source i), sorted.
    nb: Neighbours,
    /// The transpose: row j: the sources i whose row contains j, with d(i -> j).
    nbt: Neighbours,
    /// 3-D positions of the points (fallback matching).
    pos: Vec<[f64; 3]>,
    /// Absolute sigma = relative sigma * sqrt_area.
    sqrt_area: f64,
}

impl Space {
    fn new(nb: Neighbours, pos: Vec<[f64; 3]>, sqrt_area: f64) -> Self {
        let nbt = nb.transpose();
        Space { nb, nbt, pos, sqrt_area }
    }
}

/// Candidate rows of S for map `p` (N2 -> N1), plus optional must-have columns per row.
fn score_rows(
    x: &Space,
    y: &Space,
    p: &[usize],
    sigma_rel: f64,
    truncate: f64,
    candidates: usize,
    must: Option<&[usize]>,
) -> Vec<Vec<(usize, f64)>> {
    let (s1, s2) = (sigma_rel * x.sqrt_area, sigma_rel * y.sqrt_area);
    let (k1, end1) = x.nb.kernel(s1, truncate * s1);
    let (k2, end2) = y.nb.kernel(s2, truncate * s2);
    let n1 = x.nb.len();
    let n2 = y.nb.len();
    (0..n2)
        .into_par_iter()
        .map_init(
            || (vec![0f64; n1], vec![false; n1], Vec::<usize>::new()),
            |(acc, mark, touched), yi| {
                let (ny, _) = y.nb.row(yi);
                let start2 = y.nb.ptr[yi];
                for (q, &yp) in ny[..end2[yi] - start2].iter().enumerate() {
                    let w2 = k2[start2 + q] as f64;
                    let x0 = p[yp as usize];
                    let start1 = x.nb.ptr[x0];
                    let (nx, _) = x.nb.row(x0);
                    for (r, &xi) in nx[..end1[x0] - start1].iter().enumerate() {
                        let xi = xi as usize;
                        if !mark[xi] {
                            mark[xi] = true;
                            touched.push(xi);
                        }
                        acc[xi] += w2 * k1[start1 + r] as f64;
                    }
                }
                // Top `candidates` columns (ties to the lower index), then the must-have column.
                let by_score = |a: &usize, b: &usize| acc[*b].total_cmp(&acc[*a]).then(a.cmp(b));
                let k = candidates.min(touched.len());
                if touched.len() > k && k > 0 {
                    touched.select_nth_unstable_by(k - 1, by_score);
                }
                touched[..k].sort_unstable_by(by_score);
                let mut row: Vec<(usize, f64)> = touched[..k].iter().map(|&j| (j, acc[j])).collect();
                if let Some(m) = must {
                    let j = m[yi];
                    if !row.iter().any(|&(c, _)| c == j) {
                        row.push((j, acc[j]));
                    }
                }
                for &t in touched.iter() {
                    acc[t] = 0.0;
                    mark[t] = false;
                }
                touched.clear();
                row
            },
        )
        .collect()
}

/// Column-side candidates: for every column x of S, its `candidates` best rows, from
/// `S[y, x] = sum_{x' in N(x)} K_X(x, x') sum_{y' : P(y') = x'} K_Y(y', y)` (the same S as
/// [`score_rows`], accumulated from the other side). Returned as (row y, column x, score).
fn score_cols(x: &Space, y: &Space, p: &[usize], sigma_rel: f64, truncate: f64, candidates: usize) -> Vec<Vec<(usize, f64)>> {
    let (s1, s2) = (sigma_rel * x.sqrt_area, sigma_rel * y.sqrt_area);
    // Same entries as score_rows: S[y, x] = sum over y' in nb(y), x in nb(P(y')), i.e. over
    // x' with x in nb(x') (= nbt(x)) and y with y' in nb(y) (= nbt(y')).
    let (k1, end1) = x.nbt.kernel(s1, truncate * s1);
    let (k2, end2) = y.nbt.kernel(s2, truncate * s2);
    let (n1, n2) = (x.nb.len(), y.nb.len());
    // Inverse of the map, CSR: rows y' with P(y') = x'.
    let mut inv_ptr = vec![0usize; n1 + 1];
    for &v in p {
        inv_ptr[v + 1] += 1;
    }
    for i in 0..n1 {
        inv_ptr[i + 1] += inv_ptr[i];
    }
    let mut fill = inv_ptr.clone();
    let mut inv = vec![0usize; p.len()];
    for (yv, &v) in p.iter().enumerate() {
        inv[fill[v]] = yv;
        fill[v] += 1;
    }
    (0..n1)
        .into_par_iter()
        .map_init(
            || (vec![0f64; n2], vec![false; n2], Vec::<usize>::new()),
            |(acc, mark, touched), xi| {
                let (nx, _) = x.nbt.row(xi);
                let st1 = x.nbt.ptr[xi];
                for (r, &xp) in nx[..end1[xi] - st1].iter().enumerate() {
                    let w1 = k1[st1 + r] as f64;
                    let xp = xp as usize;
                    for &yp in &inv[inv_ptr[xp]..inv_ptr[xp + 1]] {
                        let (ny, _) = y.nbt.row(yp);
                        let st2 = y.nbt.ptr[yp];
                        for (q, &yv) in ny[..end2[yp] - st2].iter().enumerate() {
                            let yv = yv as usize;
                            if !mark[yv] {
                                mark[yv] = true;
                                touched.push(yv);
                            }
                            acc[yv] += w1 * k2[st2 + q] as f64;
                        }
                    }
                }
                let by_score = |a: &usize, b: &usize| acc[*b].total_cmp(&acc[*a]).then(a.cmp(b));
                let k = candidates.min(touched.len());
                if touched.len() > k && k > 0 {
                    touched.select_nth_unstable_by(k - 1, by_score);
                }
                let col: Vec<(usize, f64)> = touched[..k].iter().map(|&j| (j, acc[j])).collect();
                for &t in touched.iter() {
                    acc[t] = 0.0;
                    mark[t] = false;
                }
                touched.clear();
                col
            },
        )
        .collect()
}

/// Union of row-side and column-side candidates, one entry per (row, column).
fn merge_candidates(mut rows: Vec<Vec<(usize, f64)>>, cols: Vec<Vec<(usize, f64)>>) -> Vec<Vec<(usize, f64)>> {
    for (xi, col) in cols.into_iter().enumerate() {
        for (yv, s) in col {
            rows[yv].push((xi, s));
        }
    }
    rows.par_iter_mut().for_each(|r| {
        r.sort_by(|a, b| a.0.cmp(&b.0).then(b.1.total_cmp(&a.1)));
        r.dedup_by_key(|e| e.0);
    });
    rows
}

/// A feasible perfect matching inside (candidates + extra edges): greedy by score, then each
/// left-over row to the Euclidean-nearest left-over column from its current image `p[y]`.
fn fallback_matching(rows: &[Vec<(usize, f64)>], p: &[usize], x: &Space) -> Vec<usize> {
    let n = rows.len();
    let mut edges: Vec<(f64, usize, usize)> =
        rows.iter().enumerate().flat_map(|(i, r)| r.iter().map(move |&(j, s)| (s, i, j))).collect();
    edges.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut row_to = vec![usize::MAX; n];
    let mut col_used = vec![false; n];
    for &(_, i, j) in &edges {
        if row_to[i] == usize::MAX && !col_used[j] {
            row_to[i] = j;
            col_used[j] = true;
        }
    }
    let mut free_cols: Vec<usize> = (0..n).filter(|&j| !col_used[j]).collect();
    for i in 0..n {
        if row_to[i] != usize::MAX {
            continue;
        }
        let target = x.pos[p[i]];
        let (k, _) = free_cols
            .iter()
            .enumerate()
            .map(|(k, &j)| (k, norm(sub(x.pos[j], target))))
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
            .expect("as many free columns as free rows");
        row_to[i] = free_cols.swap_remove(k);
    }
    row_to
}

/// PMF iterations on two spaces of equal size, from map `p` (N2 -> N1).
fn pmf_iterations(x: &Space, y: &Space, mut p: Vec<usize>, params: &PmfParams) -> Result<(Vec<usize>, Vec<IterReport>)> {
    let n = y.nb.len();
    debug_assert_eq!(x.nb.len(), n);
    let mut reports = Vec::with_capacity(params.iters);
    for it in 0..params.iters {
        let t0 = Instant::now();
        let sigma = params.sigma * params.sigma_decay.powi(it as i32);
        let bij = is_permutation(&p);
        let rows = score_rows(x, y, &p, sigma, params.truncate, params.candidates, bij.then_some(&p[..]));
        let cols = score_cols(x, y, &p, sigma, params.truncate, params.candidates);
        let mut rows = merge_candidates(rows, cols);
        let mut fallback: Option<Vec<usize>> = None;
        if !bij {
            let fb = fallback_matching(&rows, &p, x);
            for (i, &j) in fb.iter().enumerate() {
                if !rows[i].iter().any(|&(c, _)| c == j) {
                    rows[i].push((j, 0.0));
                }
            }
            fallback = Some(fb);
        }
        let cost = SparseCost::from_rows(n, &rows);
        let nnz = cost.nnz();
        let tl = Instant::now();
        let a = solve_sparse(&cost.negated_rowmax()).map_err(|e| e.context("PMF assignment"))?;
        let seconds_lap = tl.elapsed().as_secs_f64();
        let mut score = 0.0;
        let mut fallback_rows = 0;
        for (i, &j) in a.iter().enumerate() {
            let s = rows[i].iter().filter(|&&(c, _)| c == j).map(|&(_, s)| s).fold(f64::NEG_INFINITY, f64::max);
            score += s;
            if s == 0.0 && fallback.as_ref().is_some_and(|f| f[i] == j) {
                fallback_rows += 1;
            }
        }
        let changed = a.iter().zip(&p).filter(|(a, b)| a != b).count();
        p = a;
        reports.push(IterReport { sigma, score, changed, candidates: nnz, fallback_rows, seconds: t0.elapsed().as_secs_f64(), seconds_lap });
    }
    Ok((p, reports))
}

fn check_connected(mesh: &Mesh, which: &str) -> Result<()> {
    let (_, k) = components(mesh);
    if k > 1 {
        return Err(FmError::input(format!(
            "{which} has {k} connected components (PMF needs connected meshes: kernels are zero across components; \
             isolated vertices count as components)"
        )));
    }
    Ok(())
}

/// Run PMF: `mesh1`, `mesh2`, initial map `p21` (for each vertex of mesh 2, a vertex of mesh 1).
/// Returns the new map (a permutation in full mode) and the report.
pub fn pmf(mesh1: &Mesh, mesh2: &Mesh, p21: &[usize], params: &PmfParams) -> Result<(Vec<usize>, PmfReport)> {
    params.check()?;
    mesh1.validate().map_err(|e| e.context("mesh 1"))?;
    mesh2.validate().map_err(|e| e.context("mesh 2"))?;
    let (n1, n2) = (mesh1.n_vertices(), mesh2.n_vertices());
    if p21.len() != n2 || p21.iter().any(|&v| v >= n1) {
        return Err(FmError::input("map does not fit the meshes (length n2, values < n1 needed)"));
    }
    check_connected(mesh1, "mesh 1")?;
    check_connected(mesh2, "mesh 2")?;
    let sa1 = mesh1.total_area().sqrt();
    let sa2 = mesh2.total_area().sqrt();
    let full = match params.samples {
        None => n1 == n2 && n1 <= params.full_max,
        Some(s) => n1 == n2 && s >= n1,
    };
    let t0 = Instant::now();
    let hg1 = HeatGeodesic::new(mesh1).map_err(|e| e.context("mesh 1"))?;
    let hg2 = HeatGeodesic::new(mesh2).map_err(|e| e.context("mesh 2"))?;
    let rmax = |sa: f64| params.truncate * params.sigma * sa;

    let mut report = PmfReport {
        mode: if full { "full" } else { "samples" }.into(),
        bijective: full,
        n1,
        n2,
        points: 0,
        sqrt_area1: sa1,
        sqrt_area2: sa2,
        input_bijective: n1 == n2 && is_permutation(p21),
        iterations: vec![],
        sigma_extension: None,
        mean_neighbours: [0.0; 2],
        seconds_geodesic: 0.0,
        seconds_pmf: 0.0,
        seconds_extension: 0.0,
        params: params.clone(),
    };

    if full {
        let all: Vec<usize> = (0..n1).collect();
        let build = |hg: &HeatGeodesic, mesh: &Mesh, sa: f64| {
            let mut rows = vec![Vec::new(); mesh.n_vertices()];
            for_each_distance_column(hg, &all, |k, col| rows[k] = truncate_row(col, &all, rmax(sa), params.max_neighbours));
            Space::new(Neighbours::from_rows(rows), mesh.vertices.clone(), sa)
        };
        let x = build(&hg1, mesh1, sa1);
        let y = build(&hg2, mesh2, sa2);
        drop((hg1, hg2));
        report.mean_neighbours = [x.nb.mean_len(), y.nb.mean_len()];
        report.seconds_geodesic = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let (p, its) = pmf_iterations(&x, &y, p21.to_vec(), params)?;
        report.seconds_pmf = t1.elapsed().as_secs_f64();
        report.points = n1;
        report.iterations = its;
        return Ok((p, report));
    }

    // Samples mode.
    let s = params.samples.unwrap_or(params.auto_samples).min(n1).min(n2);
    report.points = s;
    let g1 = EdgeGraph::new(mesh1);
    let g2 = EdgeGraph::new(mesh2);
    let (q1, near1) = farthest_point_sampling(&g1, s, 0);
    let (q2, near2) = farthest_point_sampling(&g2, s, 0);
    let sigma_last = params.sigma * params.sigma_decay.powi(params.iters as i32 - 1);
    let sigma_ext = sigma_last.max(1.0 / (s as f64).sqrt());
    report.sigma_extension = Some(sigma_ext);
    let all1: Vec<usize> = (0..n1).collect();
    // Shape 1: sample-level lists and, per sample, the vertices within the extension radius.
    let mut rows1 = vec![Vec::new(); s];
    let mut ext1 = vec![Vec::new(); s];
    let r_ext1 = params.truncate * sigma_ext * sa1;
    for_each_distance_column(&hg1, &q1, |k, col| {
        rows1[k] = truncate_row(col, &q1, rmax(sa1), params.max_neighbours);
        ext1[k] = truncate_row(col, &all1, r_ext1, usize::MAX);
    });
    // Shape 2: sample-level lists and, per vertex, the samples within the extension radius.
    let mut rows2 = vec![Vec::new(); s];
    let mut ext2: Vec<Vec<(u32, f32)>> = vec![Vec::new(); n2];
    let r_ext2 = params.truncate * sigma_ext * sa2;
    for_each_distance_column(&hg2, &q2, |k, col| {
        rows2[k] = truncate_row(col, &q2, rmax(sa2), params.max_neighbours);
        for (v, &d) in col.iter().enumerate() {
            if d <= r_ext2 {
                ext2[v].push((k as u32, d as f32));
            }
        }
    });
    drop((hg1, hg2));
    let x = Space::new(Neighbours::from_rows(rows1), q1.iter().map(|&v| mesh1.vertices[v]).collect(), sa1);
    let y = Space::new(Neighbours::from_rows(rows2), q2.iter().map(|&v| mesh2.vertices[v]).collect(), sa2);
    report.mean_neighbours = [x.nb.mean_len(), y.nb.mean_len()];
    report.seconds_geodesic = t0.elapsed().as_secs_f64();

    let t1 = Instant::now();
    // The input map on the samples: sample j of shape 2 -> the sample of shape 1 nearest P(q2_j).
    let p_s: Vec<usize> = q2.iter().map(|&v| near1[p21[v]]).collect();
    let (pi, its) = pmf_iterations(&x, &y, p_s, params)?;
    report.iterations = its;
    report.seconds_pmf = t1.elapsed().as_secs_f64();

    // Extension: one kernel density step from the sample correspondences to all vertices of 2.
    let t2 = Instant::now();
    let (s1, s2) = (sigma_ext * sa1, sigma_ext * sa2);
    let ext1 = Neighbours::from_rows(ext1);
    let (k1, _) = ext1.kernel(s1, f64::INFINITY);
    let out: Vec<usize> = (0..n2)
        .into_par_iter()
        .map_init(
            || (vec![0f64; n1], Vec::<usize>::new()),
            |(acc, touched), v| {
                for &(j, d) in &ext2[v] {
                    let d = d as f64;
                    let w2 = (-d * d / (2.0 * s2 * s2)).exp();
                    let i = pi[j as usize];
                    let (nx, _) = ext1.row(i);
                    let st = ext1.ptr[i];
                    for (r, &xv) in nx.iter().enumerate() {
                        let xv = xv as usize;
                        if acc[xv] == 0.0 {
                            touched.push(xv);
                        }
                        acc[xv] += w2 * k1[st + r] as f64;
                    }
                }
                let best = touched.iter().copied().max_by(|a, b| acc[*a].total_cmp(&acc[*b]).then(b.cmp(a)));
                let r = match best {
                    Some(b) if acc[b] > 0.0 => b,
                    _ => q1[pi[near2[v]]],
                };
                for &t in touched.iter() {
                    acc[t] = 0.0;
                }
                touched.clear();
                r
            },
        )
        .collect();
    report.seconds_extension = t2.elapsed().as_secs_f64();
    report.bijective = n1 == n2 && is_permutation(&out);
    Ok((out, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::primitives::icosphere;

    /// Mean geodesic error (on mesh 1) of a map against the identity.
    fn mean_err(hg: &HeatGeodesic, p: &[usize]) -> f64 {
        let d = hg.distances(p);
        (0..p.len()).map(|i| d[(i, i)]).sum::<f64>() / p.len() as f64
    }

    /// A noisy map on a sphere: identity, with a fraction of entries sent to random vertices.
    fn noisy(n: usize, frac: f64, seed: u64) -> Vec<usize> {
        let mut s = seed;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        (0..n).map(|i| if (next() % 1000) as f64 / 1000.0 < frac { (next() % n as u64) as usize } else { i }).collect()
    }

    #[test]
    fn full_mode_repairs_outliers_into_a_permutation() {
        let m = icosphere(3); // 642 vertices
        let n = m.n_vertices();
        let p0 = noisy(n, 0.3, 12345);
        assert!(!is_permutation(&p0));
        let params = PmfParams { sigma: 0.08, iters: 6, ..Default::default() };
        let (p, rep) = pmf(&m, &m, &p0, &params).unwrap();
        assert_eq!(rep.mode, "full");
        assert!(is_permutation(&p) && rep.bijective);
        let hg = HeatGeodesic::new(&m).unwrap();
        let (e0, e1) = (mean_err(&hg, &p0), mean_err(&hg, &p));
        assert!(e1 < 0.2 * e0, "error {e0} -> {e1}");
    }

    #[test]
    fn samples_mode_and_unequal_sizes() {
        let m1 = icosphere(3);
        let m2 = icosphere(2); // 162 vertices, same sphere
        let (n1, n2) = (m1.n_vertices(), m2.n_vertices());
        // Ground truth: icosphere(2)'s vertices are the first 162 of icosphere(3).
        for i in 0..n2 {
            assert!(norm(sub(m1.vertices[i], m2.vertices[i])) < 1e-12);
        }
        let p0: Vec<usize> = noisy(n2, 0.3, 777).into_iter().map(|v| v % n1).collect();
        let params = PmfParams { sigma: 0.08, iters: 6, ..Default::default() };
        let (p, rep) = pmf(&m1, &m2, &p0, &params).unwrap();
        assert_eq!(rep.mode, "samples");
        assert_eq!(p.len(), n2);
        let hg = HeatGeodesic::new(&m1).unwrap();
        let d = hg.distances(&(0..n2).collect::<Vec<_>>());
        let err = |p: &[usize]| (0..n2).map(|i| d[(p[i], i)]).sum::<f64>() / n2 as f64;
        assert!(err(&p) < 0.3 * err(&p0), "{} -> {}", err(&p0), err(&p));
    }

    #[test]
    fn bad_inputs() {
        let two = crate::shape::primitives::two_spheres(1);
        let p: Vec<usize> = (0..two.n_vertices()).collect();
        let e = pmf(&two, &two, &p, &PmfParams::default()).unwrap_err();
        assert!(e.msg.contains("connected components"), "{}", e.msg);
    }
}
