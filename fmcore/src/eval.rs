//! Geodesic evaluation of a point-to-point map against ground truth (the protocol of Kim,
//! Lipman, Funkhouser, "Blended Intrinsic Maps", SIGGRAPH 2011, as used by pyFM's
//! `pyFM.eval.accuracy`).
//!
//! Conventions (pyFM's): shapes 1 and 2; a point map `p2p_21` has one entry per vertex of
//! shape 2 giving a vertex of shape 1 (this is what `fm-p2p S1 S2 C12` and `fm-zoomout` write).
//! A ground-truth pair is `(x2, x1)`: vertex `x2` of shape 2 truly corresponds to vertex `x1` of
//! shape 1. Its error is
//!
//! ```text
//!     e = d_1( p2p_21[x2], x1 ) / sqrt(area(shape 1))
//! ```
//!
//! with `d_1` the geodesic distance on shape 1. The summary is the mean, the median and the
//! cumulative curve `curve(t) = #{pairs : e <= t} / #pairs` for t in [0, 0.25].
//!
//! Ground truth comes in three encodings, all turned into the list of pairs here:
//! - identity (same connectivity): pairs `(i, i)`, i = 0..n2, requires n1 == n2;
//! - a 0-based index map `gt_21` of length n2 (pyFM's `gt_p2p`): pairs `(i, gt_21[i])`;
//! - two 1-based `.vts` files of FAUST_r / TOSCA_r, `V1` for shape 1 and `V2` for shape 2, of
//!   the same length: line j of both is the same template point, pairs `(V2[j]-1, V1[j]-1)`.
//!
//! Distances are needed only from the true vertices `x1` (the sources), so they are computed
//! from the unique sources, a batch of columns at a time (never an n x n matrix).

use crate::error::{FmError, Result};
use faer::Mat;
use serde::{Deserialize, Serialize};

/// One ground-truth correspondence: vertex `x2` of shape 2 matches vertex `x1` of shape 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GtPair {
    pub x2: usize,
    pub x1: usize,
}

/// Parse a `.vts` file: one 1-based vertex index per line (blank lines only at the end), returned
/// 0-based. Errors name the line: `line 7: 'abc' is not an integer`.
pub fn parse_vts(bytes: &[u8]) -> Result<Vec<usize>> {
    let text = std::str::from_utf8(bytes).map_err(|_| FmError::input("not a text file (expected one 1-based index per line)"))?;
    let mut out = Vec::new();
    let mut blank_at: Option<usize> = None;
    for (ln, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() {
            blank_at.get_or_insert(ln + 1);
            continue;
        }
        if let Some(b) = blank_at {
            return Err(FmError::input(format!("line {b}: empty line inside the file")));
        }
        let mut toks = t.split_whitespace();
        let tok = toks.next().unwrap_or("");
        if toks.next().is_some() {
            return Err(FmError::input(format!("line {}: expected one index, found '{t}'", ln + 1)));
        }
        // Accept "12" and MATLAB-style "12.000".
        let v: i64 = match tok.parse::<i64>() {
            Ok(v) => v,
            Err(_) => match tok.parse::<f64>() {
                Ok(f) if f.is_finite() && f.fract() == 0.0 => f as i64,
                _ => return Err(FmError::input(format!("line {}: '{tok}' is not an integer", ln + 1))),
            },
        };
        if v < 1 {
            return Err(FmError::input(format!("line {}: index {v} is not 1-based (must be >= 1)", ln + 1)));
        }
        out.push((v - 1) as usize);
    }
    if out.is_empty() {
        return Err(FmError::input("empty .vts file"));
    }
    Ok(out)
}

/// Identity ground truth: pair (i, i) for every vertex; the shapes must have the same vertex count.
pub fn pairs_identity(n1: usize, n2: usize) -> Result<Vec<GtPair>> {
    if n1 != n2 {
        return Err(FmError::input(format!(
            "identity ground truth needs the same vertex count: mesh 1 has {n1} vertices, the map has {n2} entries"
        )));
    }
    Ok((0..n2).map(|i| GtPair { x2: i, x1: i }).collect())
}

/// 0-based index ground truth `gt_21` (length n2, values in 0..n1): pairs (i, gt_21[i]). An
/// entry -1 means "no counterpart" (DPFM's `.map` files, partial shapes) and gives no pair.
pub fn pairs_from_index(gt_21: &[i64], n1: usize, n2: usize) -> Result<Vec<GtPair>> {
    if gt_21.len() != n2 {
        return Err(FmError::input(format!(
            "ground truth has {} entries but the map has {n2} (one per vertex of shape 2)",
            gt_21.len()
        )));
    }
    gt_21
        .iter()
        .enumerate()
        .filter(|(_, &v)| v != -1)
        .map(|(i, &v)| {
            if v < 0 || v as u64 >= n1 as u64 {
                Err(FmError::input(format!(
                    "ground truth entry {i} is {v}, out of range for mesh 1 with {n1} vertices (0-based)"
                )))
            } else {
                Ok(GtPair { x2: i, x1: v as usize })
            }
        })
        .collect()
}

