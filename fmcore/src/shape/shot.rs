//! SHOT-style local descriptors (Tombari, Salti, Di Stefano 2010, "Unique Signatures of
//! Histograms for Local Surface Description"), the descriptor of the non-rigid puzzles paper
//! (Litany et al. 2016; course section 4.3). Being computed from a small neighbourhood, it is
//! the same on a part as on the full shape away from the cut, which WKS is not.
//!
//! At a vertex p with the neighbours q within radius R (kiddo radius query):
//! * local reference frame: the eigenvectors of the weighted covariance
//!   `M = sum_q (R - |q - p|) (q - p)(q - p)^T / sum_q (R - |q - p|)`, x the largest, z the
//!   smallest; x is signed so that `sum_q (R - |q - p|) (q - p) . x >= 0` (the side where the
//!   neighbourhood lies), z so that it agrees with the vertex normal (area-weighted face
//!   normals), `y = z x x`;
//! * histogram: each neighbour q, weighted by its vertex area, adds to the cell of its local
//!   position (azimuth, elevation, radius: `n_azimuth x n_elevation x n_radial` spatial bins)
//!   and of `cos theta = n_q . z` (`n_cos` bins), with linear interpolation in all four
//!   coordinates (azimuth circular) so that the descriptor is continuous in the geometry;
//! * the row is scaled to unit Euclidean norm (a vertex with fewer than 5 neighbours gets 0).
//!
//! The frame turns with the shape, so the descriptor is invariant to rotations and
//! translations (up to rounding, except at a vertex whose covariance has repeated eigenvalues).
//! Cost: one radius query and O(|N(p)|) work per vertex, O(n log n + n |N|) in all.

use crate::error::{FmError, Result};
use crate::shape::mesh::{cross, dot, norm, sub};
use crate::shape::Mesh;
use faer::Mat;
use rayon::prelude::*;

/// Bins of [`shot`].
#[derive(Debug, Clone, Copy)]
pub struct ShotParams {
    pub radius: f64,
    pub n_azimuth: usize,
    pub n_elevation: usize,
    pub n_radial: usize,
    pub n_cos: usize,
}

impl ShotParams {
    pub fn with_radius(radius: f64) -> Self {
        ShotParams { radius, n_azimuth: 4, n_elevation: 2, n_radial: 2, n_cos: 4 }
    }

    pub fn dim(&self) -> usize {
        self.n_azimuth * self.n_elevation * self.n_radial * self.n_cos
    }
}

/// Area-weighted vertex normals (unit; zero at an isolated vertex) and lumped vertex areas.
pub fn vertex_normals_and_areas(mesh: &Mesh) -> (Vec<[f64; 3]>, Vec<f64>) {
    let n = mesh.n_vertices();
    let mut nr = vec![[0.0; 3]; n];
    let mut ar = vec![0.0; n];
    for f in &mesh.faces {
        let [a, b, c] = f.map(|i| mesh.vertices[i]);
        let cr = cross(sub(b, a), sub(c, a));
        let area = 0.5 * norm(cr);
        for &i in f {
            for d in 0..3 {
                nr[i][d] += cr[d];
            }
            ar[i] += area / 3.0;
        }
    }
    for v in nr.iter_mut() {
        let l = norm(*v);
        if l > 0.0 {
            *v = v.map(|x| x / l);
        }
    }
    (nr, ar)
}

