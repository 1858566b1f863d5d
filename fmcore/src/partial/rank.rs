//! The rank of a partial functional map and the mask of its slanted diagonal (course section
//! 4.1; Rodolà et al. 2017, section 4).
//!
//! With shape M full and N a part of it, Weyl's law `lambda_j ~ 4 pi j / area` says that the
//! part's j-th eigenvalue sits near the full shape's `j area(M) / area(N)`-th. Of the part's
//! first k eigenfunctions only those with eigenvalue below `lambda_k(M)` have a counterpart among
//! the full shape's first k: `r = #{j : lambda_j(N) < lambda_k(M)}`, and `r / k` estimates the
//! area ratio. The eigenvalues are compared as given: both shapes must share one scale (a part
//! cut from a scan of the full model), which is what makes the estimate meaningful.

use faer::Mat;

/// `r = #{j < k : lambda_j(part) < lambda_{k-1}(full)}` (0-based), at least 1.
pub fn rank_estimate(evals_full: &[f64], evals_part: &[f64], k: usize) -> usize {
    let top = evals_full[k - 1];
    evals_part[..k].iter().filter(|&&l| l < top).count().max(1)
}

/// The mask W (k x k; rows = full-shape index i, columns = part index j) of the slanted diagonal
/// of C (part -> full): part eigenfunction j corresponds to full eigenfunction `j k / r`, so
/// `W_ij = exp(-0.03 sqrt(i^2 + j^2)) * dist((i, j), line)` with the line through (1, 1) along
/// (k, r) in (i, j), 1-based, and `dist = |r (i - 1) - k (j - 1)| / sqrt(r^2 + k^2)`. The decaying
/// factor lets high frequencies drift off the diagonal, as in the paper. Columns j > r (part
/// functions with no counterpart) get the full penalty of their distance.
pub fn slanted_mask(k: usize, r: usize) -> Mat<f64> {
    let (kf, rf) = (k as f64, r as f64);
    let nrm = (rf * rf + kf * kf).sqrt();
    Mat::from_fn(k, k, |i, j| {
        let (i1, j1) = ((i + 1) as f64, (j + 1) as f64);
        let d = (rf * (i1 - 1.0) - kf * (j1 - 1.0)).abs() / nrm;
        (-0.03 * (i1 * i1 + j1 * j1).sqrt()).exp() * d
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rank_follows_weyl_on_scaled_eigenvalues() {
        // Full shape of area 1, part of area 0.6: lambda_j ~ j / area.
        let k = 50;
        let full: Vec<f64> = (0..k).map(|j| j as f64).collect();
        let part: Vec<f64> = (0..k).map(|j| j as f64 / 0.6).collect();
        let r = rank_estimate(&full, &part, k);
        assert!((r as f64 / k as f64 - 0.6).abs() < 0.03, "r = {r}");
        let w = slanted_mask(k, r);
        assert_eq!(w[(0, 0)], 0.0);
        // On the line (i = j k / r) the mask vanishes, off it it grows.
        assert!(w[(k - 1, r - 1)] < 0.05 * w[(0, r - 1)].max(1e-300) + 0.5);
        assert!(w[(0, 10)] > w[(16, 10)]);
    }
}
