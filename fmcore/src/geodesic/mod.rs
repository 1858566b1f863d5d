//! Geodesic distances on triangle meshes.
//!
//! [`HeatGeodesic`]: the heat method (Crane, Weischedel, Wardetzky 2013, "Geodesics in heat",
//! ACM TOG 32(5), algorithm 1 and section 3.2) on our cotangent Laplacian
//! ([`crate::operators::laplacian`], W positive semi-definite, lumped barycentric mass M):
//!
//! 1. heat flow for a short time t = h^2 (h the mean edge length): `(M + t W) u = e_s`
//!    (one backward Euler step from the Kronecker delta at the source s);
//! 2. per face, the normalised field `X = -grad u / |grad u|`, with
//!    `grad u = sum_k u_k (N x e_k) / (2 A)` (e_k the edge opposite corner k, counter-clockwise);
//! 3. the integrated divergence at each vertex i,
//!    `b_i = 1/2 sum_faces [cot th_1 (e_1 . X) + cot th_2 (e_2 . X)]`
//!    (e_1, e_2 the edges leaving i, th_1, th_2 the opposite angles);
//! 4. the Poisson problem `L_C phi = b`; our W is `-L_C`, so `W phi = -b`.
//!
//! W is singular (constants per connected component). We regularise: `(W + eps M) phi = -b` with
//! `eps = 1e-10 * tr(W) / tr(M)` (about 1e-10 / h^2). b is orthogonal to the constants of every
//! component (each face's three divergence contributions sum to zero), so this changes phi by a
//! relative O(eps / lambda_1) ~ 1e-6 at most, and mostly adds a constant, which step 5 removes.
//! 5. distances `d = phi - phi_s`, clamped at >= 0 (the heat method's phi is a distance up to a
//!    constant; we fix the constant so that the source is at distance 0).
//!
//! Both matrices are factored once (sparse Cholesky, [`crate::numerics::cholesky`]) in [`HeatGeodesic::new`];
//! [`HeatGeodesic::distances`] solves many sources in batches (multi-column triangular solves).
//!
//! Disconnected meshes: connected components are found by union-find over the non-degenerate
//! faces (the faces the Laplacian uses). Distances between different components are `+inf`.
//! Vertices on no non-degenerate face (isolated, or only on zero-area faces) are components of
//! their own: distance 0 to themselves, `+inf` to everything else.
//!
//! Also here: exact shortest paths on the edge graph ([`dijkstra`], an upper bound of the
//! geodesic distance) and farthest-point sampling ([`farthest_point_sampling`]) on it.

use crate::numerics::cholesky::SparseCholesky;
use crate::error::{FmError, Result};
use crate::operators::laplacian::{barycentric_mass, cotan_stiffness};
use crate::shape::geometry::Geometry;
use crate::shape::mesh::{dot, norm, Mesh};
use crate::shape::topology::components;

pub mod graph;
pub use graph::{dijkstra, farthest_point_sampling, EdgeGraph};
use faer::sparse::{SparseColMat, Triplet};
use faer::Mat;
use rayon::prelude::*;

/// Precomputed heat-method operators of one mesh (both factorisations done once).
pub struct HeatGeodesic {
    n: usize,
    /// Heat time t = h^2.
    pub t: f64,
    /// Poisson regularisation eps (see the module documentation).
    pub eps: f64,
    faces: Vec<[usize; 3]>,
    /// Per face, the gradients of the three hat functions, (N x e_k) / (2A).
    grad: Vec<[[f64; 3]; 3]>,
    /// Per face, the divergence weights: b_{f_k} += w_k . X.
    div: Vec<[[f64; 3]; 3]>,
    heat: SparseCholesky,
    poisson: SparseCholesky,
    comp: Vec<usize>,
    n_comp: usize,
    /// Sources solved together (columns of one multi-right-hand-side solve).
    pub batch: usize,
}

impl std::fmt::Debug for HeatGeodesic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "HeatGeodesic {{ n: {}, t: {}, components: {} }}", self.n, self.t, self.n_comp)
    }
}

