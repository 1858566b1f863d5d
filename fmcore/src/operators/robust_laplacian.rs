//! The robust Laplacian of a triangle mesh: the cotangent Laplacian of the intrinsic Delaunay
//! triangulation of the tufted cover (Sharp and Crane 2020, "A Laplacian for Nonmanifold
//! Triangle Meshes", SGP; the algorithm of geometry-central's `buildTuftedLaplacian` and of the
//! `robust_laplacian` package, rewritten here with the same conventions so both agree to
//! round-off).
//!
//! 1. Edge lengths `l_ij = |p_i - p_j|` over the unique undirected edges of the input.
//! 2. Intrinsic mollification (paper section 4.5): `delta = mollify * mean edge length`,
//!    `eps = max(0, max over face corners of (l_c - l_a - l_b + delta))`, then `l += eps` on
//!    every edge, so that every triangle satisfies the triangle inequality with margin delta.
//!    `mollify = 0` skips this step.
//! 3. The tufted cover (section 4.2): every face twice, once per orientation; around each edge,
//!    the incident faces are sorted by their angle about the edge and the sides of angularly
//!    consecutive faces are glued (face i's side oriented against the edge to face i+1's side
//!    oriented along it, cyclically). A boundary edge glues a face's two sides, a manifold edge
//!    gives the doubled mesh. The result is a closed, oriented, edge-manifold Delta-complex on
//!    the same vertex set (self-loops and faces with a repeated vertex may appear after flips).
//! 4. Intrinsic Delaunay flips (section 4.3): a FIFO queue over all edges; an edge is flipped
//!    while its cotan weight `(cot a + cot b) / 2 < -1e-6`, the new diagonal's length comes from
//!    laying out the two triangles in the plane; the four outer edges of a flipped pair are
//!    queued again. Flips preserve every face pair's area, hence the total area.
//! 5. `L = 1/2 * cotan Laplacian of the cover`, `M = 1/2 * lumped mass of the cover` (each face
//!    gives a third of its Heron area to each corner): on a manifold mesh whose triangulation is
//!    already intrinsically Delaunay this is exactly the cotangent Laplacian and the barycentric
//!    mass of [`super::laplacian`].
//!
//! Signs follow [`super::laplacian`]: `L` is positive semi-definite, `L 1 = 0`, and after the
//! flips every off-diagonal entry is `<= 1e-6` (non-negative edge weights: the maximum principle).

use super::laplacian::{Laplacian, LaplacianInfo, Mass};
use crate::error::{FmError, Result};
use crate::shape::mesh::{dot, norm, sub, Mesh};
use faer::sparse::{SparseColMat, Triplet};
use rustc_hash::FxHashMap;
use std::collections::VecDeque;

/// Default relative mollification factor (geometry-central's and robust_laplacian's 1e-5).
pub const DEFAULT_MOLLIFY: f64 = 1e-5;
/// Flip an edge while its cotan weight is below `-DELAUNAY_EPS` (geometry-central's 1e-6).
pub const DELAUNAY_EPS: f64 = 1e-6;

/// `twin` of a boundary halfedge of a single sheet ([`intrinsic_delaunay_laplacian`]).
const NO_TWIN: usize = usize::MAX;

/// What the construction found and did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RobustInfo {
    /// Unique undirected edges of the input.
    pub edges: usize,
    /// Edges with a single incident face.
    pub boundary_edges: usize,
    /// Edges with three or more incident faces.
    pub nonmanifold_edges: usize,
    /// The length added to every edge by the mollification.
    pub mollify_epsilon: f64,
    /// Intrinsic edge flips made on the cover.
    pub flips: usize,
    /// Vertices in no face (zero rows, zero mass).
    pub unused_vertices: usize,
}

/// The tufted cover as a halfedge structure: halfedges `h` with `tail`, `next`, `twin`,
/// `edge`; every edge has a canonical halfedge `ehe` and a length.
struct Cover {
    tail: Vec<usize>,
    next: Vec<usize>,
    twin: Vec<usize>,
    edge: Vec<usize>,
    ehe: Vec<usize>,
    len: Vec<f64>,
}

/// Heron's formula (clamped at 0), as geometry-central's `triangleArea`.
#[inline]
fn heron(a: f64, b: f64, c: f64) -> f64 {
    let s = (a + b + c) / 2.0;
    let arg = s * (s - a) * (s - b) * (s - c);
    arg.max(0.0).sqrt()
}

