//! Geometric primitives with known spectra, for tests and benchmarks.
//!
//! - [`icosphere`]: unit sphere from a subdivided icosahedron (Laplace-Beltrami eigenvalues
//!   l(l+1), multiplicity 2l+1).
//! - [`grid`]: the flat unit square [0,1]^2 (Neumann eigenvalues pi^2 (m^2 + n^2)).
//! - [`disjoint_union`] / [`two_spheres`]: disconnected meshes (one zero eigenvalue per component).
//! - [`torus`]: a torus of revolution about the z axis (one Killing field: the rotation about z).
//! - [`subdivide`]: split every triangle into s^2 by edge subdivision (same surface, finer mesh).

use crate::shape::mesh::Mesh;
use std::collections::HashMap;

fn normalize(p: [f64; 3]) -> [f64; 3] {
    let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    [p[0] / r, p[1] / r, p[2] / r]
}

/// Unit icosphere: the icosahedron with each triangle split into 4 `subdivisions` times, the new
/// vertices projected onto the sphere. 10 * 4^s + 2 vertices (s = 4: 2562, s = 5: 10242).
/// Faces are oriented outwards.
pub fn icosphere(subdivisions: usize) -> Mesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<[f64; 3]> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|&p| normalize(p))
    .collect();
    let mut f: Vec<[usize; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut mid: HashMap<(usize, usize), usize> = HashMap::new();
        let mut nf = Vec::with_capacity(f.len() * 4);
        let mut midpoint = |a: usize, b: usize, v: &mut Vec<[f64; 3]>| -> usize {
            let key = (a.min(b), a.max(b));
            *mid.entry(key).or_insert_with(|| {
                let (p, q) = (v[a], v[b]);
                v.push(normalize([p[0] + q[0], p[1] + q[1], p[2] + q[2]]));
                v.len() - 1
            })
        };
        for &[a, b, c] in &f {
            let ab = midpoint(a, b, &mut v);
            let bc = midpoint(b, c, &mut v);
            let ca = midpoint(c, a, &mut v);
            nf.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = nf;
    }
    Mesh::new(v, f)
}

/// The corner tetrahedron: vertices 0, e_x, e_y, e_z, outward-oriented faces (three right
/// triangles of area 1/2 and an equilateral one of area sqrt(3)/2).
pub fn tetrahedron() -> Mesh {
    Mesh::new(vec![[0., 0., 0.], [1., 0., 0.], [0., 1., 0.], [0., 0., 1.]], vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
}

/// The flat unit square [0,1]^2 in the z = 0 plane, nx x ny cells, each split into two triangles
/// along the same diagonal; (nx+1)(ny+1) vertices, vertex (i, j) at index j (nx+1) + i.
pub fn grid(nx: usize, ny: usize) -> Mesh {
    assert!(nx >= 1 && ny >= 1);
    let mut v = Vec::with_capacity((nx + 1) * (ny + 1));
    for j in 0..=ny {
        for i in 0..=nx {
            v.push([i as f64 / nx as f64, j as f64 / ny as f64, 0.0]);
        }
    }
    let id = |i: usize, j: usize| j * (nx + 1) + i;
    let mut f = Vec::with_capacity(2 * nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            f.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            f.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    Mesh::new(v, f)
}

/// Flat (nx+1) x (ny+1) grid of the rectangle [0, nx h] x [0, ny h], alternating diagonals
/// (so the mesh is not biased along one diagonal).
pub fn grid_alternating(nx: usize, ny: usize, h: f64) -> Mesh {
    let mut v = Vec::new();
    for j in 0..=ny {
        for i in 0..=nx {
            v.push([i as f64 * h, j as f64 * h, 0.0]);
        }
    }
    let id = |i: usize, j: usize| j * (nx + 1) + i;
    let mut f = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            if (i + j) % 2 == 0 {
                f.push([a, b, c]);
                f.push([a, c, d]);
            } else {
                f.push([a, b, d]);
                f.push([b, c, d]);
            }
        }
    }
    Mesh::new(v, f)
}

