//! Linear assignment (min-cost perfect bipartite matching), dense and sparse.
//!
//! Both solvers are the shortest augmenting path method (Jonker and Volgenant 1987, in the form
//! described by Crouse 2016, "On implementing 2D rectangular assignment algorithms", IEEE TAES,
//! algorithm 4 there), written here from the paper's description:
//!
//! * Duals `u` (rows) and `v` (columns) are kept feasible, `c_ij - u_i - v_j >= 0` on every
//!   allowed edge, and tight (`= 0`) on every matched edge.
//! * Each free row `r` is matched by a Dijkstra search over reduced costs from `r`: a column is
//!   reached at path length `d_j = min(d_j, d_i + c_ij - u_i - v_j)`; the search stops at the first
//!   free column (the sink). Then the duals are updated (`u_r += d_sink`,
//!   `u_i += d_sink - d_{col(i)}` for the other rows on the tree, `v_j -= d_sink - d_j` for the
//!   scanned columns), which keeps them feasible and makes the path tight, and the alternating
//!   path is flipped. Ties in `d` prefer a free column (ends the search earlier).
//! * Start: column reduction for the dense solver (`v_j = min_i c_ij`, each column's argmin row is
//!   matched when still free), row reduction for the sparse one (`u_i = min_j c_ij`, the argmin
//!   column is matched when still free). Both give feasible, tight starts.
//!
//! The dense solver scans all unscanned columns at every step (O(n) per step, O(n^3) worst case);
//! the sparse one runs Dijkstra with a binary heap over a CSR candidate list, touching only the
//! columns it reaches. Costs may be `+inf` (forbidden edge); NaN and `-inf` are rejected. When no
//! perfect matching exists among the allowed edges, both return a Numeric error.
//!
//! Maximisation (e.g. kernel scores in PMF): minimise `max_j s_ij - s_ij` (row-wise shift; the
//! optimum is unchanged since every row is matched exactly once), see [`SparseCost::negated_rowmax`].

use crate::error::{FmError, Result};
use faer::MatRef;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

const NONE: usize = usize::MAX;

/// Minimum-cost perfect matching of a square dense cost matrix. Returns `assign[row] = col`.
///
/// Memory: no copy when `cost` is column- or row-major contiguous (the column-major case solves
/// the transposed problem, whose rows are the columns of `cost`, and inverts the answer).
pub fn solve_dense(cost: MatRef<'_, f64>) -> Result<Vec<usize>> {
    let (nr, nc) = (cost.nrows(), cost.ncols());
    if nr != nc {
        return Err(FmError::input(format!("assignment: cost matrix must be square, got {nr} x {nc}")));
    }
    if nr == 0 {
        return Ok(Vec::new());
    }
    for j in 0..nc {
        for i in 0..nr {
            let c = cost[(i, j)];
            if c.is_nan() || c == f64::NEG_INFINITY {
                return Err(FmError::input(format!("assignment: cost ({i}, {j}) is {c} (NaN and -inf are not allowed)")));
            }
        }
    }
    if let Some(cm) = cost.try_as_col_major() {
        // Rows of the transposed problem = contiguous columns of `cost`.
        let t_assign = dense_sap(nc, nr, |i| cm.col(i).try_as_col_major().unwrap().as_slice())?;
        // t_assign[col] = row  ->  invert.
        let mut a = vec![NONE; nr];
        for (j, &i) in t_assign.iter().enumerate() {
            a[i] = j;
        }
        return Ok(a);
    }
    if let Some(rm) = cost.transpose().try_as_col_major() {
        return dense_sap(nr, nc, |i| rm.col(i).try_as_col_major().unwrap().as_slice());
    }
    let buf: Vec<f64> = (0..nr).flat_map(|i| (0..nc).map(move |j| cost[(i, j)])).collect();
    dense_sap(nr, nc, |i| &buf[i * nc..(i + 1) * nc])
}

/// Total cost of an assignment `assign[row] = col` on a dense matrix.
pub fn dense_total(cost: MatRef<'_, f64>, assign: &[usize]) -> f64 {
    assign.iter().enumerate().map(|(i, &j)| cost[(i, j)]).sum()
}

