//! Functional vector fields (Azencot, Ben-Chen, Chazal, Ovsjanikov 2013; course chapter 6) and
//! their flows as functional maps (course sections 6.2 and 7.6).
//!
//! **Fields.** A tangent vector field is stored per face: `V` (m x 3), one vector in the plane of
//! each face (degenerate faces hold 0). Constructors: [`rotation_field`] (`V(x) = a x x`, the
//! counter-clockwise rotation about the axis `a` through the origin, evaluated at the face
//! centroid), [`gradient_field`] (`grad f`) and [`rotated_gradient_field`] (`n x grad f`, the
//! gradient turned by +90 degrees in each face); [`tangent_projection`] removes the normal part
//! of any given field.
//!
//! **The derivation operator (course section 6.1).** V acts on a function f as the directional
//! derivative `g = V(f) = <grad f, V>`: a face-constant function for a piecewise-linear f. Its
//! Galerkin projection onto the hat functions `lambda_v`, with the lumped mass M, is
//! `M g = W_V f` with
//!
//! `W_V[v, u] = sum_{t ∋ v, u} (A_t / 3) <V_t, grad_t lambda_u>`
//!
//! (`(A_t / 3)` is the integral of the face-constant derivative against `lambda_v` over t with
//! the lumped mass, i.e. `int_t lambda_v <grad f, V> = (A_t/3) <grad_t f, V_t>`). In a basis
//! `Phi` (n x k) with `Phi^T M Phi = I`, the coefficients of g are `Phi^T M g = Phi^T W_V Phi a`
//! for `f = Phi a`, so
//!
//! `D_V[i, j] = sum_t (A_t / 3) (sum_{v in t} phi_i(v)) <V_t, grad_t phi_j>  =  (S^T G)[i, j]`,
//!
//! `S[t, i] = (A_t / 3) sum_{v in t} phi_i(v)`, `G[t, j] = <V_t, grad_t phi_j>` (both m x k):
//! built in O(m k) and multiplied in O(m k^2), never an n x n dense matrix ([`reduced_operator`];
//! [`hat_operator`] gives the sparse `W_V` itself). This is the operator of
//! [`crate::operators::orientation`] with `V = n x grad w`. For a divergence-free field D_V is
//! antisymmetric up to discretisation (`int phi_i V(phi_j) = -int phi_j V(phi_i)`).
//!
//! **Flows (course 6.2).** If `phi_t` is the flow of V, `d/dt (f o phi_t) = V(f o phi_t)`, so the
//! pull-back `f -> f o phi_t` has the functional map `C_t = exp(t D_V)` in the reduced basis. In
//! pyFM's convention (C12 maps functions on shape 1 to shape 2, via `p2p_21`) this is the map with
//! shape 1 = shape 2 = the mesh and `p2p_21(x) = phi_t(x)`. A function *transported* by the flow
//! (moved along with the points, `f_t = f_0 o phi_{-t}`) has coefficients `exp(-t D_V) a_0`
//! ([`expm_multiply`]).
//!
//! **Pushforward (course 6.3).** For a functional map C12 (k2 x k1) and a field V on shape 1, the
//! operator on shape 2 is `C12 D_V C12^+` ([`pushforward`]; `C12^+` the pseudo-inverse, the
//! inverse for a square invertible map).
//!
//! **Reconstruction (course 6.1).** Since `V(x_c) = <grad x_c, V> = V_c` for a coordinate
//! function x_c and a tangent V, the field is recovered from D_V as the tangent projection of
//! `(D_V x, D_V y, D_V z)`: [`reconstruct_field`] (vertex values `Phi D_V Phi^T M X`, averaged
//! over each face and projected onto its plane).
//!
//! **Matrix exponential.** [`expm`]: scaling and squaring with the diagonal Pade approximants of
//! degree 3, 5, 7, 9 or 13 (Higham 2005, "The scaling and squaring method for the matrix
//! exponential revisited", Algorithm 2.3, with its thetas). [`expm_frechet`]: the Frechet
//! derivative `L(A, E)` as the upper-right block of `exp([[A, E], [0, A]])` (Higham 2008,
//! "Functions of Matrices", Theorem 3.6). [`expm_multiply`]: `exp(t A) B` by a truncated Taylor
//! series on `s = ceil(||t A||_1)` sub-steps (each of norm <= 1), without forming `exp(t A)`.

use crate::error::{FmError, Result};
use crate::shape::geometry::Geometry;
use crate::shape::mesh::{cross, dot, Mesh};
use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, MatRef};

/// A face field (m x 3).
pub type FaceField = Vec<[f64; 3]>;

/// The tangent part `V_t - <V_t, n_t> n_t` of a face field (0 on degenerate faces).
pub fn tangent_projection(geo: &Geometry<'_>, v: &[[f64; 3]]) -> FaceField {
    v.iter()
        .zip(geo.face_normals())
        .zip(geo.degenerate())
        .map(|((x, n), &deg)| {
            if deg {
                return [0.0; 3];
            }
            let d = dot(*x, *n);
            [x[0] - d * n[0], x[1] - d * n[1], x[2] - d * n[2]]
        })
        .collect()
}

/// Face centroids (m x 3).
pub fn face_centroids(mesh: &Mesh) -> Vec<[f64; 3]> {
    mesh.faces
        .iter()
        .map(|f| {
            let (a, b, c) = (mesh.vertices[f[0]], mesh.vertices[f[1]], mesh.vertices[f[2]]);
            [0, 1, 2].map(|d| (a[d] + b[d] + c[d]) / 3.0)
        })
        .collect()
}

