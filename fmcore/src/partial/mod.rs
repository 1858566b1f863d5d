//! Partial functional maps (course section 4.1; Rodolà, Cosmo, Bronstein, Torsello, Cremers
//! 2017, "Partial Functional Correspondence"): a part N (shape 2) matched into a full model M
//! (shape 1).
//!
//! * [`rank`]: `r = #{j : lambda_j(N) < lambda_k(M)}`, the slope r/k of the slanted diagonal
//!   (it estimates area(N)/area(M)), and the mask W of that diagonal.
//! * [`cstep`]: `min_C w ||C A - B(v)||_{2,1} + mu1 ||C o W||^2 + mu2 ||C^T C - diag(1_r, 0)||^2`,
//!   C (k x k) mapping the part's coefficients to the full shape's (rows = full index),
//!   `A = Phi_N^T S_N F`, `B(v) = Phi_M^T S_M diag(eta(v)) G`.
//! * [`vstep`]: `min_v w ||C A - B(v)||_{2,1} + mu3 (area(N) - sum_i a_i eta(v_i))^2 + mu4 MS(eta(v))`,
//!   `eta(v) = (tanh(6 (v - 1/2)) + 1) / 2`, MS the Mumford-Shah-type length of the soft
//!   boundary; v starts at the transfer of the part's constant function, `Phi_M C Phi_N^T S_N 1`.
//! * The two steps alternate (at most `outer` times, stopping when the C-energy rises);
//!   [`refine`] then runs a partial ZoomOut whose matches are restricted to `eta(v) > 1/2`.
//!
//! The published weights (mu1 = 1, mu2 = 1e3, mu3 = 1, mu4 = 1e2, sigma = 0.2) are tuned for
//! full shapes of area about 1.75e4: the energies are evaluated as if both shapes were scaled by
//! one factor s to that area (the data term scales by s, the area term by s^4, MS by s; C does not
//! change), so the weights hold at any scale. The default mu2 is 30, not 1e3: with WKS
//! descriptors (the paper used SHOT) 1e3 let the orthogonality swamp the data term (FAUST plane
//! cut, mean error x100 40.4 at 1e3, 35.9 at 1e2, 31.4 at 30, 45.3 at 1; tuned on that one pair).
//!
//! Conventions: fmtools' `C12` (k2 x k1, full -> part) is `C^T`; `p2p_21` has a full-shape
//! vertex for each part vertex. Costs: O(k^2 p + k^3) per C-step evaluation, O(n k p) per
//! v-step evaluation, no dense n x n anywhere.

pub mod clutter;
pub mod cstep;
pub mod puzzle;
use crate::numerics::lbfgs;
pub mod refine;
pub mod rank;
pub mod vstep;

use crate::error::{FmError, Result};
use crate::shape::{Geometry, Mesh};
use crate::spectral::Spectrum;
use cstep::{CEnergy, CTerms};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef};
use vstep::{eta, VEnergy, VTerms};

/// Options of [`partial_map`]; the defaults are the paper's (see the module docs).
#[derive(Debug, Clone)]
pub struct PartialOptions {
    pub k: usize,
    pub mu1: f64,
    pub mu2: f64,
    pub mu3: f64,
    pub mu4: f64,
    pub sigma: f64,
    /// Outer iterations (C-step + v-step).
    pub outer: usize,
    pub c_iters: usize,
    pub v_iters: usize,
    /// Size of the full-shape basis where the partial ZoomOut starts (0: no refinement).
    pub refine_from: usize,
    /// Area the full shape is (virtually) scaled to.
    pub ref_area: f64,
    /// The alternation stops when the C-energy rises by more than this fraction.
    pub rise_tol: f64,
    /// Initial C (k x k, part -> full) instead of the mask's `(max W - W) / max W`.
    pub init_c: Option<Mat<f64>>,
    /// Soft indicator on the full shape masking B in the first C-step (default all ones; the
    /// puzzle's partition-of-unity round passes its u_i here).
    pub init_mask: Option<Vec<f64>>,
}

impl Default for PartialOptions {
    fn default() -> Self {
        PartialOptions { k: 90, mu1: 1.0, mu2: 30.0, mu3: 1.0, mu4: 1e2, sigma: 0.2, outer: 4, c_iters: 1000, v_iters: 200, refine_from: 0, ref_area: 1.75e4, rise_tol: 0.05, init_c: None, init_mask: None }
    }
}

/// The energies after one outer iteration.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct OuterReport {
    pub c: CTerms,
    pub v: VTerms,
    pub c_iters: usize,
    pub v_iters: usize,
}

/// What [`partial_map`] computed.
#[derive(Debug, Clone)]
pub struct PartialResult {
    /// C (k x k), part -> full, rows = full index (the paper's C); `c.transpose()` is C12.
    pub c: Mat<f64>,
    /// The soft indicator eta(v) on the full shape, (n1,), in [0, 1].
    pub v: Vec<f64>,
    /// For each part vertex, a full-shape vertex.
    pub p2p_21: Vec<usize>,
    pub r: usize,
    pub slope: f64,
    pub outer: Vec<OuterReport>,
    pub area_full: f64,
    pub area_part: f64,
    /// sum_i a_i eta(v_i).
    pub area_v: f64,
    /// Relative residual of the kept outer iteration, `||C A - B(v)||_{2,1} / ||A||_{2,1}`: near
    /// 0 when the part's descriptors are explained by the model's inside v, near 1 (or above)
    /// when nothing matches (the clutter and puzzle tools reject parts by it).
    pub fit: f64,
}