/// Dense shortest augmenting path, `nr <= nc` rows each matched to a distinct column.
/// `row(i)` is the cost row `i` (length `nc`).
fn dense_sap<'a, F: Fn(usize) -> &'a [f64]>(nr: usize, nc: usize, row: F) -> Result<Vec<usize>> {
    debug_assert!(nr <= nc);
    let mut u = vec![0.0f64; nr];
    let mut v = vec![0.0f64; nc];
    let mut col4row = vec![NONE; nr];
    let mut row4col = vec![NONE; nc];

    // Column reduction (square case only: with nr < nc it would not keep v <= 0 needed for the
    // rectangular optimality conditions; we only call it square here but keep the guard).
    if nr == nc {
        let mut vmin = vec![f64::INFINITY; nc];
        let mut arg = vec![NONE; nc];
        for i in 0..nr {
            let r = row(i);
            for j in 0..nc {
                if r[j] < vmin[j] {
                    vmin[j] = r[j];
                    arg[j] = i;
                }
            }
        }
        for j in 0..nc {
            if vmin[j].is_finite() {
                v[j] = vmin[j];
                let i = arg[j];
                if col4row[i] == NONE {
                    col4row[i] = j;
                    row4col[j] = i;
                }
            } else {
                return Err(FmError::numeric(format!("assignment: column {j} has no finite cost (no perfect matching)")));
            }
        }
    }

    let mut spc = vec![f64::INFINITY; nc]; // shortest path cost to each column
    let mut path = vec![NONE; nc]; // predecessor row of each column
    let mut remaining: Vec<usize> = Vec::with_capacity(nc);
    let mut sr: Vec<usize> = Vec::with_capacity(nr); // rows in the tree
    let mut sc_list: Vec<usize> = Vec::with_capacity(nc); // scanned columns
    let mut scanned = vec![false; nc];

    for cur in 0..nr {
        if col4row[cur] != NONE {
            continue;
        }
        spc.iter_mut().for_each(|x| *x = f64::INFINITY);
        remaining.clear();
        remaining.extend((0..nc).rev());
        sr.clear();
        for &j in &sc_list {
            scanned[j] = false;
        }
        sc_list.clear();

        let mut min_val = 0.0f64;
        let mut i = cur;
        let sink;
        loop {
            sr.push(i);
            let r = row(i);
            let ui = u[i];
            let mut lowest = f64::INFINITY;
            let mut index = NONE;
            for (k, &j) in remaining.iter().enumerate() {
                let red = min_val + r[j] - ui - v[j];
                if red < spc[j] {
                    path[j] = i;
                    spc[j] = red;
                }
                let s = spc[j];
                // Prefer free columns on ties: they end the search.
                if s < lowest || (s == lowest && index != NONE && row4col[j] == NONE && row4col[remaining[index]] != NONE) {
                    lowest = s;
                    index = k;
                }
            }
            if !lowest.is_finite() {
                return Err(FmError::numeric(format!(
                    "assignment: no perfect matching (row {cur} cannot be matched with finite cost)"
                )));
            }
            min_val = lowest;
            let j = remaining.swap_remove(index);
            scanned[j] = true;
            sc_list.push(j);
            if row4col[j] == NONE {
                sink = j;
                break;
            }
            i = row4col[j];
        }

        let tree = Tree { rows: &sr, cols: &sc_list, dist: &spc, path: &path };
        update_duals_and_augment(cur, sink, min_val, &tree, &mut u, &mut v, &mut col4row, &mut row4col);
    }
    Ok(col4row)
}

/// The shortest-path tree of one augmentation: rows reached (`rows[0]` is the free row),
/// scanned columns, the path cost to each column and its predecessor row.
struct Tree<'a> {
    rows: &'a [usize],
    cols: &'a [usize],
    dist: &'a [f64],
    path: &'a [usize],
}

/// After a shortest augmenting path from the free row `cur` to the free column `sink` of
/// length `min_val`: the dual update (Crouse 2016, alg. 4) and the flip of the alternating path.
/// Shared by the dense and the sparse solver.
#[allow(clippy::too_many_arguments)]
fn update_duals_and_augment(
    cur: usize,
    sink: usize,
    min_val: f64,
    t: &Tree<'_>,
    u: &mut [f64],
    v: &mut [f64],
    col4row: &mut [usize],
    row4col: &mut [usize],
) {
    u[cur] += min_val;
    for &i in t.rows.iter().skip(1) {
        u[i] += min_val - t.dist[col4row[i]];
    }
    for &j in t.cols {
        v[j] -= min_val - t.dist[j];
    }
    let mut j = sink;
    loop {
        let i = t.path[j];
        row4col[j] = i;
        let prev = col4row[i];
        col4row[i] = j;
        if i == cur {
            break;
        }
        j = prev;
    }
}

