//! Advection of points on a triangle mesh along a tangent face field (course section 7.6: the
//! last step of Corman, Ovsjanikov, Chambolle 2015, Algorithm 4).
//!
//! **Points.** A point on the surface is a [`SurfacePoint`]: a face t and barycentric coordinates
//! `b` (`b_i >= 0`, `sum b_i = 1`), at `x = sum_i b_i p_i`.
//!
//! **Walking.** A displacement d in the plane of face t moves the barycentric coordinates by
//! `db_i = <grad lambda_i, d>` (the hat gradients of the face). The segment is followed inside t
//! until the first coordinate reaches 0 (`s = min_{db_i < 0} b_i / -db_i`); if `s < 1` the point is
//! put on that edge and the rest `(1 - s) d` is *unfolded* into the neighbour face across the
//! edge: with e the unit edge direction, m the in-plane normal of the edge pointing out of t and
//! m' the one pointing into the neighbour, `d' = <d, e> e + <d, m> m'` (a rotation about the edge,
//! which keeps the length and the angle with the edge: a straight line of the unfolded strip).
//! Each crossing costs O(1), a walk O(faces crossed).
//!
//! **Boundaries.** Points never leave the mesh. When a walk reaches a boundary edge, the rest of
//! the displacement loses its component normal to the edge and the point slides along the edge
//! (`d' = <d, e> e`, the projection of the velocity onto the boundary tangent, so a trajectory
//! pushed outwards follows the boundary with the tangential speed). At the end of the edge the
//! walk goes on into the faces around that vertex as usual (into the interior if the direction
//! points there, or onto the next boundary edge, where it is projected again). A point that can
//! neither enter a face nor slide (a corner the direction points out of) stops there; so does a
//! point pushed straight out of an edge (`<d, e> = 0`). On a closed mesh nothing changes.
//!
//! **The field at a point.** The face field `V` (piecewise constant) is made continuous before
//! integrating: vertex values `V(v) = sum_{t ∋ v} A_t V_t / sum_{t ∋ v} A_t`, interpolated
//! linearly in the face and projected onto its plane. (A fourth-order integrator gains nothing on
//! a field with jumps on every edge; on the sphere the interpolated rotation field is O(h^2) from
//! the smooth one, the face-constant one O(h).)
//!
//! **Integration.** `x' = V(x)` for t in [0, T] by RK4 with N equal steps h = T / N. The stages
//! are evaluated at points reached by walking from the step's start x: `k1 = V(x)`,
//! `k2 = V(x + h/2 k1)`, `k3 = V(x + h/2 k2)`, `k4 = V(x + h k3)` ("+" = walk); a stage vector found
//! in another face is brought into the plane of x's face by projection, keeping its length; the
//! step walks `h/6 (k1 + 2 k2 + 2 k3 + k4)`. Cost O(N) walks per point, points in parallel.

use crate::error::{FmError, Result};
use crate::shape::geometry::Geometry;
use crate::shape::mesh::{cross, dot, norm, sub};
use std::collections::HashMap;

/// A point on a mesh: a face and barycentric coordinates of its three corners.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfacePoint {
    pub face: usize,
    pub bary: [f64; 3],
}

/// Most face crossings of one walk (a guard against cycling around a vertex hit exactly).
const MAX_CROSSINGS: usize = 100_000;

/// Most exits in a row that move a point by nothing (turning around a vertex it sits on) before
/// the walk stops there (a boundary corner it cannot leave in the direction of the walk).
const MAX_STALLS: usize = 64;

/// A face field on a mesh, ready for advection: the face adjacency and the vertex field.
pub struct Advector<'a, 'g> {
    geo: &'a Geometry<'g>,
    /// `nb[t][i]`: the face across the edge opposite corner i of t (None on a boundary or a
    /// non-manifold edge).
    nb: Vec<[Option<usize>; 3]>,
    /// Faces around each vertex.
    vf: Vec<Vec<usize>>,
    /// Area-weighted vertex average of the face field.
    vfield: Vec<[f64; 3]>,
}

