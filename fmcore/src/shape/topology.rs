//! Topology: connected components of a mesh over its non-degenerate faces (the faces the
//! operators use), by union-find with path halving and union by size ([`Dsu`], also used by
//! the eigensolver and the mesh checks).

use super::geometry::{corners, is_degenerate};
use super::mesh::Mesh;

/// Union-find with path halving and union by size (also used by the eigensolver).
pub struct Dsu {
    parent: Vec<usize>,
    size: Vec<usize>,
}
impl Dsu {
    pub fn new(n: usize) -> Self {
        Dsu { parent: (0..n).collect(), size: vec![1; n] }
    }
    pub fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }
    pub fn union(&mut self, a: usize, b: usize) {
        let (mut a, mut b) = (self.find(a), self.find(b));
        if a == b {
            return;
        }
        if self.size[a] < self.size[b] {
            std::mem::swap(&mut a, &mut b);
        }
        self.parent[b] = a;
        self.size[a] += self.size[b];
    }
}

/// Connected components over the non-degenerate faces: `(label per vertex, count)`. Labels are
/// 0.. in order of the lowest vertex of each component.
pub fn components(mesh: &Mesh) -> (Vec<usize>, usize) {
    let n = mesh.n_vertices();
    let mut d = Dsu::new(n);
    for f in &mesh.faces {
        if !is_degenerate(corners(mesh, f)) {
            d.union(f[0], f[1]);
            d.union(f[1], f[2]);
        }
    }
    let mut label = vec![usize::MAX; n];
    let mut root_label = vec![usize::MAX; n];
    let mut k = 0;
    for v in 0..n {
        let r = d.find(v);
        if root_label[r] == usize::MAX {
            root_label[r] = k;
            k += 1;
        }
        label[v] = root_label[r];
    }
    (label, k)
}
