//! Convex low-rank recovery of a map network (course eq. 5.4; Huang & Guibas 2013's robust
//! formulation): the maps of N shapes stacked into the (N K x N K) block matrix X, block (j, i)
//! = C_ij (functions on i -> j) and the diagonal blocks I. A consistent network is
//! `X = R R^T` (R stacked K x K latent maps), of rank K; wrong edges are sparse block errors.
//!
//!   min ||L||_* + lambda sum_(i,j) in E  w_ij ||L_(j,i) - C_ij||_F   s.t.  L_(i,i) = I
//!
//! (nuclear norm + L2,1 data term over the edges; blocks without an edge are free). Solved by
//! ADMM on `L = D - E` on the constrained blocks (inexact ALM, as for robust PCA with missing
//! entries): L <- SVT_(1/rho)(D - E + Y/rho) (unconstrained blocks keep L), E_b <- block
//! shrinkage of (D - L + Y/rho)_b by lambda w / rho, Y += rho (D - L - E), rho *= 1.1, until
//! `||D - L - E||_F <= tol ||D||_F` on the constrained blocks. Maps for every pair: the blocks
//! of L.

use super::network::Edge;
use crate::error::{FmError, Result};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

/// Options of [`lowrank`].
#[derive(Debug, Clone)]
pub struct LowRankOptions {
    /// Weight of the L2,1 data term (default `1 / sqrt(N)`: see the module docs).
    pub lambda: Option<f64>,
    pub max_iters: usize,
    pub tol: f64,
}

impl Default for LowRankOptions {
    fn default() -> Self {
        LowRankOptions { lambda: None, max_iters: 1000, tol: 1e-7 }
    }
}

/// The recovered matrix L, and the solver's record.
pub struct LowRank {
    pub l: Mat<f64>,
    pub k: usize,
    pub iters: usize,
    pub residual: f64,
    pub lambda: f64,
    /// `||L||_*` and the effective rank (singular values above 1e-6 of the largest).
    pub nuclear: f64,
    pub rank: usize,
}

impl LowRank {
    /// C_ij (K x K, functions on i -> j): block (j, i) of L.
    pub fn map(&self, i: usize, j: usize) -> Mat<f64> {
        self.l.as_ref().submatrix(j * self.k, i * self.k, self.k, self.k).to_owned()
    }
}