/// Check the inputs of [`partial_map`]: k against both spectra, the part's area against the
/// full shape's, descriptor sizes. Errors name the offending side ("full shape", "part").
pub fn check_inputs(full: &Spectrum, part: &Spectrum, g: MatRef<'_, f64>, f: MatRef<'_, f64>, k: usize) -> Result<()> {
    if k < 2 {
        return Err(FmError::usage("k must be at least 2"));
    }
    for (s, name) in [(full, "full shape"), (part, "part")] {
        if k > s.k() {
            return Err(FmError::input(format!("{name}: k = {k} but only {} eigenpairs are stored", s.k())));
        }
    }
    let (af, ap): (f64, f64) = (full.mass.iter().sum(), part.mass.iter().sum());
    if ap > af {
        return Err(FmError::input(format!("the part's area {ap:.6} is larger than the full shape's {af:.6}")));
    }
    if g.nrows() != full.n() || f.nrows() != part.n() {
        return Err(FmError::input(format!(
            "descriptors have {} and {} rows but the shapes have {} and {} vertices",
            g.nrows(),
            f.nrows(),
            full.n(),
            part.n()
        )));
    }
    if g.ncols() != f.ncols() || g.ncols() == 0 {
        return Err(FmError::input(format!("descriptors have {} and {} columns", g.ncols(), f.ncols())));
    }
    Ok(())
}

/// Projected, masked descriptors `Phi^T diag(w) D` (k x p).
fn project(phi: MatRef<'_, f64>, w: &[f64], d: MatRef<'_, f64>) -> Mat<f64> {
    let h = Mat::from_fn(d.nrows(), d.ncols(), |i, j| w[i] * d[(i, j)]);
    crate::numerics::tall::gemm_tn(phi, h.as_ref())
}