/// A torus of revolution about the z axis, tube centre radius `big_r`, tube radius `r`: vertex
/// (i, j) at angle u = 2 pi i / nu about the axis and v = 2 pi j / nv about the tube,
/// `((R + r cos v) cos u, (R + r cos v) sin u, r sin v)`; nu nv vertices, faces oriented outwards.
pub fn torus(nu: usize, nv: usize, big_r: f64, r: f64) -> Mesh {
    assert!(nu >= 3 && nv >= 3 && big_r > r && r > 0.0);
    let tau = 2.0 * std::f64::consts::PI;
    let mut v = Vec::with_capacity(nu * nv);
    for i in 0..nu {
        let u = tau * i as f64 / nu as f64;
        for j in 0..nv {
            let w = tau * j as f64 / nv as f64;
            let rho = big_r + r * w.cos();
            v.push([rho * u.cos(), rho * u.sin(), r * w.sin()]);
        }
    }
    let id = |i: usize, j: usize| (i % nu) * nv + (j % nv);
    let mut f = Vec::with_capacity(2 * nu * nv);
    for i in 0..nu {
        for j in 0..nv {
            f.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            f.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    Mesh::new(v, f)
}

/// The union of several meshes as one mesh (vertex indices offset), without any connection.
pub fn disjoint_union(parts: &[Mesh]) -> Mesh {
    let mut out = Mesh::default();
    for p in parts {
        let off = out.vertices.len();
        out.vertices.extend_from_slice(&p.vertices);
        out.faces.extend(p.faces.iter().map(|f| [f[0] + off, f[1] + off, f[2] + off]));
    }
    out
}

/// A mesh translated by `t`.
pub fn translated(mesh: &Mesh, t: [f64; 3]) -> Mesh {
    Mesh::new(mesh.vertices.iter().map(|p| [p[0] + t[0], p[1] + t[1], p[2] + t[2]]).collect(), mesh.faces.clone())
}

/// Two disjoint unit icospheres, centres 3 apart: a mesh with two connected components.
pub fn two_spheres(subdivisions: usize) -> Mesh {
    let s = icosphere(subdivisions);
    disjoint_union(&[s.clone(), translated(&s, [3.0, 0.0, 0.0])])
}

/// Split every triangle into s^2 similar triangles (each edge cut into s equal pieces, new
/// vertices on the flat triangles, shared along edges). The surface is unchanged.
pub fn subdivide(mesh: &Mesh, s: usize) -> Mesh {
    assert!(s >= 1);
    if s == 1 {
        return mesh.clone();
    }
    let mut v = mesh.vertices.clone();
    // Interior points of each edge, keyed by (min, max), listed from min to max.
    let mut edge_pts: HashMap<(usize, usize), Vec<usize>> = HashMap::new();
    let lerp = |p: [f64; 3], q: [f64; 3], t: f64| [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]), p[2] + t * (q[2] - p[2])];
    let mut faces = Vec::with_capacity(mesh.faces.len() * s * s);
    for &[a, b, c] in &mesh.faces {
        let mut edge = |x: usize, y: usize, v: &mut Vec<[f64; 3]>| -> Vec<usize> {
            let key = (x.min(y), x.max(y));
            let pts = edge_pts
                .entry(key)
                .or_insert_with(|| {
                    (1..s)
                        .map(|t| {
                            v.push(lerp(v[key.0], v[key.1], t as f64 / s as f64));
                            v.len() - 1
                        })
                        .collect()
                })
                .clone();
            if x < y { pts } else { pts.into_iter().rev().collect() }
        };
        let ab = edge(a, b, &mut v);
        let ac = edge(a, c, &mut v);
        let bc = edge(b, c, &mut v);
        let (pa, pb, pc) = (v[a], v[b], v[c]);
        // Lattice point (i, j) = a + i/s (b - a) + j/s (c - a), i + j <= s.
        let mut idx = vec![vec![usize::MAX; s + 1]; s + 1];
        for i in 0..=s {
            for j in 0..=(s - i) {
                let id = match (i, j) {
                    (0, 0) => a,
                    (i, 0) if i == s => b,
                    (0, j) if j == s => c,
                    (i, 0) => ab[i - 1],
                    (0, j) => ac[j - 1],
                    (i, j) if i + j == s => bc[j - 1],
                    (i, j) => {
                        let (u, w) = (i as f64 / s as f64, j as f64 / s as f64);
                        v.push([
                            pa[0] + u * (pb[0] - pa[0]) + w * (pc[0] - pa[0]),
                            pa[1] + u * (pb[1] - pa[1]) + w * (pc[1] - pa[1]),
                            pa[2] + u * (pb[2] - pa[2]) + w * (pc[2] - pa[2]),
                        ]);
                        v.len() - 1
                    }
                };
                idx[i][j] = id;
            }
        }
        for i in 0..s {
            for j in 0..(s - i) {
                faces.push([idx[i][j], idx[i + 1][j], idx[i][j + 1]]);
                if i + j + 1 < s {
                    faces.push([idx[i + 1][j], idx[i + 1][j + 1], idx[i][j + 1]]);
                }
            }
        }
    }
    Mesh::new(v, faces)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_areas() {
        let s = icosphere(4);
        assert_eq!(s.n_vertices(), 2562);
        assert_eq!(s.n_faces(), 5120);
        assert!(s.vertices.iter().all(|p| ((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 1.0).abs() < 1e-14));
        let a = s.total_area();
        assert!((a - 4.0 * std::f64::consts::PI).abs() < 0.02 * a, "{a}");
        // Outward orientation: signed volume positive.
        let vol: f64 = s
            .faces
            .iter()
            .map(|f| crate::shape::mesh::dot(s.vertices[f[0]], crate::shape::mesh::cross(s.vertices[f[1]], s.vertices[f[2]])) / 6.0)
            .sum();
        assert!(vol > 4.0, "{vol}");
        let g = grid(4, 3);
        assert_eq!(g.n_vertices(), 20);
        assert!((g.total_area() - 1.0).abs() < 1e-14);
        let t = two_spheres(1);
        assert_eq!(t.n_vertices(), 84);
        let d = subdivide(&icosphere(0), 5);
        // V - E + F = 2 and 25x the faces.
        assert_eq!(d.n_faces(), 500);
        assert_eq!(d.n_vertices(), 252);
        assert!((d.total_area() - icosphere(0).total_area()).abs() < 1e-12);
    }
}
