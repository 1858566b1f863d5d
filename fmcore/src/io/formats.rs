//! The `.npz` files the tools exchange. Every array is documented in the README.
//!
//! Laplacian (fm-laplace): `W_data W_indices W_indptr W_shape` (scipy CSC, both triangles),
//! `M` (n,) for a lumped mass or `M_data M_indices M_indptr M_shape` for the full one,
//! `vertices` (n, 3) and `faces` (m, 3).
//!
//! Spectrum (fm-eigs): `evals` (k,) ascending, `evecs` (n, k) with Phi^T M Phi = I,
//! `mass` (n,) the lumped vertex areas, and `vertices`/`faces` when known.

use crate::io::npy::{npy_f64, npy_i64, npy_mat, NpzIn, NpzOut};
use crate::error::{check_finite, FmError, Result};
use crate::operators::laplacian::{row_sums, Laplacian, LaplacianInfo, Mass};
use crate::shape::mesh::Mesh;
use crate::spectral::Spectrum;
use faer::sparse::SparseColMat;


fn add_csc(out: &mut NpzOut, prefix: &str, a: &SparseColMat<usize, f64>) {
    let cp: Vec<i64> = a.symbolic().col_ptr().iter().map(|&v| v as i64).collect();
    let ri: Vec<i64> = a.symbolic().row_idx().iter().map(|&v| v as i64).collect();
    out.add(&format!("{prefix}_data"), npy_f64(&[a.val().len()], a.val()));
    out.add(&format!("{prefix}_indices"), npy_i64(&[ri.len()], &ri));
    out.add(&format!("{prefix}_indptr"), npy_i64(&[cp.len()], &cp));
    out.add(&format!("{prefix}_shape"), npy_i64(&[2], &[a.nrows() as i64, a.ncols() as i64]));
}

fn read_csc(z: &mut NpzIn, prefix: &str) -> Result<SparseColMat<usize, f64>> {
    let data = z.req_f64(&format!("{prefix}_data"))?.data;
    let ind = z.req_i64(&format!("{prefix}_indices"))?.data;
    let ptr = z.req_i64(&format!("{prefix}_indptr"))?.data;
    let shape = z.req_i64(&format!("{prefix}_shape"))?.data;
    check_finite(&data, &format!("{prefix}_data"))?;
    if shape.len() != 2 || shape[0] < 0 || shape[1] < 0 {
        return Err(FmError::input(format!("{prefix}_shape must hold two non-negative integers")));
    }
    let (r, c) = (shape[0] as usize, shape[1] as usize);
    if ptr.len() != c + 1 || ind.len() != data.len() || ptr[0] != 0 || *ptr.last().unwrap() as usize != data.len() {
        return Err(FmError::input(format!("{prefix}: inconsistent CSC arrays")));
    }
    let mut t = Vec::with_capacity(data.len());
    for j in 0..c {
        let (a, b) = (ptr[j], ptr[j + 1]);
        if a > b || b as usize > data.len() {
            return Err(FmError::input(format!("{prefix}_indptr is not non-decreasing")));
        }
        for p in a as usize..b as usize {
            let i = ind[p];
            if i < 0 || i as usize >= r {
                return Err(FmError::input(format!("{prefix}_indices has row {i} out of range (0..{r})")));
            }
            t.push(faer::sparse::Triplet::new(i as usize, j, data[p]));
        }
    }
    SparseColMat::try_new_from_triplets(r, c, &t).map_err(|e| FmError::input(format!("{prefix}: {e:?}")))
}

fn add_mesh(out: &mut NpzOut, mesh: &Mesh) {
    out.add("vertices", npy_f64(&[mesh.n_vertices(), 3], &mesh.vertices_flat()));
    out.add("faces", npy_i64(&[mesh.n_faces(), 3], &mesh.faces_flat()));
}

fn read_mesh_arrays(z: &mut NpzIn) -> Result<Option<Mesh>> {
    match (z.f64("vertices")?, z.i64("faces")?) {
        (Some(v), Some(f)) => {
            if v.ndim() != 2 || v.shape[1] != 3 || f.ndim() != 2 || f.shape[1] != 3 {
                return Err(FmError::input("'vertices' and 'faces' must be (n, 3) and (m, 3)"));
            }
            if f.shape[0] == 0 {
                return Ok(None); // a point cloud's Laplacian: no surface to hand on
            }
            Mesh::from_flat(&v.data, &f.data).map(Some)
        }
        _ => Ok(None),
    }
}

/// Serialise a Laplacian (and its mesh) as the fm-laplace `.npz`.
pub fn laplacian_to_npz(lap: &Laplacian, mesh: &Mesh) -> Result<Vec<u8>> {
    laplacian_to_npz_with(lap, mesh, None)
}

