//! Conversions between functional maps and point-to-point maps (SIGGRAPH 2017 functional-maps
//! course, sections 2.5.1 and 7.1-7.3), matching pyFM 1.3.1's `FM_to_p2p` and `p2p_to_FM`.
//!
//! Conventions (pyFM's): `C12` is (k2, k1); `p2p_21` (n2,) gives for each vertex of shape 2 a
//! vertex of shape 1; `Pi21` is the (n2, n1) matrix with `Pi21[i, p2p_21[i]] = 1`.
//!
//! - fmap -> p2p (course 2.5.1): the delta function at vertex j of shape 1 has spectral
//!   coefficients `Phi1[j, :k1]^T` (up to the mass), which `C12` sends to `C12 Phi1[j]^T`. So vertex
//!   i of shape 2 is matched to the j whose transported embedding is closest:
//!   `p2p_21[i] = argmin_j || Phi2[i, :k2] - (Phi1[:, :k1] C12^T)[j] ||` (data = rows of
//!   `Phi1 C12^T`, queries = rows of `Phi2`).
//!   The adjoint variant (course 7.3; pyFM `use_adj=True`) transports the other side instead:
//!   `argmin_j || (Phi2[:, :k2] C12)[i] - Phi1[j, :k1] ||`.
//! - p2p -> fmap (course eq. 2.8, pulled-back basis): `C12 = Phi2^+ Pi21 Phi1` with the
//!   M-weighted pseudo-inverse `Phi2^+ = Phi2^T M2` (exact because `Phi2^T M2 Phi2 = I`), i.e.
//!   pyFM's `p2p_to_FM(p2p_21, evects1, evects2, A2=mesh2.A)` as every `mesh_*` function calls it.
//! - Bijective conversion (course 7.2): when n1 = n2, the permutation minimising
//!   `sum_i || Phi2[i] - (Phi1 C12^T)[p(i)] ||^2`, a linear assignment problem.

use crate::matching::assignment;
use crate::error::{FmError, Result};
use crate::knn;
use crate::knn::clustered::ClusterIndex;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef};

/// The two point clouds compared by fmap -> p2p: (data on shape 1 (n1, k), queries on shape 2
/// (n2, k)). `phi1` and `phi2` may hold more columns than `C12` uses.
pub fn embeddings(c12: MatRef<'_, f64>, phi1: MatRef<'_, f64>, phi2: MatRef<'_, f64>, adjoint: bool) -> Result<(Mat<f64>, Mat<f64>)> {
    let t = Transported::new(c12, phi1, phi2, adjoint)?;
    let (x, q) = sides(&t, c12, phi1, phi2, adjoint);
    Ok((x.to_owned(), q.to_owned()))
}

/// (data, queries) from the transported side `t` and a slice of the other basis.
fn sides<'a>(t: &'a Transported, c12: MatRef<'_, f64>, phi1: MatRef<'a, f64>, phi2: MatRef<'a, f64>, adjoint: bool) -> (MatRef<'a, f64>, MatRef<'a, f64>) {
    let (k2, k1) = c12.shape();
    if adjoint { (phi1.subcols(0, k1), t.view()) } else { (t.view(), phi2.subcols(0, k2)) }
}

/// The transported side of [`embeddings`]: `Phi2 C12` (n2, k1) for the adjoint variant, else
/// `Phi1 C12^T` (n1, k2); the other side is a plain slice of the basis. Stored row-major (it is
/// computed as the column-major product C12^T Phi2^T, resp. C12 Phi1^T), the layout the cluster
/// search reads, so that every path sees the same values.
struct Transported {
    rows: Vec<f64>,
    n: usize,
    d: usize,
}

