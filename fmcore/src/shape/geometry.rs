//! The cached geometry of a mesh: every derived per-face and per-vertex quantity the operators
//! need, computed once on first use and shared by the Laplacian, the orientation operators,
//! geodesics and evaluation (as geometry-central's `require*` quantities).
//!
//! For a face t = (p0, p1, p2), with `N = (p1 - p0) x (p2 - p0)` (|N| = 2A):
//!
//! * degenerate: `|N| <= 2e-12 * (longest edge)^2` or not finite. Degenerate faces add nothing
//!   to any operator: their area, normal, cotangents and gradients are stored as 0.
//! * unit normal `n = N / |N|`; area `A = |N| / 2`.
//! * corner cotangents `cot_k = <u, v> / |u x v|`, u, v the edges leaving corner k (the angle
//!   at corner k is opposite the edge (k+1, k+2)).
//! * hat-function gradients `grad lambda_k = n x (p_{k+2} - p_{k+1}) / 2A`: the gradient of a
//!   vertex function f on the face is `sum_k f_k grad lambda_k`.
//! * divergence weights `D_k = (cot_{k+2} (p_{k+1} - p_k) + cot_{k+1} (p_{k+2} - p_k)) / 2`:
//!   the integrated divergence of a face field X at vertex `v_k` is `sum_t <D_k, X_t>` (the
//!   cotangent formula of Crane et al. 2013, the heat method), the adjoint of the gradient:
//!   `sum_v f_v div(X)_v = -sum_t A_t <grad_t f, X_t>`.
//! * barycentric vertex areas `A_v = sum_{t ∋ v} A_t / 3` (the lumped mass).

use super::mesh::{cross, dot, norm, sub, Mesh};
use std::sync::OnceLock;

/// Relative area below which a face counts as degenerate: twice its area <= 2 EPS (longest edge)^2.
const DEGENERATE_REL_AREA: f64 = 1e-12;

/// The corner positions of a face.
#[inline]
pub fn corners(mesh: &Mesh, f: &[usize; 3]) -> [[f64; 3]; 3] {
    [mesh.vertices[f[0]], mesh.vertices[f[1]], mesh.vertices[f[2]]]
}

/// Whether the triangle `p` is degenerate (module docs).
#[inline]
pub fn is_degenerate(p: [[f64; 3]; 3]) -> bool {
    let a2 = norm(cross(sub(p[1], p[0]), sub(p[2], p[0])));
    let l2 = [sub(p[1], p[0]), sub(p[2], p[1]), sub(p[0], p[2])].iter().map(|e| dot(*e, *e)).fold(0.0, f64::max);
    !(a2 > 2.0 * DEGENERATE_REL_AREA * l2) || !a2.is_finite()
}

/// Cotangents of the three corner angles of a non-degenerate triangle.
#[inline]
fn corner_cotangents(p: [[f64; 3]; 3]) -> [f64; 3] {
    let mut c = [0.0; 3];
    for k in 0..3 {
        let u = sub(p[(k + 1) % 3], p[k]);
        let v = sub(p[(k + 2) % 3], p[k]);
        c[k] = dot(u, v) / norm(cross(u, v));
    }
    c
}

/// A mesh with its derived quantities, each computed on first use (thread-safe).
pub struct Geometry<'m> {
    mesh: &'m Mesh,
    degenerate: OnceLock<Vec<bool>>,
    areas: OnceLock<Vec<f64>>,
    normals: OnceLock<Vec<[f64; 3]>>,
    cotangents: OnceLock<Vec<[f64; 3]>>,
    gradients: OnceLock<Vec<[[f64; 3]; 3]>>,
    div_weights: OnceLock<Vec<[[f64; 3]; 3]>>,
    vertex_areas: OnceLock<Vec<f64>>,
}

impl<'m> Geometry<'m> {
    pub fn new(mesh: &'m Mesh) -> Self {
        Geometry {
            mesh,
            degenerate: OnceLock::new(),
            areas: OnceLock::new(),
            normals: OnceLock::new(),
            cotangents: OnceLock::new(),
            gradients: OnceLock::new(),
            div_weights: OnceLock::new(),
            vertex_areas: OnceLock::new(),
        }
    }