/// The apex C of a planar triangle ABC from A, B and the lengths |BC|, |CA| (C to the left of AB).
#[inline]
fn layout_vertex(pa: [f64; 2], pb: [f64; 2], l_bc: f64, l_ca: f64) -> [f64; 2] {
    let d = [pb[0] - pa[0], pb[1] - pa[1]];
    let l_ab = (d[0] * d[0] + d[1] * d[1]).sqrt();
    let area = heron(l_ab, l_bc, l_ca);
    let h = 2.0 * area / l_ab;
    let mut w = (l_ca * l_ca - h * h).max(0.0).sqrt();
    if l_bc * l_bc > l_ab * l_ab + l_ca * l_ca {
        w = -w;
    }
    let u = [d[0] / l_ab, d[1] / l_ab];
    let perp = [-u[1], u[0]];
    [pa[0] + w * u[0] + h * perp[0], pa[1] + w * u[1] + h * perp[1]]
}

/// geometry-central's `Vector3::buildTangentBasis` (a right-handed frame around `v`).
pub(crate) fn tangent_basis(v: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let unit = |a: [f64; 3]| {
        let r = 1.0 / norm(a);
        [a[0] * r, a[1] * r, a[2] * r]
    };
    let cross = crate::shape::mesh::cross;
    let d = unit(v);
    let mut t = [1.0, 0.0, 0.0];
    if dot(t, d).abs() > 0.9 {
        t = [0.0, 1.0, 0.0];
    }
    let bx = unit(cross(t, d));
    let by = unit(cross(d, bx));
    (bx, by)
}

impl Cover {
    /// Half the cotangent of the angle opposite halfedge `h` in its face.
    #[inline]
    fn half_cot(&self, h: usize) -> f64 {
        let h2 = self.next[h];
        let h3 = self.next[h2];
        let (lij, ljk, lki) = (self.len[self.edge[h]], self.len[self.edge[h2]], self.len[self.edge[h3]]);
        let area = heron(lij, ljk, lki);
        (-lij * lij + ljk * ljk + lki * lki) / (4.0 * area) / 2.0
    }

    /// The length of the other diagonal of the two triangles at `h`'s edge.
    fn flipped_length(&self, ha0: usize) -> f64 {
        let ha1 = self.next[ha0];
        let ha2 = self.next[ha1];
        let hb0 = self.twin[ha0];
        let hb1 = self.next[hb0];
        let hb2 = self.next[hb1];
        let l01 = self.len[self.edge[ha1]];
        let l12 = self.len[self.edge[ha2]];
        let l23 = self.len[self.edge[hb1]];
        let l30 = self.len[self.edge[hb2]];
        let l02 = self.len[self.edge[ha0]];
        let p3 = [0.0, 0.0];
        let p0 = [l30, 0.0];
        let p2 = layout_vertex(p3, p0, l02, l23);
        let p1 = layout_vertex(p2, p0, l01, l12);
        ((p1[0] - p3[0]).powi(2) + (p1[1] - p3[1]).powi(2)).sqrt()
    }

    /// Flip edge `e` if it is not Delaunay; true if flipped.
    fn flip_if_not_delaunay(&mut self, e: usize) -> bool {
        let ha1 = self.ehe[e];
        let hb1 = self.twin[ha1];
        if hb1 == NO_TWIN {
            return false; // a boundary edge of a single sheet (intrinsic_delaunay_laplacian)
        }
        let w = self.half_cot(ha1) + self.half_cot(hb1);
        if !(w < -DELAUNAY_EPS) {
            return false;
        }
        let new_len = self.flipped_length(ha1);
        if !new_len.is_finite() {
            return false;
        }
        let ha2 = self.next[ha1];
        let ha3 = self.next[ha2];
        let hb2 = self.next[hb1];
        let hb3 = self.next[hb2];
        if ha2 == hb1 || hb2 == ha1 {
            return false; // a degree-1 vertex
        }
        let vc = self.tail[ha3];
        let vd = self.tail[hb3];
        self.next[ha1] = hb3;
        self.next[hb3] = ha2;
        self.next[ha2] = ha1;
        self.next[hb1] = ha3;
        self.next[ha3] = hb2;
        self.next[hb2] = hb1;
        self.tail[ha1] = vc;
        self.tail[hb1] = vd;
        self.len[e] = new_len;
        true
    }

