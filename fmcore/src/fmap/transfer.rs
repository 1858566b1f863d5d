//! Using a map once it is computed (SIGGRAPH 2017 functional-maps course, sections 2.4.6 and
//! 2.7.1): transfer functions, segmentations and coordinates from shape 1 to shape 2, and the
//! algebra of maps (composition, inversion).
//!
//! Conventions (the same as pyFM):
//! - `Phi1` (n1, K1), `Phi2` (n2, K2): Laplace-Beltrami eigenbases, M-orthonormal
//!   (`Phi^T M Phi = I`); `M1`, `M2` the lumped (diagonal) mass matrices.
//! - A functional map `C12` is (k2, k1): it maps the spectral coefficients of a function on shape 1
//!   to those of a function on shape 2. The transfer of `f` (n1, d) is
//!   `g = Phi2[:, :k2] C12 Phi1[:, :k1]^T M1 f` (n2, d); this is pyFM's
//!   `FunctionalMapping.transfer`, i.e. `mesh2.unproject(FM_12 @ mesh1.project(f, k=k1))`.
//! - A point map `p2p_21` (n2,) gives for each vertex i of shape 2 the vertex `p2p_21[i]` of
//!   shape 1 (pyFM's name and meaning). It pulls functions back: `g = f[p2p_21]`, i.e.
//!   `g = Pi21 f` with the (n2, n1) matrix `Pi21[i, p2p_21[i]] = 1`.
//! - Composition follows the matrices: `C13 = C23 C12`, and for point maps
//!   `Pi31 = Pi32 Pi21`, i.e. `p2p_31[i] = p2p_21[p2p_32[i]]`.

use crate::error::{FmError, Result};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

/// `Phi^T M f` (k, d): the spectral coefficients of the columns of `f` (course eq. 2.4; pyFM's
/// `TriMesh.project` with the lumped mass).
pub fn project(phi: MatRef<'_, f64>, mass: &[f64], f: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let n = phi.nrows();
    if mass.len() != n || f.nrows() != n {
        return Err(FmError::input(format!(
            "function has {} rows, basis has {n} rows and mass has {} values",
            f.nrows(),
            mass.len()
        )));
    }
    let mf = Mat::from_fn(n, f.ncols(), |i, j| mass[i] * f[(i, j)]);
    let mut out = Mat::zeros(phi.ncols(), f.ncols());
    // Skinny product: sequential is fastest (see docs/rust-stack notes, dense section).
    matmul(out.as_mut(), Accum::Replace, phi.transpose(), mf.as_ref(), 1.0, Par::Seq);
    Ok(out)
}

/// `Phi a` (n, d): the functions with spectral coefficients `a` (k, d) (pyFM's `unproject`).
pub fn unproject(phi: MatRef<'_, f64>, a: MatRef<'_, f64>) -> Result<Mat<f64>> {
    if a.nrows() > phi.ncols() {
        return Err(FmError::input(format!(
            "{} coefficients per function but the basis has only {} vectors",
            a.nrows(),
            phi.ncols()
        )));
    }
    let phi = phi.subcols(0, a.nrows());
    let mut out = Mat::zeros(phi.nrows(), a.ncols());
    matmul(out.as_mut(), Accum::Replace, phi, a, 1.0, Par::Seq);
    Ok(out)
}

/// Check that a (k2, k1) functional map fits bases with K1 and K2 vectors (k1 <= K1, k2 <= K2).
pub fn check_fmap_fits(c12: MatRef<'_, f64>, k1_avail: usize, k2_avail: usize) -> Result<()> {
    let (k2, k1) = (c12.nrows(), c12.ncols());
    if k1 == 0 || k2 == 0 {
        return Err(FmError::input("the functional map is empty"));
    }
    if k1 > k1_avail {
        return Err(FmError::input(format!(
            "the functional map is {k2}x{k1} (k2 x k1) but the source spectrum has only {k1_avail} eigenvectors"
        )));
    }
    if k2 > k2_avail {
        return Err(FmError::input(format!(
            "the functional map is {k2}x{k1} (k2 x k1) but the target spectrum has only {k2_avail} eigenvectors"
        )));
    }
    Ok(())
}

