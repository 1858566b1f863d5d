//! Mesh consistency report (`fm-laplace --check`) and the clean-up every spectral tool applies
//! before assembling a Laplacian.
//!
//! Definitions used by the report:
//! - the edge statistics (edges, boundary, non-manifold, orientation, loops, chi) are computed on
//!   the faces [`clean_mesh`] keeps: faces with a repeated index and duplicate faces are counted
//!   in their own fields and left out of them;
//! - an *edge* is an unordered vertex pair that is a side of at least one face;
//!   *boundary* edges are in exactly one face, *non-manifold* edges in more than two;
//! - *boundary loops* = E_b - V_b + C_b, the cycle rank of the graph of boundary edges (E_b edges,
//!   V_b vertices, C_b connected components). For a manifold boundary (every boundary vertex on
//!   two boundary edges) this is the number of loops; two loops pinched at one vertex count as 2;
//! - *connected components* are those of the face graph (vertices joined by face sides, found by
//!   union-find); isolated vertices (in no face) are counted separately, not as components;
//! - *Euler characteristic* chi = V - E + F over all vertices (an isolated vertex adds 1);
//! - *degenerate* faces have zero area by [`crate::shape::geometry::is_degenerate`]'s
//!   criterion (area <= 1e-12 (longest side)^2; includes faces with a repeated index);
//! - *duplicate* faces have the same vertex set as an earlier face (whatever the orientation);
//! - *inconsistently oriented* edges are interior edges (two faces) traversed in the same
//!   direction by both faces.

use crate::shape::geometry::Geometry;
use crate::shape::mesh::{norm, sub, Mesh};
use serde::Serialize;
use crate::shape::topology::Dsu;
// rustc's FxHash: the maps below hold millions of small integer keys, where SipHash dominated.
use rustc_hash::FxHashMap as FastMap;

fn fast_map<K, V>(cap: usize) -> FastMap<K, V> {
    FastMap::with_capacity_and_hasher(cap, Default::default())
}

/// The `fm-laplace --check` report (serialised as JSON, one field per line).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeshReport {
    pub vertices: usize,
    pub faces: usize,
    /// Unique undirected edges.
    pub edges: usize,
    /// Zero-area faces (left out of the Laplacian and the mass).
    pub degenerate_faces: usize,
    /// Faces with a repeated vertex index, e.g. (4, 4, 7) (also counted as degenerate).
    pub repeated_index_faces: usize,
    /// Faces whose vertex set equals that of an earlier face (extra copies only).
    pub duplicate_faces: usize,
    /// Edges in more than two faces.
    pub non_manifold_edges: usize,
    /// Vertices whose faces form more than one fan (faces joined through edges at the vertex):
    /// pinch points such as two cones tip to tip. Vertices on a non-manifold edge are not
    /// counted here unless they are pinched too.
    pub non_manifold_vertices: usize,
    /// Edges in exactly one face.
    pub boundary_edges: usize,
    pub boundary_loops: usize,
    /// Interior edges whose two faces traverse them in the same direction.
    pub inconsistently_oriented_edges: usize,
    /// Vertices in no face.
    pub isolated_vertices: usize,
    /// Connected components of the faces (isolated vertices not counted).
    pub connected_components: usize,
    pub total_area: f64,
    pub bbox_diagonal: f64,
    pub mean_edge_length: f64,
    /// V - E + F, F counting the faces kept by [`clean_mesh`].
    pub euler_characteristic: i64,
    /// No boundary edge and no non-manifold edge.
    pub closed: bool,
    /// No non-manifold edge (vertex manifoldness is not checked).
    pub edge_manifold: bool,
}

fn sorted(f: &[usize; 3]) -> [usize; 3] {
    let mut s = *f;
    s.sort_unstable();
    s
}

fn has_repeat(f: &[usize; 3]) -> bool {
    f[0] == f[1] || f[1] == f[2] || f[0] == f[2]
}