impl Transported {
    fn new(c12: MatRef<'_, f64>, phi1: MatRef<'_, f64>, phi2: MatRef<'_, f64>, adjoint: bool) -> Result<Transported> {
        let (k2, k1) = c12.shape();
        if k1 > phi1.ncols() || k2 > phi2.ncols() {
            return Err(FmError::input(format!(
                "the functional map is {k2}x{k1} but the bases have {} and {} vectors",
                phi1.ncols(),
                phi2.ncols()
            )));
        }
        let (p1, p2) = (phi1.subcols(0, k1), phi2.subcols(0, k2));
        let par = crate::numerics::threads::par();
        // (d, n) column-major = (n, d) row-major.
        let (lhs, basis) = if adjoint { (c12.transpose(), p2) } else { (c12, p1) };
        let (n, d) = (basis.nrows(), lhs.nrows());
        let mut rows = crate::numerics::scratch::take(n * d);
        matmul(MatMut::from_column_major_slice_mut(&mut rows, d, n), Accum::Replace, lhs, basis.transpose(), 1.0, par);
        Ok(Transported { rows, n, d })
    }

    fn view(&self) -> MatRef<'_, f64> {
        MatRef::from_row_major_slice(&self.rows, self.n, self.d)
    }
}

impl Drop for Transported {
    fn drop(&mut self) {
        crate::numerics::scratch::give(std::mem::take(&mut self.rows));
    }
}

/// pyFM's `FM_to_p2p`: `p2p_21` (n2,) by exact nearest neighbours (module docs).
pub fn fmap_to_p2p(c12: MatRef<'_, f64>, phi1: MatRef<'_, f64>, phi2: MatRef<'_, f64>, adjoint: bool) -> Result<Vec<usize>> {
    fmap_to_p2p_indexed(c12, phi1, phi2, adjoint, None, None)
}

/// [`fmap_to_p2p`] with a cluster index of the two bases (built once by a refinement loop and
/// reused at every iteration; the result is the same, only faster). An index from
/// [`ClusterIndex::for_refinement`] must have been given `phi1` and `phi2` or their leading
/// columns: its prepared query side is taken for `phi2`.
/// `hint` (optional) is a guess of the answer, such as the previous iteration's map.
pub fn fmap_to_p2p_indexed(
    c12: MatRef<'_, f64>,
    phi1: MatRef<'_, f64>,
    phi2: MatRef<'_, f64>,
    adjoint: bool,
    index: Option<&ClusterIndex>,
    hint: Option<&[usize]>,
) -> Result<Vec<usize>> {
    if phi1.nrows() == 0 || phi2.nrows() == 0 {
        return Err(FmError::input("a spectrum has no vertices"));
    }
    let t = Transported::new(c12, phi1, phi2, adjoint)?;
    let (x, q) = sides(&t, c12, phi1, phi2, adjoint);
    Ok(match index {
        // (3-D embeddings go to kiddo's kd-tree, faster there than any GEMM engine.)
        Some(_) if x.ncols() == 3 => knn::nearest(x, q),
        // The queries are the first k2 columns of the basis the index holds prepared.
        Some(ix) if !adjoint && ix.holds_basis(t.d) => ix.nearest_to_basis(&t.rows, t.d, hint),
        Some(ix) => ix.nearest_hinted(x, q, hint),
        None => knn::nearest(x, q),
    })
}

/// Bijective fmap -> p2p (course 7.2): the permutation `p2p_21` minimising the summed squared
/// embedding distances, by dense linear assignment. Needs n1 = n2; the (n, n) cost matrix takes
/// 8 n^2 bytes, so this is meant for a few thousand vertices.
pub fn fmap_to_p2p_bijective(c12: MatRef<'_, f64>, phi1: MatRef<'_, f64>, phi2: MatRef<'_, f64>, adjoint: bool) -> Result<Vec<usize>> {
    let (n1, n2) = (phi1.nrows(), phi2.nrows());
    if n1 != n2 {
        return Err(FmError::usage(format!("the bijective conversion needs shapes with the same number of vertices (got {n1} and {n2})")));
    }
    let (x, q) = embeddings(c12, phi1, phi2, adjoint)?;
    let cost = sq_dist_matrix(q.as_ref(), x.as_ref());
    assignment::solve_dense(cost.as_ref())
}