/// Pairs from the two 0-based `.vts` vectors (`v1` of shape 1, `v2` of shape 2): (v2[j], v1[j]).
/// Indices are checked against n1 (mesh 1) and n2 (the map's length). Errors are reported
/// 1-based, as in the files.
pub fn pairs_from_vts(v1: &[usize], v2: &[usize], n1: usize, n2: usize) -> Result<Vec<GtPair>> {
    if v1.len() != v2.len() {
        return Err(FmError::input(format!(
            "the two .vts files have different lengths ({} and {} lines)",
            v1.len(),
            v2.len()
        )));
    }
    let mut out = Vec::with_capacity(v1.len());
    for (j, (&a, &b)) in v1.iter().zip(v2).enumerate() {
        if a >= n1 {
            return Err(FmError::input(format!(
                "first .vts line {}: index {} out of range for mesh 1 with {n1} vertices (1-based)",
                j + 1,
                a + 1
            )));
        }
        if b >= n2 {
            return Err(FmError::input(format!(
                "second .vts line {}: index {} out of range for the map with {n2} entries (1-based)",
                j + 1,
                b + 1
            )));
        }
        out.push(GtPair { x2: b, x1: a });
    }
    Ok(out)
}

/// Normalised geodesic error of each pair: `d_1(p2p_21[x2], x1) / sqrt_area`.
///
/// `distances(sources)` must return the (n1 x s) matrix of geodesic distances on shape 1 from
/// each source (one column per source). It is called on the unique true vertices, `batch` of them
/// at a time. A pair mapped exactly to its true vertex has error 0 regardless of the solver.
/// A prediction on another connected component (distance `+inf`) is counted at the largest
/// finite distance from its source; the second value returned is how many such pairs there were.
pub fn pair_errors<F>(p2p_21: &[usize], pairs: &[GtPair], sqrt_area: f64, batch: usize, mut distances: F) -> Result<(Vec<f64>, usize)>
where
    F: FnMut(&[usize]) -> Result<Mat<f64>>,
{
    if !(sqrt_area > 0.0 && sqrt_area.is_finite()) {
        return Err(FmError::input(format!("mesh 1 has a degenerate area (sqrt(area) = {sqrt_area})")));
    }
    let mut errors = vec![0.0; pairs.len()];
    let mut n_inf = 0usize;
    // Group the pairs whose prediction is wrong by their source x1.
    let mut by_source: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for (j, p) in pairs.iter().enumerate() {
        let pred = p2p_21[p.x2];
        if pred != p.x1 {
            by_source.entry(p.x1).or_default().push(j);
        }
    }
    let sources: Vec<usize> = by_source.keys().copied().collect();
    for chunk in sources.chunks(batch.max(1)) {
        let d = distances(chunk)?;
        if d.ncols() != chunk.len() {
            return Err(FmError::numeric(format!("geodesic solver returned {} columns for {} sources", d.ncols(), chunk.len())));
        }
        for (c, s) in chunk.iter().enumerate() {
            for &j in &by_source[s] {
                let pred = p2p_21[pairs[j].x2];
                let mut v = d[(pred, c)];
                if v == f64::INFINITY {
                    // Another connected component: the largest finite distance from the source.
                    v = d.col(c).iter().copied().filter(|x| x.is_finite()).fold(0.0, f64::max);
                    n_inf += 1;
                }
                if !v.is_finite() {
                    return Err(FmError::numeric(format!("non-finite geodesic distance from vertex {s} to vertex {pred}")));
                }
                errors[j] = v.max(0.0) / sqrt_area;
            }
        }
    }
    Ok((errors, n_inf))
}

/// Number of unique sources [`pair_errors`] will need (pairs not mapped exactly).
pub fn n_sources(p2p_21: &[usize], pairs: &[GtPair]) -> usize {
    let mut s: Vec<usize> = pairs.iter().filter(|p| p2p_21[p.x2] != p.x1).map(|p| p.x1).collect();
    s.sort_unstable();
    s.dedup();
    s.len()
}