/// Compute the report of a mesh whose indices are in range (any mesh returned by the readers).
pub fn check_mesh(mesh: &Mesh) -> MeshReport {
    let n = mesh.n_vertices();
    // Per undirected edge (a < b): number of faces, and signed count of a->b traversals.
    let mut edges: FastMap<(usize, usize), (u32, i32)> = fast_map(mesh.n_faces() * 2);
    let mut used = vec![false; n];
    let mut parent = Dsu::new(n);
    let mut seen_faces: FastMap<[usize; 3], ()> = fast_map(mesh.n_faces());
    let (mut duplicate, mut repeated) = (0, 0);
    let mut kept = 0usize;
    let mut kept_faces: Vec<[usize; 3]> = Vec::with_capacity(mesh.n_faces());
    for f in &mesh.faces {
        for k in 0..3 {
            used[f[k]] = true;
            parent.union(f[k], f[(k + 1) % 3]);
        }
        if has_repeat(f) {
            // Not a triangle: its "sides" would double-count a real edge. Left out of edges.
            repeated += 1;
            continue;
        }
        if seen_faces.insert(sorted(f), ()).is_some() {
            // A copy would turn its edges into interior or non-manifold ones. Left out of edges.
            duplicate += 1;
            continue;
        }
        kept += 1;
        kept_faces.push(*f);
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            let e = edges.entry((a.min(b), a.max(b))).or_insert((0, 0));
            e.0 += 1;
            e.1 += if a < b { 1 } else { -1 };
        }
    }
    let (mut boundary, mut nonmanifold, mut misoriented) = (0, 0, 0);
    let mut length_sum = 0.0;
    // Boundary graph, for the loop count.
    let mut bparent: FastMap<usize, usize> = fast_map(0);
    let mut bedges = Vec::new();
    for (&(a, b), &(count, dir)) in &edges {
        length_sum += norm(sub(mesh.vertices[a], mesh.vertices[b]));
        match count {
            1 => {
                boundary += 1;
                bedges.push((a, b));
                bparent.insert(a, a);
                bparent.insert(b, b);
            }
            2 if dir != 0 => misoriented += 1,
            2 => {}
            _ => nonmanifold += 1,
        }
    }
    // Union-find on the boundary vertices, relabelled 0..V_b.
    let mut bverts: Vec<usize> = bparent.keys().copied().collect();
    bverts.sort_unstable();
    let id: FastMap<usize, usize> = bverts.iter().enumerate().map(|(i, &v)| (v, i)).collect();
    let mut bp = Dsu::new(bverts.len());
    for &(a, b) in &bedges {
        bp.union(id[&a], id[&b]);
    }
    let bcomp = (0..bverts.len()).filter(|&i| bp.find(i) == i).count();
    let boundary_loops = bedges.len() + bcomp - bverts.len();

    let isolated = used.iter().filter(|&&u| !u).count();
    let components = (0..n).filter(|&v| used[v] && parent.find(v) == v).count();

    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in &mesh.vertices {
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    let bbox_diagonal = if n > 0 { norm(sub(hi, lo)) } else { 0.0 };
    MeshReport {
        vertices: n,
        faces: mesh.n_faces(),
        edges: edges.len(),
        degenerate_faces: Geometry::new(mesh).n_degenerate(),
        repeated_index_faces: repeated,
        duplicate_faces: duplicate,
        non_manifold_edges: nonmanifold,
        non_manifold_vertices: pinched_vertices(n, &kept_faces),
        boundary_edges: boundary,
        boundary_loops,
        inconsistently_oriented_edges: misoriented,
        isolated_vertices: isolated,
        connected_components: components,
        total_area: mesh.total_area(),
        bbox_diagonal,
        mean_edge_length: if edges.is_empty() { 0.0 } else { length_sum / edges.len() as f64 },
        euler_characteristic: n as i64 - edges.len() as i64 + kept as i64,
        closed: boundary == 0 && nonmanifold == 0,
        edge_manifold: nonmanifold == 0,
    }
}