/// Transfer the columns of `f` (n1, d) through `C12` (k2, k1):
/// `g = Phi2[:, :k2] C12 Phi1[:, :k1]^T M1 f` (n2, d). Course section 2.4.6.
pub fn transfer_fmap(
    c12: MatRef<'_, f64>,
    phi1: MatRef<'_, f64>,
    mass1: &[f64],
    phi2: MatRef<'_, f64>,
    f: MatRef<'_, f64>,
) -> Result<Mat<f64>> {
    check_fmap_fits(c12, phi1.ncols(), phi2.ncols())?;
    if f.nrows() != phi1.nrows() {
        return Err(FmError::input(format!(
            "the function has {} rows but the source shape has {} vertices",
            f.nrows(),
            phi1.nrows()
        )));
    }
    let a1 = project(phi1.subcols(0, c12.ncols()), mass1, f)?;
    let mut a2 = Mat::zeros(c12.nrows(), f.ncols());
    matmul(a2.as_mut(), Accum::Replace, c12, a1.as_ref(), 1.0, Par::Seq);
    unproject(phi2, a2.as_ref())
}

/// Pull the columns of `f` (n1, d) back through a point map: `g[i, :] = f[p2p_21[i], :]`.
/// Indices must already be validated (see [`crate::PointMap`]).
pub fn transfer_p2p(p2p_21: &[usize], f: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(p2p_21.len(), f.ncols(), |i, j| f[(p2p_21[i], j)])
}

/// The distinct labels (ascending) and, for each vertex, the index of its label in that list.
pub fn label_classes(labels: &[i64]) -> (Vec<i64>, Vec<usize>) {
    let mut classes: Vec<i64> = labels.to_vec();
    classes.sort_unstable();
    classes.dedup();
    let idx = labels.iter().map(|l| classes.binary_search(l).unwrap()).collect();
    (classes, idx)
}

/// A transferred segmentation.
#[derive(Debug, Clone)]
pub struct LabelTransfer {
    /// The distinct source labels, ascending; column j of `soft` belongs to `classes[j]`.
    pub classes: Vec<i64>,
    /// (n2,) the label of each target vertex: the class whose transferred indicator is largest
    /// (ties go to the smaller label).
    pub labels: Vec<i64>,
    /// (n2, L) the transferred indicator functions (course section 2.7.1).
    pub soft: Mat<f64>,
}

fn argmax_labels(classes: &[i64], soft: MatRef<'_, f64>) -> Vec<i64> {
    (0..soft.nrows())
        .map(|i| {
            let mut best = 0;
            for j in 1..soft.ncols() {
                if soft[(i, j)] > soft[(i, best)] {
                    best = j;
                }
            }
            classes[best]
        })
        .collect()
}

/// The (n, L) indicator functions of the classes.
pub fn indicators(n_classes: usize, idx: &[usize]) -> Mat<f64> {
    Mat::from_fn(idx.len(), n_classes, |i, j| if idx[i] == j { 1.0 } else { 0.0 })
}

/// Segmentation transfer through a functional map: transfer the indicator function of every
/// segment, then give each target vertex the segment with the largest value (course 2.7.1).
pub fn transfer_labels_fmap(
    c12: MatRef<'_, f64>,
    phi1: MatRef<'_, f64>,
    mass1: &[f64],
    phi2: MatRef<'_, f64>,
    labels1: &[i64],
) -> Result<LabelTransfer> {
    if labels1.len() != phi1.nrows() {
        return Err(FmError::input(format!(
            "the labels have {} entries but the source shape has {} vertices",
            labels1.len(),
            phi1.nrows()
        )));
    }
    let (classes, idx) = label_classes(labels1);
    let ind = indicators(classes.len(), &idx);
    let soft = transfer_fmap(c12, phi1, mass1, phi2, ind.as_ref())?;
    let labels = argmax_labels(&classes, soft.as_ref());
    Ok(LabelTransfer { classes, labels, soft })
}