    /// Flip to intrinsic Delaunay (FIFO over edges in index order, as geometry-central).
    fn flip_to_delaunay(&mut self) -> usize {
        let ne = self.len.len();
        let mut queue: VecDeque<usize> = (0..ne).collect();
        let mut in_queue = vec![true; ne];
        let mut flips = 0;
        while let Some(e) = queue.pop_front() {
            in_queue[e] = false;
            if !self.flip_if_not_delaunay(e) {
                continue;
            }
            flips += 1;
            let h = self.ehe[e];
            let t = self.twin[h];
            let hn = self.next[h];
            let tn = self.next[t];
            for ne in [self.edge[hn], self.edge[self.next[hn]], self.edge[tn], self.edge[self.next[tn]]] {
                if !in_queue[ne] {
                    queue.push_back(ne);
                    in_queue[ne] = true;
                }
            }
        }
        flips
    }
}

/// Intrinsic mollification (module docs, step 2) of the edge lengths `len`; `he_edge[3 f + k]`
/// is the edge of face f's k-th side. Returns the length added to every edge (0 when
/// `mollify` is 0).
fn mollify_lengths(len: &mut [f64], he_edge: &[usize], mollify: f64) -> f64 {
    if !(mollify > 0.0) {
        return 0.0;
    }
    let delta = mollify * len.iter().sum::<f64>() / len.len() as f64;
    let mut eps: f64 = 0.0;
    for f in he_edge.chunks_exact(3) {
        for k in 0..3 {
            eps = eps.max(len[f[(k + 2) % 3]] - len[f[k]] - len[f[(k + 1) % 3]] + delta);
        }
    }
    for l in len.iter_mut() {
        *l += eps;
    }
    eps
}