/// Vertices whose incident faces form more than one fan (see [`MeshReport`]).
pub fn pinched_vertices(n: usize, faces: &[[usize; 3]]) -> usize {
    // Faces per vertex (CSR).
    let mut start = vec![0usize; n + 1];
    for f in faces {
        for &v in f {
            start[v + 1] += 1;
        }
    }
    for v in 0..n {
        start[v + 1] += start[v];
    }
    let mut fill = start.clone();
    let mut inc = vec![0usize; start[n]];
    for (fi, f) in faces.iter().enumerate() {
        for &v in f {
            inc[fill[v]] = fi;
            fill[v] += 1;
        }
    }
    let mut count = 0;
    let mut other: Vec<(usize, usize)> = Vec::new();
    for v in 0..n {
        let local = &inc[start[v]..start[v + 1]];
        if local.len() < 2 {
            continue;
        }
        // Faces at v sharing an edge (v, w) are in the same fan.
        other.clear();
        for (li, &fi) in local.iter().enumerate() {
            for &w in &faces[fi] {
                if w != v {
                    other.push((w, li));
                }
            }
        }
        other.sort_unstable();
        let mut dsu = Dsu::new(local.len());
        for pair in other.windows(2) {
            if pair[0].0 == pair[1].0 {
                dsu.union(pair[0].1, pair[1].1);
            }
        }
        if (0..local.len()).filter(|&i| dsu.find(i) == i).count() > 1 {
            count += 1;
        }
    }
    count
}

