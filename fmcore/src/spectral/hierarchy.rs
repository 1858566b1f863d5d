//! Nested coarse spaces of a mesh for the hierarchical eigensolver ([`super::subspace`]).
//!
//! Each level is built from the one below it by aggregation on the graph of the stiffness (the
//! mesh's edge graph): greedy aggregates (a vertex with all its still free neighbours, in vertex
//! order; the leftovers join a neighbouring aggregate), about 7 fine vertices per coarse one on
//! a triangle mesh. The prolongation is the smoothed aggregation basis
//! P = (I - omega D^-1 A) P0 (P0 the aggregate indicators, A = W + s M, D its diagonal,
//! omega = 2/3): locally supported, partition-of-unity basis functions, in the spirit of Nasikun,
//! Brandt and Hildebrandt's (SGP 2018) locally supported bases, nested by construction. The coarse
//! operators are the Galerkin products W_c = P^T W P, M_c = P^T M P (sparse). Aggregates never
//! cross connected components, so components and isolated pieces survive coarsening.

use faer::sparse::{SparseColMat, SymbolicSparseColMat, Triplet};

/// C = A B for CSC matrices (Gustavson, column by column; row indices sorted).
pub fn spmm(a: &SparseColMat<usize, f64>, b: &SparseColMat<usize, f64>) -> SparseColMat<usize, f64> {
    assert_eq!(a.ncols(), b.nrows());
    let (m, n) = (a.nrows(), b.ncols());
    let (acp, ari, av) = (a.symbolic().col_ptr(), a.symbolic().row_idx(), a.val());
    let (bcp, bri, bv) = (b.symbolic().col_ptr(), b.symbolic().row_idx(), b.val());
    let mut acc = vec![0.0f64; m];
    let mut mark = vec![usize::MAX; m];
    let mut col_ptr = Vec::with_capacity(n + 1);
    let mut row_idx = Vec::new();
    let mut val = Vec::new();
    let mut pattern: Vec<usize> = Vec::new();
    col_ptr.push(0);
    for j in 0..n {
        pattern.clear();
        for p in bcp[j]..bcp[j + 1] {
            let (kk, bkj) = (bri[p], bv[p]);
            for q in acp[kk]..acp[kk + 1] {
                let i = ari[q];
                if mark[i] != j {
                    mark[i] = j;
                    acc[i] = 0.0;
                    pattern.push(i);
                }
                acc[i] += av[q] * bkj;
            }
        }
        pattern.sort_unstable();
        for &i in &pattern {
            row_idx.push(i);
            val.push(acc[i]);
        }
        col_ptr.push(row_idx.len());
    }
    let sym = SymbolicSparseColMat::new_checked(m, n, col_ptr, None, row_idx);
    SparseColMat::new(sym, val)
}

/// A^T as a CSC matrix.
pub fn transpose(a: &SparseColMat<usize, f64>) -> SparseColMat<usize, f64> {
    let (cp, ri, v) = (a.symbolic().col_ptr(), a.symbolic().row_idx(), a.val());
    let mut t = Vec::with_capacity(v.len());
    for j in 0..a.ncols() {
        for p in cp[j]..cp[j + 1] {
            t.push(Triplet::new(j, ri[p], v[p]));
        }
    }
    SparseColMat::try_new_from_triplets(a.ncols(), a.nrows(), &t).expect("valid triplets")
}

/// (A + A^T) / 2 (the Galerkin products are symmetric up to rounding).
fn symmetrize(a: &SparseColMat<usize, f64>) -> SparseColMat<usize, f64> {
    let (cp, ri, v) = (a.symbolic().col_ptr(), a.symbolic().row_idx(), a.val());
    let mut t = Vec::with_capacity(2 * v.len());
    for j in 0..a.ncols() {
        for p in cp[j]..cp[j + 1] {
            t.push(Triplet::new(ri[p], j, 0.5 * v[p]));
            t.push(Triplet::new(j, ri[p], 0.5 * v[p]));
        }
    }
    SparseColMat::try_new_from_triplets(a.nrows(), a.ncols(), &t).expect("valid triplets")
}

