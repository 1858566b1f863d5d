//! Cotangent Laplacian (stiffness) and mass matrices of a triangle mesh (course section 2.3;
//! Pinkall and Polthier 1993, Meyer et al. 2003).
//!
//! Stiffness W (n x n, symmetric positive semi-definite, W 1 = 0):
//!   W_ij = -1/2 (cot a_ij + cot b_ij) for every edge ij (a, b the angles opposite the edge),
//!   W_ii = -sum_j W_ij.
//! This is pyFM's `cotangent_weights` (the sign that makes W positive semi-definite).
//!
//! Degenerate (zero-area) faces have undefined cotangents: they are skipped, so they add nothing
//! to W nor to M (documented treatment, counted in [`LaplacianInfo`]).

use crate::error::{FmError, Result};
use crate::shape::geometry::{corners, Geometry};
use crate::shape::mesh::{dot, sub, Mesh};
use faer::sparse::{SparseColMat, Triplet};

/// Which mass matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MassKind {
    /// Lumped: each vertex gets a third of the area of its faces (pyFM's `dia_area_mat`). Default.
    Barycentric,
    /// Lumped mixed Voronoi areas (Meyer et al. 2003).
    Voronoi,
    /// The consistent P1 finite-element mass matrix: area/6 on the diagonal, area/12 per edge.
    Full,
}

impl std::str::FromStr for MassKind {
    type Err = FmError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "barycentric" | "lumped" => Ok(MassKind::Barycentric),
            "voronoi" => Ok(MassKind::Voronoi),
            "full" => Ok(MassKind::Full),
            _ => Err(FmError::usage(format!("unknown mass kind '{s}' (expected barycentric, voronoi or full)"))),
        }
    }
}

/// A mass matrix: a diagonal (lumped) or a sparse symmetric one.
#[derive(Debug, Clone)]
pub enum Mass {
    Diagonal(Vec<f64>),
    Full(SparseColMat<usize, f64>),
}

impl Mass {
    /// Lumped vertex areas: the diagonal, or the row sums of the full matrix.
    pub fn lumped(&self) -> Vec<f64> {
        match self {
            Mass::Diagonal(d) => d.clone(),
            Mass::Full(m) => row_sums(m),
        }
    }
    pub fn n(&self) -> usize {
        match self {
            Mass::Diagonal(d) => d.len(),
            Mass::Full(m) => m.nrows(),
        }
    }
}

/// What the assembly had to work around.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LaplacianInfo {
    /// Faces with (numerically) zero area, left out of W and M.
    pub degenerate_faces: usize,
    /// Vertices with zero mass (isolated, or only on degenerate faces).
    pub zero_mass_vertices: usize,
}

/// Stiffness and mass of one mesh.
#[derive(Debug, Clone)]
pub struct Laplacian {
    pub stiffness: SparseColMat<usize, f64>,
    pub mass: Mass,
    pub info: LaplacianInfo,
}

/// The cotangent stiffness matrix W (n x n, CSC, both triangles stored).
pub fn cotan_stiffness(geo: &Geometry<'_>) -> SparseColMat<usize, f64> {
    let mesh = geo.mesh();
    let n = mesh.n_vertices();
    let mut t = Vec::with_capacity(mesh.n_faces() * 12);
    for ((f, cot), &deg) in mesh.faces.iter().zip(geo.cotangents()).zip(geo.degenerate()) {
        if deg {
            continue;
        }
        for k in 0..3 {
            // The angle at corner k is opposite the edge (k+1, k+2).
            let (i, j) = (f[(k + 1) % 3], f[(k + 2) % 3]);
            let w = 0.5 * cot[k];
            t.push(Triplet::new(i, j, -w));
            t.push(Triplet::new(j, i, -w));
            t.push(Triplet::new(i, i, w));
            t.push(Triplet::new(j, j, w));
        }
    }
    SparseColMat::try_new_from_triplets(n, n, &t).expect("valid triplets")
}

/// Lumped barycentric mass: M_ii = sum over faces at i of area/3.
pub fn barycentric_mass(geo: &Geometry<'_>) -> Vec<f64> {
    geo.vertex_areas().to_vec()
}

/// Lumped mixed Voronoi mass (Meyer et al. 2003, fig. 4): Voronoi areas on non-obtuse triangles,
/// area/2 to the obtuse corner and area/4 to the others otherwise. Sums to the total area.
pub fn voronoi_mass(geo: &Geometry<'_>) -> Vec<f64> {
    let mesh = geo.mesh();
    let mut m = vec![0.0; mesh.n_vertices()];
    for (((f, cot), &area), &deg) in mesh.faces.iter().zip(geo.cotangents()).zip(geo.face_areas()).zip(geo.degenerate()) {
        if deg {
            continue;
        }
        let p = corners(mesh, f);
        let obtuse = (0..3).find(|&k| cot[k] < 0.0);
        for k in 0..3 {
            let a = match obtuse {
                Some(o) if o == k => area / 2.0,
                Some(_) => area / 4.0,
                None => {
                    // 1/8 (|e_k,k+1|^2 cot(angle at k+2) + |e_k,k+2|^2 cot(angle at k+1))
                    let e1 = sub(p[(k + 1) % 3], p[k]);
                    let e2 = sub(p[(k + 2) % 3], p[k]);
                    (dot(e1, e1) * cot[(k + 2) % 3] + dot(e2, e2) * cot[(k + 1) % 3]) / 8.0
                }
            };
            m[f[k]] += a;
        }
    }
    m
}