impl HeatGeodesic {
    /// Validate the mesh, assemble W and M, factor `M + t W` and `W + eps M`.
    pub fn new(mesh: &Mesh) -> Result<Self> {
        mesh.validate()?;
        let n = mesh.n_vertices();
        let geo = Geometry::new(mesh);
        let h = geo.mean_edge_length();
        if !(h > 0.0) {
            return Err(FmError::input("every face is degenerate (zero area): no geodesic distances"));
        }
        let t = h * h;
        let w = cotan_stiffness(&geo);
        let m = barycentric_mass(&geo);
        let tr_w: f64 = diag(&w).iter().sum();
        let tr_m: f64 = m.iter().sum();
        let eps = 1e-10 * tr_w / tr_m;

        // Assemble both matrices from W's entries plus diagonals. Vertices with zero mass are
        // decoupled (W has no entry there): put 1 on their diagonal so both matrices are SPD.
        let cp = w.symbolic().col_ptr();
        let ri = w.symbolic().row_idx();
        let wv = w.val();
        let mut th = Vec::with_capacity(wv.len() + n);
        let mut tp = Vec::with_capacity(wv.len() + n);
        for j in 0..n {
            for p in cp[j]..cp[j + 1] {
                th.push(Triplet::new(ri[p], j, t * wv[p]));
                tp.push(Triplet::new(ri[p], j, wv[p]));
            }
        }
        for (i, &mi) in m.iter().enumerate() {
            if mi > 0.0 {
                th.push(Triplet::new(i, i, mi));
                tp.push(Triplet::new(i, i, eps * mi));
            } else {
                th.push(Triplet::new(i, i, 1.0));
                tp.push(Triplet::new(i, i, 1.0));
            }
        }
        let a_heat = SparseColMat::try_new_from_triplets(n, n, &th)
            .map_err(|e| FmError::numeric(format!("heat matrix assembly failed: {e:?}")))?;
        let a_pois = SparseColMat::try_new_from_triplets(n, n, &tp)
            .map_err(|e| FmError::numeric(format!("Poisson matrix assembly failed: {e:?}")))?;
        let heat = SparseCholesky::factor(&a_heat).map_err(|e| e.context("heat method (M + tW)"))?;
        let poisson = SparseCholesky::factor(&a_pois).map_err(|e| e.context("heat method (W + eps M)"))?;

        // Only the non-degenerate faces, with their hat gradients and divergence weights.
        let mut faces = Vec::with_capacity(mesh.n_faces());
        let mut grad = Vec::with_capacity(mesh.n_faces());
        let mut divw = Vec::with_capacity(mesh.n_faces());
        for (t, f) in mesh.faces.iter().enumerate() {
            if geo.degenerate()[t] {
                continue;
            }
            faces.push(*f);
            grad.push(geo.hat_gradients()[t]);
            divw.push(geo.divergence_weights()[t]);
        }
        let (comp, n_comp) = components(mesh);
        Ok(HeatGeodesic { n, t, eps, faces, grad, div: divw, heat, poisson, comp, n_comp, batch: 32 })
    }

    pub fn n_vertices(&self) -> usize {
        self.n
    }
    /// Number of connected components (see the module documentation).
    pub fn n_components(&self) -> usize {
        self.n_comp
    }
    /// Component label of every vertex.
    pub fn component_labels(&self) -> &[usize] {
        &self.comp
    }

    /// Error unless every source index is < n.
    pub fn check_sources(&self, sources: &[usize]) -> Result<()> {
        if let Some(&s) = sources.iter().find(|&&s| s >= self.n) {
            return Err(FmError::input(format!("source index {s} out of range (mesh has {} vertices)", self.n)));
        }
        Ok(())
    }

    /// Geodesic distances from each source to every vertex: an (n, s) matrix, column j for
    /// `sources[j]`; 0 at the source, >= 0, `+inf` on other components.
    ///
    /// Panics if a source is out of range (check with [`HeatGeodesic::check_sources`]).
    pub fn distances(&self, sources: &[usize]) -> Mat<f64> {
        let mut out = Mat::<f64>::zeros(self.n, sources.len());
        let b = self.batch.max(1);
        for (k, chunk) in sources.chunks(b).enumerate() {
            let d = self.distances_batch(chunk);
            out.as_mut().subcols_mut(k * b, chunk.len()).copy_from(d.as_ref());
        }
        out
    }