/// The rotation field about `axis` (through the origin, counter-clockwise seen from the axis tip):
/// `V_t = axis x c_t` at the face centroid c_t, projected onto the face plane. The axis is used
/// as given (its length scales the angular speed: |axis| radians per unit time).
pub fn rotation_field(geo: &Geometry<'_>, axis: [f64; 3]) -> Result<FaceField> {
    let len = dot(axis, axis).sqrt();
    if !(len > 0.0) || !len.is_finite() {
        return Err(FmError::input(format!("rotation axis {axis:?} has zero or non-finite length")));
    }
    let raw: FaceField = face_centroids(geo.mesh()).iter().map(|&c| cross(axis, c)).collect();
    Ok(tangent_projection(geo, &raw))
}

/// `grad f` per face (m x 3) of a vertex function f (n,).
pub fn gradient_field(geo: &Geometry<'_>, f: &[f64]) -> Result<FaceField> {
    check_len(f.len(), geo.mesh().n_vertices(), "function")?;
    Ok(geo.gradient(f))
}

/// `n x grad f` per face (m x 3): the gradient turned by +90 degrees about the face normal.
pub fn rotated_gradient_field(geo: &Geometry<'_>, f: &[f64]) -> Result<FaceField> {
    check_len(f.len(), geo.mesh().n_vertices(), "function")?;
    Ok(geo.gradient(f).iter().zip(geo.face_normals()).map(|(g, n)| cross(*n, *g)).collect())
}

fn check_len(got: usize, want: usize, what: &str) -> Result<()> {
    if got != want {
        return Err(FmError::input(format!("{what} has {got} values but the mesh has {want} vertices")));
    }
    Ok(())
}

/// Check a face field: one finite vector per face.
pub fn check_field(mesh: &Mesh, v: &[[f64; 3]]) -> Result<()> {
    if v.len() != mesh.n_faces() {
        return Err(FmError::input(format!("face field has {} rows but the mesh has {} faces", v.len(), mesh.n_faces())));
    }
    if let Some(t) = v.iter().position(|x| x.iter().any(|c| !c.is_finite())) {
        return Err(FmError::input(format!("face field row {t} is not finite ({:?})", v[t])));
    }
    Ok(())
}

/// Per-face `<V_t, grad_t lambda_u>` for the three corners u (m x 3).
fn corner_derivatives(geo: &Geometry<'_>, v: &[[f64; 3]]) -> Vec<[f64; 3]> {
    geo.hat_gradients().iter().zip(v).map(|(g, x)| [dot(g[0], *x), dot(g[1], *x), dot(g[2], *x)]).collect()
}

/// The sparse Galerkin operator `W_V` (n x n) in the hat basis (module docs): `M^-1 W_V f` is the
/// vertex function `<grad f, V>`, and `Phi^T W_V Phi` is [`reduced_operator`].
pub fn hat_operator(geo: &Geometry<'_>, v: &[[f64; 3]]) -> Result<SparseColMat<usize, f64>> {
    let mesh = geo.mesh();
    check_field(mesh, v)?;
    let w = corner_derivatives(geo, v);
    let mut t = Vec::with_capacity(9 * mesh.n_faces());
    for ((f, wt), &a) in mesh.faces.iter().zip(&w).zip(geo.face_areas()) {
        for &row in f {
            for (c, &col) in f.iter().enumerate() {
                t.push(Triplet::new(row, col, a / 3.0 * wt[c]));
            }
        }
    }
    SparseColMat::try_new_from_triplets(mesh.n_vertices(), mesh.n_vertices(), &t)
        .map_err(|e| FmError::numeric(format!("hat operator: {e:?}")))
}

/// The test side `S[t, i] = (A_t / 3) sum_{v in t} phi_i(v)` (m x k) of [`reduced_operator`],
/// shared by every field on the same basis.
pub struct ReducedBasis<'a, 'g> {
    geo: &'a Geometry<'g>,
    phi: MatRef<'a, f64>,
    /// S, column-major m x k.
    s: Vec<f64>,
    m: usize,
}

impl<'a, 'g> ReducedBasis<'a, 'g> {
    /// `phi` (n x k), M-orthonormal for the lumped mass of the mesh.
    pub fn new(geo: &'a Geometry<'g>, phi: MatRef<'a, f64>) -> Result<Self> {
        let mesh = geo.mesh();
        if phi.nrows() != mesh.n_vertices() {
            return Err(FmError::input(format!(
                "basis has {} rows but the mesh has {} vertices",
                phi.nrows(),
                mesh.n_vertices()
            )));
        }
        let (m, k) = (mesh.n_faces(), phi.ncols());
        let areas = geo.face_areas();
        // Column i of S, one task per column, written in place (column-major m x k).
        use rayon::prelude::*;
        let mut s = vec![0.0; m * k];
        s.par_chunks_mut(m.max(1)).enumerate().for_each(|(i, col)| {
            let p = phi.col(i);
            for ((o, f), &a) in col.iter_mut().zip(&mesh.faces).zip(areas) {
                *o = a / 3.0 * (p[f[0]] + p[f[1]] + p[f[2]]);
            }
        });
        Ok(ReducedBasis { geo, phi, s, m })
    }

    pub fn k(&self) -> usize {
        self.phi.ncols()
    }

    /// `G[t, j] = <V_t, grad_t phi_j>` (m x k, column-major).
    fn derivatives(&self, v: &[[f64; 3]]) -> Vec<f64> {
        let mesh = self.geo.mesh();
        let w = corner_derivatives(self.geo, v);
        let (m, k) = (mesh.n_faces(), self.k());
        use rayon::prelude::*;
        let mut g = vec![0.0; m * k];
        g.par_chunks_mut(m.max(1)).enumerate().for_each(|(j, col)| {
            let p = self.phi.col(j);
            for ((o, f), w) in col.iter_mut().zip(&mesh.faces).zip(&w) {
                *o = w[0] * p[f[0]] + w[1] * p[f[1]] + w[2] * p[f[2]];
            }
        });
        g
    }

