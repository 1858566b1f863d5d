//! Non-rigid puzzles (course section 4.3; Litany, Rodolà, Bronstein, Bronstein, Cremers 2016):
//! parts 1..p matched into one model M. Each part gets a partial functional map C_i and a
//! point map into M; the model gets a segmentation u (n_M x (p+1)) with `sum_i u_i = 1` per
//! vertex, column 0 the part of M that no part covers ("missing").
//!
//! Our version of the paper's alternation:
//! 1. votes: every part vertex votes, with its area, for the model vertex whose descriptor
//!    (rows scaled to unit norm) is nearest; the votes of part i, a measure on the model, are
//!    smoothed in the model's first `k_smooth` eigenfunctions, `s_i = Phi (Phi^T votes_i)`, a
//!    density near 1 where the part lies and low elsewhere (a local descriptor such as SHOT is
//!    needed: it is the same on a part and on the model away from the cut);
//! 2. competition (the u-step): each model vertex goes to the part of largest `s_i`, or to
//!    "missing" when every `s_i < tau`; `u_i = s_i^+ / (tau + sum_j s_j^+)`, `u_0 = tau / (..)`.
//!    A part that wins less than `min_won` of its own area is rejected (a part of nothing
//!    spreads its votes thin) and the competition is run again without it;
//! 3. C-steps: each accepted part is matched by the 4.1 partial map ([`super::partial_map`],
//!    judged by [`super::clutter::judge`]: relative residual, metric distortion) with the model's
//!    descriptors masked by its region (the first C-step); a part failing those tests is
//!    rejected and (2) is run again; its point map is restricted to its region;
//! 4. `rounds` (default 1) times the joint u-step of the 4.1 energies: u a row-wise softmax of
//!    free variables z (rows on the simplex),
//!    `E(u) = sum_i [ w ||C_i A_i - Phi^T S diag(u_i) G||_{2,1} + mu3 (area_i - a . u_i)^2
//!    + mu4 MS(u_i) ]` ([`super::vstep::VEnergy::eval_u`] summed), L-BFGS from (2)'s u,
//!    alternated with C-steps masked by u_i.
//!
//! Parts are matched one after the other (deterministic). Costs: the votes are one nearest
//! neighbour search per part (GEMM-pruned, [`crate::knn::nearest`]) and O(n k_smooth); a joint
//! u-step evaluation is O(p n_M k d); nothing n x n is stored.

use super::clutter::{judge, Candidate};
use super::cstep::CEnergy;
use super::vstep::VEnergy;
use super::{project, rank, refine, PartialOptions};
use crate::error::{FmError, Result};
use crate::numerics::lbfgs;
use crate::shape::{Geometry, Mesh};
use crate::spectral::Spectrum;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef};

/// What [`puzzle`] computed.
#[derive(Debug, Clone)]
pub struct PuzzleResult {
    /// (n_M, p + 1): column 0 missing, column i part i; rows sum to 1.
    pub u: Mat<f64>,
    /// Per part: C12 (k_i x k_i, model -> part; zero for a rejected part).
    pub c12: Vec<Mat<f64>>,
    /// Per part: a model vertex per part vertex, -1 for a rejected part.
    pub p2p: Vec<Vec<i64>>,
    pub parts: Vec<Candidate>,
    /// Joint u-step energy after each round (the first: from the parts' own indicators).
    pub energies: Vec<f64>,
}

/// Options of [`puzzle`] beyond the 4.1 map's.
#[derive(Debug, Clone)]
pub struct PuzzleOptions {
    pub max_fit: f64,
    pub max_distortion: f64,
    /// Rounds of (joint u-step, C-steps).
    pub rounds: usize,
    /// L-BFGS iterations of each joint u-step.
    pub u_iters: usize,
    /// Eigenfunctions of the model smoothing the votes.
    pub k_smooth: usize,
    /// Density below which a model vertex is "missing".
    pub tau: f64,
    /// Smallest fraction of its own area a part must win.
    pub min_won: f64,
}

impl Default for PuzzleOptions {
    fn default() -> Self {
        PuzzleOptions { max_fit: 0.5, max_distortion: 1.0, rounds: 1, u_iters: 150, k_smooth: 20, tau: 0.2, min_won: 0.5 }
    }
}

/// One accepted part's fixed data for the joint steps.
struct PartData {
    idx: usize,
    k: usize,
    r: usize,
    /// Phi_N^T S_N F scaled as in partial_map, (k x d).
    a: Mat<f64>,
    w2: Mat<f64>,
    d: Vec<f64>,
    eps: f64,
    area: f64,
    /// C (k x k, part -> model), column-major.
    c: Vec<f64>,
}