    /// One batch (all sources solved in one multi-column solve).
    fn distances_batch(&self, sources: &[usize]) -> Mat<f64> {
        let (n, s) = (self.n, sources.len());
        for &src in sources {
            assert!(src < n, "source {src} out of range (n = {n})");
        }
        // 1. heat flow
        let mut u = Mat::<f64>::zeros(n, s);
        for (j, &src) in sources.iter().enumerate() {
            u[(src, j)] = 1.0;
        }
        self.heat.solve_in_place(u.as_mut());
        // 2-3. normalised gradient, divergence (right-hand side -b of W phi = -b)
        let mut rhs = vec![0.0f64; n * s];
        rhs.par_chunks_mut(n).enumerate().for_each(|(j, bcol)| {
            let ucol = u.col_as_slice(j);
            for (fi, f) in self.faces.iter().enumerate() {
                let g = &self.grad[fi];
                let (u0, u1, u2) = (ucol[f[0]], ucol[f[1]], ucol[f[2]]);
                let gx = [
                    u0 * g[0][0] + u1 * g[1][0] + u2 * g[2][0],
                    u0 * g[0][1] + u1 * g[1][1] + u2 * g[2][1],
                    u0 * g[0][2] + u1 * g[1][2] + u2 * g[2][2],
                ];
                let l = norm(gx);
                if !(l > 0.0) || !l.is_finite() {
                    continue; // no heat reached this face (another component): X = 0
                }
                let x = [-gx[0] / l, -gx[1] / l, -gx[2] / l];
                let w = &self.div[fi];
                for k in 0..3 {
                    bcol[f[k]] -= dot(w[k], x);
                }
            }
        });
        let mut phi = Mat::from_fn(n, s, |i, j| rhs[j * n + i]);
        drop(rhs);
        // 4. Poisson
        self.poisson.solve_in_place(phi.as_mut());
        // 5. shift, clamp, +inf across components
        for (j, &src) in sources.iter().enumerate() {
            let c = self.comp[src];
            let p0 = phi[(src, j)];
            let col = phi.col_as_slice_mut(j);
            for (i, v) in col.iter_mut().enumerate() {
                *v = if self.comp[i] != c {
                    f64::INFINITY
                } else if i == src {
                    0.0
                } else {
                    (*v - p0).max(0.0)
                };
            }
        }
        phi
    }
}