/// Summary statistics of the errors.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    pub n_pairs: usize,
    pub mean: f64,
    pub median: f64,
    pub max: f64,
    /// Thresholds t_i = 0.25 i / (n-1).
    pub thresholds: Vec<f64>,
    /// Fraction of pairs with error <= t_i.
    pub curve: Vec<f64>,
}

/// Default number of curve points (0, 0.0025, ..., 0.25).
pub const CURVE_POINTS: usize = 101;
/// Largest threshold of the cumulative curve.
pub const CURVE_MAX: f64 = 0.25;

/// Mean, median (mean of the two middle values for an even count), max and cumulative curve.
pub fn summarize(errors: &[f64], n_points: usize) -> Result<Summary> {
    if errors.is_empty() {
        return Err(FmError::input("no ground-truth pairs to evaluate"));
    }
    let n = errors.len();
    let mut s = errors.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let mean = s.iter().sum::<f64>() / n as f64;
    let median = if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) };
    let np = n_points.max(2);
    let thresholds: Vec<f64> = (0..np).map(|i| CURVE_MAX * i as f64 / (np - 1) as f64).collect();
    // s sorted: #{e <= t} = partition point.
    let curve = thresholds.iter().map(|&t| s.partition_point(|&e| e <= t) as f64 / n as f64).collect();
    Ok(Summary { n_pairs: n, mean, median, max: s[n - 1], thresholds, curve })
}

/// Distances of the vertex pairs `queries` (source, target), from a distance oracle called on
/// batches of at most `batch` distinct sources (it returns an (n, s) matrix, column j for
/// `sources[j]`). Each source is solved once.
pub fn pair_distances<F>(queries: &[(usize, usize)], batch: usize, mut distances: F) -> Result<Vec<f64>>
where
    F: FnMut(&[usize]) -> Result<Mat<f64>>,
{
    let mut order: Vec<usize> = (0..queries.len()).collect();
    order.sort_by_key(|&q| queries[q]);
    let mut out = vec![0.0; queries.len()];
    let mut sources: Vec<usize> = queries.iter().map(|q| q.0).collect();
    sources.sort_unstable();
    sources.dedup();
    let mut at = 0;
    for chunk in sources.chunks(batch.max(1)) {
        let d = distances(chunk)?;
        for (j, &src) in chunk.iter().enumerate() {
            while at < order.len() && queries[order[at]].0 == src {
                out[order[at]] = d[(queries[order[at]].1, j)];
                at += 1;
            }
        }
    }
    Ok(out)
}

/// pyFM's `continuity` of a vertex map `p2p_21` (`pyFM.eval.continuity`): over the edges (u, v)
/// of shape 2, the mean of `d_1(p2p_21[u], p2p_21[v]) / d_2(u, v)`, with geodesic distances on
/// both shapes (1 for an isometry; a map that tears raises it, one that collapses lowers it).
/// `edges2` are shape 2's edges; `dist1` / `dist2` the distance oracles of the two shapes
/// ([`pair_distances`]). Edges of zero length on shape 2 are skipped; returns (mean, edges used,
/// edges whose image distance is infinite, counted in neither).
pub fn continuity<F1, F2>(p2p_21: &[usize], edges2: &[(usize, usize)], batch: usize, dist1: F1, dist2: F2) -> Result<(f64, usize, usize)>
where
    F1: FnMut(&[usize]) -> Result<Mat<f64>>,
    F2: FnMut(&[usize]) -> Result<Mat<f64>>,
{
    if let Some(&(u, v)) = edges2.iter().find(|&&(u, v)| u >= p2p_21.len() || v >= p2p_21.len()) {
        return Err(FmError::input(format!("edge ({u}, {v}) of shape 2 out of range for a map of {} vertices", p2p_21.len())));
    }
    let q1: Vec<(usize, usize)> = edges2.iter().map(|&(u, v)| (p2p_21[u], p2p_21[v])).collect();
    let d1 = pair_distances(&q1, batch, dist1)?;
    let d2 = pair_distances(edges2, batch, dist2)?;
    let (mut sum, mut used, mut inf) = (0.0, 0, 0);
    for (a, b) in d1.iter().zip(&d2) {
        if !(*b > 0.0 && b.is_finite()) {
            continue;
        }
        if !a.is_finite() {
            inf += 1;
            continue;
        }
        sum += a / b;
        used += 1;
    }
    if used == 0 {
        return Err(FmError::input("shape 2 has no edge of positive geodesic length"));
    }
    Ok((sum / used as f64, used, inf))
}

/// The edges (u < v) of a triangle mesh, sorted.
pub fn mesh_edges(faces: &[[usize; 3]]) -> Vec<(usize, usize)> {
    let mut e: Vec<(usize, usize)> = faces.iter().flat_map(|f| (0..3).map(move |i| (f[i].min(f[(i + 1) % 3]), f[i].max(f[(i + 1) % 3])))).collect();
    e.sort_unstable();
    e.dedup();
    e
}