    /// `D_V = S^T G` (k x k): coefficients of `<grad f, V>` from those of f (module docs).
    pub fn operator(&self, v: &[[f64; 3]]) -> Result<Mat<f64>> {
        check_field(self.geo.mesh(), v)?;
        let g = self.derivatives(v);
        let (m, k) = (self.m, self.k());
        let s = MatRef::from_column_major_slice(&self.s, m, k);
        Ok(crate::numerics::tall::gemm_tn(s, MatRef::from_column_major_slice(&g, m, k)))
    }
}

/// `D_V` (k x k) of the face field `v` in the basis `phi` (n x k) (module docs), O(m k^2).
pub fn reduced_operator(geo: &Geometry<'_>, phi: MatRef<'_, f64>, v: &[[f64; 3]]) -> Result<Mat<f64>> {
    ReducedBasis::new(geo, phi)?.operator(v)
}

/// The face field of a reduced operator `d` (k x k) on the basis `phi` (n x k, mass `mass`):
/// the tangent projection of the face mean of `Phi d Phi^T M X` (module docs), (m x 3).
pub fn reconstruct_field(geo: &Geometry<'_>, phi: MatRef<'_, f64>, mass: &[f64], d: MatRef<'_, f64>) -> Result<FaceField> {
    let mesh = geo.mesh();
    let (n, k) = phi.shape();
    if n != mesh.n_vertices() || mass.len() != n || d.nrows() != k || d.ncols() != k {
        return Err(FmError::input(format!(
            "reconstruction: basis {n} x {k}, mass {}, operator {} x {} for a mesh of {} vertices",
            mass.len(),
            d.nrows(),
            d.ncols(),
            mesh.n_vertices()
        )));
    }
    let mx = Mat::from_fn(n, 3, |i, c| mass[i] * mesh.vertices[i][c]);
    let a = crate::numerics::tall::gemm_tn(phi, mx.as_ref()); // k x 3
    let da = d * &a;
    let vert = phi * &da; // n x 3
    let raw: FaceField = mesh
        .faces
        .iter()
        .map(|f| [0, 1, 2].map(|c| (vert[(f[0], c)] + vert[(f[1], c)] + vert[(f[2], c)]) / 3.0))
        .collect();
    Ok(tangent_projection(geo, &raw))
}

/// The pushforward `C D C^+` (k2 x k2) of an operator `d` (k1 x k1) on shape 1 by the functional
/// map `c` (k2 x k1) (module docs).
pub fn pushforward(c: MatRef<'_, f64>, d: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let (k2, k1) = c.shape();
    if d.nrows() != k1 || d.ncols() != k1 {
        return Err(FmError::input(format!("pushforward: map is {k2} x {k1} but the operator is {} x {}", d.nrows(), d.ncols())));
    }
    let pinv = c.svd().map_err(|e| FmError::numeric(format!("pushforward: SVD failed ({e:?})")))?.pseudoinverse();
    Ok(c * d * &pinv)
}

/// Largest absolute column sum.
pub fn norm1(a: MatRef<'_, f64>) -> f64 {
    (0..a.ncols()).map(|j| a.col(j).iter().map(|x| x.abs()).sum::<f64>()).fold(0.0, f64::max)
}

fn check_square_finite(a: MatRef<'_, f64>, what: &str) -> Result<()> {
    if a.nrows() != a.ncols() {
        return Err(FmError::input(format!("{what}: matrix is {} x {}, not square", a.nrows(), a.ncols())));
    }
    for j in 0..a.ncols() {
        if a.col(j).iter().any(|x| !x.is_finite()) {
            return Err(FmError::input(format!("{what}: matrix has non-finite entries")));
        }
    }
    Ok(())
}

const PADE3: [f64; 4] = [120.0, 60.0, 12.0, 1.0];
const PADE5: [f64; 6] = [30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0];
const PADE7: [f64; 8] = [17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0];
const PADE9: [f64; 10] =
    [17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0, 110880.0, 3960.0, 90.0, 1.0];
const PADE13: [f64; 14] = [
    64764752532480000.0,
    32382376266240000.0,
    7771770303897600.0,
    1187353796428800.0,
    129060195264000.0,
    10559470521600.0,
    670442572800.0,
    33522128640.0,
    1323241920.0,
    40840800.0,
    960960.0,
    16380.0,
    182.0,
    1.0,
];
/// Higham (2005), Table 2.3: the largest ||A||_1 for which the [m/m] approximant is accurate to
/// the unit roundoff, m = 3, 5, 7, 9, 13.
const THETA: [f64; 5] = [1.495585217958292e-2, 2.539398330063230e-1, 9.504178996162932e-1, 2.097847961257068, 5.371920351148152];

/// `sum_j c_j X_j` of matrices of one shape.
fn lin(terms: &[(f64, &Mat<f64>)]) -> Mat<f64> {
    let (r, c) = terms[0].1.shape();
    let mut out = Mat::<f64>::zeros(r, c);
    for &(w, x) in terms {
        if w != 0.0 {
            out += faer::Scale(w) * x;
        }
    }
    out
}