/// Low-rank recovery (module docs) of the network's maps truncated to K x K.
pub fn lowrank(n: usize, edges: &[Edge], k: usize, opt: &LowRankOptions) -> Result<LowRank> {
    super::network::check(n, edges, k)?;
    let nk = n * k;
    let lambda = opt.lambda.unwrap_or(1.0 / (n as f64).sqrt());
    // Constrained blocks: the edges (weight w) and the diagonal (exact: infinite weight).
    let mut d = Mat::<f64>::zeros(nk, nk);
    let mut blocks: Vec<(usize, usize, f64)> = Vec::new(); // (block row j, block col i, w; <0: exact)
    for i in 0..n {
        for a in 0..k {
            d[(i * k + a, i * k + a)] = 1.0;
        }
        blocks.push((i, i, -1.0));
    }
    for e in edges {
        for b in 0..k {
            for a in 0..k {
                d[(e.j * k + a, e.i * k + b)] = e.c[(a, b)];
            }
        }
        blocks.push((e.j, e.i, e.w));
    }
    let dnorm = blocks.iter().map(|&(r, c, _)| block_norm2(&d, r, c, k)).sum::<f64>().sqrt();
    let mut l = Mat::<f64>::zeros(nk, nk);
    let mut e = Mat::<f64>::zeros(nk, nk);
    let mut y = Mat::<f64>::zeros(nk, nk);
    // rho from the spectral norm of D, as the inexact ALM of robust PCA.
    let s0 = d.thin_svd().map_err(|e| FmError::numeric(format!("low-rank: SVD ({e:?})")))?.S().column_vector()[0];
    let mut rho = 1.25 / s0.max(1e-12);
    let (mut it, mut residual) = (0, f64::INFINITY);
    let (mut nuclear, mut rank) = (0.0, 0);
    while it < opt.max_iters {
        it += 1;
        // L step: G = D - E + Y/rho on the constrained blocks, L elsewhere.
        let mut g = l.clone();
        for &(r, c, _) in &blocks {
            for b in 0..k {
                for a in 0..k {
                    let (p, q) = (r * k + a, c * k + b);
                    g[(p, q)] = d[(p, q)] - e[(p, q)] + y[(p, q)] / rho;
                }
            }
        }
        let svd = g.thin_svd().map_err(|e| FmError::numeric(format!("low-rank: SVD ({e:?})")))?;
        let (u, s, v) = (svd.U(), svd.S().column_vector(), svd.V());
        let t = 1.0 / rho;
        let keep: Vec<usize> = (0..s.nrows()).filter(|&x| s[x] > t).collect();
        let us = Mat::from_fn(nk, keep.len(), |a, x| u[(a, keep[x])] * (s[keep[x]] - t));
        let vk = Mat::from_fn(nk, keep.len(), |a, x| v[(a, keep[x])]);
        matmul(l.as_mut(), Accum::Replace, us.as_ref(), vk.transpose(), 1.0, Par::Seq);
        nuclear = keep.iter().map(|&x| s[x] - t).sum();
        let smax = keep.first().map_or(0.0, |&x| s[x] - t);
        rank = keep.iter().filter(|&&x| s[x] - t > 1e-6 * smax).count();
        // E step (block shrinkage; 0 on the diagonal) and the multipliers.
        let mut r2 = 0.0;
        for &(r, c, w) in &blocks {
            let mut nrm = 0.0;
            let mut rb = Mat::<f64>::zeros(k, k);
            for b in 0..k {
                for a in 0..k {
                    let (p, q) = (r * k + a, c * k + b);
                    rb[(a, b)] = d[(p, q)] - l[(p, q)] + y[(p, q)] / rho;
                    nrm += rb[(a, b)] * rb[(a, b)];
                }
            }
            let nrm = nrm.sqrt();
            let f = if w < 0.0 { 0.0 } else if nrm > 0.0 { (1.0 - lambda * w / (rho * nrm)).max(0.0) } else { 0.0 };
            for b in 0..k {
                for a in 0..k {
                    let (p, q) = (r * k + a, c * k + b);
                    e[(p, q)] = f * rb[(a, b)];
                    let res = d[(p, q)] - l[(p, q)] - e[(p, q)];
                    y[(p, q)] += rho * res;
                    r2 += res * res;
                }
            }
        }
        residual = r2.sqrt() / dnorm;
        if residual <= opt.tol {
            break;
        }
        rho = (rho * 1.1).min(1e10);
    }
    Ok(LowRank { l, k, iters: it, residual, lambda, nuclear, rank })
}

fn block_norm2(m: &Mat<f64>, r: usize, c: usize, k: usize) -> f64 {
    let mut s = 0.0;
    for b in 0..k {
        for a in 0..k {
            s += m[(r * k + a, c * k + b)].powi(2);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rnd(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }

    #[test]
    fn corrupted_edges_of_a_consistent_network_are_recovered() {
        // C_ij = R_j R_i^T (random orthogonal R_i, K = 6, N = 8, every ordered pair), 20 % of
        // the edges replaced by random orthogonal maps: L recovers every block to 1e-3 and is
        // of rank K.
        let (n, k) = (8, 6);
        let mut seed = 9;
        let r: Vec<Mat<f64>> = (0..n).map(|_| Mat::from_fn(k, k, |_, _| rnd(&mut seed)).qr().compute_thin_Q()).collect();
        let mul = |a: &Mat<f64>, b: faer::MatRef<'_, f64>| {
            let mut c = Mat::zeros(k, k);
            matmul(c.as_mut(), Accum::Replace, a.as_ref(), b, 1.0, Par::Seq);
            c
        };
        let mut edges = Vec::new();
        let mut x = 0;
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    x += 1;
                    let c = if x % 5 == 0 { Mat::from_fn(k, k, |_, _| rnd(&mut seed)).qr().compute_thin_Q() } else { mul(&r[j], r[i].transpose()) };
                    edges.push(Edge { i, j, c, w: 1.0 });
                }
            }
        }
        let z = lowrank(n, &edges, k, &LowRankOptions::default()).unwrap();
        assert!(z.residual <= 1e-7, "{}", z.residual);
        assert_eq!(z.rank, k);
        for i in 0..n {
            for j in 0..n {
                let t = mul(&r[j], r[i].transpose());
                let c = z.map(i, j);
                let mut m = 0.0f64;
                for b in 0..k {
                    for a in 0..k {
                        m = m.max((c[(a, b)] - t[(a, b)]).abs());
                    }
                }
                assert!(m < 1e-3, "({i},{j}) {m}");
            }
        }
    }
}