/// Row-wise softmax of z (n x q, column-major) into u.
fn softmax(z: &[f64], n: usize, q: usize, u: &mut [f64]) {
    for x in 0..n {
        let m = (0..q).map(|j| z[x + j * n]).fold(f64::NEG_INFINITY, f64::max);
        let mut s = 0.0;
        for j in 0..q {
            let e = (z[x + j * n] - m).exp();
            u[x + j * n] = e;
            s += e;
        }
        for j in 0..q {
            u[x + j * n] /= s;
        }
    }
}

/// Rows of `d` scaled to unit Euclidean norm (zero rows stay zero).
fn unit_rows(d: MatRef<'_, f64>) -> Mat<f64> {
    let l: Vec<f64> = (0..d.nrows()).map(|i| (0..d.ncols()).map(|j| d[(i, j)] * d[(i, j)]).sum::<f64>().sqrt()).collect();
    Mat::from_fn(d.nrows(), d.ncols(), |i, j| if l[i] > 0.0 { d[(i, j)] / l[i] } else { 0.0 })
}

/// The smoothed vote density of a part on the model (step 1 of the module docs).
pub fn vote_density(model: &Spectrum, g_unit: MatRef<'_, f64>, part: &Spectrum, f: MatRef<'_, f64>, k_smooth: usize) -> Vec<f64> {
    let n = model.n();
    let nn = crate::knn::nearest(g_unit, unit_rows(f).as_ref());
    let mut votes = vec![0.0; n];
    for (x, &y) in nn.iter().enumerate() {
        votes[y] += part.mass[x];
    }
    let k = k_smooth.clamp(1, model.k());
    let phi = model.evecs.as_ref().subcols(0, k);
    let c: Vec<f64> = (0..k).map(|j| (0..n).map(|x| phi[(x, j)] * votes[x]).sum()).collect();
    (0..n).map(|x| (0..k).map(|j| phi[(x, j)] * c[j]).sum()).collect()
}

/// The competition (step 2): labels (0 = missing, i + 1 = part i) over the active parts.
fn compete(dens: &[Vec<f64>], active: &[bool], tau: f64, n: usize) -> Vec<usize> {
    (0..n)
        .map(|x| {
            let mut best = (0usize, tau);
            for (i, d) in dens.iter().enumerate() {
                if active[i] && d[x] > best.1 {
                    best = (i + 1, d[x]);
                }
            }
            best.0
        })
        .collect()
}