/// The matrix exponential `exp(A)` (module docs): Higham's (2005) scaling and squaring.
pub fn expm(a: MatRef<'_, f64>) -> Result<Mat<f64>> {
    check_square_finite(a, "expm")?;
    let k = a.nrows();
    let id = Mat::<f64>::identity(k, k);
    if k == 0 {
        return Ok(id);
    }
    let nrm = norm1(a);
    let a = a.to_owned();
    let a2 = &a * &a;
    // Low degrees: U = A sum_{j odd} b_j A^{j-1}, V = sum_{j even} b_j A^j.
    for (idx, b) in [&PADE3[..], &PADE5[..], &PADE7[..], &PADE9[..]].iter().enumerate() {
        if nrm <= THETA[idx] {
            let mut pw = vec![id.clone(), a2.clone()];
            while pw.len() * 2 < b.len() {
                let next = pw.last().unwrap() * &a2;
                pw.push(next);
            }
            let u_in: Vec<(f64, &Mat<f64>)> = pw.iter().enumerate().map(|(i, p)| (b[2 * i + 1], p)).collect();
            let v_in: Vec<(f64, &Mat<f64>)> = pw.iter().enumerate().map(|(i, p)| (b[2 * i], p)).collect();
            let u = &a * lin(&u_in);
            let v = lin(&v_in);
            return pade_ratio(&u, &v, 0);
        }
    }
    // Degree 13 with scaling A / 2^s, ||A / 2^s||_1 <= theta_13.
    let s = if nrm > THETA[4] { (nrm / THETA[4]).log2().ceil().max(0.0) as i32 } else { 0 };
    let sc = 0.5f64.powi(s);
    let a = faer::Scale(sc) * &a;
    let a2 = faer::Scale(sc * sc) * &a2;
    let a4 = &a2 * &a2;
    let a6 = &a4 * &a2;
    let b = &PADE13;
    let u_inner = lin(&[(b[13], &a6), (b[11], &a4), (b[9], &a2)]);
    let u = &a * (&a6 * &u_inner + lin(&[(b[7], &a6), (b[5], &a4), (b[3], &a2), (b[1], &id)]));
    let v_inner = lin(&[(b[12], &a6), (b[10], &a4), (b[8], &a2)]);
    let v = &a6 * &v_inner + lin(&[(b[6], &a6), (b[4], &a4), (b[2], &a2), (b[0], &id)]);
    pade_ratio(&u, &v, s)
}

/// `(V - U)^-1 (V + U)`, squared `s` times.
fn pade_ratio(u: &Mat<f64>, v: &Mat<f64>, s: i32) -> Result<Mat<f64>> {
    let p = v + u;
    let q = v - u;
    let mut r = q.partial_piv_lu().solve(&p);
    for _ in 0..s {
        r = &r * &r;
    }
    if (0..r.ncols()).any(|j| r.col(j).iter().any(|x| !x.is_finite())) {
        return Err(FmError::numeric("expm: result is not finite (matrix norm too large)"));
    }
    Ok(r)
}

/// The Frechet derivative `L(A, E) = d/dh exp(A + h E) |_{h=0}` (module docs), (k x k).
pub fn expm_frechet(a: MatRef<'_, f64>, e: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let k = a.nrows();
    if e.shape() != a.shape() {
        return Err(FmError::input(format!("expm_frechet: A is {} x {} but E is {} x {}", a.nrows(), a.ncols(), e.nrows(), e.ncols())));
    }
    let big = Mat::from_fn(2 * k, 2 * k, |i, j| match (i < k, j < k) {
        (true, true) => a[(i, j)],
        (true, false) => e[(i, j - k)],
        (false, false) => a[(i - k, j - k)],
        (false, true) => 0.0,
    });
    let x = expm(big.as_ref())?;
    Ok(x.as_ref().submatrix(0, k, k, k).to_owned())
}

/// `exp(t A) B` (k x p) without forming `exp(t A)` (module docs): `s = ceil(||t A||_1)`
/// sub-steps, each a Taylor series summed until its terms fall below the unit roundoff.
pub fn expm_multiply(a: MatRef<'_, f64>, t: f64, b: MatRef<'_, f64>) -> Result<Mat<f64>> {
    check_square_finite(a, "expm_multiply")?;
    if b.nrows() != a.nrows() {
        return Err(FmError::input(format!("expm_multiply: A is {} x {} but B has {} rows", a.nrows(), a.ncols(), b.nrows())));
    }
    if !t.is_finite() {
        return Err(FmError::input(format!("expm_multiply: time {t} is not finite")));
    }
    let inf = |m: &Mat<f64>| (0..m.ncols()).map(|j| m.col(j).iter().fold(0.0f64, |x, v| x.max(v.abs()))).fold(0.0, f64::max);
    let steps = (norm1(a) * t.abs()).ceil().max(1.0) as usize;
    let h = t / steps as f64;
    let mut x = b.to_owned();
    for _ in 0..steps {
        let mut term = x.clone();
        let mut sum = x.clone();
        for j in 1..=60 {
            term = faer::Scale(h / j as f64) * (a * &term);
            sum += &term;
            if inf(&term) <= f64::EPSILON * 0.5 * inf(&sum) {
                break;
            }
        }
        x = sum;
    }
    Ok(x)
}


// ---------------------------------------------------------------------------------------------
// Design (course section 6.3): fields in a basis of gradients and rotated gradients.
// ---------------------------------------------------------------------------------------------

/// The design basis of `b` fields from the eigenfunctions `phi` (n x K, the constant phi_0 first):
/// `grad phi_1, n x grad phi_1, grad phi_2, n x grad phi_2, ...`, the first `b` of them (needs
/// `K >= 1 + ceil(b / 2)`).
pub fn design_basis(geo: &Geometry<'_>, phi: MatRef<'_, f64>, b: usize) -> Result<Vec<FaceField>> {
    let need = 1 + b.div_ceil(2);
    if phi.ncols() < need || b == 0 {
        return Err(FmError::input(format!("a basis of {b} fields needs {need} eigenfunctions, {} given", phi.ncols())));
    }
    let mut out = Vec::with_capacity(b);
    for i in 1..need {
        let f: Vec<f64> = phi.col(i).iter().copied().collect();
        let g = gradient_field(geo, &f)?;
        let r: FaceField = g.iter().zip(geo.face_normals()).map(|(g, n)| cross(*n, *g)).collect();
        out.push(g);
        if out.len() < b {
            out.push(r);
        }
    }
    Ok(out)
}