/// (m, n) matrix of squared distances between the rows of `q` (m, d) and of `x` (n, d), summed
/// directly in f64 (exact enough that an assignment on it is reproducible).
pub fn sq_dist_matrix(q: MatRef<'_, f64>, x: MatRef<'_, f64>) -> Mat<f64> {
    let d = q.ncols();
    let qr: Vec<Vec<f64>> = (0..q.nrows()).map(|i| (0..d).map(|k| q[(i, k)]).collect()).collect();
    let xr: Vec<Vec<f64>> = (0..x.nrows()).map(|j| (0..d).map(|k| x[(j, k)]).collect()).collect();
    Mat::from_fn(q.nrows(), x.nrows(), |i, j| qr[i].iter().zip(&xr[j]).map(|(a, b)| (a - b) * (a - b)).sum())
}

/// pyFM's `p2p_to_FM` with the mass: `C12 = Phi2^T M2 Phi1[p2p_21]` (k2, k1), where `phi1` is
/// (n1, k1) and `phi2` (n2, k2) (pass exactly the columns wanted) and `mass2` the diagonal of M2.
pub fn p2p_to_fmap(p2p_21: &[usize], phi1: MatRef<'_, f64>, phi2: MatRef<'_, f64>, mass2: &[f64]) -> Result<Mat<f64>> {
    let (n1, k1) = phi1.shape();
    let n2 = phi2.nrows();
    if p2p_21.len() != n2 || mass2.len() != n2 {
        return Err(FmError::input(format!(
            "point map has {} entries and mass {} values but shape 2 has {n2} vertices",
            p2p_21.len(),
            mass2.len()
        )));
    }
    if let Some(&bad) = p2p_21.iter().find(|&&j| j >= n1) {
        return Err(FmError::input(format!("point map entry {bad} out of range for shape 1 with {n1} vertices")));
    }
    // M2 Pi21 Phi1 (n2, k1), a column per task, then Phi2^T times it.
    use rayon::prelude::*;
    let mut pulled = crate::numerics::scratch::take(n2 * k1);
    pulled.par_chunks_mut(n2.max(1)).enumerate().for_each(|(k, dst)| {
        let src = crate::knn::screen::col(phi1, k);
        // One sequential pass first brings the column into cache (every line once, in order),
        // so the random reads below hit it.
        std::hint::black_box(src.iter().step_by(8).fold(0.0, |a: f64, &v| a + v));
        for ((o, &j), &m) in dst.iter_mut().zip(p2p_21).zip(mass2) {
            *o = m * src[j];
        }
    });
    let c12 = crate::numerics::tall::gemm_tn(phi2, MatRef::from_column_major_slice(&pulled, n2, k1));
    crate::numerics::scratch::give(pulled);
    Ok(c12)
}

#[cfg(test)]
pub(crate) mod tests_support {
    use faer::Mat;

    /// A toy orthonormal basis: n points, the first k columns of a random orthogonal matrix
    /// scaled for the mass (Phi^T M Phi = I).
    pub fn toy_basis(n: usize, k: usize, seed: u64) -> (Mat<f64>, Vec<f64>) {
        let mut s = seed;
        let mut r = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let a = Mat::from_fn(n, k, |_, _| r());
        let mass: Vec<f64> = (0..n).map(|_| 0.5 + (r() + 0.5)).collect();
        let q = a.qr().compute_thin_Q();
        let phi = Mat::from_fn(n, k, |i, j| q[(i, j)] / mass[i].sqrt());
        (phi, mass)
    }

}

#[cfg(test)]
mod tests {
    use super::tests_support::toy_basis;
    use super::*;

    #[test]
    fn p2p_fmap_p2p_roundtrip_permutation() {
        // With n = k the basis is complete: a permutation gives an orthogonal C12, and the
        // conversion back recovers the permutation exactly.
        let n = 40;
        // Equal masses on both shapes (with unequal ones Phi1 Phi1^T = M1^-1 rescales the rows).
        let scale = |(phi, m): (Mat<f64>, Vec<f64>)| {
            let phi = Mat::from_fn(n, n, |i, j| phi[(i, j)] * (m[i] / 0.7).sqrt());
            (phi, vec![0.7; n])
        };
        let (phi1, _m1) = scale(toy_basis(n, n, 3));
        let (phi2, m2) = scale(toy_basis(n, n, 4));
        let p: Vec<usize> = (0..n).map(|i| (i * 17 + 5) % n).collect();
        let c = p2p_to_fmap(&p, phi1.as_ref(), phi2.as_ref(), &m2).unwrap();
        assert_eq!(fmap_to_p2p(c.as_ref(), phi1.as_ref(), phi2.as_ref(), false).unwrap(), p);
        let b = fmap_to_p2p_bijective(c.as_ref(), phi1.as_ref(), phi2.as_ref(), false).unwrap();
        assert_eq!(b, p);
    }