/// Build the mollified tufted cover of a mesh (faces' indices in range, at least one face).
fn tufted_cover(mesh: &Mesh, mollify: f64, info: &mut RobustInfo) -> Cover {
    let m = mesh.n_faces();
    let p = &mesh.vertices;
    // Original edges, numbered in order of first appearance (face order, corner order); the
    // canonical halfedge is the first one seen. Front halfedge 3f+k runs f[k] -> f[k+1].
    let mut key_to_edge: FxHashMap<(usize, usize), usize> = FxHashMap::default();
    key_to_edge.reserve(m * 2);
    let mut front_edge = vec![0usize; 3 * m];
    let mut orig_he: Vec<usize> = Vec::with_capacity(m * 3 / 2 + 3);
    let mut edge_faces: Vec<Vec<usize>> = Vec::with_capacity(m * 3 / 2 + 3);
    for (fi, f) in mesh.faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            let key = (a.min(b), a.max(b));
            let h = 3 * fi + k;
            let e = *key_to_edge.entry(key).or_insert_with(|| {
                orig_he.push(h);
                edge_faces.push(Vec::new());
                orig_he.len() - 1
            });
            front_edge[h] = e;
            edge_faces[e].push(h);
        }
    }
    let n_orig = orig_he.len();
    let front_tail = |h: usize| mesh.faces[h / 3][h % 3];
    let front_tip = |h: usize| mesh.faces[h / 3][(h % 3 + 1) % 3];
    let mut len: Vec<f64> = orig_he.iter().map(|&h| norm(sub(p[front_tip(h)], p[front_tail(h)]))).collect();
    info.edges = n_orig;
    info.boundary_edges = edge_faces.iter().filter(|v| v.len() == 1).count();
    info.nonmanifold_edges = edge_faces.iter().filter(|v| v.len() > 2).count();

    info.mollify_epsilon = mollify_lengths(&mut len, &front_edge, mollify);

    // The two sheets: back face m+f has vertices (f0, f2, f1); halfedge 3(m+f)+j. The other
    // sheet's copy of front halfedge 3f+k is 3(m+f)+(2-k).
    let nh = 6 * m;
    let mut tail = vec![0usize; nh];
    let mut next = vec![0usize; nh];
    for (fi, f) in mesh.faces.iter().enumerate() {
        let back = [f[0], f[2], f[1]];
        for k in 0..3 {
            tail[3 * fi + k] = f[k];
            next[3 * fi + k] = 3 * fi + (k + 1) % 3;
            tail[3 * (m + fi) + k] = back[k];
            next[3 * (m + fi) + k] = 3 * (m + fi) + (k + 1) % 3;
        }
    }
    let other = |h: usize| {
        let (f, k) = (h / 3, h % 3);
        if f < m {
            3 * (m + f) + (2 - k)
        } else {
            3 * (f - m) + (2 - k)
        }
    };
    let n_cover: usize = edge_faces.iter().map(|v| v.len()).sum();
    let mut twin = vec![usize::MAX; nh];
    let mut edge = vec![usize::MAX; nh];
    let mut ehe = vec![usize::MAX; n_cover];
    len.resize(n_cover, 0.0);
    let mut next_new = n_orig;
    for e in 0..n_orig {
        let canon = orig_he[e];
        let (u, v) = (front_tail(canon), front_tip(canon));
        let mut fh = edge_faces[e].clone();
        let (bx, by) = tangent_basis(sub(p[v], p[u]));
        let pt = p[u];
        let angle = |h: usize| {
            let opp = mesh.faces[h / 3][(h % 3 + 2) % 3];
            let d = sub(p[opp], pt);
            let r = 1.0 / norm(d);
            let o = [d[0] * r, d[1] * r, d[2] * r];
            dot(by, o).atan2(dot(bx, o))
        };
        if fh.len() > 2 {
            // geometry-central lists an edge's halfedges from the first one seen, then the
            // others latest first (its sibling cycle); the sort below is stable, so faces at the
            // same angle (coincident copies, as in a point cloud's triangle soup) keep that order.
            fh[1..].reverse();
            let mut keyed: Vec<(f64, usize)> = fh.iter().map(|&h| (angle(h), h)).collect();
            keyed.sort_by(|a, b| b.0.partial_cmp(&a.0).unwrap_or(std::cmp::Ordering::Equal));
            fh = keyed.into_iter().map(|(_, h)| h).collect();
        } else if fh.len() == 2 && angle(fh[0]) < angle(fh[1]) {
            fh.swap(0, 1);
        }
        // Along the canonical direction (u -> v)?
        let along = |h: usize| front_tail(h) == u;
        let k = fh.len();
        for i in 0..k {
            let hi = fh[i];
            let hj = fh[(i + 1) % k];
            let a = if along(hi) { other(hi) } else { hi };
            let b = if along(hj) { hj } else { other(hj) };
            twin[a] = b;
            twin[b] = a;
            let (ce, ch) = if i + 1 < k {
                next_new += 1;
                (next_new - 1, a)
            } else if k == 1 {
                (e, canon)
            } else {
                // geometry-central keeps the last pair on the original edge, its canonical
                // halfedge the one of the lower-numbered original face.
                let fa = if a / 3 < m { a / 3 } else { a / 3 - m };
                let fb = if b / 3 < m { b / 3 } else { b / 3 - m };
                (e, if fa <= fb { a } else { b })
            };
            edge[a] = ce;
            edge[b] = ce;
            ehe[ce] = ch;
            len[ce] = len[e];
        }
    }
    debug_assert_eq!(next_new, n_cover);
    Cover { tail, next, twin, edge, ehe, len }
}

/// Stiffness (n x n CSC, positive semi-definite) and lumped mass of the robust Laplacian.
pub fn robust_stiffness_mass(mesh: &Mesh, mollify: f64) -> (SparseColMat<usize, f64>, Vec<f64>, RobustInfo) {
    let mut info = RobustInfo::default();
    let mut cover = tufted_cover(mesh, mollify, &mut info);
    info.flips = cover.flip_to_delaunay();
    // The cover holds every face twice: half its Laplacian and mass.
    let (stiffness, mass) = assemble(&cover, mesh, 0.5);
    info.unused_vertices = unused_vertices(mesh);
    (stiffness, mass, info)
}

fn unused_vertices(mesh: &Mesh) -> usize {
    let mut used = vec![false; mesh.n_vertices()];
    for f in &mesh.faces {
        for &v in f {
            used[v] = true;
        }
    }
    used.iter().filter(|&&u| !u).count()
}