/// `a + s b`.
fn axpy(a: [f64; 3], s: f64, b: [f64; 3]) -> [f64; 3] {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

fn scale(s: f64, a: [f64; 3]) -> [f64; 3] {
    [s * a[0], s * a[1], s * a[2]]
}

impl<'a, 'g> Advector<'a, 'g> {
    /// The advector of the face field `v` (m x 3, tangent) on the mesh of `geo`.
    pub fn new(geo: &'a Geometry<'g>, v: &[[f64; 3]]) -> Result<Self> {
        let mesh = geo.mesh();
        crate::operators::vector_field::check_field(mesh, v)?;
        let (n, m) = (mesh.n_vertices(), mesh.n_faces());
        let mut edges: HashMap<(usize, usize), Vec<(usize, usize)>> = HashMap::with_capacity(3 * m / 2 + 1);
        let mut vf = vec![Vec::new(); n];
        for (t, f) in mesh.faces.iter().enumerate() {
            for i in 0..3 {
                let (a, b) = (f[(i + 1) % 3], f[(i + 2) % 3]);
                edges.entry((a.min(b), a.max(b))).or_default().push((t, i));
                vf[f[i]].push(t);
            }
        }
        let mut nb = vec![[None; 3]; m];
        for list in edges.values() {
            if let [(t1, i1), (t2, i2)] = list[..] {
                nb[t1][i1] = Some(t2);
                nb[t2][i2] = Some(t1);
            }
        }
        let areas = geo.face_areas();
        let vfield = vf
            .iter()
            .map(|faces| {
                let (mut s, mut w) = ([0.0; 3], 0.0);
                for &t in faces {
                    s = axpy(s, areas[t], v[t]);
                    w += areas[t];
                }
                if w > 0.0 { scale(1.0 / w, s) } else { [0.0; 3] }
            })
            .collect();
        Ok(Advector { geo, nb, vf, vfield })
    }

    /// The position `sum_i b_i p_i` of a surface point.
    pub fn position(&self, p: &SurfacePoint) -> [f64; 3] {
        let mesh = self.geo.mesh();
        let f = mesh.faces[p.face];
        let mut x = [0.0; 3];
        for c in 0..3 {
            x = axpy(x, p.bary[c], mesh.vertices[f[c]]);
        }
        x
    }

    /// The corner of the point's face nearest to it (Euclidean).
    pub fn nearest_vertex(&self, p: &SurfacePoint) -> usize {
        let mesh = self.geo.mesh();
        let x = self.position(p);
        let f = mesh.faces[p.face];
        *f.iter().min_by(|&&a, &&b| norm(sub(mesh.vertices[a], x)).total_cmp(&norm(sub(mesh.vertices[b], x)))).unwrap()
    }

    /// Project `d` onto the plane of face t.
    fn project(&self, t: usize, d: [f64; 3]) -> [f64; 3] {
        let n = self.geo.face_normals()[t];
        axpy(d, -dot(d, n), n)
    }

    /// The (continuous) field at a point, in the plane of its face (module docs).
    pub fn field_at(&self, p: &SurfacePoint) -> [f64; 3] {
        let f = self.geo.mesh().faces[p.face];
        let mut v = [0.0; 3];
        for c in 0..3 {
            v = axpy(v, p.bary[c], self.vfield[f[c]]);
        }
        self.project(p.face, v)
    }

    /// The vertex `v` as a surface point, on the face around it into which `dir` points (the
    /// first face when `dir` is 0 or points into none, e.g. on a boundary).
    pub fn vertex_point(&self, v: usize, dir: [f64; 3]) -> Result<SurfacePoint> {
        let mesh = self.geo.mesh();
        let faces = self.vf.get(v).ok_or_else(|| FmError::input(format!("vertex {v} out of range")))?;
        let &first = faces.first().ok_or_else(|| FmError::input(format!("vertex {v} is on no face")))?;
        let grads = self.geo.hat_gradients();
        let mut best = (f64::NEG_INFINITY, first);
        for &t in faces {
            let d = self.project(t, dir);
            let c = mesh.faces[t].iter().position(|&u| u == v).unwrap();
            // Moving into t: the coordinates of the two other corners grow.
            let worst = dot(grads[t][(c + 1) % 3], d).min(dot(grads[t][(c + 2) % 3], d));
            if worst > best.0 {
                best = (worst, t);
            }
        }
        let t = best.1;
        let c = mesh.faces[t].iter().position(|&u| u == v).unwrap();
        let mut bary = [0.0; 3];
        bary[c] = 1.0;
        Ok(SurfacePoint { face: t, bary })
    }

    /// The vertex `v` as a surface point oriented along the field there ([`Self::vertex_point`]).
    pub fn start_at_vertex(&self, v: usize) -> Result<SurfacePoint> {
        let dir = self.vfield.get(v).copied().unwrap_or([0.0; 3]);
        self.vertex_point(v, dir)
    }

    /// Walk from `p` by the displacement `d` (projected onto the plane of p's face), unfolding
    /// across edges (module docs).
    pub fn walk(&self, p: &SurfacePoint, d: [f64; 3]) -> SurfacePoint {
        let mesh = self.geo.mesh();
        let grads = self.geo.hat_gradients();
        let (mut t, mut b) = (p.face, p.bary);
        let mut d = self.project(t, d);
        // The boundary edge of t the point slides along (its coordinate stays 0), and the number
        // of exits in a row that moved the point by nothing.
        let mut slide: Option<usize> = None;
        let mut stalls = 0;
        for _ in 0..MAX_CROSSINGS {
            let g = grads[t];
            let mut db = [dot(g[0], d), dot(g[1], d), dot(g[2], d)];
            if let Some(i) = slide {
                db[i] = 0.0;
            }
            let (mut s, mut exit) = (1.0, None);
            for i in 0..3 {
                if db[i] < 0.0 {
                    let si = (b[i].max(0.0)) / -db[i];
                    if si < s {
                        (s, exit) = (si, Some(i));
                    }
                }
            }
            for i in 0..3 {
                b[i] = (b[i] + s * db[i]).max(0.0);
            }
            let Some(i) = exit else {
                return SurfacePoint { face: t, bary: normalized(b) };
            };
            b[i] = 0.0;
            b = normalized(b);
            stalls = if s > 0.0 { 0 } else { stalls + 1 };
            if stalls > MAX_STALLS {
                // Pinned at a corner: no face to enter and no boundary edge to slide along.
                return SurfacePoint { face: t, bary: b };
            }
            let rest = scale(1.0 - s, d);
            let f = mesh.faces[t];
            let (vj, vk) = (f[(i + 1) % 3], f[(i + 2) % 3]);
            let (pj, pk, pi) = (mesh.vertices[vj], mesh.vertices[vk], mesh.vertices[f[i]]);
            let Some(t2) = self.nb[t][i] else {
                // A boundary edge: drop the normal part of the rest and slide along the edge.
                let el = norm(sub(pk, pj));
                if !(el > 0.0) {
                    return SurfacePoint { face: t, bary: b };
                }
                let e = scale(1.0 / el, sub(pk, pj));
                d = scale(dot(rest, e), e);
                if !(norm(d) > 0.0) {
                    return SurfacePoint { face: t, bary: b };
                }
                slide = Some(i);
                continue;
            };
            slide = None;
            let f2 = mesh.faces[t2];
            let Some(q) = f2.iter().copied().find(|&u| u != vj && u != vk) else {
                return SurfacePoint { face: t, bary: b };
            };
            let el = norm(sub(pk, pj));
            if !(el > 0.0) {
                return SurfacePoint { face: t, bary: b };
            }
            let e = scale(1.0 / el, sub(pk, pj));
            // In-plane edge normals: m out of t, m2 into t2.
            let mut m = cross(e, self.geo.face_normals()[t]);
            if dot(m, sub(pi, pj)) > 0.0 {
                m = scale(-1.0, m);
            }
            let mut m2 = cross(e, self.geo.face_normals()[t2]);
            if dot(m2, sub(mesh.vertices[q], pj)) < 0.0 {
                m2 = scale(-1.0, m2);
            }
            d = axpy(scale(dot(rest, e), e), dot(rest, m), m2);
            let mut b2 = [0.0; 3];
            for (c, &u) in f2.iter().enumerate() {
                b2[c] = if u == vj {
                    b[(i + 1) % 3]
                } else if u == vk {
                    b[(i + 2) % 3]
                } else {
                    0.0
                };
            }
            (t, b) = (t2, normalized(b2));
            if norm(d) == 0.0 {
                break;
            }
        }
        SurfacePoint { face: t, bary: b }
    }

    /// A vector found at `from` brought into the plane of face `to` (projection, length kept).
    fn carry(&self, v: [f64; 3], from: usize, to: usize) -> [f64; 3] {
        if from == to {
            return v;
        }
        let p = self.project(to, v);
        let (lp, lv) = (norm(p), norm(v));
        if lp > 1e-12 * lv { scale(lv / lp, p) } else { [0.0; 3] }
    }

    /// One RK4 step of length `h` from `p` (module docs).
    pub fn rk4_step(&self, p: &SurfacePoint, h: f64) -> SurfacePoint {
        let t = p.face;
        let k1 = self.field_at(p);
        let stage = |k: [f64; 3], c: f64| {
            let q = self.walk(p, scale(c * h, k));
            self.carry(self.field_at(&q), q.face, t)
        };
        let k2 = stage(k1, 0.5);
        let k3 = stage(k2, 0.5);
        let k4 = stage(k3, 1.0);
        let mut d = axpy(k1, 2.0, k2);
        d = axpy(d, 2.0, k3);
        d = axpy(d, 1.0, k4);
        self.walk(p, scale(h / 6.0, d))
    }

    /// `p` advected for the time `time` in `steps` RK4 steps.
    pub fn advect(&self, p: &SurfacePoint, time: f64, steps: usize) -> SurfacePoint {
        let steps = steps.max(1);
        let h = time / steps as f64;
        let mut q = *p;
        for _ in 0..steps {
            q = self.rk4_step(&q, h);
        }
        q
    }

    /// Every vertex in `starts` (of this mesh) advected for `time` ([`Self::advect`]), in
    /// parallel.
    pub fn advect_vertices(&self, starts: &[usize], time: f64, steps: usize) -> Result<Vec<SurfacePoint>> {
        use rayon::prelude::*;
        starts.par_iter().map(|&v| Ok(self.advect(&self.start_at_vertex(v)?, time, steps))).collect()
    }

    /// Every surface point in `starts` advected for `time` ([`Self::advect`]), in parallel.
    pub fn advect_points(&self, starts: &[SurfacePoint], time: f64, steps: usize) -> Vec<SurfacePoint> {
        use rayon::prelude::*;
        starts.par_iter().map(|p| self.advect(p, time, steps)).collect()
    }
}

fn normalized(b: [f64; 3]) -> [f64; 3] {
    let s = b[0] + b[1] + b[2];
    if s > 0.0 { [b[0] / s, b[1] / s, b[2] / s] } else { [1.0 / 3.0; 3] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::vector_field::rotation_field;
    use crate::shape::mesh::Mesh;
    use crate::shape::primitives::{grid, icosphere};

    #[test]
    fn straight_walk_on_a_flat_grid_is_exact() {
        // A unit square grid: a constant field moves every interior point by exactly t V.
        let m = grid(12, 12);
        let geo = Geometry::new(&m);
        let (x0, x1) = m.vertices.iter().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p[0]), b.max(p[0])));
        let w = x1 - x0;
        let v = vec![[0.13 * w, 0.21 * w, 0.0]; m.n_faces()];
        let adv = Advector::new(&geo, &v).unwrap();
        let c = m.vertices.iter().enumerate().min_by(|a, b| {
            let d = |p: &[f64; 3]| (p[0] - x0 - 0.3 * w).powi(2) + (p[1] - x0 - 0.3 * w).powi(2);
            d(a.1).total_cmp(&d(b.1))
        });
        let (vi, p0) = c.unwrap();
        let q = adv.advect(&adv.start_at_vertex(vi).unwrap(), 1.7, 7);
        let x = adv.position(&q);
        let want = [p0[0] + 1.7 * v[0][0], p0[1] + 1.7 * v[0][1], p0[2]];
        let err = norm(sub(x, want));
        assert!(err < 1e-12 * w, "{err}");
    }

    #[test]
    fn points_slide_along_the_boundary_of_a_square() {
        // The unit square, a constant field V = (0.3, 0.15): the velocity projected onto the
        // boundary tangent moves each coordinate independently until it reaches 1, so at time T
        // the exact point is (min(x0 + 0.3 T, 1), min(y0 + 0.15 T, 1)) (corners stop both).
        let m = grid(10, 10);
        let geo = Geometry::new(&m);
        let v = vec![[0.3, 0.15, 0.0]; m.n_faces()];
        let adv = Advector::new(&geo, &v).unwrap();
        let n = m.n_vertices();
        let time = 2.0;
        let pts = adv.advect_vertices(&(0..n).collect::<Vec<_>>(), time, 8).unwrap();
        let (mut worst, mut on_right, mut in_corner) = (0.0f64, 0, 0);
        for (p, q) in m.vertices.iter().zip(&pts) {
            assert!(q.bary.iter().all(|&b| (0.0..=1.0).contains(&b)) && (q.bary.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{q:?}");
            let want = [(p[0] + 0.3 * time).min(1.0), (p[1] + 0.15 * time).min(1.0), 0.0];
            worst = worst.max(norm(sub(adv.position(q), want)));
            on_right += usize::from(want[0] == 1.0 && want[1] < 1.0);
            in_corner += usize::from(want == [1.0, 1.0, 0.0]);
        }
        eprintln!("square: worst error {worst:.2e}; {on_right} points slid up the right edge, {in_corner} stopped in the corner");
        assert!(on_right > 20 && in_corner > 5, "{on_right} {in_corner}");
        assert!(worst < 1e-9, "{worst}");
    }

    /// The upper unit hemisphere: icosphere(4) vertices with z >= 0, the boundary vertices moved
    /// onto the equator circle.
    fn hemisphere() -> Mesh {
        let s = icosphere(4);
        let kept: Vec<usize> = (0..s.n_vertices()).filter(|&i| s.vertices[i][2] >= -1e-9).collect();
        let mut m = s.submesh(&kept);
        let mut count: HashMap<(usize, usize), usize> = HashMap::new();
        for f in &m.faces {
            for i in 0..3 {
                let (a, b) = (f[i], f[(i + 1) % 3]);
                *count.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        for (&(a, b), &c) in &count {
            if c == 1 {
                for v in [a, b] {
                    let p = m.vertices[v];
                    let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
                    m.vertices[v] = [p[0] / r, p[1] / r, 0.0];
                }
            }
        }
        m
    }

    #[test]
    fn trajectories_slide_along_the_rim_of_a_hemisphere() {
        // V = a x x with the tilted axis a = (sin 0.6, 0, cos 0.6): on the rim x = (cos th, sin th, 0)
        // it is (-cos 0.6 sin th, cos 0.6 cos th, sin 0.6 sin th), pushed out of the hemisphere where
        // sin th < 0; the projected flow slides there with th' = cos 0.6. Reference: the exact
        // rotation in 20000 small steps, each projected back onto the equator when it leaves z >= 0.
        let m = hemisphere();
        let geo = Geometry::new(&m);
        assert!(geo.face_normals().iter().zip(&m.faces).all(|(nrm, f)| dot(*nrm, m.vertices[f[0]]) > 0.0));
        let al = 0.6f64;
        let axis = [al.sin(), 0.0, al.cos()];
        let v = rotation_field(&geo, axis).unwrap();
        let adv = Advector::new(&geo, &v).unwrap();
        let time = 1.5;
        let n = m.n_vertices();
        let pts = adv.advect_vertices(&(0..n).collect::<Vec<_>>(), time, 30).unwrap();
        let rot = |x: [f64; 3], t: f64| {
            // Rodrigues: rotation by t about the unit axis.
            let (c, s) = (t.cos(), t.sin());
            let ax = cross(axis, x);
            let d = dot(axis, x);
            [0, 1, 2].map(|i| c * x[i] + s * ax[i] + (1.0 - c) * d * axis[i])
        };
        let steps = 20000;
        let h = time / steps as f64;
        let (mut sum, mut slid, mut worst_z) = (0.0, 0, 0.0f64);
        for (p, q) in m.vertices.iter().zip(&pts) {
            let mut x = *p;
            let mut on_rim_since = None;
            for k in 0..steps {
                x = rot(x, h);
                if x[2] < 0.0 {
                    let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
                    x = [x[0] / r, x[1] / r, 0.0];
                    on_rim_since.get_or_insert(k);
                } else if x[2] > 0.0 {
                    on_rim_since = None;
                }
            }
            let y = adv.position(q);
            assert!(q.bary.iter().all(|&b| b >= 0.0) && (q.bary.iter().sum::<f64>() - 1.0).abs() < 1e-12 && y[2] >= -1e-12, "{q:?}");
            sum += norm(sub(y, x));
            // Points that have slid along the rim for at least 0.2 and are still pushed out end on
            // the mesh's boundary (z = 0 exactly there).
            if on_rim_since.is_some_and(|k| (steps - k) as f64 * h > 0.2) && x[1] < -0.2 {
                slid += 1;
                worst_z = worst_z.max(y[2]);
            }
        }
        let mean = sum / n as f64;
        let edge = geo.mean_edge_length();
        eprintln!("hemisphere: mean error {mean:.2e} (edge {edge:.2e}); {slid} points slid along the rim, worst height {worst_z:.1e}");
        assert!(slid > 20, "{slid}");
        assert!(worst_z < 1e-9, "{worst_z}");
        assert!(mean < 0.1 * edge, "{mean}");
    }

    #[test]
    fn rotation_on_the_sphere_follows_the_circle() {
        let m = icosphere(4);
        let geo = Geometry::new(&m);
        let v = rotation_field(&geo, [0.0, 0.0, 1.0]).unwrap();
        let adv = Advector::new(&geo, &v).unwrap();
        let angle = 0.8f64;
        let (c, s) = (angle.cos(), angle.sin());
        let pts = adv.advect_vertices(&(0..m.n_vertices()).collect::<Vec<_>>(), angle, 20).unwrap();
        let mut err = 0.0;
        for (p, q) in m.vertices.iter().zip(&pts) {
            let want = [c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]];
            err += norm(sub(adv.position(q), want));
        }
        err /= m.n_vertices() as f64;
        eprintln!("sphere rotation by {angle}: mean error {err:.2e} (edge {:.2e})", geo.mean_edge_length());
        assert!(err < 0.1 * geo.mean_edge_length(), "{err}");
    }
}
