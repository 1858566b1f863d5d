//! Shape difference operators (course section 5.1; Rustamov et al. 2013), as pyFM 1.3.1's
//! `area_SD`, `conformal_SD` and `compute_SD` (formulas in the [module docs](super)).
//! Every operator is k1 x k1 and acts on the spectral coefficients of functions on shape 1.

use crate::error::{FmError, Result};
use crate::fmap::convert::p2p_to_fmap;
use crate::shape::Geometry;
use crate::spectral::Spectrum;
use faer::linalg::matmul::matmul;
use faer::sparse::SparseColMat;
use faer::{Accum, Mat, MatRef};

/// The two operators of one map.
#[derive(Debug, Clone)]
pub struct ShapeDifference {
    /// D_A (k1 x k1).
    pub area: Mat<f64>,
    /// D_C (k1 x k1).
    pub conformal: Mat<f64>,
}

/// pyFM's `SD_type`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdType {
    /// Both shapes in their eigenbases: through `C12` (k2 x k1).
    Spectral,
    /// Shape 2 in its hat basis: through `Phi1[p2p_21]` and shape 2's mass and stiffness.
    Semican,
}

impl std::str::FromStr for SdType {
    type Err = FmError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "spectral" => Ok(SdType::Spectral),
            "semican" => Ok(SdType::Semican),
            _ => Err(FmError::usage(format!("unknown shape difference type '{s}' (expected spectral or semican)"))),
        }
    }
}

/// numpy's `pinv(np.diag(v))` as a diagonal: `1/v_i` where `|v_i| > 1e-15 max_j |v_j|`, else 0
/// (numpy's default `rcond`).
pub fn pinv_diag(v: &[f64]) -> Vec<f64> {
    let vmax = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let cutoff = 1e-15 * vmax;
    v.iter().map(|&x| if x.abs() > cutoff { 1.0 / x } else { 0.0 }).collect()
}

fn tn(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut out = Mat::zeros(a.ncols(), b.ncols());
    matmul(out.as_mut(), Accum::Replace, a.transpose(), b, 1.0, crate::numerics::threads::par());
    out
}

/// pyFM's `area_SD(C12)`: `C12^T C12` (k1 x k1).
pub fn area_sd(c12: MatRef<'_, f64>) -> Mat<f64> {
    tn(c12, c12)
}

/// pyFM's `conformal_SD(C12, evals1, evals2)`: `pinv(diag(evals1[:k1])) C12^T diag(evals2[:k2])
/// C12`. Error when fewer than k1 (k2) eigenvalues are given.
pub fn conformal_sd(c12: MatRef<'_, f64>, evals1: &[f64], evals2: &[f64]) -> Result<Mat<f64>> {
    let (k2, k1) = c12.shape();
    if evals1.len() < k1 || evals2.len() < k2 {
        return Err(FmError::input(format!(
            "the functional map is {k2}x{k1} but the spectra have {} and {} eigenvalues",
            evals1.len(),
            evals2.len()
        )));
    }
    let l2c = Mat::from_fn(k2, k1, |i, j| evals2[i] * c12[(i, j)]);
    Ok(scale_rows(tn(c12, l2c.as_ref()), &pinv_diag(&evals1[..k1])))
}

fn scale_rows(mut m: Mat<f64>, d: &[f64]) -> Mat<f64> {
    for j in 0..m.ncols() {
        for (i, &di) in d.iter().enumerate() {
            m[(i, j)] *= di;
        }
    }
    m
}

/// Both operators of a functional map (k2 x k1): [`area_sd`] and [`conformal_sd`].
pub fn from_fmap(c12: MatRef<'_, f64>, evals1: &[f64], evals2: &[f64]) -> Result<ShapeDifference> {
    Ok(ShapeDifference { area: area_sd(c12), conformal: conformal_sd(c12, evals1, evals2)? })
}