/// [`laplacian_to_npz`], with a point cloud's triangle soup as `cloud_triangles` (m, 3) int64.
pub fn laplacian_to_npz_with(lap: &Laplacian, mesh: &Mesh, soup: Option<&[[usize; 3]]>) -> Result<Vec<u8>> {
    let mut out = NpzOut::new();
    add_csc(&mut out, "W", &lap.stiffness);
    match &lap.mass {
        Mass::Diagonal(d) => {
            out.add("M", npy_f64(&[d.len()], d));
        }
        Mass::Full(m) => add_csc(&mut out, "M", m),
    }
    add_mesh(&mut out, mesh);
    if let Some(t) = soup {
        let flat: Vec<i64> = t.iter().flat_map(|f| f.iter().map(|&v| v as i64)).collect();
        out.add("cloud_triangles", npy_i64(&[t.len(), 3], &flat));
    }
    out.to_bytes()
}

/// Read an fm-laplace `.npz`: the Laplacian and, when stored, the mesh.
pub fn laplacian_from_npz(bytes: impl AsRef<[u8]> + Send + Sync + 'static) -> Result<(Laplacian, Option<Mesh>)> {
    let mut z = NpzIn::from_bytes(bytes)?;
    if !z.has("W_data") {
        return Err(FmError::input("not an fm-laplace archive (no W_data array)"));
    }
    let w = read_csc(&mut z, "W")?;
    let n = w.nrows();
    if w.ncols() != n {
        return Err(FmError::input(format!("W is {}x{}, not square", n, w.ncols())));
    }
    let mass = if let Some(m) = z.f64("M")? {
        let m = m.into_vec1("M")?;
        Mass::Diagonal(m)
    } else {
        Mass::Full(read_csc(&mut z, "M")?)
    };
    if mass.n() != n {
        return Err(FmError::input(format!("M has {} rows but W has {n}", mass.n())));
    }
    let lumped = match &mass {
        Mass::Diagonal(d) => d.clone(),
        Mass::Full(m) => row_sums(m),
    };
    check_finite(&lumped, "M")?;
    if lumped.iter().any(|&v| v < 0.0) {
        return Err(FmError::input("M has negative entries"));
    }
    let mesh = read_mesh_arrays(&mut z)?;
    let info = LaplacianInfo { degenerate_faces: 0, zero_mass_vertices: lumped.iter().filter(|&&v| v <= 0.0).count() };
    Ok((Laplacian { stiffness: w, mass, info }, mesh))
}

/// The full-information shape difference file (`fm-shapediff --hat`): `hat` = [1] (int64, the
/// flag), shape 2's full FEM mass `M_*` and cotangent stiffness `W_*` (scipy CSC arrays, as in
/// the Laplacian file) and the shared `faces` (m, 3). The operators `D_A = M1^-1 M2` and
/// `D_C = W1^+ W2` are implied (see `collection::shape_from_operators`).
pub fn hat_sd_to_npz(m2: &SparseColMat<usize, f64>, w2: &SparseColMat<usize, f64>, mesh: &Mesh) -> Result<Vec<u8>> {
    let mut out = NpzOut::new();
    out.add("hat", npy_i64(&[1], &[1]));
    add_csc(&mut out, "M", m2);
    add_csc(&mut out, "W", w2);
    out.add("faces", npy_i64(&[mesh.n_faces(), 3], &mesh.faces_flat()));
    out.to_bytes()
}

/// Read a full-information shape difference file: (M2, W2, faces as stored).
pub fn hat_sd_from_npz(bytes: impl AsRef<[u8]> + Send + Sync + 'static) -> Result<(SparseColMat<usize, f64>, SparseColMat<usize, f64>, Vec<[usize; 3]>)> {
    let mut z = NpzIn::from_bytes(bytes)?;
    match z.i64("hat")? {
        Some(h) if h.data == [1] => {}
        Some(_) => return Err(FmError::input("'hat' must be [1]")),
        None => return Err(FmError::input("not a full-information shape difference (no 'hat' flag; write it with fm-shapediff --hat)")),
    }
    let m = read_csc(&mut z, "M")?;
    let w = read_csc(&mut z, "W")?;
    let f = z.req_i64("faces")?;
    if f.ndim() != 2 || f.shape[1] != 3 {
        return Err(FmError::input("'faces' must be (m, 3)"));
    }
    let n = m.nrows();
    let mut faces = Vec::with_capacity(f.shape[0]);
    for c in f.data.chunks_exact(3) {
        if c.iter().any(|&v| v < 0 || v as usize >= n) {
            return Err(FmError::input(format!("'faces' has a vertex index out of range (0..{n})")));
        }
        faces.push([c[0] as usize, c[1] as usize, c[2] as usize]);
    }
    Ok((m, w, faces))
}