    pub fn mesh(&self) -> &'m Mesh {
        self.mesh
    }

    /// `f(t, corners of t)` for every face t, `zero` for degenerate faces.
    fn per_face<T: Clone>(&self, f: impl Fn(usize, [[f64; 3]; 3]) -> T, zero: T) -> Vec<T> {
        let deg = self.degenerate();
        self.mesh
            .faces
            .iter()
            .enumerate()
            .map(|(t, face)| if deg[t] { zero.clone() } else { f(t, corners(self.mesh, face)) })
            .collect()
    }

    /// Degenerate flag of every face, (m,).
    pub fn degenerate(&self) -> &[bool] {
        self.degenerate.get_or_init(|| self.mesh.faces.iter().map(|f| is_degenerate(corners(self.mesh, f))).collect())
    }

    /// Number of degenerate faces.
    pub fn n_degenerate(&self) -> usize {
        self.degenerate().iter().filter(|&&d| d).count()
    }

    /// Face areas A_t, (m,), 0 for degenerate faces.
    pub fn face_areas(&self) -> &[f64] {
        self.areas.get_or_init(|| self.per_face(|_, p| 0.5 * norm(cross(sub(p[1], p[0]), sub(p[2], p[0]))), 0.0))
    }

    /// Total area (sum of the face areas).
    pub fn total_area(&self) -> f64 {
        self.face_areas().iter().sum()
    }

    /// Unit face normals n_t, (m, 3), 0 for degenerate faces.
    pub fn face_normals(&self) -> &[[f64; 3]] {
        self.normals.get_or_init(|| {
            self.per_face(
                |_, p| {
                    let c = cross(sub(p[1], p[0]), sub(p[2], p[0]));
                    let l = norm(c);
                    [c[0] / l, c[1] / l, c[2] / l]
                },
                [0.0; 3],
            )
        })
    }

    /// Corner cotangents, (m, 3), 0 for degenerate faces.
    pub fn cotangents(&self) -> &[[f64; 3]] {
        self.cotangents.get_or_init(|| self.per_face(|_, p| corner_cotangents(p), [0.0; 3]))
    }

    /// Hat-function gradients `grad lambda_k` per face, (m, 3, 3), 0 for degenerate faces.
    pub fn hat_gradients(&self) -> &[[[f64; 3]; 3]] {
        self.gradients.get_or_init(|| {
            let normals = self.face_normals();
            self.per_face(
                |t, p| {
                    let a2 = norm(cross(sub(p[1], p[0]), sub(p[2], p[0])));
                    let n = normals[t];
                    let mut g = [[0.0; 3]; 3];
                    for k in 0..3 {
                        let x = cross(n, sub(p[(k + 2) % 3], p[(k + 1) % 3]));
                        g[k] = [x[0] / a2, x[1] / a2, x[2] / a2];
                    }
                    g
                },
                [[0.0; 3]; 3],
            )
        })
    }

    /// Divergence weights `D_k` per face, (m, 3, 3) (module docs), 0 for degenerate faces.
    pub fn divergence_weights(&self) -> &[[[f64; 3]; 3]] {
        self.div_weights.get_or_init(|| {
            self.per_face(
                |_, p| {
                    let cot = corner_cotangents(p);
                    let mut d = [[0.0; 3]; 3];
                    for k in 0..3 {
                        let e1 = sub(p[(k + 1) % 3], p[k]);
                        let e2 = sub(p[(k + 2) % 3], p[k]);
                        for c in 0..3 {
                            d[k][c] = 0.5 * (cot[(k + 2) % 3] * e1[c] + cot[(k + 1) % 3] * e2[c]);
                        }
                    }
                    d
                },
                [[0.0; 3]; 3],
            )
        })
    }

    /// Barycentric vertex areas `A_v = sum_{t ∋ v} A_t / 3`, (n,).
    pub fn vertex_areas(&self) -> &[f64] {
        self.vertex_areas.get_or_init(|| {
            let mut m = vec![0.0; self.mesh.n_vertices()];
            for (f, &a) in self.mesh.faces.iter().zip(self.face_areas()) {
                for &v in f {
                    m[v] += a / 3.0;
                }
            }
            m
        })
    }

    /// Per-face gradient of a vertex function, `sum_k f_k grad lambda_k`, (m, 3).
    pub fn gradient(&self, f: &[f64]) -> Vec<[f64; 3]> {
        let mut out = Vec::with_capacity(self.mesh.n_faces());
        self.gradient_into(f, &mut out);
        out
    }

    /// [`Geometry::gradient`] into a reused vector.
    pub fn gradient_into(&self, f: &[f64], out: &mut Vec<[f64; 3]>) {
        let g = self.hat_gradients();
        out.clear();
        out.extend(self.mesh.faces.iter().zip(g).map(|(&[a, b, c], g)| {
            let (fa, fb, fc) = (f[a], f[b], f[c]);
            [0, 1, 2].map(|d| fa * g[0][d] + fb * g[1][d] + fc * g[2][d])
        }));
    }

    /// Integrated divergence of a face field X (m, 3) at every vertex (module docs), (n,).
    pub fn divergence(&self, x: &[[f64; 3]]) -> Vec<f64> {
        let d = self.divergence_weights();
        let mut out = vec![0.0; self.mesh.n_vertices()];
        for ((f, dk), xt) in self.mesh.faces.iter().zip(d).zip(x) {
            for k in 0..3 {
                out[f[k]] += dot(dk[k], *xt);
            }
        }
        out
    }

    /// Mean edge length over the non-degenerate faces (each interior edge counted twice).
    pub fn mean_edge_length(&self) -> f64 {
        let (mut s, mut c) = (0.0, 0usize);
        for (f, &d) in self.mesh.faces.iter().zip(self.degenerate()) {
            if d {
                continue;
            }
            let p = corners(self.mesh, f);
            for k in 0..3 {
                s += norm(sub(p[(k + 1) % 3], p[k]));
                c += 1;
            }
        }
        if c == 0 { 0.0 } else { s / c as f64 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::primitives::{grid, icosphere};

    #[test]
    fn gradient_of_a_linear_function_is_exact_and_divergence_is_its_adjoint() {
        let m = icosphere(2);
        let geo = Geometry::new(&m);
        // On a flat triangle the gradient of a linear function is its tangent projection.
        let g = grid(5, 4);
        let gg = Geometry::new(&g);
        let f: Vec<f64> = g.vertices.iter().map(|p| 2.0 * p[0] - 3.0 * p[1] + 7.0 * p[2]).collect();
        for v in gg.gradient(&f) {
            assert!((v[0] - 2.0).abs() < 1e-12 && (v[1] + 3.0).abs() < 1e-12 && v[2].abs() < 1e-12, "{v:?}");
        }
        // <f, div X> = -sum_t A_t <grad f, X> for any X and f.
        let f: Vec<f64> = m.vertices.iter().map(|p| p[0] * p[1] + p[2]).collect();
        let x: Vec<[f64; 3]> = (0..m.n_faces()).map(|t| [(t as f64).sin(), (t as f64 * 0.7).cos(), 0.3]).collect();
        let lhs: f64 = f.iter().zip(geo.divergence(&x)).map(|(a, b)| a * b).sum();
        let rhs: f64 = -geo.gradient(&f).iter().zip(&x).zip(geo.face_areas()).map(|((g, x), a)| a * dot(*g, *x)).sum::<f64>();
        assert!((lhs - rhs).abs() < 1e-12 * rhs.abs().max(1.0), "{lhs} vs {rhs}");
        // Vertex areas sum to the total area; unit sphere area approaches 4 pi.
        let va: f64 = geo.vertex_areas().iter().sum();
        assert!((va - geo.total_area()).abs() < 1e-12);
        assert!((geo.total_area() / (4.0 * std::f64::consts::PI) - 1.0).abs() < 0.05);
    }
}
