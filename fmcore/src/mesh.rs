//! The triangle mesh type and its basic geometry (areas, normals). Readers and writers are in
//! [`crate::mesh_io`], the consistency report in [`crate::mesh_check`].

use crate::error::{FmError, Result};

/// A triangle mesh: `vertices` (n, 3) and `faces` (m, 3) of 0-based vertex indices.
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

    /// Unnormalised face normal (p1 - p0) x (p2 - p0); its length is twice the face area.
    pub fn face_cross(&self, f: usize) -> [f64; 3] {
        let [a, b, c] = self.faces[f];
        let (p0, p1, p2) = (self.vertices[a], self.vertices[b], self.vertices[c]);
        cross(sub(p1, p0), sub(p2, p0))
    }

    /// Area of every face, (m,).
    pub fn face_areas(&self) -> Vec<f64> {
        (0..self.faces.len()).map(|f| 0.5 * norm(self.face_cross(f))).collect()
    }

    pub fn total_area(&self) -> f64 {
        self.face_areas().iter().sum()
    }

    /// Unit face normals (m, 3); zero for degenerate faces.
    pub fn face_normals(&self) -> Vec<[f64; 3]> {
        (0..self.faces.len())
            .map(|f| {
                let c = self.face_cross(f);
                let l = norm(c);
                if l > 0.0 { [c[0] / l, c[1] / l, c[2] / l] } else { [0.0; 3] }
            })
            .collect()
    }

    /// Area-weighted unit vertex normals (n, 3); zero for isolated vertices.
    pub fn vertex_normals(&self) -> Vec<[f64; 3]> {
        let mut vn = vec![[0.0; 3]; self.vertices.len()];
        for (f, face) in self.faces.iter().enumerate() {
            let c = self.face_cross(f);
            for &v in face {
                for d in 0..3 {
                    vn[v][d] += c[d];
                }
            }
        }
        for n in vn.iter_mut() {
            let l = norm(*n);
            if l > 0.0 {
                for c in n.iter_mut() {
                    *c /= l;
                }
            }
        }
        vn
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