/// Segmentation transfer through a point map: `labels2 = labels1[p2p_21]`; the soft values are
/// the (0/1) pulled-back indicators.
pub fn transfer_labels_p2p(p2p_21: &[usize], labels1: &[i64]) -> Result<LabelTransfer> {
    if let Some(&m) = p2p_21.iter().max() {
        if m >= labels1.len() {
            return Err(FmError::input(format!(
                "the point map refers to vertex {m} but the labels have only {} entries",
                labels1.len()
            )));
        }
    }
    let (classes, idx) = label_classes(labels1);
    let labels = p2p_21.iter().map(|&v| labels1[v]).collect();
    let soft = Mat::from_fn(p2p_21.len(), classes.len(), |i, j| if idx[p2p_21[i]] == j { 1.0 } else { 0.0 });
    Ok(LabelTransfer { classes, labels, soft })
}

/// The coordinates as RGB functions in [0, 1] (n, 3): each axis scaled by the bounding box,
/// `(x - min) / (max - min)` (a flat axis gives 0.5). Course figure 2.6.
pub fn xyz_rgb_functions(vertices: &[[f64; 3]]) -> Mat<f64> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for v in vertices {
        for a in 0..3 {
            lo[a] = lo[a].min(v[a]);
            hi[a] = hi[a].max(v[a]);
        }
    }
    Mat::from_fn(vertices.len(), 3, |i, a| {
        let d = hi[a] - lo[a];
        if d > 0.0 { (vertices[i][a] - lo[a]) / d } else { 0.5 }
    })
}

/// (n, 3) values in [0, 1] (clamped) to 8-bit colours.
pub fn rgb_to_u8(rgb: MatRef<'_, f64>) -> Vec<[u8; 3]> {
    // NaN (no value: an unmatched vertex) is mid-grey.
    let q = |v: f64| if v.is_nan() { 128 } else { (v.clamp(0.0, 1.0) * 255.0).round() as u8 };
    (0..rgb.nrows()).map(|i| [q(rgb[(i, 0)]), q(rgb[(i, 1)]), q(rgb[(i, 2)])]).collect()
}

/// The palette colour of the j-th class: hues spaced by the golden ratio (so neighbouring
/// indices differ strongly), alternating saturation/value bands so hues that come back around
/// remain distinguishable.
pub fn palette_color(j: usize) -> [u8; 3] {
    let h = (j as f64 * 0.618_033_988_749_895).fract();
    let (s, v) = match (j / 7) % 3 {
        0 => (0.70, 0.95),
        1 => (0.45, 0.80),
        _ => (0.90, 0.65),
    };
    // HSV -> RGB.
    let h6 = h * 6.0;
    let sector = h6.floor() as i64 % 6;
    let f = h6 - h6.floor();
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    let (r, g, b) = match sector {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    };
    let c = |x: f64| (x * 255.0).round() as u8;
    [c(r), c(g), c(b)]
}