/// A sparse cost matrix in CSR form: row `i` allows columns `col_idx[row_ptr[i]..row_ptr[i+1]]`
/// with costs `cost[...]`. Missing entries are forbidden edges. Duplicate columns in a row are
/// allowed (the cheaper one counts).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SparseCost {
    pub n_rows: usize,
    pub n_cols: usize,
    pub row_ptr: Vec<usize>,
    pub col_idx: Vec<usize>,
    pub cost: Vec<f64>,
}

impl SparseCost {
    /// Build from per-row lists of (column, cost).
    pub fn from_rows(n_cols: usize, rows: &[Vec<(usize, f64)>]) -> Self {
        let mut row_ptr = Vec::with_capacity(rows.len() + 1);
        row_ptr.push(0);
        let nnz = rows.iter().map(|r| r.len()).sum();
        let mut col_idx = Vec::with_capacity(nnz);
        let mut cost = Vec::with_capacity(nnz);
        for r in rows {
            for &(j, c) in r {
                col_idx.push(j);
                cost.push(c);
            }
            row_ptr.push(col_idx.len());
        }
        SparseCost { n_rows: rows.len(), n_cols, row_ptr, col_idx, cost }
    }

    /// All finite entries of a dense matrix (`+inf` entries are left out).
    pub fn from_dense(c: MatRef<'_, f64>) -> Self {
        let rows: Vec<Vec<(usize, f64)>> = (0..c.nrows())
            .map(|i| (0..c.ncols()).filter(|&j| c[(i, j)].is_finite()).map(|j| (j, c[(i, j)])).collect())
            .collect();
        SparseCost::from_rows(c.ncols(), &rows)
    }

    pub fn nnz(&self) -> usize {
        self.col_idx.len()
    }

    /// For a matrix of scores to MAXIMISE, the equivalent min-cost problem `max_j s_ij - s_ij`
    /// (non-negative, same optimal assignments).
    pub fn negated_rowmax(&self) -> SparseCost {
        let mut out = self.clone();
        for i in 0..self.n_rows {
            let r = self.row_ptr[i]..self.row_ptr[i + 1];
            let m = self.cost[r.clone()].iter().copied().fold(f64::NEG_INFINITY, f64::max);
            for p in r {
                out.cost[p] = m - self.cost[p];
            }
        }
        out
    }

    /// Total cost of an assignment (the cheapest entry when a column is listed twice); `None`
    /// when an assigned edge is not in the matrix.
    pub fn total(&self, assign: &[usize]) -> Option<f64> {
        let mut t = 0.0;
        for (i, &j) in assign.iter().enumerate() {
            let r = self.row_ptr[i]..self.row_ptr[i + 1];
            let c = r.filter(|&p| self.col_idx[p] == j).map(|p| self.cost[p]).fold(f64::INFINITY, f64::min);
            if !c.is_finite() {
                return None;
            }
            t += c;
        }
        Some(t)
    }

    fn check(&self) -> Result<()> {
        if self.row_ptr.len() != self.n_rows + 1
            || self.row_ptr[0] != 0
            || *self.row_ptr.last().unwrap() != self.col_idx.len()
            || self.col_idx.len() != self.cost.len()
            || self.row_ptr.windows(2).any(|w| w[0] > w[1])
        {
            return Err(FmError::input("assignment: malformed CSR cost matrix"));
        }
        if let Some(p) = self.col_idx.iter().position(|&j| j >= self.n_cols) {
            return Err(FmError::input(format!("assignment: column index {} out of range ({} columns)", self.col_idx[p], self.n_cols)));
        }
        if let Some(p) = self.cost.iter().position(|c| c.is_nan() || *c == f64::NEG_INFINITY) {
            return Err(FmError::input(format!("assignment: cost entry {p} is {} (NaN and -inf are not allowed)", self.cost[p])));
        }
        Ok(())
    }
}

