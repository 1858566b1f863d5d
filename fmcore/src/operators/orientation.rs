//! Orientation-preserving operators (Ren, Poulenard, Wonka, Ovsjanikov 2018, "Continuous and
//! orientation-preserving correspondences via functional maps", section 4), as pyFM 1.3.1's
//! `TriMesh.gradient` + `geometry.get_orientation_op` + `FunctionalMapping._compute_orientation_op`.
//!
//! For a function f, the operator `g -> <n x grad f, grad g>` (per vertex: the area-weighted mean
//! over the adjacent faces, pyFM's `inv_area @ W`). In the reduced basis (pyFM: `Phi^T A O Phi`
//! with `A` the lumped mass, whose inverse inside O cancels):
//!
//! `O(f)[i, k] = sum_faces (A_t / 3) (sum_{v in t} phi_i(v)) <n_t x grad_t f, grad_t phi_k>`.
//!
//! Per face t = (v1, v2, v3), with unit normal `n = (v2-v1) x (v3-v1) / |.|` and area A:
//! `grad_t f = (f2 - f1) n x (v1 - v3) / 2A + (f3 - f1) n x (v2 - v1) / 2A` (pyFM's grad_f).
//! Degenerate faces (zero area) contribute nothing (pyFM would produce NaN).

use crate::shape::geometry::Geometry;
use crate::shape::mesh::{cross, dot, Mesh};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef};

/// Per-face weights of the orientation operators: `bw[t][u] = (A_t / 3) grad lambda_u` (pyFM's
/// `Jc_u / 3`, since `Jc_u = A grad lambda_u`), so that `(A/3) <r, grad g> = sum_u g_u <bw[u], r>`.
fn corner_weights(geo: &Geometry<'_>) -> Vec<[[f64; 3]; 3]> {
    geo.hat_gradients().iter().zip(geo.face_areas()).map(|(g, &a)| g.map(|v| v.map(|x| x * (a / 3.0)))).collect()
}

/// Per-face gradient of a vertex function in pyFM's non-symmetric form
/// `(f2 - f1) grad lambda_2 + (f3 - f1) grad lambda_3` (pyFM's `grad_f`), (m, 3), into `out`.
pub fn face_gradient_into(geo: &Geometry<'_>, f: &[f64], out: &mut Vec<[f64; 3]>) {
    let g = geo.hat_gradients();
    out.clear();
    out.extend(geo.mesh().faces.iter().zip(g).map(|(&[a, b, c], g)| {
        let (d2, d3) = (f[b] - f[a], f[c] - f[a]);
        let (u, v) = (g[1], g[2]);
        [d2 * u[0] + d3 * v[0], d2 * u[1] + d3 * v[1], d2 * u[2] + d3 * v[2]]
    }));
}

/// The vertex-vertex pattern of `W(f)` (CSR): row v lists the vertices sharing a face with v,
/// v included; `slot[t]` gives, for face t = (a, b, c), the entries (v, u) for v, u in (a, b, c),
/// row by row.
struct VertexPattern {
    start: Vec<usize>,
    col: Vec<usize>,
    slot: Vec<[u32; 9]>,
}

impl VertexPattern {
    fn new(mesh: &Mesh) -> VertexPattern {
        let n = mesh.n_vertices();
        // Each face adds its three vertices to the rows of its three vertices.
        let mut count = vec![0usize; n + 1];
        for f in &mesh.faces {
            for &v in f {
                count[v + 1] += 3;
            }
        }
        for v in 0..n {
            count[v + 1] += count[v];
        }
        let mut raw = vec![0usize; count[n]];
        let mut fill = count.clone();
        for f in &mesh.faces {
            for &v in f {
                raw[fill[v]..fill[v] + 3].copy_from_slice(f);
                fill[v] += 3;
            }
        }
        let mut start = Vec::with_capacity(n + 1);
        let mut col = Vec::with_capacity(raw.len() / 2);
        start.push(0);
        for v in 0..n {
            let row = &mut raw[count[v]..count[v + 1]];
            row.sort_unstable();
            let s0 = col.len();
            for &u in row.iter() {
                if col.len() == s0 || col[col.len() - 1] != u {
                    col.push(u);
                }
            }
            start.push(col.len());
        }
        let find = |v: usize, u: usize| -> u32 {
            let row = &col[start[v]..start[v + 1]];
            (start[v] + row.partition_point(|&x| x < u)) as u32
        };
        let slot = mesh
            .faces
            .iter()
            .map(|f| {
                let mut s = [0u32; 9];
                for (i, &v) in f.iter().enumerate() {
                    for (j, &u) in f.iter().enumerate() {
                        s[3 * i + j] = find(v, u);
                    }
                }
                s
            })
            .collect();
        VertexPattern { start, col, slot }
    }
}