    #[test]
    fn identity_map_gives_identity_fmap() {
        let (phi, m) = toy_basis(60, 10, 7);
        let id: Vec<usize> = (0..60).collect();
        let c = p2p_to_fmap(&id, phi.as_ref(), phi.as_ref(), &m).unwrap();
        for i in 0..10 {
            for j in 0..10 {
                assert!((c[(i, j)] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
        assert_eq!(fmap_to_p2p(c.as_ref(), phi.as_ref(), phi.as_ref(), true).unwrap(), id);
    }

    #[test]
    fn adjoint_and_plain_embeddings() {
        let (phi1, _) = toy_basis(30, 6, 1);
        let (phi2, _) = toy_basis(25, 5, 2);
        let c = Mat::from_fn(4, 3, |i, j| (i * 3 + j) as f64 * 0.1 - 0.3);
        let (x, q) = embeddings(c.as_ref(), phi1.as_ref(), phi2.as_ref(), false).unwrap();
        assert_eq!((x.shape(), q.shape()), ((30, 4), (25, 4)));
        let (x, q) = embeddings(c.as_ref(), phi1.as_ref(), phi2.as_ref(), true).unwrap();
        assert_eq!((x.shape(), q.shape()), ((30, 3), (25, 3)));
        assert!((q[(2, 1)] - (0..4).map(|k| phi2[(2, k)] * c[(k, 1)]).sum::<f64>()).abs() < 1e-14);
        assert!(embeddings(c.as_ref(), phi1.subcols(0, 2), phi2.as_ref(), false).is_err());
    }

    /// Every permutation of 0..n (Heap's algorithm).
    fn permutations(n: usize) -> Vec<Vec<usize>> {
        fn heap(k: usize, a: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
            if k <= 1 {
                out.push(a.clone());
                return;
            }
            for i in 0..k {
                heap(k - 1, a, out);
                let j = if k % 2 == 0 { i } else { 0 };
                a.swap(j, k - 1);
            }
        }
        let mut out = Vec::new();
        heap(n, &mut (0..n).collect(), &mut out);
        out
    }

    #[test]
    fn bijective_is_optimal_by_exhaustive_search() {
        for seed in 0..5u64 {
            let n = 7;
            let (phi1, _) = toy_basis(n, 4, 10 + seed);
            let (phi2, _) = toy_basis(n, 4, 20 + seed);
            let c = Mat::from_fn(4, 4, |i, j| ((i * 5 + j * 3 + seed as usize) % 7) as f64 * 0.2 - 0.6);
            for adj in [false, true] {
                let p = fmap_to_p2p_bijective(c.as_ref(), phi1.as_ref(), phi2.as_ref(), adj).unwrap();
                let (x, q) = embeddings(c.as_ref(), phi1.as_ref(), phi2.as_ref(), adj).unwrap();
                let cost = sq_dist_matrix(q.as_ref(), x.as_ref());
                let total = |p: &[usize]| p.iter().enumerate().map(|(i, &j)| cost[(i, j)]).sum::<f64>();
                let mut sorted = p.clone();
                sorted.sort();
                assert_eq!(sorted, (0..n).collect::<Vec<_>>(), "not a permutation");
                let best = permutations(n).iter().map(|q| total(q)).fold(f64::INFINITY, f64::min);
                assert!(total(&p) <= best + 1e-12, "seed {seed}: {} > {best}", total(&p));
            }
        }
        assert_eq!(permutations(5).len(), 120);
    }
}
