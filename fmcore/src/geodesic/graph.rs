//! Exact shortest paths on the edge graph of a mesh (Dijkstra; an upper bound of the geodesic
//! distance) and farthest-point sampling on it (used by PMF's sampled mode).

use crate::shape::mesh::{norm, sub, Mesh};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Undirected edge graph of a mesh (every face edge, including degenerate faces), as adjacency
/// lists with Euclidean edge lengths.
pub struct EdgeGraph {
    pub adj_ptr: Vec<usize>,
    pub adj: Vec<(usize, f64)>,
}

impl EdgeGraph {
    pub fn new(mesh: &Mesh) -> Self {
        let n = mesh.n_vertices();
        let mut e: Vec<(usize, usize)> = Vec::with_capacity(mesh.n_faces() * 6);
        for f in &mesh.faces {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                if a != b {
                    e.push((a, b));
                    e.push((b, a));
                }
            }
        }
        e.sort_unstable();
        e.dedup();
        let mut adj_ptr = vec![0usize; n + 1];
        for &(a, _) in &e {
            adj_ptr[a + 1] += 1;
        }
        for i in 0..n {
            adj_ptr[i + 1] += adj_ptr[i];
        }
        let adj = e.iter().map(|&(a, b)| (b, norm(sub(mesh.vertices[a], mesh.vertices[b])))).collect();
        EdgeGraph { adj_ptr, adj }
    }
    pub fn n(&self) -> usize {
        self.adj_ptr.len() - 1
    }
    fn nbrs(&self, v: usize) -> &[(usize, f64)] {
        &self.adj[self.adj_ptr[v]..self.adj_ptr[v + 1]]
    }
}

#[derive(PartialEq)]
struct Item(f64, usize);
impl Eq for Item {}
impl Ord for Item {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// Relax `dist` by Dijkstra from `src` on the edge graph, only where it improves `dist`
/// (so repeated calls compute the distance to the nearest of several sources).
fn dijkstra_into(g: &EdgeGraph, src: usize, dist: &mut [f64]) {
    let mut heap = BinaryHeap::new();
    dist[src] = 0.0;
    heap.push(Item(0.0, src));
    while let Some(Item(d, v)) = heap.pop() {
        if d > dist[v] {
            continue;
        }
        for &(w, l) in g.nbrs(v) {
            let nd = d + l;
            if nd < dist[w] {
                dist[w] = nd;
                heap.push(Item(nd, w));
            }
        }
    }
}

/// Exact shortest-path distances along mesh edges from `src` (+inf where unreachable). An upper
/// bound of the geodesic distance.
pub fn dijkstra(g: &EdgeGraph, src: usize) -> Vec<f64> {
    let mut d = vec![f64::INFINITY; g.n()];
    dijkstra_into(g, src, &mut d);
    d
}

/// Farthest-point sampling of `k` vertices with edge-graph distances: the first sample is the
/// vertex farthest from vertex `start`, each next one the vertex farthest from all samples so far
/// (deterministic; ties to the lowest index). On a disconnected mesh unreachable vertices count
/// as infinitely far, so every component gets a sample first. Also returns, for every vertex, the
/// index (into the result) of its nearest sample.
pub fn farthest_point_sampling(g: &EdgeGraph, k: usize, start: usize) -> (Vec<usize>, Vec<usize>) {
    let n = g.n();
    let k = k.min(n);
    let mut samples = Vec::with_capacity(k);
    let mut nearest = vec![0usize; n];
    if k == 0 {
        return (samples, nearest);
    }
    let d0 = dijkstra(g, start);
    let argmax = |d: &[f64]| {
        let mut best = 0;
        for i in 1..d.len() {
            if d[i] > d[best] {
                best = i;
            }
        }
        best
    };
    let first = argmax(&d0);
    let mut dist = vec![f64::INFINITY; n];
    let mut next = first;
    let mut tmp = vec![f64::INFINITY; n];
    for si in 0..k {
        samples.push(next);
        // Distances from the new sample, pruned where they cannot improve `dist`.
        let mut heap = BinaryHeap::new();
        tmp[next] = 0.0;
        let mut touched = vec![next];
        heap.push(Item(0.0, next));
        while let Some(Item(d, v)) = heap.pop() {
            if d > tmp[v] || d >= dist[v] && v != next {
                continue;
            }
            if d < dist[v] || v == next {
                dist[v] = d;
                nearest[v] = si;
            }
            for &(w, l) in g.nbrs(v) {
                let nd = d + l;
                if nd < tmp[w] && nd < dist[w] {
                    if tmp[w] == f64::INFINITY {
                        touched.push(w);
                    }
                    tmp[w] = nd;
                    heap.push(Item(nd, w));
                }
            }
        }
        for &v in &touched {
            tmp[v] = f64::INFINITY;
        }
        next = argmax(&dist);
    }
    (samples, nearest)
}