/// Match `parts` (spectrum, descriptors) into the model (see the module docs).
pub fn puzzle(
    model: &Spectrum,
    mesh_model: &Mesh,
    g: MatRef<'_, f64>,
    parts: &[(&Spectrum, MatRef<'_, f64>)],
    opt: &PartialOptions,
    popt: &PuzzleOptions,
    on_iter: &mut dyn FnMut(&str),
) -> Result<PuzzleResult> {
    if parts.is_empty() {
        return Err(FmError::usage("no parts"));
    }
    let n = model.n();
    let p = parts.len();
    let area_model: f64 = model.mass.iter().sum();
    // (1) Votes.
    let g_unit = unit_rows(g);
    let dens: Vec<Vec<f64>> = parts
        .iter()
        .enumerate()
        .map(|(i, (sp, f))| {
            on_iter(&format!("part {} of {p}: descriptor votes", i + 1));
            vote_density(model, g_unit.as_ref(), sp, *f, popt.k_smooth)
        })
        .collect();
    let areas: Vec<f64> = parts.iter().map(|(sp, _)| sp.mass.iter().sum()).collect();
    let mut cands: Vec<Candidate> = parts
        .iter()
        .enumerate()
        .map(|(i, (sp, _))| Candidate { n_vertices: sp.n(), area: areas[i], k: opt.k.min(sp.k()), fit: f64::INFINITY, r: 0, area_v: 0.0, distortion: f64::INFINITY, accepted: true, reason: String::new() })
        .collect();
    let mut active = vec![true; p];
    // (2) Competition; reject the part winning the smallest share below min_won, repeat.
    let mut label = compete(&dens, &active, popt.tau, n);
    loop {
        let won: Vec<f64> = (0..p).map(|i| (0..n).filter(|&x| label[x] == i + 1).map(|x| model.mass[x]).sum::<f64>() / areas[i].max(1e-300)).collect();
        let worst = (0..p).filter(|&i| active[i] && won[i] < popt.min_won).min_by(|&a, &b| won[a].total_cmp(&won[b]));
        let Some(i) = worst else { break };
        active[i] = false;
        cands[i].accepted = false;
        cands[i].reason = format!("won {:.3} of its area in the competition for the model (below {})", won[i], popt.min_won);
        on_iter(&format!("part {}: rejected, {}", i + 1, cands[i].reason));
        label = compete(&dens, &active, popt.tau, n);
    }
    // (3) Each accepted part matched with the model masked by its region.
    let mut alone: Vec<Option<super::PartialResult>> = vec![None; p];
    for (i, (sp, f)) in parts.iter().enumerate() {
        if !active[i] {
            continue;
        }
        on_iter(&format!("part {} of {p}: partial map into its region", i + 1));
        let mask: Vec<f64> = (0..n).map(|x| if label[x] == i + 1 { 1.0 } else { 0.0 }).collect();
        let o = PartialOptions { init_mask: Some(mask), ..opt.clone() };
        let (cand, res) = judge(model, mesh_model, g, sp, sp.mesh.as_ref(), *f, &o, popt.max_fit, popt.max_distortion, on_iter)?;
        cands[i] = cand;
        if cands[i].accepted {
            alone[i] = res;
        } else {
            active[i] = false;
            on_iter(&format!("part {}: rejected, {}", i + 1, cands[i].reason));
        }
    }
    // Fixed data of the accepted parts, scaled as in partial_map.
    let s2 = opt.ref_area / area_model;
    let s = s2.sqrt();
    let gs = area_model.sqrt();
    let gm = Mat::from_fn(g.nrows(), g.ncols(), |i, j| gs * g[(i, j)]);
    let mut pd: Vec<PartData> = Vec::new();
    for (i, (sp, f)) in parts.iter().enumerate() {
        let (true, Some(res)) = (cands[i].accepted, alone[i].as_ref()) else { continue };
        let k = res.c.nrows();
        let area: f64 = sp.mass.iter().sum();
        let fmass: Vec<f64> = sp.mass.iter().map(|m| m * area.sqrt()).collect();
        let a = project(sp.evecs.as_ref().subcols(0, k), &fmass, *f);
        let scale_a = (0..a.ncols()).map(|j| a.col(j).norm_l2()).sum::<f64>() / a.ncols() as f64;
        let r = rank::rank_estimate(&model.evals, &sp.evals, k);
        let w = rank::slanted_mask(k, r);
        let w2 = Mat::from_fn(k, k, |x, y| w[(x, y)] * w[(x, y)]);
        let d: Vec<f64> = (0..k).map(|x| if x < r { 1.0 } else { 0.0 }).collect();
        let c: Vec<f64> = (0..k * k).map(|x| res.c[(x % k, x / k)]).collect();
        pd.push(PartData { idx: i, k, r, a, w2, d, eps: 1e-6 * scale_a.max(1e-300), area, c });
    }
    let q = pd.len() + 1;
    let mut u = vec![0.0; n * q];
    let mut energies = Vec::new();
    if !pd.is_empty() {
        // Start: the competition's u (rows on the simplex).
        let mut z = vec![0.0; n * q];
        for x in 0..n {
            let sp: Vec<f64> = pd.iter().map(|d| dens[d.idx][x].max(0.0)).collect();
            let den = popt.tau + sp.iter().sum::<f64>();
            u[x] = popt.tau / den;
            for (j, v) in sp.iter().enumerate() {
                u[x + (j + 1) * n] = v / den;
            }
            for j in 0..q {
                z[x + j * n] = u[x + j * n].max(1e-3).ln();
            }
        }
        let geo = Geometry::new(mesh_model);
        for round in 0..popt.rounds {
            // (2) Joint u-step.
            let ves: Vec<VEnergy> = pd
                .iter()
                .map(|d| {
                    let k = d.k;
                    let cm = MatRef::from_column_major_slice(&d.c, k, k);
                    let mut ca = Mat::<f64>::zeros(k, d.a.ncols());
                    matmul(ca.as_mut(), Accum::Replace, cm, d.a.as_ref(), 1.0, faer::Par::Seq);
                    let mut ve = VEnergy::new(ca, model.evecs.as_ref().subcols(0, k), gm.as_ref(), &model.mass, &geo, d.area);
                    ve.w_data = s;
                    ve.mu3 = opt.mu3 * s2 * s2;
                    ve.mu4 = opt.mu4 * s;
                    ve.sigma = opt.sigma;
                    ve.eps = d.eps;
                    ve
                })
                .collect();
            let mut uu = vec![0.0; n * q];
            let mut gu = vec![0.0; n];
            let mut fg = |zz: &[f64], grad: &mut [f64]| -> f64 {
                softmax(zz, n, q, &mut uu);
                let mut e = 0.0;
                // grad_u per column, then the softmax Jacobian: dz_j = u_j (g_j - sum_l u_l g_l).
                let mut gall = vec![0.0; n * q];
                for (j, ve) in ves.iter().enumerate() {
                    let col = &uu[(j + 1) * n..(j + 2) * n];
                    e += ve.eval_u(col, Some(&mut gu)).total;
                    gall[(j + 1) * n..(j + 2) * n].copy_from_slice(&gu);
                }
                for x in 0..n {
                    let mean: f64 = (0..q).map(|j| uu[x + j * n] * gall[x + j * n]).sum();
                    for j in 0..q {
                        grad[x + j * n] = uu[x + j * n] * (gall[x + j * n] - mean);
                    }
                }
                e
            };
            let mut g0 = vec![0.0; n * q];
            let e0 = fg(&z, &mut g0);
            if round == 0 {
                energies.push(e0);
            }
            let rep = lbfgs::minimize_gtol(&mut fg, z.clone(), 1e-8, popt.u_iters);
            z = rep.x;
            let e1 = fg(&z, &mut g0);
            energies.push(e1);
            softmax(&z, n, q, &mut u);
            let areas: Vec<String> = (0..q).map(|j| format!("{:.3}", (0..n).map(|x| u[x + j * n] * model.mass[x]).sum::<f64>() / area_model)).collect();
            on_iter(&format!("round {}: u-step {} iterations, energy {e0:.4e} -> {e1:.4e}, area fractions [{}]", round + 1, rep.n_iter, areas.join(", ")));
            // (3) C-steps with the model's descriptors masked by u_i.
            for (j, d) in pd.iter_mut().enumerate() {
                let k = d.k;
                let au: Vec<f64> = (0..n).map(|x| model.mass[x] * u[x + (j + 1) * n]).collect();
                let ce = CEnergy { a: d.a.clone(), b: project(model.evecs.as_ref().subcols(0, k), &au, gm.as_ref()), w2: d.w2.clone(), d: d.d.clone(), w_data: s, mu1: opt.mu1, mu2: opt.mu2, eps: d.eps };
                let rep = lbfgs::minimize_gtol(|x, gr| ce.eval(x, Some(gr)).total, std::mem::take(&mut d.c), 1e-6, opt.c_iters);
                d.c = rep.x;
                on_iter(&format!("round {}: part {} C-step {} iterations", round + 1, d.idx + 1, rep.n_iter));
            }
        }
    } else {
        u.iter_mut().for_each(|x| *x = 1.0);
    }
    // Outputs: u with p + 1 columns (zeros for rejected parts), maps restricted to each part's
    // argmax region.
    let mut uo = Mat::<f64>::zeros(n, p + 1);
    for x in 0..n {
        uo[(x, 0)] = u[x];
        for (j, d) in pd.iter().enumerate() {
            uo[(x, d.idx + 1)] = u[x + (j + 1) * n];
        }
    }
    let label: Vec<usize> = (0..n).map(|x| (0..q).fold(0, |b, j| if u[x + j * n] > u[x + b * n] { j } else { b })).collect();
    let mut c12: Vec<Mat<f64>> = cands.iter().map(|c| Mat::zeros(c.k, c.k)).collect();
    let mut p2p: Vec<Vec<i64>> = parts.iter().map(|(s, _)| vec![-1; s.n()]).collect();
    for (j, d) in pd.iter().enumerate() {
        let k = d.k;
        let cm = MatRef::from_column_major_slice(&d.c, k, k);
        let mut region: Vec<usize> = (0..n).filter(|&x| label[x] == j + 1).collect();
        if region.is_empty() {
            region = (0..n).collect();
        }
        let sp = parts[d.idx].0;
        let pm = refine::partial_p2p(cm.submatrix(0, 0, k, d.r), model.evecs.as_ref().subcols(0, k), sp.evecs.as_ref().subcols(0, k), &region);
        p2p[d.idx] = pm.iter().map(|&x| x as i64).collect();
        c12[d.idx] = cm.transpose().to_owned();
        cands[d.idx].area_v = (0..n).map(|x| u[x + (j + 1) * n] * model.mass[x]).sum();
    }
    Ok(PuzzleResult { u: uo, c12, p2p, parts: cands, energies })
}
