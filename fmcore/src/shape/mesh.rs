//! The triangle mesh type: vertex positions and faces (connectivity); derived quantities live
//! in [`crate::shape::geometry`]. Readers and writers are in
//! [`crate::io::mesh`], the consistency report in [`crate::shape::check`].

use crate::error::{FmError, Result};

/// A triangle mesh: `vertices` (n, 3) and `faces` (m, 3) of 0-based vertex indices. A point
/// cloud ([`crate::io::cloud`]) is a `Mesh` with no faces ([`Mesh::is_point_cloud`]): every
/// spectral tool works from its Laplacian, the tools that need a surface refuse it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<[f64; 3]>,
    pub faces: Vec<[usize; 3]>,
}

#[inline]
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
#[inline]
pub fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

impl Mesh {
    pub fn new(vertices: Vec<[f64; 3]>, faces: Vec<[usize; 3]>) -> Self {
        Mesh { vertices, faces }
    }
    pub fn n_vertices(&self) -> usize {
        self.vertices.len()
    }
    pub fn n_faces(&self) -> usize {
        self.faces.len()
    }
    /// No faces: the points of a point cloud.
    pub fn is_point_cloud(&self) -> bool {
        self.faces.is_empty()
    }

    /// Checks every consumer relies on: at least one face, indices in range, finite coordinates.
    pub fn validate(&self) -> Result<()> {
        if self.vertices.is_empty() || self.faces.is_empty() {
            return Err(FmError::input(format!(
                "empty mesh ({} vertices, {} faces)",
                self.vertices.len(),
                self.faces.len()
            )));
        }
        let n = self.vertices.len();
        for (fi, f) in self.faces.iter().enumerate() {
            if let Some(&v) = f.iter().find(|&&v| v >= n) {
                return Err(FmError::input(format!("face {fi} has vertex index {v} out of range (mesh has {n} vertices)")));
            }
        }
        for (vi, p) in self.vertices.iter().enumerate() {
            if p.iter().any(|c| !c.is_finite()) {
                return Err(FmError::input(format!("vertex {vi} has a non-finite coordinate {p:?}")));
            }
        }
        Ok(())
    }

    /// The submesh on the vertices `kept` (in that order: vertex j of the result is vertex
    /// `kept[j]` here) with the faces whose three vertices are all kept, reindexed.
    pub fn submesh(&self, kept: &[usize]) -> Mesh {
        let mut new = vec![usize::MAX; self.n_vertices()];
        for (j, &i) in kept.iter().enumerate() {
            new[i] = j;
        }
        let faces = self.faces.iter().filter(|f| f.iter().all(|&v| new[v] != usize::MAX)).map(|f| f.map(|v| new[v])).collect();
        Mesh::new(kept.iter().map(|&i| self.vertices[i]).collect(), faces)
    }

    /// Total surface area (see [`crate::shape::Geometry`] for every other derived quantity).
    pub fn total_area(&self) -> f64 {
        super::geometry::Geometry::new(self).total_area()
    }

    /// Flat vertex coordinates, C order (n*3).
    pub fn vertices_flat(&self) -> Vec<f64> {
        self.vertices.iter().flat_map(|p| p.iter().copied()).collect()
    }
    /// Flat faces, C order (m*3), as i64.
    pub fn faces_flat(&self) -> Vec<i64> {
        self.faces.iter().flat_map(|f| f.iter().map(|&v| v as i64)).collect()
    }
    /// Rebuild a mesh from flat (n*3) coordinates and (m*3) faces, with validation.
    pub fn from_flat(v: &[f64], f: &[i64]) -> Result<Mesh> {
        if v.len() % 3 != 0 || f.len() % 3 != 0 {
            return Err(FmError::input("vertices and faces must have 3 columns"));
        }
        let n = v.len() / 3;
        let mut faces = Vec::with_capacity(f.len() / 3);
        for t in f.chunks_exact(3) {
            if t.iter().any(|&i| i < 0 || i as usize >= n) {
                return Err(FmError::input(format!("face {t:?} has a vertex index out of range (mesh has {n} vertices)")));
            }
            faces.push([t[0] as usize, t[1] as usize, t[2] as usize]);
        }
        let m = Mesh { vertices: v.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(), faces };
        m.validate()?;
        Ok(m)
    }

    /// Scale all coordinates by `s` (areas scale by s^2, eigenvalues by 1/s^2).
    pub fn scaled(&self, s: f64) -> Mesh {
        Mesh {
            vertices: self.vertices.iter().map(|p| [p[0] * s, p[1] * s, p[2] * s]).collect(),
            faces: self.faces.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn submesh_keeps_the_faces_inside_and_reindexes() {
        // Two triangles sharing the edge 1-2; keeping 3, 1, 2 leaves the second, reindexed.
        let m = Mesh::new(vec![[0., 0., 0.], [1., 0., 0.], [0., 1., 0.], [1., 1., 0.]], vec![[0, 1, 2], [1, 3, 2]]);
        let s = m.submesh(&[3, 1, 2]);
        assert_eq!(s.vertices, vec![[1., 1., 0.], [1., 0., 0.], [0., 1., 0.]]);
        assert_eq!(s.faces, vec![[1, 0, 2]]);
        assert_eq!(m.submesh(&[0, 1]).faces.len(), 0);
    }
}
