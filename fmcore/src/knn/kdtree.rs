//! Exact nearest neighbours of 3-D points with a kiddo kd-tree (the one place kiddo is used;
//! kd-trees win only in low dimension).

use super::brute::nearest_naive;
use faer::Mat;

/// Exact nearest neighbours of 3-D points with a kiddo kd-tree. Exactly duplicated data points
/// are merged first, keeping the smallest index, so duplicated vertices resolve to the first.
pub fn nearest_kdtree3(data: &[[f64; 3]], queries: &[[f64; 3]]) -> Vec<usize> {
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    assert!(!data.is_empty() || queries.is_empty(), "nearest_kdtree3: no data points");
    if queries.is_empty() {
        return Vec::new();
    }
    let mut order: Vec<usize> = (0..data.len()).collect();
    let key = |p: &[f64; 3]| [p[0].to_bits(), p[1].to_bits(), p[2].to_bits()];
    order.sort_by(|&a, &b| {
        let (pa, pb) = (&data[a], &data[b]);
        pa[0].total_cmp(&pb[0]).then(pa[1].total_cmp(&pb[1])).then(pa[2].total_cmp(&pb[2])).then(a.cmp(&b))
    });
    let mut pts = Vec::with_capacity(data.len());
    let mut idx = Vec::with_capacity(data.len());
    for (t, &o) in order.iter().enumerate() {
        if t > 0 && key(&data[order[t - 1]]) == key(&data[o]) {
            continue;
        }
        pts.push(data[o]);
        idx.push(o);
    }
    let tree = match ImmutableKdTree::<f64, 3>::new_from_slice(&pts) {
        Ok(t) => t,
        Err(_) => {
            let dm = Mat::from_fn(data.len(), 3, |i, k| data[i][k]);
            let qm = Mat::from_fn(queries.len(), 3, |i, k| queries[i][k]);
            return nearest_naive(dm.as_ref(), qm.as_ref());
        }
    };
    let res = tree.query_batch(queries).nearest_one::<SquaredEuclidean<f64>>().execute();
    res.iter().map(|r| idx[r.item as usize]).collect()
}

