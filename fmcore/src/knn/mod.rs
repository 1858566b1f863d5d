//! Exact nearest neighbours: for every query row q, the index of the data row x minimising
//! ||q - x||^2 (the squared distances summed directly in f64; ties go to the smallest index).
//!
//! Three engines:
//! - [`nearest_brute`], for any dimension (the 20-300-D spectral embeddings of fm-p2p, ICP and
//!   ZoomOut): blocked GEMM. With both sets centred on the data mean,
//!   ||q - x||^2 = ||q||^2 + (||x||^2 - 2 q.x), and ||q||^2 does not change the argmin, so every
//!   block of scores s(x) = ||x||^2 - 2 q.x is one matrix product X_b Q_b^T plus a rank-1 term.
//!   The product runs in f32 (twice the f64 GEMM rate) as a *screen* only: with the rigorous
//!   rounding bound |s32 - s| <= E(q) every x with s32(x) <= min s32 + 2E(q) is kept as a
//!   candidate (the true argmin always is one), and the candidates are then compared with the
//!   exact f64 distance. Rayon parallelises over blocks of queries; each GEMM is sequential.
//! - [`nearest_kdtree3`], for 3-D points: kiddo's `ImmutableKdTree` (the one place kiddo is
//!   used). kd-trees win only in low dimension (rust-stack notes, section 4).
//!
//! - [`crate::knn::clustered`], for large embeddings and for search loops (ICP, ZoomOut): the
//!   brute engine's screen and exact check on the few candidates that cluster bounds leave.
//!
//! [`nearest`] picks the engine from the dimension and the size.
//!
//! Files: [`screen`] (the f32 screen and exact check shared by the engines), [`brute`],
//! [`kdtree`], [`clustered`]; this file only dispatches.

pub mod brute;
pub mod clustered;
pub mod kdtree;
pub(crate) mod screen;

use faer::MatRef;

pub use brute::{nearest_brute, nearest_naive};
pub use kdtree::nearest_kdtree3;

