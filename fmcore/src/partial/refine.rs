//! Partial refinement: ZoomOut (Melzi et al. 2019) on a partial map, with the part's basis
//! growing at the slope r/k of the full shape's and the matches restricted to the full-shape
//! vertices inside the indicator (course section 4.1's partial ICP, in ZoomOut's form).
//!
//! With C (kf x kp, part -> full): p2p_21 = for every part vertex x, the full vertex y in the
//! region minimising `||Phi_N[x, :kp] - (Phi_M[:, :kf] C)[y]||`; then
//! `C = (Phi_N[:, :kp']^T S_N Phi_M[p2p_21, :kf'])^T` at the next sizes.

use crate::error::Result;
use crate::fmap::convert::p2p_to_fmap;
use crate::knn;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef};

/// p2p_21 of C (kf x kp) restricted to the full-shape vertices `region` (non-empty).
pub fn partial_p2p(c: MatRef<'_, f64>, phi_full: MatRef<'_, f64>, phi_part: MatRef<'_, f64>, region: &[usize]) -> Vec<usize> {
    let (kf, kp) = c.shape();
    let sub = Mat::from_fn(region.len(), kf, |i, j| phi_full[(region[i], j)]);
    let mut emb = Mat::<f64>::zeros(region.len(), kp);
    matmul(emb.as_mut(), Accum::Replace, sub.as_ref(), c, 1.0, crate::numerics::threads::par());
    let nn = knn::nearest(emb.as_ref(), phi_part.subcols(0, kp));
    nn.into_iter().map(|i| region[i]).collect()
}

/// Partial ZoomOut from C (kf0 x kp0) to (k x r), one full-shape eigenfunction per step and the
/// part's following at the slope r/k. Returns the final C and its point map.
pub fn partial_zoomout(
    c0: MatRef<'_, f64>,
    phi_full: MatRef<'_, f64>,
    phi_part: MatRef<'_, f64>,
    mass_part: &[f64],
    region: &[usize],
    k: usize,
    r: usize,
) -> Result<(Mat<f64>, Vec<usize>)> {
    let mut c = c0.to_owned();
    loop {
        let p2p = partial_p2p(c.as_ref(), phi_full, phi_part, region);
        let kf = c.nrows();
        if kf >= k {
            return Ok((c, p2p));
        }
        let kf2 = kf + 1;
        let kp2 = ((kf2 as f64 * r as f64 / k as f64).round() as usize).clamp(1, r);
        // p2p_to_fmap gives Phi_N^T S_N Phi_M[p2p] (kp2 x kf2), the map full -> part.
        let c12 = p2p_to_fmap(&p2p, phi_full.subcols(0, kf2), phi_part.subcols(0, kp2), mass_part)?;
        c = c12.transpose().to_owned();
    }
}