/// Greedy aggregation on the graph of the off-diagonal nonzeros of `a`: aggregate index per
/// vertex, and the number of aggregates. Deterministic (vertex order).
pub fn aggregate(a: &SparseColMat<usize, f64>) -> (Vec<usize>, usize) {
    let n = a.nrows();
    let (cp, ri, v) = (a.symbolic().col_ptr(), a.symbolic().row_idx(), a.val());
    let nbrs = |j: usize| (cp[j]..cp[j + 1]).filter(move |&p| ri[p] != j && v[p] != 0.0).map(move |p| ri[p]);
    const FREE: usize = usize::MAX;
    let mut agg = vec![FREE; n];
    let mut na = 0;
    // Pass 1: a free vertex whose neighbours are all free roots an aggregate with them.
    for j in 0..n {
        if agg[j] != FREE || nbrs(j).any(|i| agg[i] != FREE) {
            continue;
        }
        agg[j] = na;
        for i in nbrs(j) {
            agg[i] = na;
        }
        na += 1;
    }
    // Pass 2: the rest join the aggregate of their strongest aggregated neighbour (from pass 1).
    let first = agg.clone();
    for j in 0..n {
        if agg[j] != FREE {
            continue;
        }
        let mut best = (0.0f64, FREE);
        for p in cp[j]..cp[j + 1] {
            let i = ri[p];
            if i != j && first[i] != FREE && v[p].abs() > best.0 {
                best = (v[p].abs(), first[i]);
            }
        }
        agg[j] = best.1;
    }
    // Pass 3: still free (no aggregated neighbour): aggregates of free neighbours, then singletons.
    for j in 0..n {
        if agg[j] != FREE {
            continue;
        }
        agg[j] = na;
        for i in nbrs(j).collect::<Vec<_>>() {
            if agg[i] == FREE {
                agg[i] = na;
            }
        }
        na += 1;
    }
    (agg, na)
}

/// One coarse level: the prolongation from it to the level below (n_fine x n_coarse) and its
/// Galerkin operators.
pub struct Level {
    pub p: SparseColMat<usize, f64>,
    pub w: SparseColMat<usize, f64>,
    pub m: SparseColMat<usize, f64>,
}

/// The smoothed-aggregation prolongation of (W, M) with shift s, and the coarse operators.
pub fn coarsen(w: &SparseColMat<usize, f64>, m: &SparseColMat<usize, f64>, shift: f64) -> Level {
    let n = w.nrows();
    let (agg, nc) = aggregate(w);
    // D^-1 A with A = W + s M: rows scaled by the diagonal of A.
    let diag = |a: &SparseColMat<usize, f64>| {
        let (cp, ri, v) = (a.symbolic().col_ptr(), a.symbolic().row_idx(), a.val());
        let mut d = vec![0.0; n];
        for j in 0..n {
            for p in cp[j]..cp[j + 1] {
                if ri[p] == j {
                    d[j] += v[p];
                }
            }
        }
        d
    };
    let (dw, dm) = (diag(w), diag(m));
    let omega = 2.0 / 3.0;
    // P = P0 - omega D^-1 A P0, assembled by triplets: column a of P0 is the indicator of aggregate a.
    let mut t = Vec::with_capacity(8 * n);
    for (i, &a) in agg.iter().enumerate() {
        t.push(Triplet::new(i, a, 1.0));
    }
    for (src, s) in [(w, 1.0), (m, shift)] {
        let (cp, ri, v) = (src.symbolic().col_ptr(), src.symbolic().row_idx(), src.val());
        for j in 0..n {
            for p in cp[j]..cp[j + 1] {
                let i = ri[p];
                let di = dw[i] + shift * dm[i];
                if di > 0.0 {
                    t.push(Triplet::new(i, agg[j], -omega * s * v[p] / di));
                }
            }
        }
    }
    let p = SparseColMat::try_new_from_triplets(n, nc, &t).expect("valid triplets");
    let pt = transpose(&p);
    let wc = symmetrize(&spmm(&pt, &spmm(w, &p)));
    let mc = symmetrize(&spmm(&pt, &spmm(m, &p)));
    Level { p, w: wc, m: mc }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::laplacian::{laplacian, MassKind};
    use crate::shape::primitives::icosphere;

    #[test]
    fn galerkin_operators_keep_constants_and_mass() {
        let lap = laplacian(&icosphere(4), MassKind::Barycentric).unwrap();
        let n = lap.stiffness.nrows();
        let md: Vec<_> = lap.mass.lumped().iter().enumerate().map(|(i, &d)| Triplet::new(i, i, d)).collect();
        let m = SparseColMat::try_new_from_triplets(n, n, &md).unwrap();
        let lv = coarsen(&lap.stiffness, &m, 0.01);
        let nc = lv.w.nrows();
        assert!(nc > n / 40 && nc < n / 3, "{n} -> {nc}");
        // Constants are (nearly) in the coarse space: (P 1)_i = 1 - omega s (M 1)_i / D_ii.
        let ones = faer::Mat::<f64>::from_fn(nc, 1, |_, _| 1.0);
        let p1 = &lv.p * &ones;
        let dev = (0..n).map(|i| (p1[(i, 0)] - 1.0).abs()).fold(0.0, f64::max);
        assert!(dev < 0.05, "P 1 - 1 = {dev}");
        let wc1 = &lv.w * &ones;
        let w_max = lv.w.val().iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!((0..nc).all(|i| wc1[(i, 0)].abs() < 0.05 * w_max), "W_c 1 is not small");
    }
}