fn diag(a: &SparseColMat<usize, f64>) -> Vec<f64> {
    let mut d = vec![0.0; a.nrows()];
    let cp = a.symbolic().col_ptr();
    let ri = a.symbolic().row_idx();
    for j in 0..a.ncols() {
        for p in cp[j]..cp[j + 1] {
            if ri[p] == j {
                d[j] += a.val()[p];
            }
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::mesh::{cross, sub};

    use crate::shape::primitives::{grid_alternating as grid, icosphere};

    #[test]
    fn divergence_is_minus_area_weighted_gradient_transpose() {
        // Check the cot-formula divergence weights against the FEM identity w_k = -A g_k.
        let m = icosphere(1);
        let hg = HeatGeodesic::new(&m).unwrap();
        for (fi, f) in hg.faces.iter().enumerate() {
            let p = [m.vertices[f[0]], m.vertices[f[1]], m.vertices[f[2]]];
            let a = 0.5 * norm(cross(sub(p[1], p[0]), sub(p[2], p[0])));
            for k in 0..3 {
                for c in 0..3 {
                    assert!((hg.div[fi][k][c] + a * hg.grad[fi][k][c]).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn flat_grid_close_to_euclidean() {
        let (nx, h) = (60, 1.0 / 60.0);
        let m = grid(nx, nx, h);
        let hg = HeatGeodesic::new(&m).unwrap();
        let centre = 30 * (nx + 1) + 30;
        let corner = 10 * (nx + 1) + 12;
        let d = hg.distances(&[centre, corner]);
        let g = EdgeGraph::new(&m);
        for (j, &s) in [centre, corner].iter().enumerate() {
            let dj = dijkstra(&g, s);
            let ps = m.vertices[s];
            let (mut max_rel, mut sum_rel, mut cnt) = (0.0f64, 0.0, 0);
            for (i, p) in m.vertices.iter().enumerate() {
                let exact = norm(sub(*p, ps));
                // The heat method overestimates by up to ~2% near the corners of the square
                // (its Neumann boundary condition), where Dijkstra is exact (grid diagonals).
                assert!(d[(i, j)] <= dj[i] * 1.03 + 1e-9, "above Dijkstra at {i}: {} vs {}", d[(i, j)], dj[i]);
                // away from the boundary (heat method's boundary effect) and the source
                let border = p[0].min(p[1]).min(1.0 - p[0]).min(1.0 - p[1]);
                if border > 0.15 && exact > 0.1 {
                    let rel = (d[(i, j)] - exact).abs() / exact;
                    max_rel = max_rel.max(rel);
                    sum_rel += rel;
                    cnt += 1;
                }
            }
            let mean = sum_rel / cnt as f64;
            assert!(mean < 0.02 && max_rel < 0.05, "source {s}: mean rel err {mean}, max {max_rel}");
            assert_eq!(d[(s, j)], 0.0);
        }
    }

    #[test]
    fn sphere_close_to_great_circle() {
        let m = icosphere(4); // 2562 vertices, mean edge about 0.076
        let hg = HeatGeodesic::new(&m).unwrap();
        let srcs = [0usize, 17, 1000];
        let d = hg.distances(&srcs);
        let g = EdgeGraph::new(&m);
        for (j, &s) in srcs.iter().enumerate() {
            let dj = dijkstra(&g, s);
            let ps = m.vertices[s];
            let (mut max_abs, mut sum_rel, mut cnt) = (0.0f64, 0.0, 0);
            for (i, p) in m.vertices.iter().enumerate() {
                let exact = dot(*p, ps).clamp(-1.0, 1.0).acos();
                assert!(d[(i, j)] <= dj[i] * 1.01 + 1e-9, "above Dijkstra at {i}: {} vs {}", d[(i, j)], dj[i]);
                max_abs = max_abs.max((d[(i, j)] - exact).abs());
                if exact > 0.2 {
                    sum_rel += (d[(i, j)] - exact).abs() / exact;
                    cnt += 1;
                }
            }
            let mean = sum_rel / cnt as f64;
            assert!(mean < 0.02 && max_abs < 0.05, "source {s}: mean rel err {mean}, max abs err {max_abs}");
        }
    }

    #[test]
    fn batching_does_not_change_results() {
        let m = icosphere(2);
        let mut hg = HeatGeodesic::new(&m).unwrap();
        let srcs: Vec<usize> = (0..m.n_vertices()).step_by(7).collect();
        hg.batch = 5;
        let a = hg.distances(&srcs);
        hg.batch = 1000;
        let b = hg.distances(&srcs);
        assert!((&a - &b).norm_max() < 1e-10);
    }

    #[test]
    fn disconnected_mesh_gives_infinity() {
        let a = icosphere(1);
        let mut m = a.clone();
        let off = a.n_vertices();
        m.vertices.extend(a.vertices.iter().map(|p| [p[0] + 5.0, p[1], p[2]]));
        m.faces.extend(a.faces.iter().map(|f| [f[0] + off, f[1] + off, f[2] + off]));
        m.vertices.push([9.0, 9.0, 9.0]); // isolated vertex
        let hg = HeatGeodesic::new(&m).unwrap();
        assert_eq!(hg.n_components(), 3);
        let iso = m.n_vertices() - 1;
        let d = hg.distances(&[0, off + 3, iso]);
        for i in 0..m.n_vertices() {
            let same0 = i < off;
            assert_eq!(d[(i, 0)].is_finite(), same0);
            assert_eq!(d[(i, 1)].is_finite(), i >= off && i < iso);
            assert_eq!(d[(i, 2)].is_finite(), i == iso);
        }
        // Each component's distances equal those of the sphere alone.
        let d1 = HeatGeodesic::new(&a).unwrap().distances(&[0, 3]);
        for i in 0..off {
            assert!((d[(i, 0)] - d1[(i, 0)]).abs() < 1e-8);
            assert!((d[(off + i, 1)] - d1[(i, 1)]).abs() < 1e-8);
        }
    }

    #[test]
    fn fps_spreads_samples() {
        let m = grid(20, 20, 0.05);
        let g = EdgeGraph::new(&m);
        let (s, near) = farthest_point_sampling(&g, 4, 0);
        assert_eq!(s.len(), 4);
        // the first sample is the corner farthest from vertex 0, the second the opposite one
        assert_eq!(s[0], 20 * 21 + 20);
        assert_eq!(s[1], 0);
        for (v, &k) in near.iter().enumerate() {
            let dv: Vec<f64> = s.iter().map(|&x| dijkstra(&g, x)[v]).collect();
            let best = dv.iter().cloned().fold(f64::INFINITY, f64::min);
            assert!((dv[k] - best).abs() < 1e-12);
        }
    }
}