/// Column c of `z` (g k long, columns contiguous) = `[sum_e vals[e, q] phit[.., col[e]]]_q`
/// over the entries e of row c (`start[c]..start[c + 1]`; `vals` row-major with g columns,
/// `phit` k x n column-major).
#[inline(always)]
fn weighted_rows_body(vals: &[f64], g: usize, start: &[usize], col: &[usize], phit: &[f64], k: usize, z: &mut [f64]) {
    let gk = g * k;
    for (c, out) in z.chunks_exact_mut(gk).take(start.len() - 1).enumerate() {
        out.iter_mut().for_each(|x| *x = 0.0);
        for e in start[c]..start[c + 1] {
            let (s, src) = (&vals[e * g..e * g + g], &phit[col[e] * k..col[e] * k + k]);
            for (&sq, o) in s.iter().zip(out.chunks_exact_mut(k)) {
                for (o, &x) in o.iter_mut().zip(src) {
                    *o += sq * x;
                }
            }
        }
    }
}

crate::numerics::simd::widest_simd!(weighted_rows, weighted_rows_body, (vals: &[f64], g: usize, start: &[usize], col: &[usize], phit: &[f64], k: usize, z: &mut [f64]));

/// Reduced orientation operators `O(w_j) = Phi^T W(w_j) Phi` (k x k) for the columns w_j of `ws`
/// (n x r), on the basis `phi` (n x k). `sign = -1` gives orientation-reversing operators.
pub fn reduced_orientation_ops(geo: &Geometry<'_>, phi: MatRef<'_, f64>, ws: MatRef<'_, f64>, sign: f64) -> Vec<Mat<f64>> {
    // Descriptors per group (they share the reads of Phi) and vertices per block (the block of
    // W Phi stays in cache).
    const GROUP: usize = 4;
    const BLOCK: usize = 128;
    let (n, k, r) = (phi.nrows(), phi.ncols(), ws.ncols());
    let mesh = geo.mesh();
    let (normals, bws) = (geo.face_normals(), corner_weights(geo));
    let pat = VertexPattern::new(mesh);
    let nnz = pat.col.len();
    // Rotated gradients rot_j(t) = n_t x grad_t w_j and the per-face weights
    // s_{j,t,u} = <bw[u], rot_j(t)>: W(w_j)[v, u] = sum_{t ∋ v, u} s_{j,t,u}, a sparse matrix on
    // the vertex adjacency. For a group of g descriptors and a block of vertices:
    // Z = [(W(w_1) Phi)^T; ...; (W(w_g) Phi)^T] restricted to the block (g k x b, column v
    // contiguous), then [O_1^T; ...; O_g^T] += Z Phi[block] (g k x k). The groups are
    // independent: in parallel, each with its own buffers and sequential products (the same
    // arithmetic on any number of threads).
    use rayon::prelude::*;
    let mut phit = vec![0.0; n * k];
    for c in 0..k {
        for (i, &x) in phi.col(c).iter().enumerate() {
            phit[i * k + c] = x;
        }
    }
    let groups: Vec<usize> = (0..r).step_by(GROUP).collect();
    // Buffers per worker, reused from group to group (fresh pages cost ~1.5 us each, and
    // concurrent first touches contend in the kernel).
    let init = || (vec![0.0; nnz * GROUP], vec![0.0; n], Vec::with_capacity(mesh.n_faces()), vec![0.0; GROUP * k * BLOCK.min(n)]);
    // At most one piece of the groups per thread, so one set of buffers each.
    let per_thread = groups.len().div_ceil(crate::numerics::threads::count().max(1));
    let per_group: Vec<Vec<Mat<f64>>> = groups
        .into_par_iter()
        .with_min_len(per_thread.max(1))
        .map_init(init, |(vals, w, grad, z), j0| {
            let g = GROUP.min(r - j0);
            let gk = g * k;
            let vals = &mut vals[..nnz * g];
            vals.iter_mut().for_each(|x| *x = 0.0);
            for q in 0..g {
                for (i, x) in w.iter_mut().enumerate() {
                    *x = ws[(i, j0 + q)];
                }
                face_gradient_into(geo, w, grad);
                for (t, slot) in pat.slot.iter().enumerate() {
                    let rot = cross(normals[t], grad[t]);
                    let bw = &bws[t];
                    let s = [dot(bw[0], rot), dot(bw[1], rot), dot(bw[2], rot)];
                    for (e, &sl) in slot.iter().enumerate() {
                        vals[sl as usize * g + q] += s[e % 3];
                    }
                }
            }
            let mut ot = Mat::<f64>::zeros(gk, k);
            let mut v0 = 0;
            while v0 < n {
                let b = BLOCK.min(n - v0);
                weighted_rows(vals, g, &pat.start[v0..v0 + b + 1], &pat.col, &phit, k, z);
                let zb = MatRef::from_column_major_slice(&z[..gk * b], gk, b);
                matmul(ot.as_mut(), Accum::Add, zb, phi.subrows(v0, b), sign, faer::Par::Seq);
                v0 += b;
            }
            (0..g).map(|q| ot.as_ref().subrows(q * k, k).transpose().to_owned()).collect()
        })
        .collect();
    per_group.into_iter().flatten().collect()
}