/// Consistent P1 FEM mass matrix (pyFM's `fem_area_mat`).
pub fn full_mass(geo: &Geometry<'_>) -> SparseColMat<usize, f64> {
    let mesh = geo.mesh();
    let n = mesh.n_vertices();
    let mut t = Vec::with_capacity(mesh.n_faces() * 9);
    for ((f, &a), &deg) in mesh.faces.iter().zip(geo.face_areas()).zip(geo.degenerate()) {
        if deg {
            continue;
        }
        for i in 0..3 {
            for j in 0..3 {
                t.push(Triplet::new(f[i], f[j], if i == j { a / 6.0 } else { a / 12.0 }));
            }
        }
    }
    SparseColMat::try_new_from_triplets(n, n, &t).expect("valid triplets")
}

/// Row sums of a CSC matrix (for symmetric matrices, also the column sums).
pub fn row_sums(a: &SparseColMat<usize, f64>) -> Vec<f64> {
    let mut s = vec![0.0; a.nrows()];
    let cp = a.symbolic().col_ptr();
    let ri = a.symbolic().row_idx();
    let v = a.val();
    for j in 0..a.ncols() {
        for p in cp[j]..cp[j + 1] {
            s[ri[p]] += v[p];
        }
    }
    s
}

/// y = A x for a CSC matrix.
pub fn sparse_matvec(a: &SparseColMat<usize, f64>, x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; a.nrows()];
    let cp = a.symbolic().col_ptr();
    let ri = a.symbolic().row_idx();
    let v = a.val();
    for j in 0..a.ncols() {
        let xj = x[j];
        for p in cp[j]..cp[j + 1] {
            y[ri[p]] += v[p] * xj;
        }
    }
    y
}

/// Stiffness and the chosen mass of a validated mesh.
pub fn laplacian(mesh: &Mesh, kind: MassKind) -> Result<Laplacian> {
    mesh.validate()?;
    let geo = Geometry::new(mesh);
    let stiffness = cotan_stiffness(&geo);
    let mass = match kind {
        MassKind::Barycentric => Mass::Diagonal(barycentric_mass(&geo)),
        MassKind::Voronoi => Mass::Diagonal(voronoi_mass(&geo)),
        MassKind::Full => Mass::Full(full_mass(&geo)),
    };
    let lumped = mass.lumped();
    let info = LaplacianInfo {
        degenerate_faces: geo.n_degenerate(),
        zero_mass_vertices: lumped.iter().filter(|&&m| m <= 0.0).count(),
    };
    if info.zero_mass_vertices == mesh.n_vertices() {
        return Err(FmError::input("every face is degenerate (zero area): no Laplacian"));
    }
    Ok(Laplacian { stiffness, mass, info })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    use crate::shape::primitives::tetrahedron as tetra;

    /// A sparse matrix as dense rows (tests only).
    pub(crate) fn dense(a: &SparseColMat<usize, f64>) -> Vec<Vec<f64>> {
        let n = a.nrows();
        let mut d = vec![vec![0.0; n]; n];
        let cp = a.symbolic().col_ptr();
        let ri = a.symbolic().row_idx();
        for j in 0..n {
            for p in cp[j]..cp[j + 1] {
                d[ri[p]][j] += a.val()[p];
            }
        }
        d
    }

    #[test]
    fn tetrahedron_exact_entries() {
        // Corner (0,0,0): three right-angled faces. Edge 0-1 is in faces (0,2,1) and (0,1,3):
        // opposite angles are at vertex 2 and 3, both 45 degrees (cot = 1), so W_01 = -1.
        // Edge 1-2 is in (0,2,1) (angle at 0: 90 deg, cot 0) and the equilateral face (1,2,3)
        // (angle at 3: 60 deg, cot 1/sqrt 3), so W_12 = -1/(2 sqrt 3).
        let w = dense(&cotan_stiffness(&Geometry::new(&tetra())));
        let s3 = 1.0 / (2.0 * 3f64.sqrt());
        assert!((w[0][1] + 1.0).abs() < 1e-14);
        assert!((w[1][2] + s3).abs() < 1e-14);
        assert!((w[0][0] - 3.0).abs() < 1e-14);
        assert!((w[1][1] - (1.0 + 2.0 * s3)).abs() < 1e-14);
        for i in 0..4 {
            assert!(w[i].iter().sum::<f64>().abs() < 1e-14, "W 1 = 0");
            for j in 0..4 {
                assert_eq!(w[i][j], w[j][i], "symmetric");
            }
        }
        let m = barycentric_mass(&Geometry::new(&tetra()));
        let area = 1.5 + 3f64.sqrt() / 2.0;
        assert!((m.iter().sum::<f64>() - area).abs() < 1e-14);
        assert!((m[0] - 0.5).abs() < 1e-14);
        let v = voronoi_mass(&Geometry::new(&tetra()));
        assert!((v.iter().sum::<f64>() - area).abs() < 1e-14);
        let f = row_sums(&full_mass(&Geometry::new(&tetra())));
        assert!((f.iter().sum::<f64>() - area).abs() < 1e-14);
    }

    #[test]
    fn degenerate_face_is_skipped() {
        let mut m = tetra();
        m.vertices.push([2., 0., 0.]);
        m.faces.push([0, 1, 4]); // collinear: zero area
        let l = laplacian(&m, MassKind::Barycentric).unwrap();
        assert_eq!(l.info.degenerate_faces, 1);
        assert_eq!(l.info.zero_mass_vertices, 1);
        let w = dense(&l.stiffness);
        assert!(w.iter().flatten().all(|v| v.is_finite()));
    }
}