/// The clean-up applied before a Laplacian is built (fm-laplace, fm-eigs):
/// - faces with a repeated vertex index are removed (they have zero area and no cotangents);
/// - duplicate faces (same vertex set as an earlier face, whatever the orientation) are removed,
///   the first occurrence is kept (a copy would double its cotangent weights and its area);
/// - vertices are never removed or renumbered, so vertex indices (ground-truth maps) still refer
///   to the input file. Isolated vertices get zero mass; zero-area faces are kept in the mesh
///   but contribute nothing to W and M (see [`crate::operators::laplacian`]).
///
/// Returns the cleaned mesh and one warning line per kind of problem found (removed faces,
/// zero-area faces kept, zero-mass vertices).
pub fn clean_mesh(mesh: &Mesh) -> (Mesh, Vec<String>) {
    let mut seen: FastMap<[usize; 3], ()> = fast_map(mesh.n_faces());
    let (mut duplicate, mut repeated) = (0usize, 0usize);
    let mut faces = Vec::with_capacity(mesh.n_faces());
    for f in &mesh.faces {
        if has_repeat(f) {
            repeated += 1;
        } else if seen.insert(sorted(f), ()).is_some() {
            duplicate += 1;
        } else {
            faces.push(*f);
        }
    }
    let out = Mesh { vertices: mesh.vertices.clone(), faces };
    let mut warnings = Vec::new();
    if repeated > 0 {
        warnings.push(format!("removed {repeated} face(s) with a repeated vertex index"));
    }
    if duplicate > 0 {
        warnings.push(format!("removed {duplicate} duplicate face(s) (same vertices as an earlier face; the first is kept)"));
    }
    let degenerate = Geometry::new(&out).n_degenerate();
    if degenerate > 0 {
        warnings.push(format!("{degenerate} zero-area face(s) are left out of the Laplacian and the mass"));
    }
    // Vertices in no face, and vertices only in zero-area faces: both get zero mass.
    let mut in_face = vec![false; out.n_vertices()];
    for f in &out.faces {
        for &v in f {
            in_face[v] = true;
        }
    }
    let isolated = in_face.iter().filter(|&&u| !u).count();
    if isolated > 0 {
        let first = in_face.iter().position(|&u| !u).unwrap();
        warnings.push(format!(
            "{isolated} isolated vertex(es) (in no face, first: {first}) have zero mass and are left out of the eigenproblem"
        ));
    }
    if degenerate > 0 {
        let lumped = Geometry::new(&out).vertex_areas().to_vec();
        let only_degenerate = (0..out.n_vertices()).filter(|&v| in_face[v] && lumped[v] <= 0.0).count();
        if only_degenerate > 0 {
            warnings.push(format!(
                "{only_degenerate} vertex(es) only in zero-area faces have zero mass and are left out of the eigenproblem"
            ));
        }
    }
    (out, warnings)
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::shape::primitives::tetrahedron as tetra;

    fn square() -> Mesh {
        crate::shape::primitives::grid(1, 1)
    }

    #[test]
    fn tetrahedron_is_closed() {
        let r = check_mesh(&tetra());
        assert_eq!((r.vertices, r.faces, r.edges), (4, 4, 6));
        assert_eq!(r.euler_characteristic, 2);
        assert_eq!(r.connected_components, 1);
        assert_eq!((r.boundary_edges, r.boundary_loops, r.non_manifold_edges), (0, 0, 0));
        assert_eq!(r.inconsistently_oriented_edges, 0);
        assert!(r.closed && r.edge_manifold);
        assert!((r.total_area - (1.5 + 3f64.sqrt() / 2.0)).abs() < 1e-14);
        assert!((r.bbox_diagonal - 3f64.sqrt()).abs() < 1e-14);
        let mean = (3.0 + 3.0 * 2f64.sqrt()) / 6.0;
        assert!((r.mean_edge_length - mean).abs() < 1e-14);
        let json = serde_json::to_string(&r).unwrap();
        assert!(json.contains("\"euler_characteristic\":2"));
    }

    #[test]
    fn square_has_one_boundary_loop() {
        let r = check_mesh(&square());
        assert_eq!((r.edges, r.boundary_edges, r.boundary_loops), (5, 4, 1));
        assert_eq!(r.euler_characteristic, 1);
        assert!(!r.closed);
        // Flip one triangle: the diagonal becomes inconsistently oriented.
        let mut m = square();
        m.faces[1] = [0, 2, 3];
        assert_eq!(check_mesh(&m).inconsistently_oriented_edges, 1);
    }

    #[test]
    fn non_manifold_edge_and_pinched_loops() {
        // Three triangles on the edge 0-1.
        let m = Mesh::new(
            vec![[0., 0., 0.], [1., 0., 0.], [0., 1., 0.], [0., -1., 0.], [0., 0., 1.]],
            vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]],
        );
        let r = check_mesh(&m);
        assert_eq!(r.non_manifold_edges, 1);
        assert!(!r.edge_manifold);
        assert_eq!(r.boundary_edges, 6);
        // Bowtie: two triangles sharing vertex 0 only: two boundary loops, one component.
        let b = Mesh::new(
            vec![[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [-1., 0., 0.], [-1., -1., 0.]],
            vec![[0, 1, 2], [0, 3, 4]],
        );
        let r = check_mesh(&b);
        assert_eq!((r.boundary_loops, r.connected_components, r.non_manifold_edges), (2, 1, 0));
    }

    #[test]
    fn isolated_vertex_components_and_cleaning() {
        let mut m = tetra();
        m.vertices.push([5., 5., 5.]); // isolated: 4
        // A second component far away, duplicated once with the other orientation.
        m.vertices.extend([[10., 0., 0.], [11., 0., 0.], [10., 1., 0.]]);
        m.faces.push([5, 6, 7]);
        m.faces.push([5, 7, 6]);
        m.faces.push([1, 1, 2]); // repeated index
        let r = check_mesh(&m);
        assert_eq!(r.isolated_vertices, 1);
        assert_eq!(r.connected_components, 2);
        assert_eq!(r.duplicate_faces, 1);
        assert_eq!(r.repeated_index_faces, 1);
        assert_eq!(r.degenerate_faces, 1);
        // Neither the copy nor the repeated-index face changes the edge statistics.
        assert_eq!((r.boundary_edges, r.non_manifold_edges, r.boundary_loops), (3, 0, 1));
        assert_eq!(r.euler_characteristic, 8 - 9 + 5);
        let (c, w) = clean_mesh(&m);
        assert_eq!(c.n_vertices(), m.n_vertices());
        assert_eq!(c.faces, vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3], [5, 6, 7]]);
        assert_eq!(w.len(), 3, "{w:?}");
        assert!(w[0].contains("repeated vertex index"));
        assert!(w[1].contains("duplicate"));
        assert!(w[2].contains("1 isolated vertex") && w[2].contains("first: 4"));
        let (_, w) = clean_mesh(&tetra());
        assert!(w.is_empty());
    }

    #[test]
    fn zero_area_face_warns() {
        let mut m = tetra();
        m.vertices.push([2., 0., 0.]);
        m.faces.push([0, 1, 4]); // collinear
        let (c, w) = clean_mesh(&m);
        assert_eq!(c.n_faces(), 5, "zero-area faces are kept");
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w[0].contains("1 zero-area face"));
        assert!(w[1].contains("only in zero-area faces"));
    }
}