/// The full (n x n) operator of pyFM's `get_orientation_op` applied to g, for tests:
/// `(O g)_v = (1 / area_v) sum_{t ∋ v} (A_t / 3) <n_t x grad_t f, grad_t g>`.
pub fn apply_orientation_op(mesh: &Mesh, vertex_area: &[f64], f: &[f64], g: &[f64]) -> Vec<f64> {
    let geo = Geometry::new(mesh);
    let (normals, bws) = (geo.face_normals(), corner_weights(&geo));
    let mut gf = Vec::new();
    face_gradient_into(&geo, f, &mut gf);
    let mut out = vec![0.0; mesh.n_vertices()];
    for (t, &[a, b, c]) in mesh.faces.iter().enumerate() {
        let rot = cross(normals[t], gf[t]);
        let bw = &bws[t];
        let v = dot(bw[0], rot) * g[a] + dot(bw[1], rot) * g[b] + dot(bw[2], rot) * g[c];
        out[a] += v;
        out[b] += v;
        out[c] += v;
    }
    out.iter_mut().zip(vertex_area).for_each(|(o, &m)| *o /= m);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::primitives::grid;

    #[test]
    fn gradient_and_operator_on_linear_functions() {
        let m = grid(6, 5);
        let geo = Geometry::new(&m);
        let fx: Vec<f64> = m.vertices.iter().map(|p| 2.0 * p[0] - 3.0 * p[1]).collect();
        let mut grad = Vec::new();
        face_gradient_into(&geo, &fx, &mut grad);
        for g in grad {
            assert!((g[0] - 2.0).abs() < 1e-12 && (g[1] + 3.0).abs() < 1e-12 && g[2].abs() < 1e-12);
        }
        // f = x, g = y: n x grad f = z x x = y, <y, grad y> = 1 everywhere, so O g = 1 with the
        // lumped areas; and O f = 0 (<n x grad f, grad f> = 0).
        let f: Vec<f64> = m.vertices.iter().map(|p| p[0]).collect();
        let g: Vec<f64> = m.vertices.iter().map(|p| p[1]).collect();
        let area = geo.vertex_areas().to_vec();
        for v in apply_orientation_op(&m, &area, &f, &g) {
            assert!((v - 1.0).abs() < 1e-10, "{v}");
        }
        for v in apply_orientation_op(&m, &area, &f, &f) {
            assert!(v.abs() < 1e-10);
        }
    }

    #[test]
    fn reduced_ops_equal_projection_of_full_operator() {
        // A flat grid with 3 basis functions, and a bent one with 19 and varying normals; both
        // orientations.
        // The last case has an isolated vertex (a zero row of W) and, with 6 descriptors, a
        // group of 4 and one of 2.
        for (nx, ny, k, bend, isolated, r) in [(5, 4, 3, 0.0, false, 2), (9, 7, 19, 0.3, false, 2), (6, 5, 8, 0.2, true, 6)] {
            let mut m = grid(nx, ny);
            if isolated {
                m.vertices.push([5.0, 5.0, 1.0]);
            }
            for p in &mut m.vertices {
                p[2] = bend * (3.0 * p[0]).sin() * (2.0 * p[1]).cos();
            }
            let n = m.n_vertices();
            let phi = Mat::from_fn(n, k, |i, c| ((i * (c + 2)) as f64 * 0.37).sin());
            let ws = Mat::from_fn(n, r, |i, j| ((i + 3 * j) as f64 * 0.21).cos());
            for sign in [1.0, -1.0] {
                let ops = reduced_orientation_ops(&Geometry::new(&m), phi.as_ref(), ws.as_ref(), sign);
                let area = vec![1.0; n]; // unit areas: Phi^T diag(area) O Phi = Phi^T W Phi
                assert_eq!(ops.len(), r);
                for j in 0..r {
                    let w: Vec<f64> = (0..n).map(|i| ws[(i, j)]).collect();
                    for c in 0..k {
                        let pk: Vec<f64> = (0..n).map(|i| phi[(i, c)]).collect();
                        let og = apply_orientation_op(&m, &area, &w, &pk);
                        for i in 0..k {
                            let v: f64 = sign * (0..n).map(|x| phi[(x, i)] * og[x]).sum::<f64>();
                            assert!((ops[j][(i, c)] - v).abs() < 1e-12, "grid {nx}x{ny} k {k}: {} vs {v}", ops[j][(i, c)]);
                        }
                    }
                }
            }
        }
    }
}