/// Eigen-decomposition of a symmetric 3 x 3 matrix by cyclic Jacobi rotations: eigenvalues in
/// descending order and the eigenvectors (rows of the second value).
pub fn sym3_eigen(m: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let mut a = m;
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..50 {
        let off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
        let diag = a[0][0] * a[0][0] + a[1][1] * a[1][1] + a[2][2] * a[2][2];
        if off <= 1e-30 * diag.max(1e-300) {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // A <- J^T A J with J the rotation in the (p, q) plane.
            for k in 0..3 {
                let (akp, akq) = (a[k][p], a[k][q]);
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let (apk, aqk) = (a[p][k], a[q][k]);
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&i, &j| a[j][j].total_cmp(&a[i][i]));
    let vals = idx.map(|i| a[i][i]);
    let vecs = idx.map(|i| [v[0][i], v[1][i], v[2][i]]);
    (vals, vecs)
}

/// Linear interpolation of a coordinate t (in bin units, centres at b + 1/2) onto bins 0..nb:
/// two (bin, weight) pairs; clamped at the ends, or wrapped when `circular`.
fn soft_bin(t: f64, nb: usize, circular: bool) -> [(usize, f64); 2] {
    let s = t - 0.5;
    let b0 = s.floor();
    let w1 = s - b0;
    let b0 = b0 as i64;
    let nbi = nb as i64;
    if circular {
        let i0 = b0.rem_euclid(nbi) as usize;
        let i1 = (b0 + 1).rem_euclid(nbi) as usize;
        [(i0, 1.0 - w1), (i1, w1)]
    } else {
        let i0 = b0.clamp(0, nbi - 1) as usize;
        let i1 = (b0 + 1).clamp(0, nbi - 1) as usize;
        [(i0, 1.0 - w1), (i1, w1)]
    }
}

/// SHOT descriptors of every vertex of `mesh`, (n x dim), rows of unit norm (see the module
/// docs). Errors on a mesh without faces or a radius that is not positive and finite.
pub fn shot(mesh: &Mesh, p: &ShotParams) -> Result<Mat<f64>> {
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    if mesh.faces.is_empty() {
        return Err(FmError::input("SHOT needs a mesh with faces (vertex normals)"));
    }
    if !(p.radius.is_finite() && p.radius > 0.0) {
        return Err(FmError::usage(format!("the SHOT radius must be positive, got {}", p.radius)));
    }
    if p.n_azimuth == 0 || p.n_elevation == 0 || p.n_radial == 0 || p.n_cos == 0 {
        return Err(FmError::usage("every SHOT bin count must be at least 1"));
    }
    let n = mesh.n_vertices();
    let (normals, areas) = vertex_normals_and_areas(mesh);
    let pts = &mesh.vertices;
    let tree = ImmutableKdTree::<f64, 3>::new_from_slice(pts).map_err(|e| FmError::input(format!("kd-tree: {e:?}")))?;
    let r = p.radius;
    let dim = p.dim();
    let rows: Vec<Vec<f64>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let c = pts[i];
            let mut nb: Vec<usize> = tree.query(&c).within::<SquaredEuclidean<f64>>(r * r).unsorted().execute().iter().map(|x| x.item as usize).collect();
            nb.sort_unstable();
            let mut h = vec![0.0; dim];
            if nb.len() < 5 {
                return h;
            }
            // Weighted covariance and the side of the neighbourhood.
            let mut m = [[0.0; 3]; 3];
            let mut wsum = 0.0;
            for &j in &nb {
                let d = sub(pts[j], c);
                let w = r - norm(d);
                wsum += w;
                for a in 0..3 {
                    for b in 0..3 {
                        m[a][b] += w * d[a] * d[b];
                    }
                }
            }
            if wsum <= 0.0 {
                return h;
            }
            let m = m.map(|row| row.map(|x| x / wsum));
            let (_, vecs) = sym3_eigen(m);
            let (mut x, mut z) = (vecs[0], vecs[2]);
            let sx: f64 = nb.iter().map(|&j| {
                let d = sub(pts[j], c);
                (r - norm(d)) * dot(d, x)
            }).sum();
            if sx < 0.0 {
                x = x.map(|t| -t);
            }
            if dot(z, normals[i]) < 0.0 {
                z = z.map(|t| -t);
            }
            let y = cross(z, x);
            let (na, ne, nr, nc) = (p.n_azimuth, p.n_elevation, p.n_radial, p.n_cos);
            for &j in &nb {
                if j == i {
                    continue;
                }
                let d = sub(pts[j], c);
                let (lx, ly, lz) = (dot(d, x), dot(d, y), dot(d, z));
                let rho = norm(d) / r;
                let az = ly.atan2(lx); // (-pi, pi]
                let el = lz.atan2((lx * lx + ly * ly).sqrt()); // [-pi/2, pi/2]
                let cs = dot(normals[j], z).clamp(-1.0, 1.0);
                let ta = (az + std::f64::consts::PI) / (2.0 * std::f64::consts::PI) * na as f64;
                let te = (el + std::f64::consts::FRAC_PI_2) / std::f64::consts::PI * ne as f64;
                let tr = rho * nr as f64;
                let tc = (cs + 1.0) * 0.5 * nc as f64;
                let w = areas[j];
                for (ia, wa) in soft_bin(ta, na, true) {
                    for (ie, we) in soft_bin(te, ne, false) {
                        for (ir, wr) in soft_bin(tr, nr, false) {
                            for (ic, wc) in soft_bin(tc, nc, false) {
                                h[((ia * ne + ie) * nr + ir) * nc + ic] += w * wa * we * wr * wc;
                            }
                        }
                    }
                }
            }
            let l = h.iter().map(|t| t * t).sum::<f64>().sqrt();
            if l > 0.0 {
                h.iter_mut().for_each(|t| *t /= l);
            }
            h
        })
        .collect();
    Ok(Mat::from_fn(n, dim, |i, j| rows[i][j]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_diagonalises() {
        let m = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 1.0]];
        let (vals, vecs) = sym3_eigen(m);
        assert!(vals[0] >= vals[1] && vals[1] >= vals[2]);
        for (l, v) in vals.iter().zip(&vecs) {
            for a in 0..3 {
                let mv: f64 = (0..3).map(|b| m[a][b] * v[b]).sum();
                assert!((mv - l * v[a]).abs() < 1e-12, "{mv} vs {}", l * v[a]);
            }
        }
    }

    #[test]
    fn shot_is_rotation_invariant_on_a_torus() {
        // A torus with deterministic bumps (a perfect torus has mirror-symmetric
        // neighbourhoods, where the sign of x is undetermined).
        let t = crate::shape::primitives::torus(40, 20, 1.0, 0.35);
        let bump = |i: usize, d: usize| 0.02 * ((i * 7 + d * 13) as f64 * 1.618).sin();
        let m = Mesh::new(t.vertices.iter().enumerate().map(|(i, p)| [0, 1, 2].map(|d| p[d] + bump(i, d))).collect(), t.faces.clone());
        // A rotation about an oblique axis plus a translation.
        let (ax, ang) = ([0.48f64, -0.6, 0.64], 0.9f64);
        let l = norm(ax);
        let k = ax.map(|t| t / l);
        let rot = |p: [f64; 3]| {
            let (c, s) = (ang.cos(), ang.sin());
            let kx = cross(k, p);
            let kd = dot(k, p);
            [0, 1, 2].map(|d| p[d] * c + kx[d] * s + k[d] * kd * (1.0 - c) + [0.3, -1.0, 2.0][d])
        };
        let m2 = Mesh::new(m.vertices.iter().map(|&p| rot(p)).collect(), m.faces.clone());
        let p = ShotParams::with_radius(0.3);
        let (a, b) = (shot(&m, &p).unwrap(), shot(&m2, &p).unwrap());
        let mut worst = 0.0f64;
        for i in 0..a.nrows() {
            for j in 0..a.ncols() {
                worst = worst.max((a[(i, j)] - b[(i, j)]).abs());
            }
        }
        assert!(worst < 1e-9, "max difference {worst}");
        // Not trivially zero.
        assert!((0..a.nrows()).all(|i| (0..a.ncols()).map(|j| a[(i, j)] * a[(i, j)]).sum::<f64>() > 0.99));
    }
}