/// Semi-canonical operators (pyFM `compute_SD(..., SD_type="semican")`): `F = Phi1[p2p_21, :k1]`,
/// `D_A = F^T diag(mass2) F`, `D_C = pinv(diag(evals1[:k1])) F^T W2 F`.
pub fn semican(p2p_21: &[usize], s1: &Spectrum, k1: usize, mass2: &[f64], w2: &SparseColMat<usize, f64>) -> Result<ShapeDifference> {
    let phi1 = s1.basis(k1)?;
    let n2 = p2p_21.len();
    if mass2.len() != n2 || w2.nrows() != n2 || w2.ncols() != n2 {
        return Err(FmError::input(format!(
            "point map has {n2} entries but shape 2 has mass {} and stiffness {}x{}",
            mass2.len(),
            w2.nrows(),
            w2.ncols()
        )));
    }
    if let Some(&bad) = p2p_21.iter().find(|&&j| j >= s1.n()) {
        return Err(FmError::input(format!("point map entry {bad} out of range for shape 1 with {} vertices", s1.n())));
    }
    // F, M2 F and W2 F (n2 x k1), column-major, a column per task. W2 is symmetric:
    // (W2 f)_r = sum over column c of W2 of W2[r, c] f_c.
    use rayon::prelude::*;
    let (cp, ri, v) = (w2.symbolic().col_ptr(), w2.symbolic().row_idx(), w2.val());
    let f = gather(phi1, p2p_21);
    let mut mf = vec![0.0; n2 * k1];
    let mut wf = vec![0.0; n2 * k1];
    mf.par_chunks_mut(n2.max(1)).zip(wf.par_chunks_mut(n2.max(1))).enumerate().for_each(|(j, (mcol, wcol))| {
        let fc = &f[j * n2..(j + 1) * n2];
        for ((o, &a), &m) in mcol.iter_mut().zip(fc).zip(mass2) {
            *o = a * m;
        }
        for (c, &x) in fc.iter().enumerate() {
            for p in cp[c]..cp[c + 1] {
                wcol[ri[p]] += v[p] * x;
            }
        }
    });
    let (f, mf, wf) = (
        MatRef::from_column_major_slice(&f, n2, k1),
        MatRef::from_column_major_slice(&mf, n2, k1),
        MatRef::from_column_major_slice(&wf, n2, k1),
    );
    let area = crate::numerics::tall::gemm_tn(f, mf);
    let conformal = scale_rows(crate::numerics::tall::gemm_tn(f, wf), &pinv_diag(&s1.evals[..k1]));
    Ok(ShapeDifference { area, conformal })
}

/// `Phi1[p2p_21, :]` (n2 x k) column-major, a column per task.
fn gather(phi1: MatRef<'_, f64>, p2p_21: &[usize]) -> Vec<f64> {
    use rayon::prelude::*;
    let n2 = p2p_21.len();
    let mut f = vec![0.0; n2 * phi1.ncols()];
    f.par_chunks_mut(n2.max(1)).enumerate().for_each(|(j, dst)| {
        let src = crate::knn::screen::col(phi1, j);
        for (o, &i) in dst.iter_mut().zip(p2p_21) {
            *o = src[i];
        }
    });
    f
}