/// `scale` times the cotan stiffness and lumped mass of the (flipped) triangulation.
fn assemble(cover: &Cover, mesh: &Mesh, scale: f64) -> (SparseColMat<usize, f64>, Vec<f64>) {
    let n = mesh.n_vertices();
    let nh = cover.tail.len();
    let mut seen = vec![false; nh];
    let mut t = Vec::with_capacity(nh * 4);
    let mut mass = vec![0.0; n];
    for h0 in 0..nh {
        if seen[h0] {
            continue;
        }
        let h1 = cover.next[h0];
        let h2 = cover.next[h1];
        seen[h0] = true;
        seen[h1] = true;
        seen[h2] = true;
        let area = heron(cover.len[cover.edge[h0]], cover.len[cover.edge[h1]], cover.len[cover.edge[h2]]);
        for h in [h0, h1, h2] {
            let w = scale * cover.half_cot(h);
            let (i, j) = (cover.tail[h], cover.tail[cover.next[h]]);
            t.push(Triplet::new(i, i, w));
            t.push(Triplet::new(j, j, w));
            t.push(Triplet::new(i, j, -w));
            t.push(Triplet::new(j, i, -w));
            mass[i] += scale * area / 3.0;
        }
    }
    let stiffness = SparseColMat::try_new_from_triplets(n, n, &t).expect("valid triplets");
    (stiffness, mass)
}

/// The single sheet of an oriented edge-manifold mesh as a halfedge structure (boundary
/// halfedges have no twin), with the mollified lengths; None names the first edge that is
/// non-manifold (three or more faces) or inconsistently oriented (two faces running it the
/// same way).
fn single_sheet(mesh: &Mesh, mollify: f64, info: &mut RobustInfo) -> std::result::Result<Cover, (usize, usize)> {
    let m = mesh.n_faces();
    let p = &mesh.vertices;
    let mut key_to_edge: FxHashMap<(usize, usize), usize> = FxHashMap::default();
    key_to_edge.reserve(m * 2);
    let mut edge = vec![0usize; 3 * m];
    let mut ehe: Vec<usize> = Vec::with_capacity(m * 3 / 2 + 3);
    let mut twin = vec![NO_TWIN; 3 * m];
    let mut tail = vec![0usize; 3 * m];
    let mut next = vec![0usize; 3 * m];
    let mut len = Vec::with_capacity(m * 3 / 2 + 3);
    let mut faces_of_edge: Vec<u8> = Vec::with_capacity(m * 3 / 2 + 3);
    for (fi, f) in mesh.faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            let h = 3 * fi + k;
            tail[h] = a;
            next[h] = 3 * fi + (k + 1) % 3;
            let key = (a.min(b), a.max(b));
            match key_to_edge.get(&key) {
                None => {
                    key_to_edge.insert(key, ehe.len());
                    edge[h] = ehe.len();
                    ehe.push(h);
                    len.push(norm(sub(p[b], p[a])));
                    faces_of_edge.push(1);
                }
                Some(&e) => {
                    let h0 = ehe[e];
                    if faces_of_edge[e] >= 2 || tail[h0] == a {
                        return Err(key);
                    }
                    faces_of_edge[e] = 2;
                    twin[h] = h0;
                    twin[h0] = h;
                    edge[h] = e;
                }
            }
        }
    }
    info.edges = ehe.len();
    info.boundary_edges = faces_of_edge.iter().filter(|&&c| c == 1).count();
    info.mollify_epsilon = mollify_lengths(&mut len, &edge, mollify);
    Ok(Cover { tail, next, twin, edge, ehe, len })
}

/// The intrinsic Delaunay Laplacian of an oriented edge-manifold mesh (Bobenko and Springborn
/// 2007; Sharp and Crane 2020 without the tufted cover): the same mollification and flips as
/// [`robust_laplacian`] on the mesh itself, boundary edges never flipped. On a closed manifold
/// mesh it equals the robust Laplacian (the cover is two copies of the mesh); with a boundary
/// the robust one also flips across the boundary (the cover glues a boundary face's two sides),
/// this one keeps the boundary as it is. Non-manifold or inconsistently oriented edges are an
/// error (use [`robust_laplacian`]).
pub fn intrinsic_delaunay_laplacian(mesh: &Mesh, mollify: f64) -> Result<(Laplacian, RobustInfo)> {
    mesh.validate()?;
    if !(mollify >= 0.0 && mollify.is_finite()) {
        return Err(FmError::usage(format!("--mollify {mollify} must be a finite number >= 0")));
    }
    let mut info = RobustInfo::default();
    let mut sheet = single_sheet(mesh, mollify, &mut info).map_err(|(a, b)| {
        FmError::input(format!(
            "edge {a}-{b} is non-manifold or its faces are oriented inconsistently: the intrinsic Delaunay Laplacian needs an oriented manifold mesh (use --laplacian robust)"
        ))
    })?;
    info.flips = sheet.flip_to_delaunay();
    let (stiffness, mass) = assemble(&sheet, mesh, 1.0);
    info.unused_vertices = unused_vertices(mesh);
    finish(mesh, stiffness, mass, info)
}