/// What a designed field minimises (`D = D_V(a)` in the reduced basis, `L = diag(evals)`).
#[derive(Debug, Clone, Copy)]
pub enum DesignGoal<'a> {
    /// Killing fields: `||D L - L D||_F^2` (the flow commutes with the Laplacian: an isometry).
    Killing,
    /// Symmetric fields for a symmetry map C_S (k x k): `||D C_S - C_S D||_F^2`.
    Symmetric(MatRef<'a, f64>),
    /// Antisymmetric fields: `||D C_S + C_S D||_F^2`.
    Antisymmetric(MatRef<'a, f64>),
}

/// Designed fields, ascending energy: `energies` (N,), `coeffs` (N x B) in the design basis,
/// normalised `sum_t A_t |V_t|^2 = 1`, `fields` N face fields.
pub struct Design {
    pub energies: Vec<f64>,
    pub coeffs: Mat<f64>,
    pub fields: Vec<FaceField>,
}

/// The `count` fields `V = sum_i a_i B_i` of lowest energy `E(a) = a^T G a` (G the Gram matrix of
/// the residual operators of the basis fields, for `goal`) under `a^T F a = 1`, F the L2 Gram
/// matrix of the basis fields: the generalised eigenproblem `G a = E F a`, solved as the
/// symmetric `F^-1/2 G F^-1/2` (basis directions of F below 1e-12 of its largest dropped).
/// `phi` (n x k) is the reduced basis of the operators, `evals` its eigenvalues.
pub fn design_fields(geo: &Geometry<'_>, phi: MatRef<'_, f64>, evals: &[f64], basis: &[FaceField], goal: DesignGoal<'_>, count: usize) -> Result<Design> {
    use faer::Side;
    let k = phi.ncols();
    if evals.len() < k {
        return Err(FmError::input(format!("{} eigenvalues for a basis of {k}", evals.len())));
    }
    if let DesignGoal::Symmetric(c) | DesignGoal::Antisymmetric(c) = goal {
        if c.nrows() != k || c.ncols() != k {
            return Err(FmError::input(format!("symmetry map is {} x {} but the basis has {k} functions", c.nrows(), c.ncols())));
        }
        check_square_finite(c, "symmetry map")?;
    }
    let b = basis.len();
    let rb = ReducedBasis::new(geo, phi)?;
    let residuals: Vec<Mat<f64>> = basis
        .iter()
        .map(|v| {
            let d = rb.operator(v)?;
            Ok(match goal {
                DesignGoal::Killing => Mat::from_fn(k, k, |p, q| d[(p, q)] * (evals[q] - evals[p])),
                DesignGoal::Symmetric(c) => &d * c - c * &d,
                DesignGoal::Antisymmetric(c) => &d * c + c * &d,
            })
        })
        .collect::<Result<_>>()?;
    let g = Mat::from_fn(b, b, |i, j| {
        let (x, y) = (&residuals[i], &residuals[j]);
        let mut s = 0.0;
        for c in 0..k {
            s += x.col(c).iter().zip(y.col(c).iter()).map(|(a, b)| a * b).sum::<f64>();
        }
        s
    });
    let areas = geo.face_areas();
    let f = Mat::from_fn(b, b, |i, j| basis[i].iter().zip(&basis[j]).zip(areas).map(|((x, y), a)| a * dot(*x, *y)).sum::<f64>());
    let fe = f.self_adjoint_eigen(Side::Lower).map_err(|e| FmError::numeric(format!("field Gram matrix: {e:?}")))?;
    let sv = fe.S().column_vector();
    let smax = (0..b).fold(0.0f64, |m, i| m.max(sv[i]));
    if !(smax > 0.0) {
        return Err(FmError::input("the design basis fields are all zero"));
    }
    let keep: Vec<usize> = (0..b).filter(|&i| sv[i] > 1e-12 * smax).collect();
    if count > keep.len() {
        return Err(FmError::input(format!("{count} fields asked for but the basis spans {} independent fields", keep.len())));
    }
    // W = U_keep S^-1/2 (b x r): a = W y turns a^T F a = 1 into |y| = 1.
    let w = Mat::from_fn(b, keep.len(), |i, j| fe.U()[(i, keep[j])] / sv[keep[j]].sqrt());
    let h = w.transpose() * &g * &w;
    let h = Mat::from_fn(h.nrows(), h.ncols(), |i, j| 0.5 * (h[(i, j)] + h[(j, i)]));
    let he = h.self_adjoint_eigen(Side::Lower).map_err(|e| FmError::numeric(format!("design energy matrix: {e:?}")))?;
    let ev = he.S().column_vector();
    let mut order: Vec<usize> = (0..keep.len()).collect();
    order.sort_by(|&x, &y| ev[x].total_cmp(&ev[y]));
    let mut coeffs = Mat::<f64>::zeros(count, b);
    let mut energies = Vec::with_capacity(count);
    let mut fields = Vec::with_capacity(count);
    for (r, &o) in order.iter().take(count).enumerate() {
        let a = &w * he.U().col(o);
        // Sign: the entry of largest |value| positive (deterministic output).
        let imax = (0..b).fold(0, |m, i| if a[i].abs() > a[m].abs() { i } else { m });
        let sg = if a[imax] < 0.0 { -1.0 } else { 1.0 };
        for i in 0..b {
            coeffs[(r, i)] = sg * a[i];
        }
        energies.push(ev[o].max(0.0));
        let mut v = vec![[0.0; 3]; geo.mesh().n_faces()];
        for (i, bi) in basis.iter().enumerate() {
            let c = coeffs[(r, i)];
            for (x, y) in v.iter_mut().zip(bi) {
                for d in 0..3 {
                    x[d] += c * y[d];
                }
            }
        }
        fields.push(v);
    }
    Ok(Design { energies, coeffs, fields })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::laplacian::{laplacian, MassKind};
    use crate::shape::primitives::icosphere;
    use crate::spectral::eigs::{laplacian_eigs, EigsOptions};
    use std::f64::consts::PI;

    fn sphere_basis(sub: usize, k: usize) -> (Mesh, Mat<f64>, Vec<f64>) {
        let m = icosphere(sub);
        let lap = laplacian(&m, MassKind::Barycentric).unwrap();
        let e = laplacian_eigs(&lap, &EigsOptions::new(k), &mut |_| {}).unwrap();
        (m, e.evecs, lap.mass.lumped())
    }

    fn fro(a: MatRef<'_, f64>) -> f64 {
        a.norm_l2()
    }

    /// Largest absolute entry.
    fn max_abs(a: MatRef<'_, f64>) -> f64 {
        a.norm_max()
    }

    /// The value at q (a unit vector) of the piecewise-linear interpolant of f, on the face of the
    /// sphere mesh hit by the ray through q (searched among the faces around the nearest vertex
    /// and their neighbours).
    fn interpolate(m: &Mesh, vf: &[Vec<usize>], near: usize, q: [f64; 3], f: &dyn Fn(usize) -> f64) -> f64 {
        let mut best = (f64::NEG_INFINITY, 0.0);
        let mut cand: Vec<usize> = vf[near].clone();
        for &t in &vf[near] {
            for &v in &m.faces[t] {
                cand.extend(&vf[v]);
            }
        }
        for t in cand {
            let [a, b, c] = m.faces[t];
            let (pa, pb, pc) = (m.vertices[a], m.vertices[b], m.vertices[c]);
            // q = x pa + y pb + z pc (Cramer), barycentric = (x, y, z) / (x + y + z).
            let det = dot(pa, cross(pb, pc));
            let (x, y, z) = (dot(q, cross(pb, pc)) / det, dot(pa, cross(q, pc)) / det, dot(pa, cross(pb, q)) / det);
            let s = x + y + z;
            let (x, y, z) = (x / s, y / s, z / s);
            let worst = x.min(y).min(z);
            if worst > best.0 {
                best = (worst, x * f(a) + y * f(b) + z * f(c));
            }
            if worst >= -1e-12 {
                return x * f(a) + y * f(b) + z * f(c);
            }
        }
        best.1
    }

    /// The functional map `Phi^T M Phi(R_angle x)` (pull-back by the rotation about e_z).
    fn rotation_fmap(m: &Mesh, phi: MatRef<'_, f64>, mass: &[f64], angle: f64) -> Mat<f64> {
        let (c, s) = (angle.cos(), angle.sin());
        let q: Vec<[f64; 3]> = m.vertices.iter().map(|p| [c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]]).collect();
        let near = crate::knn::kdtree::nearest_kdtree3(&m.vertices, &q);
        let mut vf = vec![Vec::new(); m.n_vertices()];
        for (t, f) in m.faces.iter().enumerate() {
            for &v in f {
                vf[v].push(t);
            }
        }
        let k = phi.ncols();
        let pulled = Mat::from_fn(m.n_vertices(), k, |i, j| mass[i] * interpolate(m, &vf, near[i], q[i], &|v| phi[(v, j)]));
        crate::numerics::tall::gemm_tn(phi, pulled.as_ref())
    }

    #[test]
    fn rotation_on_the_sphere_has_the_analytic_spectrum_and_flow() {
        let k = 16;
        let (m, phi, mass) = sphere_basis(5, k);
        let geo = Geometry::new(&m);
        let v = rotation_field(&geo, [0.0, 0.0, 1.0]).unwrap();
        let d = reduced_operator(&geo, phi.as_ref(), &v).unwrap();
        // Antisymmetry.
        let anti = fro((&d + d.transpose()).as_ref()) / fro(d.as_ref());
        eprintln!("antisymmetry {anti:.2e}");
        assert!(anti < 1e-2, "{anti}");
        // Eigenvalues +-i m with multiplicities 4, 6, 4, 2.
        let ev = d.eigenvalues().unwrap();
        let mut im: Vec<f64> = ev.iter().map(|z| z.im.abs()).collect();
        im.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let want = [0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0, 3.0, 3.0];
        let err_im = im.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let err_re = ev.iter().map(|z| z.re.abs()).fold(0.0, f64::max);
        eprintln!("eigenvalues: max |Im| error {err_im:.2e}, max |Re| {err_re:.2e}");
        assert!(err_im < 2e-2 && err_re < 2e-2, "{im:?} {ev:?}");
        // exp(2 pi D) = I.
        let full = expm((faer::Scale(2.0 * PI) * &d).as_ref()).unwrap();
        let diff = &full - Mat::<f64>::identity(k, k);
        let e_id = max_abs(diff.as_ref());
        eprintln!("exp(2 pi D) - I: max entry {e_id:.2e}, Frobenius {:.2e}", fro(diff.as_ref()));
        assert!(e_id < 0.05, "{e_id}");
        // exp(pi/2 D) = the quarter rotation's functional map.
        let quarter = expm((faer::Scale(PI / 2.0) * &d).as_ref()).unwrap();
        let cq = rotation_fmap(&m, phi.as_ref(), &mass, PI / 2.0);
        let diff = &quarter - &cq;
        let e_q = max_abs(diff.as_ref());
        eprintln!("exp(pi/2 D) - C_rot: max entry {e_q:.2e}, Frobenius {:.2e}", fro(diff.as_ref()));
        assert!(e_q < 0.05, "{e_q}");
        // Transport: f_t = exp(-t D) f_0 equals f_0 o R_{-t} (the function rotated by t).
        let f0 = |p: [f64; 3]| p[0] + 0.5 * p[1] * p[2] + 0.3 * p[0] * p[0] * p[1] - 0.2 * p[2];
        let a0 = crate::numerics::tall::gemm_tn(phi.as_ref(), Mat::from_fn(m.n_vertices(), 1, |i, _| mass[i] * f0(m.vertices[i])).as_ref());
        for t in [0.3, 1.0, 2.5] {
            let at = expm_multiply(d.as_ref(), -t, a0.as_ref()).unwrap();
            let ft = &phi * &at;
            let (c, s) = (t.cos(), t.sin());
            let (mut num, mut den) = (0.0, 0.0);
            for (i, p) in m.vertices.iter().enumerate() {
                let truth = f0([c * p[0] + s * p[1], -s * p[0] + c * p[1], p[2]]);
                num += mass[i] * (ft[(i, 0)] - truth).powi(2);
                den += mass[i] * truth * truth;
            }
            let rel = (num / den).sqrt();
            eprintln!("transport t = {t}: relative L2 error {rel:.2e}");
            assert!(rel < 0.02, "t = {t}: {rel}");
        }
        // Reconstruction: the field comes back from D_V.
        let rec = reconstruct_field(&geo, phi.as_ref(), &mass, d.as_ref()).unwrap();
        let (mut num, mut den) = (0.0, 0.0);
        for ((r, x), a) in rec.iter().zip(&v).zip(geo.face_areas()) {
            let dd = [r[0] - x[0], r[1] - x[1], r[2] - x[2]];
            num += a * dot(dd, dd);
            den += a * dot(*x, *x);
        }
        let rel = (num / den).sqrt();
        eprintln!("reconstruction relative L2 error {rel:.2e}");
        assert!(rel < 1e-2, "{rel}");
    }

    #[test]
    fn eigenvalue_error_shrinks_under_refinement() {
        let mut errs = Vec::new();
        for sub in [3, 4] {
            let (m, phi, _) = sphere_basis(sub, 9);
            let geo = Geometry::new(&m);
            let d = reduced_operator(&geo, phi.as_ref(), &rotation_field(&geo, [0.0, 0.0, 1.0]).unwrap()).unwrap();
            let mut im: Vec<f64> = d.eigenvalues().unwrap().iter().map(|z| z.im.abs()).collect();
            im.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let want = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 2.0, 2.0];
            errs.push(im.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max));
        }
        eprintln!("eigenvalue errors at subdivisions 3, 4: {errs:?}");
        assert!(errs[1] < errs[0], "{errs:?}");
    }

    #[test]
    fn reduced_operator_is_the_projection_of_the_hat_operator() {
        let m = icosphere(2);
        let geo = Geometry::new(&m);
        let n = m.n_vertices();
        let phi = Mat::from_fn(n, 7, |i, c| ((i * (c + 2)) as f64 * 0.37).sin());
        let f: Vec<f64> = m.vertices.iter().map(|p| p[0] * p[1] + (2.0 * p[2]).sin()).collect();
        for v in [
            gradient_field(&geo, &f).unwrap(),
            rotated_gradient_field(&geo, &f).unwrap(),
            rotation_field(&geo, [0.3, -1.0, 2.0]).unwrap(),
        ] {
            let d = reduced_operator(&geo, phi.as_ref(), &v).unwrap();
            let w = hat_operator(&geo, &v).unwrap();
            let wphi = &w * &phi;
            let p = phi.transpose() * &wphi;
            assert!(fro((&d - &p).as_ref()) < 1e-12 * fro(p.as_ref()).max(1.0));
        }
        // The rotated gradient is tangent and orthogonal to the gradient; the derivative of f
        // along n x grad f is 0 (W f = 0 on every vertex up to rounding).
        let g = gradient_field(&geo, &f).unwrap();
        let r = rotated_gradient_field(&geo, &f).unwrap();
        for ((a, b), nrm) in g.iter().zip(&r).zip(geo.face_normals()) {
            assert!(dot(*a, *b).abs() < 1e-12 && dot(*b, *nrm).abs() < 1e-12);
        }
        let w = hat_operator(&geo, &r).unwrap();
        let fm = Mat::from_fn(n, 1, |i, _| f[i]);
        let wf = &w * &fm;
        assert!(fro(wf.as_ref()) < 1e-12);
    }

    #[test]
    fn bad_fields_are_refused() {
        let m = icosphere(1);
        let geo = Geometry::new(&m);
        let phi = Mat::<f64>::zeros(m.n_vertices(), 3);
        assert!(reduced_operator(&geo, phi.as_ref(), &vec![[0.0; 3]; m.n_faces() - 1]).unwrap_err().to_string().contains("faces"));
        let mut v = vec![[0.0; 3]; m.n_faces()];
        v[3][1] = f64::NAN;
        assert!(reduced_operator(&geo, phi.as_ref(), &v).unwrap_err().to_string().contains("row 3"));
        assert!(rotation_field(&geo, [0.0; 3]).is_err());
        assert!(rotation_field(&geo, [f64::NAN, 0.0, 1.0]).is_err());
        assert!(gradient_field(&geo, &[1.0; 5]).is_err());
        let mut a = Mat::<f64>::zeros(3, 3);
        a[(1, 1)] = f64::INFINITY;
        assert!(expm(a.as_ref()).is_err());
        assert!(expm(Mat::<f64>::zeros(2, 3).as_ref()).is_err());
    }

    /// A deterministic test matrix.
    fn test_matrix(k: usize, scale: f64, seed: f64) -> Mat<f64> {
        Mat::from_fn(k, k, |i, j| scale * ((i * 7 + j * 3) as f64 * 0.61 + seed).sin())
    }

    #[test]
    fn expm_against_series_and_known_values() {
        // exp of a rotation generator, of a nilpotent matrix and of a diagonal matrix; each
        // degree of the Pade selection (norms across the thetas).
        let mut r = Mat::<f64>::zeros(2, 2);
        r[(0, 1)] = -1.3;
        r[(1, 0)] = 1.3;
        let e = expm(r.as_ref()).unwrap();
        assert!((e[(0, 0)] - 1.3f64.cos()).abs() < 1e-15 && (e[(1, 0)] - 1.3f64.sin()).abs() < 1e-15);
        for scale in [1e-3, 0.02, 0.1, 0.3, 1.0, 5.0] {
            let a = test_matrix(6, scale, 0.2);
            // Reference: Taylor series of exp(A / 2^8), squared 8 times.
            let b = faer::Scale(1.0 / 256.0) * &a;
            let mut term = Mat::<f64>::identity(6, 6);
            let mut sum = term.clone();
            for j in 1..30 {
                term = faer::Scale(1.0 / j as f64) * (&term * &b);
                sum += &term;
            }
            for _ in 0..8 {
                sum = &sum * &sum;
            }
            let e = expm(a.as_ref()).unwrap();
            let err = fro((&e - &sum).as_ref()) / fro(sum.as_ref());
            assert!(err < 1e-12, "scale {scale}: {err}");
            // expm_multiply agrees.
            let bvec = Mat::from_fn(6, 2, |i, j| (i + 2 * j) as f64 - 2.0);
            let x = expm_multiply(a.as_ref(), 0.7, bvec.as_ref()).unwrap();
            let y = expm((faer::Scale(0.7) * &a).as_ref()).unwrap() * &bvec;
            assert!(fro((&x - &y).as_ref()) < 1e-12 * fro(y.as_ref()), "scale {scale}");
        }
    }

    #[test]
    fn frechet_derivative_matches_finite_differences() {
        for scale in [0.05, 0.5, 3.0] {
            let a = test_matrix(5, scale, 0.4);
            let e = test_matrix(5, 1.0, 1.7);
            let l = expm_frechet(a.as_ref(), e.as_ref()).unwrap();
            let h = 1e-6;
            let plus = expm((&a + faer::Scale(h) * &e).as_ref()).unwrap();
            let minus = expm((&a - faer::Scale(h) * &e).as_ref()).unwrap();
            let fd = faer::Scale(0.5 / h) * (&plus - &minus);
            let err = fro((&l - &fd).as_ref()) / fro(l.as_ref());
            assert!(err < 1e-7, "scale {scale}: {err}");
        }
    }

    #[test]
    fn pushforward_by_an_orthogonal_map_conjugates() {
        let d = test_matrix(4, 1.0, 0.0);
        // A rotation in the (0, 1) plane: C D C^T.
        let mut c = Mat::<f64>::identity(4, 4);
        let (co, si) = (0.6, 0.8);
        c[(0, 0)] = co;
        c[(0, 1)] = -si;
        c[(1, 0)] = si;
        c[(1, 1)] = co;
        let p = pushforward(c.as_ref(), d.as_ref()).unwrap();
        let want = &c * &d * c.transpose();
        assert!(fro((&p - &want).as_ref()) < 1e-12);
    }

    #[test]
    fn killing_fields_on_the_sphere_are_the_three_rotations() {
        let (m, phi, _) = sphere_basis(4, 30);
        let geo = Geometry::new(&m);
        let lap = laplacian(&m, MassKind::Barycentric).unwrap();
        let e = laplacian_eigs(&lap, &EigsOptions::new(30), &mut |_| {}).unwrap();
        let basis = design_basis(&geo, phi.as_ref(), 30).unwrap();
        let d = design_fields(&geo, phi.subcols(0, 16), &e.evals, &basis, DesignGoal::Killing, 6).unwrap();
        eprintln!("sphere Killing energies {:?}", d.energies);
        assert!(d.energies[2] < 1e-3 * d.energies[3], "{:?}", d.energies);
        // Each is a rotation: V = a x x for some a, i.e. V is tangent and |V + n x grad(a.x)| ~ 0;
        // check that V is orthogonal to every gradient field of the basis (divergence-free).
        let areas = geo.face_areas();
        for v in &d.fields[..3] {
            for g in basis.iter().step_by(2) {
                let ip: f64 = v.iter().zip(g).zip(areas).map(|((x, y), a)| a * dot(*x, *y)).sum();
                let ng: f64 = g.iter().zip(areas).map(|(y, a)| a * dot(*y, *y)).sum::<f64>().sqrt();
                assert!(ip.abs() < 1e-2 * ng, "{ip} {ng}");
            }
        }
    }

    #[test]
    fn killing_design_on_a_torus_of_revolution() {
        // The rotation about the axis is the one Killing field; its L2 part in the span of
        // gradients and rotated gradients (what the design basis holds) is measured: most of it
        // is harmonic (dual 1-form r^2 dtheta, whose projection on the harmonic dtheta is the area).
        let m = crate::shape::primitives::torus(96, 48, 1.0, 0.4);
        let geo = Geometry::new(&m);
        let lap = laplacian(&m, MassKind::Barycentric).unwrap();
        let e = laplacian_eigs(&lap, &EigsOptions::new(40), &mut |_| {}).unwrap();
        let basis = design_basis(&geo, e.evecs.as_ref(), 60).unwrap();
        let d = design_fields(&geo, e.evecs.subcols(0, 20), &e.evals, &basis, DesignGoal::Killing, 4).unwrap();
        eprintln!("torus Killing energies (gradient basis) {:?}", d.energies);
        // With the rotation field itself added to the basis, exactly one energy is near zero.
        let mut with_rot = basis.clone();
        with_rot.push(rotation_field(&geo, [0.0, 0.0, 1.0]).unwrap());
        let d = design_fields(&geo, e.evecs.subcols(0, 20), &e.evals, &with_rot, DesignGoal::Killing, 4).unwrap();
        eprintln!("torus Killing energies (basis + rotation) {:?}", d.energies);
        assert!(d.energies[0] < 1e-3 * d.energies[1], "{:?}", d.energies);
    }
}