#[cfg(test)]
mod tests {
    #[test]
    fn continuity_on_a_path_with_exact_distances() {
        // Shape 2 = shape 1 = a path 0-1-2-3 with unit spacing; distances |i - j| (exact).
        let oracle = |n: usize| move |src: &[usize]| -> Result<Mat<f64>> { Ok(Mat::from_fn(n, src.len(), |i, j| (i as f64 - src[j] as f64).abs())) };
        let edges = vec![(0, 1), (1, 2), (2, 3)];
        let (c, used, inf) = super::continuity(&[0, 1, 2, 3], &edges, 2, oracle(4), oracle(4)).unwrap();
        assert_eq!((c, used, inf), (1.0, 3, 0));
        // A tear (3 -> 0) and a collapse (1 = 0): ratios 0, 2, 2 -> mean 4/3.
        let (c, _, _) = super::continuity(&[0, 0, 2, 0], &edges, 1, oracle(4), oracle(4)).unwrap();
        assert!((c - 4.0 / 3.0).abs() < 1e-15, "{c}");
        assert!(super::continuity(&[0, 1], &edges, 2, oracle(4), oracle(4)).is_err());
    }

    use super::*;

    /// A flat (nx x ny) grid of spacing h in the z = 0 plane: geodesics are Euclidean.
    fn grid(nx: usize, ny: usize, h: f64) -> (Vec<[f64; 3]>, f64) {
        let mut v = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                v.push([i as f64 * h, j as f64 * h, 0.0]);
            }
        }
        let area = ((nx - 1) as f64 * h) * ((ny - 1) as f64 * h);
        (v, area)
    }

    fn euclid(v: &[[f64; 3]]) -> impl FnMut(&[usize]) -> Result<Mat<f64>> + '_ {
        move |src: &[usize]| {
            Ok(Mat::from_fn(v.len(), src.len(), |i, c| {
                let (a, b) = (v[i], v[src[c]]);
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            }))
        }
    }

    #[test]
    fn gt_map_has_zero_error() {
        let (v, area) = grid(10, 8, 0.1);
        let n = v.len();
        let pairs = pairs_identity(n, n).unwrap();
        let p2p: Vec<usize> = (0..n).collect();
        let mut calls = 0;
        let e = pair_errors(&p2p, &pairs, area.sqrt(), 16, |s| {
            calls += 1;
            euclid(&v)(s)
        })
        .unwrap()
        .0;
        assert!(e.iter().all(|&x| x == 0.0));
        assert_eq!(calls, 0, "no geodesics needed for an exact map");
        let s = summarize(&e, CURVE_POINTS).unwrap();
        assert_eq!((s.mean, s.median, s.curve[0]), (0.0, 0.0, 1.0));
    }

    #[test]
    fn neighbour_shift_gives_edge_over_sqrt_area() {
        let h = 0.05;
        let (nx, ny) = (21, 11);
        let (v, area) = grid(nx, ny, h);
        let n = v.len();
        // Shift every vertex to its right neighbour (left neighbour on the last column).
        let p2p: Vec<usize> = (0..n).map(|i| if i % nx + 1 < nx { i + 1 } else { i - 1 }).collect();
        let pairs = pairs_identity(n, n).unwrap();
        let e = pair_errors(&p2p, &pairs, area.sqrt(), 7, euclid(&v)).unwrap().0;
        let s = summarize(&e, CURVE_POINTS).unwrap();
        let want = h / area.sqrt();
        assert!((s.mean - want).abs() < 1e-12 * want.max(1.0), "{} vs {want}", s.mean);
        assert!((s.median - want).abs() < 1e-12);
        // curve: 0 below the error, 1 from it on.
        let i = s.thresholds.iter().position(|&t| t >= want).unwrap();
        assert_eq!(s.curve[i - 1], 0.0);
        assert_eq!(s.curve[i], 1.0);
    }

    #[test]
    fn vts_pairs_direction_and_batching() {
        let (v, area) = grid(6, 6, 1.0);
        let n1 = v.len();
        // Shape 2 has 4 vertices; its vts lines 1..3 point to vertices 0, 3, 3 (0-based).
        let v1 = vec![0usize, 7, 35];
        let v2 = vec![0usize, 3, 3];
        let pairs = pairs_from_vts(&v1, &v2, n1, 4).unwrap();
        assert_eq!(pairs[1], GtPair { x2: 3, x1: 7 });
        let p2p = vec![0usize, 0, 0, 7]; // x2=3 -> 7: pair 1 exact, pair 2 off by d(7, 35)
        let e = pair_errors(&p2p, &pairs, area.sqrt(), 1, euclid(&v)).unwrap().0;
        let d = ((5.0f64 - 1.0).powi(2) + (5.0f64 - 1.0).powi(2)).sqrt();
        assert_eq!(e[0], 0.0);
        assert_eq!(e[1], 0.0);
        assert!((e[2] - d / 5.0).abs() < 1e-12);
        assert_eq!(n_sources(&p2p, &pairs), 1);
    }

    #[test]
    fn median_even_and_curve() {
        let s = summarize(&[0.0, 0.1, 0.2, 0.3], 6).unwrap();
        assert!((s.median - 0.15).abs() < 1e-15);
        assert!((s.mean - 0.15).abs() < 1e-15);
        assert_eq!(s.thresholds, vec![0.0, 0.05, 0.1, 0.15, 0.2, 0.25]);
        assert_eq!(s.curve, vec![0.25, 0.25, 0.5, 0.5, 0.75, 0.75]);
    }

    #[test]
    fn bad_inputs() {
        assert!(parse_vts(b"1\n2\nx3\n").unwrap_err().msg.contains("line 3: 'x3' is not an integer"));
        assert!(parse_vts(b"1\n0\n").unwrap_err().msg.contains("line 2: index 0 is not 1-based"));
        assert!(parse_vts(b"1\n\n2\n").unwrap_err().msg.contains("line 2: empty line"));
        assert!(parse_vts(b"").unwrap_err().msg.contains("empty"));
        assert_eq!(parse_vts(b"3\n1.000\n\n").unwrap(), vec![2, 0]);
        assert!(pairs_from_index(&[0, 1], 5, 3).unwrap_err().msg.contains("2 entries but the map has 3"));
        assert!(pairs_from_index(&[0, 5, 1], 5, 3).unwrap_err().msg.contains("entry 1 is 5, out of range"));
        assert!(pairs_from_vts(&[0, 1], &[0], 5, 3).unwrap_err().msg.contains("different lengths"));
        assert!(pairs_from_vts(&[9], &[0], 5, 3).unwrap_err().msg.contains("index 10 out of range for mesh 1"));
        assert!(pairs_identity(4, 5).unwrap_err().msg.contains("same vertex count"));
    }

    /// Through the heat method on the unit icosphere (geodesic = great-circle angle).
    #[test]
    fn heat_geodesic_errors_on_sphere() {
        use crate::geodesic::HeatGeodesic;
        let m = crate::shape::primitives::icosphere(4);
        let n = m.n_vertices();
        let geo = HeatGeodesic::new(&m).unwrap();
        let sqrt_area = m.total_area().sqrt();
        let heat = |s: &[usize]| Ok(geo.distances(s));
        let pairs = pairs_identity(n, n).unwrap();
        // Exact map: 0.
        let id: Vec<usize> = (0..n).collect();
        let e = pair_errors(&id, &pairs, sqrt_area, 64, heat).unwrap().0;
        assert!(e.iter().all(|&x| x == 0.0));
        // Each vertex to its first neighbour: about the mean edge length / sqrt(area).
        let mut nb = vec![usize::MAX; n];
        for f in &m.faces {
            for k in 0..3 {
                if nb[f[k]] == usize::MAX {
                    nb[f[k]] = f[(k + 1) % 3];
                }
            }
        }
        let arc = |a: usize, b: usize| crate::shape::mesh::dot(m.vertices[a], m.vertices[b]).clamp(-1.0, 1.0).acos();
        let want = (0..n).map(|i| arc(i, nb[i])).sum::<f64>() / n as f64 / sqrt_area;
        let e = pair_errors(&nb, &pairs, sqrt_area, 64, heat).unwrap().0;
        let got = summarize(&e, CURVE_POINTS).unwrap().mean;
        assert!((got - want).abs() < 0.15 * want, "neighbour shift: {got} vs {want}");
        // A far map (i -> a pseudo-random vertex): mean within 2% of the exact great-circle mean.
        let far: Vec<usize> = (0..n).map(|i| (i * 7919 + 13) % n).collect();
        let want = (0..n).map(|i| arc(i, far[i])).sum::<f64>() / n as f64 / sqrt_area;
        let e = pair_errors(&far, &pairs, sqrt_area, 100, heat).unwrap().0;
        let got = summarize(&e, CURVE_POINTS).unwrap().mean;
        assert!((got - want).abs() < 0.02 * want, "far map: {got} vs {want}");
    }
}