/// Partial functional map of `part` (shape 2) into `full` (shape 1) from descriptors `g` on the
/// full shape and `f` on the part (same columns). `mesh_full` gives the MS term its gradients.
pub fn partial_map(full: &Spectrum, part: &Spectrum, mesh_full: &Mesh, g: MatRef<'_, f64>, f: MatRef<'_, f64>, opt: &PartialOptions, on_iter: &mut dyn FnMut(&str)) -> Result<PartialResult> {
    let k = opt.k;
    check_inputs(full, part, g, f, k)?;
    if mesh_full.n_vertices() != full.n() {
        return Err(FmError::input(format!("full shape: the mesh has {} vertices but the spectrum {}", mesh_full.n_vertices(), full.n())));
    }
    let (phi_m, phi_n) = (full.evecs.as_ref().subcols(0, k), part.evecs.as_ref().subcols(0, k));
    let (area_full, area_part): (f64, f64) = (full.mass.iter().sum(), part.mass.iter().sum());
    let s2 = opt.ref_area / area_full;
    let s = s2.sqrt();
    let r = rank::rank_estimate(&full.evals, &part.evals, k);
    let w = rank::slanted_mask(k, r);
    let wmax = (0..k).flat_map(|j| (0..k).map(move |i| (i, j))).fold(0.0f64, |m, (i, j)| m.max(w[(i, j)]));
    let w2 = Mat::from_fn(k, k, |i, j| w[(i, j)] * w[(i, j)]);
    let d: Vec<f64> = (0..k).map(|i| if i < r { 1.0 } else { 0.0 }).collect();
    // Descriptor columns are taken as unit M-norm on their own shape (fm-descriptors'
    // convention); scaled by sqrt(own area) they have unit mean square on both shapes, the
    // scale a part shares with its model.
    let (gs, fs) = (area_full.sqrt(), area_part.sqrt());
    let g = Mat::from_fn(g.nrows(), g.ncols(), |i, j| gs * g[(i, j)]);
    let g = g.as_ref();
    let fmass: Vec<f64> = part.mass.iter().map(|m| m * fs).collect();
    let a = project(phi_n, &fmass, f);
    let scale_a = (0..a.ncols()).map(|j| a.col(j).norm_l2()).sum::<f64>() / a.ncols() as f64;
    let eps = 1e-6 * scale_a.max(1e-300);
    let geo = Geometry::new(mesh_full);
    let mut c: Vec<f64> = match &opt.init_c {
        Some(c0) if c0.shape() == (k, k) => (0..k * k).map(|x| c0[(x % k, x / k)]).collect(),
        Some(c0) => return Err(FmError::input(format!("initial map is {}x{}, expected {k}x{k}", c0.nrows(), c0.ncols()))),
        None => (0..k * k).map(|x| (wmax - w[(x % k, x / k)]) / wmax.max(1e-300)).collect(),
    };
    let mut v: Vec<f64> = vec![1.0; full.n()];
    let mut u: Vec<f64> = match &opt.init_mask {
        Some(m) if m.len() == full.n() => m.clone(),
        Some(m) => return Err(FmError::input(format!("initial mask has {} values, expected {}", m.len(), full.n()))),
        None => vec![1.0; full.n()],
    };
    let a_norm: f64 = (0..a.ncols()).map(|j| a.col(j).norm_l2()).sum::<f64>().max(1e-300);
    let mut outer = Vec::new();
    let mut best: Option<(f64, Vec<f64>, Vec<f64>)> = None;
    for it in 0..opt.outer.max(1) {
        // C-step.
        let au: Vec<f64> = full.mass.iter().zip(&u).map(|(m, u)| m * u).collect();
        let ce = CEnergy { a: a.clone(), b: project(phi_m, &au, g), w2: w2.clone(), d: d.clone(), w_data: s, mu1: opt.mu1, mu2: opt.mu2, eps };
        let rep = lbfgs::minimize_gtol(
            |x, gr| ce.eval(x, Some(gr)).total,
            std::mem::take(&mut c),
            1e-6,
            opt.c_iters,
        );
        c = rep.x;
        let cterms = ce.eval(&c, None);
        on_iter(&format!("outer {}: C-step {} iterations, energy {:.6e}", it + 1, rep.n_iter, cterms.total));
        if let Some((e, _, _)) = &best {
            if cterms.total > *e * (1.0 + opt.rise_tol) {
                break;
            }
        }
        // v-step.
        let cm = MatRef::from_column_major_slice(&c, k, k);
        if it == 0 {
            // v0 = Phi_M C Phi_N^T S_N 1.
            let ones = Mat::from_fn(part.n(), 1, |_, _| 1.0);
            let c1 = project(phi_n, &part.mass, ones.as_ref());
            let mut cc1 = Mat::<f64>::zeros(k, 1);
            matmul(cc1.as_mut(), Accum::Replace, cm, c1.as_ref(), 1.0, faer::Par::Seq);
            let mut v0 = Mat::<f64>::zeros(full.n(), 1);
            matmul(v0.as_mut(), Accum::Replace, phi_m, cc1.as_ref(), 1.0, crate::numerics::threads::par());
            v = (0..full.n()).map(|i| v0[(i, 0)].clamp(-0.5, 1.5)).collect();
        }
        let mut ca = Mat::<f64>::zeros(k, a.ncols());
        matmul(ca.as_mut(), Accum::Replace, cm, a.as_ref(), 1.0, faer::Par::Seq);
        let mut ve = VEnergy::new(ca, phi_m, g, &full.mass, &geo, area_part);
        ve.w_data = s;
        ve.mu3 = opt.mu3 * s2 * s2;
        ve.mu4 = opt.mu4 * s;
        ve.sigma = opt.sigma;
        ve.eps = eps;
        let vrep = lbfgs::minimize_gtol(|x, gr| ve.eval(x, Some(gr)).total, std::mem::take(&mut v), 1e-8, opt.v_iters);
        v = vrep.x;
        let vterms = ve.eval(&v, None);
        u = v.iter().map(|&x| eta(x)).collect();
        on_iter(&format!("outer {}: v-step {} iterations, area {:.4} of {:.4}", it + 1, vrep.n_iter, vterms.area_u, area_part));
        outer.push(OuterReport { c: cterms, v: vterms, c_iters: rep.n_iter, v_iters: vrep.n_iter });
        best = Some((cterms.total, c.clone(), u.clone()));
    }
    let fit = outer.last().map(|o| o.v.data / a_norm).unwrap_or(f64::INFINITY);
    let (_, c_best, u_best) = best.expect("one outer iteration");
    let c_mat = MatRef::from_column_major_slice(&c_best, k, k).to_owned();
    let mut region: Vec<usize> = (0..full.n()).filter(|&i| u_best[i] > 0.5).collect();
    if region.is_empty() {
        region = (0..full.n()).collect();
    }
    let (c_out, p2p) = if opt.refine_from > 0 && opt.refine_from < k {
        on_iter("partial ZoomOut");
        let kf0 = opt.refine_from;
        let kp0 = ((kf0 as f64 * r as f64 / k as f64).round() as usize).clamp(1, r);
        let (cr, p) = refine::partial_zoomout(c_mat.as_ref().submatrix(0, 0, kf0, kp0), phi_m, phi_n, &part.mass, &region, k, r)?;
        let mut cfull = Mat::<f64>::zeros(k, k);
        for j in 0..cr.ncols() {
            for i in 0..cr.nrows() {
                cfull[(i, j)] = cr[(i, j)];
            }
        }
        (cfull, p)
    } else {
        let p = refine::partial_p2p(c_mat.as_ref().submatrix(0, 0, k, r), phi_m, phi_n, &region);
        (c_mat, p)
    };
    let area_v = u_best.iter().zip(&full.mass).map(|(u, m)| u * m).sum();
    Ok(PartialResult { c: c_out, v: u_best, p2p_21: p2p, r, slope: r as f64 / k as f64, outer, area_full, area_part, area_v, fit })
}

#[cfg(test)]
mod tests;