/// Heap entry: smallest distance first, then free columns first, then lowest column index
/// (deterministic).
#[derive(Clone, Copy, PartialEq)]
struct HeapItem {
    d: f64,
    assigned: bool,
    j: usize,
}
impl Eq for HeapItem {}
impl Ord for HeapItem {
    fn cmp(&self, o: &Self) -> Ordering {
        // BinaryHeap is a max-heap: reverse everything.
        o.d.total_cmp(&self.d).then(o.assigned.cmp(&self.assigned)).then(o.j.cmp(&self.j))
    }
}
impl PartialOrd for HeapItem {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// Minimum-cost perfect matching on a sparse square cost matrix. Returns `assign[row] = col`.
/// Errors (Numeric) when the allowed edges contain no perfect matching.
pub fn solve_sparse(c: &SparseCost) -> Result<Vec<usize>> {
    c.check()?;
    let (nr, nc) = (c.n_rows, c.n_cols);
    if nr != nc {
        return Err(FmError::input(format!("assignment: cost matrix must be square, got {nr} x {nc}")));
    }
    let mut u = vec![0.0f64; nr];
    let mut v = vec![0.0f64; nc];
    let mut col4row = vec![NONE; nr];
    let mut row4col = vec![NONE; nc];

    // Row reduction: u_i = min_j c_ij (v = 0), then match each row to its argmin column if free.
    for i in 0..nr {
        let (mut best, mut arg) = (f64::INFINITY, NONE);
        for p in c.row_ptr[i]..c.row_ptr[i + 1] {
            if c.cost[p] < best {
                best = c.cost[p];
                arg = c.col_idx[p];
            }
        }
        if arg == NONE {
            return Err(FmError::numeric(format!("assignment: row {i} has no finite cost (no perfect matching)")));
        }
        u[i] = best;
        if row4col[arg] == NONE {
            row4col[arg] = i;
            col4row[i] = arg;
        }
    }

    let mut dist = vec![f64::INFINITY; nc];
    let mut path = vec![NONE; nc];
    let mut scanned = vec![false; nc];
    let mut touched: Vec<usize> = Vec::new();
    let mut sc_list: Vec<usize> = Vec::new();
    let mut sr: Vec<usize> = Vec::new();
    let mut heap: BinaryHeap<HeapItem> = BinaryHeap::new();

    for cur in 0..nr {
        if col4row[cur] != NONE {
            continue;
        }
        for &j in &touched {
            dist[j] = f64::INFINITY;
            scanned[j] = false;
        }
        touched.clear();
        sc_list.clear();
        sr.clear();
        heap.clear();

        let mut min_val = 0.0f64;
        let mut i = cur;
        let sink;
        loop {
            sr.push(i);
            let ui = u[i];
            for p in c.row_ptr[i]..c.row_ptr[i + 1] {
                let j = c.col_idx[p];
                if scanned[j] {
                    continue;
                }
                let red = min_val + c.cost[p] - ui - v[j];
                if red < dist[j] {
                    if dist[j] == f64::INFINITY {
                        touched.push(j);
                    }
                    dist[j] = red;
                    path[j] = i;
                    heap.push(HeapItem { d: red, assigned: row4col[j] != NONE, j });
                }
            }
            // Pop the closest unscanned column (lazy deletion of stale entries).
            let j = loop {
                match heap.pop() {
                    None => {
                        return Err(FmError::numeric(format!(
                            "assignment: no perfect matching among the allowed entries (row {cur} cannot be matched)"
                        )))
                    }
                    Some(h) if scanned[h.j] || h.d > dist[h.j] => continue,
                    Some(h) => break h.j,
                }
            };
            min_val = dist[j];
            scanned[j] = true;
            sc_list.push(j);
            if row4col[j] == NONE {
                sink = j;
                break;
            }
            i = row4col[j];
        }

        let tree = Tree { rows: &sr, cols: &sc_list, dist: &dist, path: &path };
        update_duals_and_augment(cur, sink, min_val, &tree, &mut u, &mut v, &mut col4row, &mut row4col);
    }
    Ok(col4row)
}

/// True when `p` is a permutation of `0..p.len()`.
pub fn is_permutation(p: &[usize]) -> bool {
    let mut seen = vec![false; p.len()];
    for &j in p {
        if j >= p.len() || seen[j] {
            return false;
        }
        seen[j] = true;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    /// Small deterministic generator (xorshift64*), no dependency.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545F4914F6CDD1D)
        }
        fn unif(&mut self) -> f64 {
            (self.next() >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// Minimum total over all permutations (Heap's algorithm), `+inf` if none is finite.
    fn brute(c: &Mat<f64>) -> f64 {
        let n = c.nrows();
        let mut p: Vec<usize> = (0..n).collect();
        let total = |p: &[usize]| p.iter().enumerate().map(|(i, &j)| c[(i, j)]).sum::<f64>();
        let mut best = total(&p);
        let mut cnt = vec![0usize; n];
        let mut k = 0;
        while k < n {
            if cnt[k] < k {
                if k % 2 == 0 { p.swap(0, k) } else { p.swap(cnt[k], k) }
                best = best.min(total(&p));
                cnt[k] += 1;
                k = 0;
            } else {
                cnt[k] = 0;
                k += 1;
            }
        }
        best
    }

    fn random_cost(rng: &mut Rng, n: usize, kind: usize) -> Mat<f64> {
        match kind {
            // uniform reals
            0 => Mat::from_fn(n, n, |_, _| rng.unif()),
            // small integers: many ties
            1 => Mat::from_fn(n, n, |_, _| (rng.next() % 4) as f64),
            // geometric: squared distances between random points (like PMF / p2p)
            _ => {
                let a: Vec<[f64; 2]> = (0..n).map(|_| [rng.unif(), rng.unif()]).collect();
                let b: Vec<[f64; 2]> = (0..n).map(|_| [rng.unif(), rng.unif()]).collect();
                Mat::from_fn(n, n, |i, j| (a[i][0] - b[j][0]).powi(2) + (a[i][1] - b[j][1]).powi(2))
            }
        }
    }

    #[test]
    fn dense_matches_exhaustive_search() {
        let mut rng = Rng(0x9E3779B97F4A7C15);
        for trial in 0..300 {
            let n = 1 + trial % 8;
            let c = random_cost(&mut rng, n, trial % 3);
            let a = solve_dense(c.as_ref()).unwrap();
            assert!(is_permutation(&a));
            let got = dense_total(c.as_ref(), &a);
            let want = brute(&c);
            assert!((got - want).abs() <= 1e-12 * (1.0 + want.abs()), "trial {trial} n {n}: {got} vs {want}");
            // Same answer on a row-major copy and on a strided view.
            let t = c.transpose().to_owned();
            let a2 = solve_dense(t.as_ref().transpose()).unwrap();
            assert!((dense_total(c.as_ref(), &a2) - want).abs() <= 1e-12 * (1.0 + want.abs()));
        }
    }

    #[test]
    fn dense_with_forbidden_entries() {
        let mut rng = Rng(42);
        for trial in 0..200 {
            let n = 2 + trial % 7;
            let mut c = random_cost(&mut rng, n, 0);
            for i in 0..n {
                for j in 0..n {
                    if rng.unif() < 0.4 {
                        c[(i, j)] = f64::INFINITY;
                    }
                }
            }
            let want = brute(&c);
            match solve_dense(c.as_ref()) {
                Ok(a) => {
                    assert!(want.is_finite(), "trial {trial}: solver found a matching brute force did not");
                    assert!((dense_total(c.as_ref(), &a) - want).abs() <= 1e-12 * (1.0 + want));
                }
                Err(e) => {
                    assert!(!want.is_finite(), "trial {trial}: {e}");
                    assert!(e.msg.contains("no perfect matching"), "{}", e.msg);
                }
            }
        }
    }

    #[test]
    fn sparse_matches_exhaustive_and_dense() {
        let mut rng = Rng(7);
        for trial in 0..300 {
            let n = 1 + trial % 8;
            let mut c = random_cost(&mut rng, n, trial % 3);
            if trial % 2 == 1 {
                for i in 0..n {
                    for j in 0..n {
                        if rng.unif() < 0.35 {
                            c[(i, j)] = f64::INFINITY;
                        }
                    }
                }
            }
            let s = SparseCost::from_dense(c.as_ref());
            let want = brute(&c);
            let rs = solve_sparse(&s);
            let rd = solve_dense(c.as_ref());
            match (rs, rd) {
                (Ok(a), Ok(b)) => {
                    assert!(is_permutation(&a));
                    let ts = s.total(&a).unwrap();
                    assert!((ts - want).abs() <= 1e-12 * (1.0 + want.abs()), "trial {trial}: {ts} vs {want}");
                    assert!((dense_total(c.as_ref(), &b) - ts).abs() <= 1e-12 * (1.0 + want.abs()));
                }
                (Err(_), Err(_)) => assert!(!want.is_finite()),
                (a, b) => panic!("trial {trial}: sparse {:?} dense {:?} brute {want}", a.is_ok(), b.is_ok()),
            }
        }
    }

    #[test]
    fn sparse_vs_dense_larger() {
        // n = 300, geometric costs restricted to 20 nearest columns plus the identity (feasible).
        let mut rng = Rng(123);
        let n = 300;
        let c = random_cost(&mut rng, n, 2);
        let mut rows = Vec::new();
        for i in 0..n {
            let mut js: Vec<usize> = (0..n).collect();
            js.sort_by(|&a, &b| c[(i, a)].total_cmp(&c[(i, b)]));
            let mut r: Vec<(usize, f64)> = js[..20].iter().map(|&j| (j, c[(i, j)])).collect();
            if !js[..20].contains(&i) {
                r.push((i, c[(i, i)]));
            }
            rows.push(r);
        }
        let s = SparseCost::from_rows(n, &rows);
        let a = solve_sparse(&s).unwrap();
        assert!(is_permutation(&a));
        let mut d = Mat::from_fn(n, n, |_, _| f64::INFINITY);
        for (i, r) in rows.iter().enumerate() {
            for &(j, v) in r {
                d[(i, j)] = v;
            }
        }
        let b = solve_dense(d.as_ref()).unwrap();
        let (ts, td) = (s.total(&a).unwrap(), dense_total(d.as_ref(), &b));
        assert!((ts - td).abs() < 1e-9 * td, "{ts} vs {td}");
        // Full dense optimum is at most the restricted one.
        let full = solve_dense(c.as_ref()).unwrap();
        assert!(dense_total(c.as_ref(), &full) <= ts + 1e-12);
    }

    #[test]
    fn maximisation_via_rowmax_shift() {
        let mut rng = Rng(99);
        for trial in 0..100 {
            let n = 1 + trial % 7;
            let score = random_cost(&mut rng, n, 0);
            let s = SparseCost::from_dense(score.as_ref());
            let a = solve_sparse(&s.negated_rowmax()).unwrap();
            let got: f64 = a.iter().enumerate().map(|(i, &j)| score[(i, j)]).sum();
            let neg = Mat::from_fn(n, n, |i, j| -score[(i, j)]);
            let want = -brute(&neg);
            assert!((got - want).abs() < 1e-12 * (1.0 + want));
        }
    }

    /// Timing on geometric costs (squared distances of random points on the unit sphere, as in
    /// rust-stack.md section 7). Run: `cargo test --release -p fmcore --lib assignment::tests::timing
    /// -- --ignored --nocapture`; set FM_LAP_DUMP=dir to write the cost matrices for SciPy.
    #[test]
    #[ignore]
    fn timing() {
        let mut rng = Rng(2024);
        for &n in &[1000usize, 2000, 5000] {
            let pts = |rng: &mut Rng| -> Vec<[f64; 3]> {
                (0..n)
                    .map(|_| {
                        let (z, t) = (2.0 * rng.unif() - 1.0, 2.0 * std::f64::consts::PI * rng.unif());
                        let r = (1.0 - z * z).sqrt();
                        [r * t.cos(), r * t.sin(), z]
                    })
                    .collect()
            };
            let (a, b) = (pts(&mut rng), pts(&mut rng));
            let c = Mat::from_fn(n, n, |i, j| (0..3).map(|k| (a[i][k] - b[j][k]).powi(2)).sum::<f64>());
            if let Ok(d) = std::env::var("FM_LAP_DUMP") {
                std::fs::write(format!("{d}/lap_{n}.npy"), crate::io::npy::npy_mat(c.as_ref())).unwrap();
            }
            let t = std::time::Instant::now();
            let s = solve_dense(c.as_ref()).unwrap();
            eprintln!("n = {n}: dense {:.3} s, total {:.6}", t.elapsed().as_secs_f64(), dense_total(c.as_ref(), &s));
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let c = Mat::from_fn(2, 3, |_, _| 1.0);
        assert!(solve_dense(c.as_ref()).unwrap_err().msg.contains("square"));
        let mut c = Mat::from_fn(2, 2, |_, _| 1.0);
        c[(0, 1)] = f64::NAN;
        assert!(solve_dense(c.as_ref()).unwrap_err().msg.contains("NaN"));
        let s = SparseCost::from_rows(2, &[vec![(0, 1.0)], vec![(0, 2.0)]]);
        assert!(solve_sparse(&s).unwrap_err().msg.contains("no perfect matching"));
        let s = SparseCost::from_rows(2, &[vec![(0, 1.0)], vec![(5, 2.0)]]);
        assert!(solve_sparse(&s).unwrap_err().msg.contains("out of range"));
        assert_eq!(solve_dense(Mat::<f64>::zeros(0, 0).as_ref()).unwrap(), Vec::<usize>::new());
    }
}
