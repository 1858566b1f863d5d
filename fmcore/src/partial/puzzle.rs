//! Non-rigid puzzles (course section 4.3; Litany, Rodolà, Bronstein, Bronstein, Cremers 2016):
//! parts 1..p matched into one model M. Each part gets a partial functional map C_i and a
//! point map into M; the model gets a segmentation u (n_M x (p+1)) with `sum_i u_i = 1` per
//! vertex, column 0 the part of M that no part covers ("missing").
//!
//! Alternation (our simplification of the paper's): (1) every part is matched alone by the 4.1
//! partial map ([`super::partial_map`]) and judged by its relative residual
//! ([`super::clutter::judge`]): parts above `max_fit` match nothing (all their p2p entries -1,
//! no column in u beyond zeros); (2) u-step: the accepted parts' indicators eta(v_i) are put on
//! the simplex, `u_i = eta(v_i) / max(1, sum_j eta(v_j))`, `u_0 = 1 - sum_i u_i`; (3) each
//! accepted part is matched again from its C_i with the model's descriptors masked by u_i (so a
//! region claimed by another part stops attracting it), then (2) again; `rounds` times.
//! Parts are matched one after the other (deterministic).

use super::clutter::{judge, Candidate};
use super::{partial_map, PartialOptions};
use crate::error::{FmError, Result};
use crate::shape::Mesh;
use crate::spectral::Spectrum;
use faer::{Mat, MatRef};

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
}

/// u from the indicators of the accepted parts (None = rejected).
fn simplex(n: usize, v: &[Option<Vec<f64>>]) -> Mat<f64> {
    let p = v.len();
    let mut u = Mat::<f64>::zeros(n, p + 1);
    for x in 0..n {
        let s: f64 = v.iter().flatten().map(|vi| vi[x]).sum();
        let d = s.max(1.0);
        for (i, vi) in v.iter().enumerate() {
            if let Some(vi) = vi {
                u[(x, i + 1)] = vi[x] / d;
            }
        }
        u[(x, 0)] = (1.0 - s / d).max(0.0);
    }
    u
}

/// Match `parts` (spectrum, descriptors) into the model (see the module docs).
#[allow(clippy::too_many_arguments)]
pub fn puzzle(
    model: &Spectrum,
    mesh_model: &Mesh,
    g: MatRef<'_, f64>,
    parts: &[(&Spectrum, MatRef<'_, f64>)],
    opt: &PartialOptions,
    max_fit: f64,
    max_distortion: f64,
    rounds: usize,
    on_iter: &mut dyn FnMut(&str),
) -> Result<PuzzleResult> {
    if parts.is_empty() {
        return Err(FmError::usage("no parts"));
    }
    let n = model.n();
    let p = parts.len();
    let mut cands = Vec::with_capacity(p);
    let mut v: Vec<Option<Vec<f64>>> = vec![None; p];
    let mut cs: Vec<Option<Mat<f64>>> = vec![None; p];
    let mut p2p: Vec<Vec<i64>> = parts.iter().map(|(s, _)| vec![-1; s.n()]).collect();
    for (i, (s, f)) in parts.iter().enumerate() {
        on_iter(&format!("part {} of {p}: matched alone", i + 1));
        let (cand, res) = judge(model, mesh_model, g, s, s.mesh.as_ref(), *f, opt, max_fit, max_distortion, on_iter)?;
        if let (true, Some(res)) = (cand.accepted, res) {
            v[i] = Some(res.v.clone());
            p2p[i] = res.p2p_21.iter().map(|&x| x as i64).collect();
            cs[i] = Some(res.c);
        }
        cands.push(cand);
    }
    let mut u = simplex(n, &v);
    for round in 0..rounds {
        for (i, (s, f)) in parts.iter().enumerate() {
            let Some(c0) = cs[i].clone() else { continue };
            on_iter(&format!("round {}: part {} of {p} against u_{}", round + 1, i + 1, i + 1));
            let k = c0.nrows();
            let o = PartialOptions { k, outer: 1, init_c: Some(c0), init_mask: Some(u.col(i + 1).iter().copied().collect()), ..opt.clone() };
            let res = partial_map(model, s, mesh_model, g, *f, &o, on_iter)?;
            cands[i].fit = res.fit;
            cands[i].area_v = res.area_v;
            v[i] = Some(res.v.clone());
            p2p[i] = res.p2p_21.iter().map(|&x| x as i64).collect();
            cs[i] = Some(res.c);
        }
        u = simplex(n, &v);
    }
    let c12 = cs.into_iter().zip(&cands).map(|(c, cand)| c.map(|c| c.transpose().to_owned()).unwrap_or_else(|| Mat::zeros(cand.k, cand.k))).collect();
    Ok(PuzzleResult { u, c12, p2p, parts: cands })
}