/// The robust Laplacian of a validated mesh, in the types of [`super::laplacian::laplacian`]
/// (lumped mass). `mollify` is the relative mollification factor ([`DEFAULT_MOLLIFY`]).
pub fn robust_laplacian(mesh: &Mesh, mollify: f64) -> Result<(Laplacian, RobustInfo)> {
    mesh.validate()?;
    if !(mollify >= 0.0 && mollify.is_finite()) {
        return Err(FmError::usage(format!("--mollify {mollify} must be a finite number >= 0")));
    }
    let (stiffness, mass, rinfo) = robust_stiffness_mass(mesh, mollify);
    finish(mesh, stiffness, mass, rinfo)
}

/// Checks shared by both intrinsic Laplacians, and the [`Laplacian`] they return.
fn finish(mesh: &Mesh, stiffness: SparseColMat<usize, f64>, mass: Vec<f64>, rinfo: RobustInfo) -> Result<(Laplacian, RobustInfo)> {
    if mass.iter().any(|m| !m.is_finite()) || stiffness.val().iter().any(|v| !v.is_finite()) {
        return Err(FmError::input(
            "the intrinsic Laplacian has non-finite entries (degenerate faces without mollification: use --mollify > 0)",
        ));
    }
    let info = LaplacianInfo { degenerate_faces: 0, zero_mass_vertices: mass.iter().filter(|&&m| m <= 0.0).count() };
    if info.zero_mass_vertices == mesh.n_vertices() {
        return Err(FmError::input("every face has zero area: no Laplacian"));
    }
    Ok((Laplacian { stiffness, mass: Mass::Diagonal(mass), info }, rinfo))
}

/// `fm-laplace --check`: the mesh report, and what the robust Laplacian does with the mesh.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MeshReportRobust {
    #[serde(flatten)]
    pub mesh: crate::shape::check::MeshReport,
    /// The robust Laplacian of the cleaned mesh (at the given mollification).
    pub robust_laplacian: RobustReport,
}

/// What the robust Laplacian did (see the module documentation).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RobustReport {
    /// Relative mollification used.
    pub mollify: f64,
    /// The length added to every edge so that each triangle satisfies the triangle inequality
    /// by mollify x mean edge length (0 when none was needed).
    pub mollify_epsilon: f64,
    /// Non-manifold edges: their faces are sorted by angle around the edge and each face is
    /// glued to the next (the tufted cover), so every cover edge has exactly two sides.
    pub nonmanifold_edges_glued: usize,
    /// Boundary edges: the face's two sheets are glued to each other along them.
    pub boundary_edges_glued: usize,
    /// Non-manifold (pinched) vertices: kept as one vertex, one row of W; the fans meet only there.
    pub nonmanifold_vertices_kept: usize,
    /// Intrinsic Delaunay edge flips on the cover (each removes a negative cotan weight).
    pub flips: usize,
    /// Negative off-diagonal entries of the cotan W of the same (cleaned) mesh: what the flips remove.
    pub cotan_negative_weights: usize,
    /// Smallest off-diagonal entry of the robust W (>= -1e-6 after the flips).
    pub robust_min_offdiagonal: f64,
}