/// Per-vertex palette colours of a labelling, the class index taken in `classes` (ascending).
pub fn label_colors(labels: &[i64], classes: &[i64]) -> Vec<[u8; 3]> {
    labels
        .iter()
        .map(|l| match classes.binary_search(l) {
            Ok(j) => palette_color(j),
            Err(_) => [128, 128, 128],
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fmap::algebra::*;

    /// A deterministic pseudo-random generator (xorshift) for test data.
    fn rng(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    fn rand_mat(r: usize, c: usize, seed: &mut u64) -> Mat<f64> {
        Mat::from_fn(r, c, |_, _| rng(seed))
    }

    /// An orthonormal n x n matrix (Q of a QR factorisation of a random matrix).
    fn rand_orth(n: usize, seed: &mut u64) -> Mat<f64> {
        rand_mat(n, n, seed).qr().compute_thin_Q()
    }

    fn max_abs_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
        assert_eq!((a.nrows(), a.ncols()), (b.nrows(), b.ncols()));
        let mut m = 0.0f64;
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                m = m.max((a[(i, j)] - b[(i, j)]).abs());
            }
        }
        m
    }

    /// A "shape" whose basis is M-orthonormal for a given diagonal mass: Phi = M^{-1/2} Q.
    fn basis(n: usize, mass: &[f64], seed: &mut u64) -> Mat<f64> {
        let q = rand_orth(n, seed);
        Mat::from_fn(n, n, |i, j| q[(i, j)] / mass[i].sqrt())
    }

    #[test]
    fn full_basis_identity_map_reproduces_function() {
        // With a complete basis (k = n) and C = I on the same shape, the transfer is exact.
        let mut seed = 7u64;
        let n = 12;
        let mass: Vec<f64> = (0..n).map(|i| 0.5 + i as f64 * 0.1).collect();
        let phi = basis(n, &mass, &mut seed);
        let f = rand_mat(n, 3, &mut seed);
        let c = Mat::<f64>::identity(n, n);
        let g = transfer_fmap(c.as_ref(), phi.as_ref(), &mass, phi.as_ref(), f.as_ref()).unwrap();
        assert!(max_abs_diff(g.as_ref(), f.as_ref()) < 1e-12);
    }

    #[test]
    fn fmap_of_permutation_equals_p2p_transfer() {
        // C12 = Phi2^T M2 Pi21 Phi1 with complete bases: fmap transfer == pointwise transfer.
        let mut seed = 11u64;
        let n = 10;
        let m1: Vec<f64> = (0..n).map(|i| 1.0 + (i % 3) as f64).collect();
        let p2p: Vec<usize> = (0..n).map(|i| (i * 3 + 1) % n).collect(); // a permutation
        // Shape 2 is shape 1 with vertices permuted, so its masses are m1[p2p].
        let m2: Vec<f64> = p2p.iter().map(|&v| m1[v]).collect();
        let phi1 = basis(n, &m1, &mut seed);
        let phi2 = basis(n, &m2, &mut seed);
        let pb = transfer_p2p(&p2p, phi1.as_ref());
        let c12 = project(phi2.as_ref(), &m2, pb.as_ref()).unwrap();
        let f = rand_mat(n, 2, &mut seed);
        let g = transfer_fmap(c12.as_ref(), phi1.as_ref(), &m1, phi2.as_ref(), f.as_ref()).unwrap();
        let h = transfer_p2p(&p2p, f.as_ref());
        assert!(max_abs_diff(g.as_ref(), h.as_ref()) < 1e-11);
        // And the C of a mass-preserving permutation is orthonormal: transpose == pinv.
        assert!(orthonormality_error(c12.as_ref()) < 1e-12);
    }

    #[test]
    fn transfer_shape_errors() {
        let mass = vec![1.0; 5];
        let phi = Mat::<f64>::identity(5, 5);
        let f = Mat::<f64>::zeros(4, 1);
        let c = Mat::<f64>::identity(3, 3);
        let e = transfer_fmap(c.as_ref(), phi.as_ref(), &mass, phi.as_ref(), f.as_ref()).unwrap_err();
        assert!(e.msg.contains("4 rows but the source shape has 5 vertices"), "{}", e.msg);
        let c = Mat::<f64>::identity(3, 6);
        let f = Mat::<f64>::zeros(5, 1);
        let e = transfer_fmap(c.as_ref(), phi.as_ref(), &mass, phi.as_ref(), f.as_ref()).unwrap_err();
        assert!(e.msg.contains("source spectrum has only 5"), "{}", e.msg);
        let c = Mat::<f64>::identity(6, 3);
        let e = transfer_fmap(c.as_ref(), phi.as_ref(), &mass, phi.as_ref(), f.as_ref()).unwrap_err();
        assert!(e.msg.contains("target spectrum has only 5"), "{}", e.msg);
    }

    #[test]
    fn truncated_basis_uses_leading_vectors() {
        // A (2, 3) map on 5-vector bases uses Phi1[:, :3] and Phi2[:, :2]; compare with the
        // explicit product.
        let mut seed = 3u64;
        let n = 6;
        let mass = vec![0.5; n];
        let phi = basis(n, &mass, &mut seed);
        let c = rand_mat(2, 3, &mut seed);
        let f = rand_mat(n, 1, &mut seed);
        let g = transfer_fmap(c.as_ref(), phi.as_ref(), &mass, phi.as_ref(), f.as_ref()).unwrap();
        for i in 0..n {
            let mut want = 0.0;
            for a in 0..2 {
                for b in 0..3 {
                    let mut pf = 0.0;
                    for v in 0..n {
                        pf += phi[(v, b)] * mass[v] * f[(v, 0)];
                    }
                    want += phi[(i, a)] * c[(a, b)] * pf;
                }
            }
            assert!((g[(i, 0)] - want).abs() < 1e-12);
        }
    }

    #[test]
    fn labels_argmax_and_p2p() {
        let (classes, idx) = label_classes(&[5, -1, 5, 2]);
        assert_eq!(classes, vec![-1, 2, 5]);
        assert_eq!(idx, vec![2, 0, 2, 1]);
        // Identity map with a complete basis: labels come back exactly, soft = one-hot.
        let mut seed = 5u64;
        let n = 8;
        let mass = vec![1.0 / n as f64; n];
        let phi = basis(n, &mass, &mut seed);
        let l1 = vec![3, 3, 1, 1, 1, 7, 7, 3];
        let c = Mat::<f64>::identity(n, n);
        let t = transfer_labels_fmap(c.as_ref(), phi.as_ref(), &mass, phi.as_ref(), &l1).unwrap();
        assert_eq!(t.labels, l1);
        assert_eq!(t.classes, vec![1, 3, 7]);
        assert!((t.soft[(0, 1)] - 1.0).abs() < 1e-12 && t.soft[(0, 0)].abs() < 1e-12);
        let p = vec![2usize, 5, 0];
        let t = transfer_labels_p2p(&p, &l1).unwrap();
        assert_eq!(t.labels, vec![1, 7, 3]);
        assert_eq!(t.soft[(1, 2)], 1.0);
        assert!(transfer_labels_p2p(&[9], &l1).is_err());
        // Ties go to the smaller label.
        let soft = Mat::from_fn(1, 2, |_, _| 0.5);
        assert_eq!(argmax_labels(&[4, 9], soft.as_ref()), vec![4]);
    }

    #[test]
    fn p2p_checks_and_composition() {
        // p2p_21: shape 2 (3 vertices) -> shape 1; p2p_32: shape 3 (4 vertices) -> shape 2.
        let p21 = vec![10, 20, 30];
        let p32 = vec![2, 0, 1, 1];
        assert_eq!(compose_p2p(&p21, &p32).unwrap(), vec![30, 10, 20, 20]);
        assert!(compose_p2p(&p21, &[3]).is_err());
        // Function transfer through the composition equals transfer through each map in turn
        // (pull back to 2 with p2p_21, then to 3 with p2p_32).
        let f = Mat::from_fn(31, 1, |i, _| i as f64 * 1.5);
        let g2 = transfer_p2p(&p21, f.as_ref());
        let g3 = transfer_p2p(&p32, g2.as_ref());
        let p31 = compose_p2p(&p21, &p32).unwrap();
        assert_eq!(max_abs_diff(g3.as_ref(), transfer_p2p(&p31, f.as_ref()).as_ref()), 0.0);
    }

    #[test]
    fn compose_fmaps_is_c23_c12() {
        let mut seed = 9u64;
        let c12 = rand_mat(4, 3, &mut seed);
        let c23 = rand_mat(5, 4, &mut seed);
        let c13 = compose_fmaps(c12.as_ref(), c23.as_ref()).unwrap();
        assert_eq!((c13.nrows(), c13.ncols()), (5, 3));
        let want = &c23 * &c12;
        assert!(max_abs_diff(c13.as_ref(), want.as_ref()) < 1e-14);
        let e = compose_fmaps(c23.as_ref(), c12.as_ref()).unwrap_err();
        assert!(e.msg.contains("must have 5 columns"), "{}", e.msg);
    }

    #[test]
    fn invert_orthonormal_and_general() {
        let mut seed = 13u64;
        let q = rand_orth(6, &mut seed);
        let (inv, rep) = invert_fmap(q.as_ref(), InvertMethod::Auto, 1e-8).unwrap();
        assert_eq!(rep.method, "transpose");
        assert!(rep.ortho_error < 1e-12 && (rep.cond - 1.0).abs() < 1e-10);
        assert!(max_abs_diff(inv.as_ref(), q.transpose()) == 0.0);
        // Not orthonormal: least squares; pinv(C) C = I for a full-column-rank tall map.
        let c = rand_mat(7, 5, &mut seed);
        let (inv, rep) = invert_fmap(c.as_ref(), InvertMethod::Auto, 1e-8).unwrap();
        assert_eq!(rep.method, "least-squares");
        assert_eq!(rep.rank, 5);
        assert_eq!((inv.nrows(), inv.ncols()), (5, 7));
        let id = &inv * &c;
        assert!(max_abs_diff(id.as_ref(), Mat::<f64>::identity(5, 5).as_ref()) < 1e-12);
        // Square, non-orthonormal: the least-squares inverse is the inverse.
        let c = rand_mat(5, 5, &mut seed);
        let (inv, _) = invert_fmap(c.as_ref(), InvertMethod::Auto, 1e-8).unwrap();
        let id = &c * &inv;
        assert!(max_abs_diff(id.as_ref(), Mat::<f64>::identity(5, 5).as_ref()) < 1e-10);
        // Forced transpose.
        let (inv, rep) = invert_fmap(c.as_ref(), InvertMethod::Transpose, 1e-8).unwrap();
        assert_eq!(rep.method, "transpose");
        assert!(max_abs_diff(inv.as_ref(), c.transpose()) == 0.0);
        // Rank-deficient: the zero singular value is dropped, no infinities.
        let mut c = rand_mat(4, 4, &mut seed);
        for i in 0..4 {
            c[(i, 3)] = c[(i, 0)] * 2.0;
        }
        let (inv, rep) = invert_fmap(c.as_ref(), InvertMethod::Auto, 1e-8).unwrap();
        assert_eq!(rep.rank, 3);
        assert!(inv.col_iter().all(|col| col.iter().all(|v| v.is_finite())));
    }

    #[test]
    fn colours() {
        let v = vec![[0.0, 1.0, 5.0], [2.0, 3.0, 5.0], [1.0, 2.0, 5.0]];
        let rgb = xyz_rgb_functions(&v);
        assert_eq!(rgb_to_u8(rgb.as_ref()), vec![[0, 0, 128], [255, 255, 128], [128, 128, 128]]);
        // Out-of-range transferred values are clamped.
        let m = Mat::from_fn(1, 3, |_, j| [-0.2, 1.3, 0.5][j]);
        assert_eq!(rgb_to_u8(m.as_ref()), vec![[0, 255, 128]]);
        // The first palette colours are pairwise distinct.
        let p: Vec<[u8; 3]> = (0..30).map(palette_color).collect();
        for i in 0..p.len() {
            for j in 0..i {
                assert_ne!(p[i], p[j], "{i} {j}");
            }
        }
        assert_eq!(label_colors(&[4, 2], &[2, 4]), vec![palette_color(1), palette_color(0)]);
    }
}