/// [`semican`] with W2 taken from shape 2's mesh without assembling it: `W2 F = sum over face
/// corners of w (e_i - e_j)(F_i - F_j)`, w = cot(angle)/2 opposite the edge ij (the same terms,
/// skipping the same degenerate faces, as `cotan_stiffness`).
pub fn semican_mesh(p2p_21: &[usize], s1: &Spectrum, k1: usize, mass2: &[f64], mesh2: &crate::shape::mesh::Mesh) -> Result<ShapeDifference> {
    let phi1 = s1.basis(k1)?;
    let n2 = p2p_21.len();
    if mass2.len() != n2 || mesh2.n_vertices() != n2 {
        return Err(FmError::input(format!(
            "point map has {n2} entries but shape 2 has mass {} and {} vertices",
            mass2.len(),
            mesh2.n_vertices()
        )));
    }
    if let Some(&bad) = p2p_21.iter().find(|&&j| j >= s1.n()) {
        return Err(FmError::input(format!("point map entry {bad} out of range for shape 1 with {} vertices", s1.n())));
    }
    use rayon::prelude::*;
    let geo = Geometry::new(mesh2);
    // The (edge, weight) of every face corner.
    let mut edges: Vec<(usize, usize, f64)> = Vec::with_capacity(3 * mesh2.n_faces());
    for ((fc, cot), &deg) in mesh2.faces.iter().zip(geo.cotangents()).zip(geo.degenerate()) {
        if !deg {
            for k in 0..3 {
                edges.push((fc[(k + 1) % 3], fc[(k + 2) % 3], 0.5 * cot[k]));
            }
        }
    }
    let f = gather(phi1, p2p_21);
    let mut mf = vec![0.0; n2 * k1];
    let mut wf = vec![0.0; n2 * k1];
    mf.par_chunks_mut(n2.max(1)).zip(wf.par_chunks_mut(n2.max(1))).enumerate().for_each(|(j, (mcol, wcol))| {
        let fc = &f[j * n2..(j + 1) * n2];
        for ((o, &a), &m) in mcol.iter_mut().zip(fc).zip(mass2) {
            *o = a * m;
        }
        for &(a, b, cw) in &edges {
            let d = cw * (fc[a] - fc[b]);
            wcol[a] += d;
            wcol[b] -= d;
        }
    });
    let fm = MatRef::from_column_major_slice(&f, n2, k1);
    let area = crate::numerics::tall::gemm_tn(fm, MatRef::from_column_major_slice(&mf, n2, k1));
    let ftwf = crate::numerics::tall::gemm_tn(fm, MatRef::from_column_major_slice(&wf, n2, k1));
    Ok(ShapeDifference { area, conformal: scale_rows(ftwf, &pinv_diag(&s1.evals[..k1])) })
}

/// pyFM's `compute_SD(mesh1, mesh2, k1, k2, p2p, SD_type)`: k1 defaults to all of shape 1's
/// eigenpairs, k2 to 3 k1 (then, as numpy slicing does, to at most what shape 2 stores); the
/// point map to the identity. "semican" needs shape 2's mesh (for W2; M2 is its mass).
pub fn compute_sd(s1: &Spectrum, s2: &Spectrum, k1: Option<usize>, k2: Option<usize>, p2p_21: Option<&[usize]>, ty: SdType) -> Result<ShapeDifference> {
    let k1 = k1.unwrap_or(s1.k());
    let k2 = k2.unwrap_or(3 * k1).min(s2.k());
    let ident: Vec<usize>;
    let p2p = match p2p_21 {
        Some(p) => p,
        None => {
            if s1.n() != s2.n() {
                return Err(FmError::input(format!(
                    "no point map: the identity needs shapes with the same number of vertices ({} and {})",
                    s1.n(),
                    s2.n()
                )));
            }
            ident = (0..s2.n()).collect();
            &ident
        }
    };
    match ty {
        SdType::Spectral => {
            let c12 = p2p_to_fmap(p2p, s1.basis(k1)?, s2.basis(k2)?, &s2.mass)?;
            from_fmap(c12.as_ref(), &s1.evals, &s2.evals)
        }
        SdType::Semican => {
            let mesh = s2.mesh.as_ref().ok_or_else(|| FmError::input("semican shape differences need shape 2's mesh (a spectrum with vertices and faces)"))?;
            if p2p.len() != s2.n() {
                return Err(FmError::input(format!("point map has {} entries but shape 2 has {} vertices", p2p.len(), s2.n())));
            }
            semican_mesh(p2p, s1, k1, &s2.mass, mesh)
        }
    }
}

/// Frobenius distances between operators (all k x k): (N, N), symmetric, zero diagonal.
pub fn distances(ops: &[Mat<f64>]) -> Mat<f64> {
    let n = ops.len();
    Mat::from_fn(n, n, |i, j| (&ops[i] - &ops[j]).norm_l2())
}