/// The mesh report of `mesh` (any mesh with indices in range and at least one face) and the
/// robust Laplacian's treatment of its cleaned version.
pub fn check_mesh_robust(mesh: &Mesh, mollify: f64) -> MeshReportRobust {
    let report = crate::shape::check::check_mesh(mesh);
    let (clean, _) = crate::shape::check::clean_mesh(mesh);
    let (w, _, info) = robust_stiffness_mass(&clean, mollify);
    let offdiag_min = |a: &SparseColMat<usize, f64>| {
        let mut lo = 0.0f64;
        let mut neg = 0usize;
        for j in 0..a.ncols() {
            for p in a.col_ptr()[j]..a.col_ptr()[j + 1] {
                // W's off-diagonal entries are minus the edge weights.
                if a.row_idx()[p] != j {
                    let wgt = -a.val()[p];
                    lo = lo.min(wgt);
                    if wgt < 0.0 {
                        neg += 1;
                    }
                }
            }
        }
        (lo, neg / 2)
    };
    let cot = super::laplacian::cotan_stiffness(&crate::shape::geometry::Geometry::new(&clean));
    let (_, cot_neg) = offdiag_min(&cot);
    let (rmin, _) = offdiag_min(&w);
    MeshReportRobust {
        robust_laplacian: RobustReport {
            mollify,
            mollify_epsilon: info.mollify_epsilon,
            nonmanifold_edges_glued: info.nonmanifold_edges,
            boundary_edges_glued: info.boundary_edges,
            nonmanifold_vertices_kept: report.non_manifold_vertices,
            flips: info.flips,
            cotan_negative_weights: cot_neg,
            robust_min_offdiagonal: rmin,
        },
        mesh: report,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::laplacian::tests::dense;
    use crate::operators::laplacian::{barycentric_mass, cotan_stiffness};
    use crate::shape::geometry::Geometry;
    use crate::shape::primitives::icosphere;


    fn max_abs_diff(a: &SparseColMat<usize, f64>, b: &SparseColMat<usize, f64>) -> f64 {
        let (da, db) = (dense(a), dense(b));
        da.iter().flatten().zip(db.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn robust_equals_cotan_on_a_delaunay_sphere() {
        let mesh = icosphere(2);
        let geo = Geometry::new(&mesh);
        let w = cotan_stiffness(&geo);
        let m = barycentric_mass(&geo);
        let (l, rm, info) = robust_stiffness_mass(&mesh, DEFAULT_MOLLIFY);
        assert_eq!(info.flips, 0);
        assert_eq!(info.mollify_epsilon, 0.0);
        assert_eq!(info.boundary_edges + info.nonmanifold_edges, 0);
        let scale = dense(&w).iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(max_abs_diff(&w, &l) < 1e-12 * scale, "{}", max_abs_diff(&w, &l));
        for (a, b) in m.iter().zip(&rm) {
            assert!((a - b).abs() < 1e-14 * a.abs().max(1e-300));
        }
    }

    #[test]
    fn flips_preserve_area_and_make_weights_nonnegative() {
        // A bumpy grid with alternating diagonals pushed to be non-Delaunay.
        let mut mesh = crate::shape::primitives::grid(8, 8);
        for (i, v) in mesh.vertices.iter_mut().enumerate() {
            v[0] += 0.03 * ((i * 7) % 5) as f64;
            v[2] = 0.05 * ((i * 3) % 4) as f64;
        }
        let area: f64 = Geometry::new(&mesh).face_areas().iter().sum();
        let (l, m, info) = robust_stiffness_mass(&mesh, 0.0);
        assert!(info.flips > 0, "the test mesh should need flips");
        assert!((m.iter().sum::<f64>() - area).abs() < 1e-12 * area);
        let d = dense(&l);
        for i in 0..d.len() {
            assert!(d[i].iter().sum::<f64>().abs() < 1e-10);
            for j in 0..d.len() {
                assert!((d[i][j] - d[j][i]).abs() < 1e-12);
                if i != j {
                    assert!(d[i][j] <= 1e-6, "negative edge weight {}", d[i][j]);
                }
            }
        }
    }

    #[test]
    fn nonmanifold_edge_and_boundary() {
        // Three triangles on the edge 0-1, plus a fourth on a boundary.
        let mesh = Mesh::new(
            vec![[0., 0., 0.], [1., 0., 0.], [0.5, 1., 0.], [0.5, -0.7, 0.6], [0.4, -0.5, -0.9], [1.5, 1., 0.]],
            vec![[0, 1, 2], [1, 0, 3], [0, 1, 4], [1, 5, 2]],
        );
        let (l, m, info) = robust_stiffness_mass(&mesh, DEFAULT_MOLLIFY);
        assert_eq!(info.nonmanifold_edges, 1);
        let area: f64 = Geometry::new(&mesh).face_areas().iter().sum();
        assert!((m.iter().sum::<f64>() - area).abs() < 1e-10 * area);
        let d = dense(&l);
        for row in &d {
            assert!(row.iter().sum::<f64>().abs() < 1e-12);
        }
    }

    #[test]
    fn intrinsic_delaunay_equals_robust_on_a_closed_mesh_and_keeps_the_boundary() {
        // Closed: a sphere with non-Delaunay triangles (vertices pulled along a direction).
        let mut mesh = icosphere(3);
        for (i, v) in mesh.vertices.iter_mut().enumerate() {
            let s = 1.0 + 0.25 * ((i * 7) % 5) as f64 / 5.0;
            v[0] *= s;
        }
        let (lr, mr, ir) = robust_stiffness_mass(&mesh, DEFAULT_MOLLIFY);
        let (li, ii) = intrinsic_delaunay_laplacian(&mesh, DEFAULT_MOLLIFY).unwrap();
        assert!(ir.flips > 0 && ii.flips > 0, "the test mesh should need flips: {ir:?} {ii:?}");
        // Two sheets flip like one: the cover makes twice the flips.
        assert_eq!(ir.flips, 2 * ii.flips);
        let scale = dense(&lr).iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(max_abs_diff(&lr, &li.stiffness) < 1e-12 * scale, "{}", max_abs_diff(&lr, &li.stiffness));
        for (a, b) in mr.iter().zip(li.mass.lumped()) {
            assert!((a - b).abs() < 1e-13 * a.abs());
        }
        // With a boundary (a bumpy grid): interior edges Delaunay, area kept, boundary edges
        // never flipped, and the result differs from the tufted one (which flips across it).
        let mut grid = crate::shape::primitives::grid(8, 8);
        for (i, v) in grid.vertices.iter_mut().enumerate() {
            v[0] += 0.03 * ((i * 7) % 5) as f64;
            v[2] = 0.05 * ((i * 3) % 4) as f64;
        }
        let area: f64 = Geometry::new(&grid).face_areas().iter().sum();
        let (l, info) = intrinsic_delaunay_laplacian(&grid, 0.0).unwrap();
        assert!(info.flips > 0 && info.boundary_edges == 32, "{info:?}");
        let m = l.mass.lumped();
        assert!((m.iter().sum::<f64>() - area).abs() < 1e-12 * area);
        let d = dense(&l.stiffness);
        let mut boundary = std::collections::HashSet::new();
        let mut count = std::collections::HashMap::new();
        for f in &grid.faces {
            for k in 0..3 {
                let (a, b) = (f[k].min(f[(k + 1) % 3]), f[k].max(f[(k + 1) % 3]));
                *count.entry((a, b)).or_insert(0) += 1;
            }
        }
        for (&e, &c) in &count {
            if c == 1 {
                boundary.insert(e);
            }
        }
        for i in 0..d.len() {
            assert!(d[i].iter().sum::<f64>().abs() < 1e-10);
            for j in 0..i {
                assert!((d[i][j] - d[j][i]).abs() < 1e-12);
                if d[i][j] > 1e-6 && !boundary.contains(&(j, i)) {
                    panic!("interior edge {j}-{i} has a negative weight {}", d[i][j]);
                }
            }
        }
        for &(a, b) in &boundary {
            assert!(d[a][b] != 0.0, "boundary edge {a}-{b} was flipped away");
        }
        let (lt, _, _) = robust_stiffness_mass(&grid, 0.0);
        assert!(max_abs_diff(&lt, &l.stiffness) > 1e-6);
    }

    #[test]
    fn intrinsic_delaunay_refuses_nonmanifold_and_misoriented_meshes() {
        let fin = Mesh::new(
            vec![[0., 0., 0.], [1., 0., 0.], [0.5, 1., 0.], [0.5, -0.7, 0.6], [0.4, -0.5, -0.9]],
            vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]],
        );
        let e = intrinsic_delaunay_laplacian(&fin, DEFAULT_MOLLIFY).unwrap_err().to_string();
        assert!(e.contains("edge 0-1") && e.contains("--laplacian robust"), "{e}");
        let flipped = Mesh::new(vec![[0., 0., 0.], [1., 0., 0.], [0.5, 1., 0.], [0.5, -1., 0.]], vec![[0, 1, 2], [0, 1, 3]]);
        let e = intrinsic_delaunay_laplacian(&flipped, DEFAULT_MOLLIFY).unwrap_err().to_string();
        assert!(e.contains("oriented"), "{e}");
    }
}