/// Nearest data row for every query row (`data` is (n, d), `queries` (m, d), n >= 1).
/// kiddo for d = 3 (and enough points), cluster-pruned GEMM ([`crate::knn::clustered`]) for
/// large sets, blocked GEMM otherwise.
pub fn nearest(data: MatRef<'_, f64>, queries: MatRef<'_, f64>) -> Vec<usize> {
    assert_eq!(data.ncols(), queries.ncols(), "nearest: dimension mismatch");
    if data.ncols() == 3 && data.nrows() >= 64 {
        let d: Vec<[f64; 3]> = (0..data.nrows()).map(|i| [data[(i, 0)], data[(i, 1)], data[(i, 2)]]).collect();
        let q: Vec<[f64; 3]> = (0..queries.nrows()).map(|i| [queries[(i, 0)], queries[(i, 1)], queries[(i, 2)]]).collect();
        nearest_kdtree3(&d, &q)
    } else if data.nrows() >= crate::knn::clustered::MIN_POINTS_ONE_OFF {
        crate::knn::clustered::nearest_clustered(data, queries)
    } else {
        nearest_brute(data, queries)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    /// Deterministic uniform numbers in [-1/2, 1/2) (splitmix64).
    fn rand_mat(n: usize, d: usize, seed: u64) -> Mat<f64> {
        let mut s = seed;
        Mat::from_fn(n, d, |_, _| {
            s = s.wrapping_add(0x9E3779B97F4A7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        })
    }

    #[test]
    fn brute_matches_naive_50d() {
        let x = rand_mat(3000, 50, 1);
        let q = rand_mat(700, 50, 2);
        assert_eq!(nearest_brute(x.as_ref(), q.as_ref()), nearest_naive(x.as_ref(), q.as_ref()));
    }

    #[test]
    fn brute_matches_naive_offset_and_small_dims() {
        // Far from the origin (centring matters) and odd sizes around the block edges.
        for (n, m, d) in [(1025, 257, 7), (300, 513, 1), (2049, 100, 120)] {
            let mut x = rand_mat(n, d, 3 + d as u64);
            let mut q = rand_mat(m, d, 4 + d as u64);
            for k in 0..d {
                for i in 0..n {
                    x[(i, k)] += 1e3;
                }
                for i in 0..m {
                    q[(i, k)] = q[(i, k)] * 1.5 + 1e3;
                }
            }
            assert_eq!(nearest_brute(x.as_ref(), q.as_ref()), nearest_naive(x.as_ref(), q.as_ref()), "n={n} m={m} d={d}");
        }
    }

    #[test]
    fn queries_on_data_find_themselves() {
        let x = rand_mat(2000, 30, 5);
        let p: Vec<usize> = (0..2000).map(|i| (i * 7919) % 2000).collect();
        let q = Mat::from_fn(2000, 30, |i, k| x[(p[i], k)]);
        assert_eq!(nearest_brute(x.as_ref(), q.as_ref()), p);
    }

    #[test]
    fn ties_go_to_smallest_index() {
        // Data: 0, 1, 1 (dup), 2 on a line, then duplicates of everything; queries at midpoints.
        let vals = [0.0, 1.0, 1.0, 2.0, 0.0, 2.0];
        let x = Mat::from_fn(6, 2, |i, k| if k == 0 { vals[i] } else { 0.0 });
        let q = Mat::from_fn(3, 2, |i, k| if k == 0 { [0.5, 1.0, 1.5][i] } else { 0.0 });
        assert_eq!(nearest_brute(x.as_ref(), q.as_ref()), vec![0, 1, 1]);
        assert_eq!(nearest_naive(x.as_ref(), q.as_ref()), vec![0, 1, 1]);
        // Many identical points: the candidate list overflows, the exact fall-back decides.
        let x = Mat::from_fn(5000, 4, |_, _| 0.25);
        let q = rand_mat(10, 4, 9);
        assert_eq!(nearest_brute(x.as_ref(), q.as_ref()), vec![0; 10]);
    }

    #[test]
    fn kdtree_matches_brute_3d() {
        let x = rand_mat(20000, 3, 11);
        let q = rand_mat(5000, 3, 12);
        let xs: Vec<[f64; 3]> = (0..x.nrows()).map(|i| [x[(i, 0)], x[(i, 1)], x[(i, 2)]]).collect();
        let qs: Vec<[f64; 3]> = (0..q.nrows()).map(|i| [q[(i, 0)], q[(i, 1)], q[(i, 2)]]).collect();
        let tree = nearest_kdtree3(&xs, &qs);
        assert_eq!(tree, nearest_brute(x.as_ref(), q.as_ref()));
        assert_eq!(tree, nearest_naive(x.as_ref(), q.as_ref()));
        assert_eq!(nearest(x.as_ref(), q.as_ref()), tree);
    }

    #[test]
    fn kdtree_duplicates_resolve_to_first() {
        let mut xs: Vec<[f64; 3]> = (0..200).map(|i| [i as f64, 0.0, 0.0]).collect();
        xs.push([5.0, 0.0, 0.0]);
        xs.insert(0, [7.0, 0.0, 0.0]);
        let qs = vec![[5.1, 0.0, 0.0], [7.0, 0.1, 0.0]];
        // data index 0 is the inserted 7, index 8 is the original 7; 5 is at index 6 (and 201).
        assert_eq!(nearest_kdtree3(&xs, &qs), vec![6, 0]);
    }
}

#[cfg(test)]
mod bench {
    use super::*;
    use faer::Mat;

    /// Throughput of the brute engine at d = 100 on random data (run with
    /// `cargo test --release -p fmcore --lib knn::bench -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn throughput_100d() {
        for &(n, d) in &[(5000usize, 100usize), (20000, 100)] {
            let mut s = 7u64;
            let mut r = || {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            };
            let x = Mat::from_fn(n, d, |_, _| r());
            let q = Mat::from_fn(n, d, |_, _| r());
            let mut best = f64::INFINITY;
            for _ in 0..3 {
                let t = std::time::Instant::now();
                let p = nearest_brute(x.as_ref(), q.as_ref());
                best = best.min(t.elapsed().as_secs_f64());
                assert_eq!(p.len(), n);
            }
            println!(
                "n = m = {n}, d = {d}, threads = {}: {best:.3} s, {:.0} queries/s, {:.3e} distances/s",
                crate::numerics::threads::count(),
                n as f64 / best,
                (n * n) as f64 / best
            );
        }
    }
}