/// PCA of the flattened operators: (coordinates (N, d), variance explained by each of the d
/// components (fractions of the total)). d = min(dims, N).
pub fn pca(ops: &[Mat<f64>], dims: usize) -> Result<(Mat<f64>, Vec<f64>)> {
    let n = ops.len();
    if n == 0 {
        return Err(FmError::input("no operators to embed"));
    }
    let k = ops[0].nrows();
    if ops.iter().any(|o| o.nrows() != k || o.ncols() != k) {
        return Err(FmError::input("operators of different sizes cannot be embedded together"));
    }
    let p = k * k;
    let mut x = Mat::from_fn(n, p, |i, c| ops[i][(c % k, c / k)]);
    for c in 0..p {
        let mean = (0..n).map(|i| x[(i, c)]).sum::<f64>() / n as f64;
        for i in 0..n {
            x[(i, c)] -= mean;
        }
    }
    // The N x N Gram matrix X X^T = U S^2 U^T: coordinates U S.
    let mut g = Mat::<f64>::zeros(n, n);
    matmul(g.as_mut(), Accum::Replace, x.as_ref(), x.as_ref().transpose(), 1.0, crate::numerics::threads::par());
    let eig = g.self_adjoint_eigen(faer::Side::Lower).map_err(|e| FmError::numeric(format!("PCA eigen-decomposition: {e:?}")))?;
    let (u, s) = (eig.U(), eig.S());
    let s = s.column_vector();
    let total: f64 = (0..n).map(|i| s[i].max(0.0)).sum();
    let d = dims.min(n);
    // Eigenvalues ascending: take the last d, largest first; sign: largest |entry| positive.
    let mut coords = Mat::<f64>::zeros(n, d);
    let mut explained = Vec::with_capacity(d);
    for c in 0..d {
        let col = n - 1 - c;
        let lam = s[col].max(0.0);
        let big = (0..n).max_by(|&a, &b| u[(a, col)].abs().total_cmp(&u[(b, col)].abs())).unwrap();
        let sign = if u[(big, col)] < 0.0 { -1.0 } else { 1.0 };
        for i in 0..n {
            coords[(i, c)] = sign * u[(i, col)] * lam.sqrt();
        }
        explained.push(if total > 0.0 { lam / total } else { 0.0 });
    }
    Ok((coords, explained))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::laplacian::{cotan_stiffness, laplacian, MassKind};
    use crate::shape::mesh::Mesh;

    /// A small closed mesh: an icosahedron subdivided once (42 vertices).
    fn sphere() -> Mesh {
        crate::shape::primitives::icosphere(1)
    }

    /// The spectrum of a mesh from dense generalized eigenpairs (all n).
    fn spectrum(mesh: &Mesh) -> Spectrum {
        let lap = laplacian(mesh, MassKind::Barycentric).unwrap();
        let m = lap.mass.lumped();
        let n = m.len();
        let w = lap.stiffness.to_dense();
        // M^-1/2 W M^-1/2 = V L V^T; Phi = M^-1/2 V.
        let a = Mat::from_fn(n, n, |i, j| w[(i, j)] / (m[i] * m[j]).sqrt());
        let e = a.self_adjoint_eigen(faer::Side::Lower).unwrap();
        let evals: Vec<f64> = (0..n).map(|i| e.S().column_vector()[i]).collect();
        let evecs = Mat::from_fn(n, n, |i, j| e.U()[(i, j)] / m[i].sqrt());
        Spectrum { evals, evecs, mass: m, mesh: Some(mesh.clone()) }
    }

    /// Shape 1 scaled by s, analytically: evals / s^2, evecs / s, mass s^2.
    fn scaled(s1: &Spectrum, s: f64) -> Spectrum {
        Spectrum {
            evals: s1.evals.iter().map(|l| l / (s * s)).collect(),
            evecs: Mat::from_fn(s1.n(), s1.k(), |i, j| s1.evecs[(i, j)] / s),
            mass: s1.mass.iter().map(|m| m * s * s).collect(),
            mesh: s1.mesh.as_ref().map(|m| m.scaled(s)),
        }
    }

    fn max_dev(a: MatRef<'_, f64>, b: impl Fn(usize, usize) -> f64, skip00: bool) -> f64 {
        let mut d = 0.0f64;
        for i in 0..a.nrows() {
            for j in 0..a.ncols() {
                if skip00 && i == 0 && j == 0 {
                    continue;
                }
                d = d.max((a[(i, j)] - b(i, j)).abs());
            }
        }
        d
    }

    #[test]
    fn scaling_gives_s2_identity_and_identity() {
        let s1 = spectrum(&sphere());
        for s in [2.0, 0.3] {
            let s2 = scaled(&s1, s);
            let k1 = 10;
            for ty in [SdType::Spectral, SdType::Semican] {
                let sd = compute_sd(&s1, &s2, Some(k1), None, None, ty).unwrap();
                let id = |i: usize, j: usize| if i == j { 1.0 } else { 0.0 };
                assert!(max_dev(sd.area.as_ref(), |i, j| s * s * id(i, j), false) < 1e-8 * s * s, "{ty:?} D_A");
                assert!(max_dev(sd.conformal.as_ref(), id, true) < 1e-8, "{ty:?} D_C");
                // The constant mode: lambda_0 ~ 0 is cut by the pseudo-inverse (or gives 1).
                let c00 = sd.conformal[(0, 0)];
                assert!(c00.abs() < 1e-8 || (c00 - 1.0).abs() < 1e-6, "{ty:?} D_C[0,0] = {c00}");
            }
        }
    }

    #[test]
    fn semican_without_assembly_equals_sparse_w() {
        let s1 = spectrum(&sphere());
        let s2 = scaled(&s1, 1.7);
        let p: Vec<usize> = (0..s1.n()).map(|i| (i * 7 + 3) % s1.n()).collect();
        let mesh = s2.mesh.as_ref().unwrap();
        let w2 = cotan_stiffness(&Geometry::new(mesh));
        let a = semican(&p, &s1, 12, &s2.mass, &w2).unwrap();
        let b = semican_mesh(&p, &s1, 12, &s2.mass, mesh).unwrap();
        assert!((&a.area - &b.area).norm_max() < 1e-12 && (&a.conformal - &b.conformal).norm_max() < 1e-10);
    }

    #[test]
    fn pinv_diag_follows_numpy() {
        assert_eq!(pinv_diag(&[1e-20, 2.0, -4.0]), vec![0.0, 0.5, -0.25]);
        assert_eq!(pinv_diag(&[0.0, 0.0]), vec![0.0, 0.0]);
    }

    #[test]
    fn mismatched_sizes_are_errors() {
        let s1 = spectrum(&sphere());
        let c = Mat::<f64>::identity(5, 50);
        assert!(conformal_sd(c.as_ref(), &s1.evals[..10], &s1.evals[..5]).is_err());
        let bad = vec![0usize; 7];
        assert!(compute_sd(&s1, &s1, Some(5), None, Some(&bad), SdType::Spectral).is_err());
        assert!(compute_sd(&s1, &s1, Some(5), None, Some(&bad), SdType::Semican).is_err());
        assert!(compute_sd(&s1, &s1, Some(500), None, None, SdType::Spectral).is_err());
    }

    #[test]
    fn pca_separates_two_groups() {
        let mk = |a: f64| Mat::from_fn(3, 3, |i, j| if i == j { a } else { 0.0 });
        let ops = vec![mk(1.0), mk(1.1), mk(3.0), mk(3.1)];
        let (x, ev) = pca(&ops, 2).unwrap();
        assert!(x[(0, 0)] * x[(2, 0)] < 0.0 && x[(0, 0)] * x[(1, 0)] > 0.0);
        assert!(ev[0] > 0.99);
        let d = distances(&ops);
        assert!((d[(0, 2)] - 2.0 * 3f64.sqrt()).abs() < 1e-12 && d[(1, 1)] == 0.0);
    }
}