/// The spectrum file (`fm-eigs`): see the module docs for its arrays.
impl Spectrum {
    pub fn to_npz(&self) -> Result<Vec<u8>> {
        let mut out = NpzOut::new();
        out.add("evals", npy_f64(&[self.k()], &self.evals));
        out.add("evecs", npy_mat(self.evecs.as_ref()));
        out.add("mass", npy_f64(&[self.mass.len()], &self.mass));
        if let Some(m) = &self.mesh {
            add_mesh(&mut out, m);
        }
        out.to_bytes()
    }
    /// From the bytes of the `.npz` (a `Vec<u8>` or any owner of them, such as a mapped file).
    pub fn from_npz(bytes: impl AsRef<[u8]> + Send + Sync + 'static) -> Result<Spectrum> {
        Self::from_npz_first(bytes, usize::MAX)
    }
    /// [`Spectrum::from_npz`] keeping only the first `max_k` eigenpairs (all when fewer are
    /// stored): the other eigenvectors are not read.
    pub fn from_npz_first(bytes: impl AsRef<[u8]> + Send + Sync + 'static, max_k: usize) -> Result<Spectrum> {
        let mut z = NpzIn::from_bytes(bytes)?;
        if !z.has("evecs") || !z.has("evals") {
            return Err(FmError::input("not an fm-eigs spectrum (needs 'evals' and 'evecs')"));
        }
        let mut evals = z.req_f64("evals")?.into_vec1("evals")?;
        let (ev, stored) = z.mat_cols("evecs", max_k)?.ok_or_else(|| FmError::input("missing array 'evecs'"))?;
        let (n, k) = ev.shape();
        if stored != evals.len() {
            return Err(FmError::input(format!("evecs has {stored} columns but evals has {} values", evals.len())));
        }
        evals.truncate(k);
        check_finite(&evals, "evals")?;
        for j in 0..k {
            check_finite(ev.col_as_slice(j), "evecs")?;
        }
        let mass = match z.f64("mass")? {
            Some(m) => m.into_vec1("mass")?,
            None => return Err(FmError::input("missing array 'mass'")),
        };
        if mass.len() != n {
            return Err(FmError::input(format!("mass has {} values but evecs has {n} rows", mass.len())));
        }
        check_finite(&mass, "mass")?;
        let mesh = read_mesh_arrays(&mut z)?;
        if let Some(m) = &mesh {
            if m.n_vertices() != n {
                return Err(FmError::input(format!("vertices has {} rows but evecs has {n}", m.n_vertices())));
            }
        }
        Ok(Spectrum { evals, evecs: ev, mass, mesh })
    }
}

/// The two spectra of `make demo` and one of its maps (`out/demo/`), for the ignored timing
/// tests (run `make demo` first).
#[cfg(test)]
pub(crate) fn demo_pair(map: &str) -> (Spectrum, Spectrum, faer::Mat<f64>) {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../out/demo/");
    let spec = |name: &str| Spectrum::from_npz(std::fs::read(format!("{root}{name}.S.npz")).unwrap()).unwrap();
    let c = crate::io::npy::read_npy_mat(&std::fs::read(format!("{root}{map}")).unwrap(), map).unwrap();
    (spec("tr_reg_000"), spec("tr_reg_001"), c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spectrum_read_to_its_first_eigenpairs() {
        let (n, k) = (7, 5);
        let s = Spectrum {
            evals: (0..k).map(|i| i as f64).collect(),
            evecs: faer::Mat::from_fn(n, k, |i, j| (i * k + j) as f64 * 0.1),
            mass: vec![0.5; n],
            mesh: None,
        };
        let bytes = s.to_npz().unwrap();
        let t = Spectrum::from_npz_first(bytes.clone(), 3).unwrap();
        assert_eq!((t.n(), t.k(), t.evals.as_slice()), (n, 3, &s.evals[..3]));
        assert_eq!(t.evecs.as_ref(), s.evecs.as_ref().subcols(0, 3));
        assert_eq!(Spectrum::from_npz_first(bytes, 10).unwrap().evecs, s.evecs);
        // A count mismatch is still seen when only a few columns are read.
        let mut bad = NpzOut::new();
        bad.add("evals", npy_f64(&[4], &s.evals[..4])).add("evecs", npy_mat(s.evecs.as_ref())).add("mass", npy_f64(&[n], &s.mass));
        let err = Spectrum::from_npz_first(bad.to_bytes().unwrap(), 2).unwrap_err().to_string();
        assert!(err.contains("evecs has 5 columns but evals has 4 values"), "{err}");
    }
}
