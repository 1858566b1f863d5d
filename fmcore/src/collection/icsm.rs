//! ICSM edge weights of a map network (Huang et al. 2020's adaptation of Wang & Guibas 2013,
//! "image co-segmentation by map synchronisation"), as pyFM 1.3.1's `FMN.set_weights("icsm")`.
//!
//! * 3-cycles: every directed cycle i -> j -> k -> i whose three edges are all present, once
//!   (pyFM's order: for each i, first the triples i > j > k, then i < j < k).
//! * Cycle cost: `max` over the three starting points of `||C_ij C_jk C_ki - I||_F` (and its
//!   rotations), the maps truncated to M x M. (pyFM's literal product; for exactly consistent
//!   maps every rotation is the identity.)
//! * Edge cost `w_e = 1 / sum of the costs of the cycles through e` (0 for edges on no cycle).
//! * The linear program `min w^T x` subject to `A x >= c` and `x >= 0` (A: cycles x edges,
//!   1 where the edge is on the cycle; c: the cycle costs): x_e is the share of the
//!   inconsistency blamed on edge e. Solved by the simplex method of `microlp`, where pyFM uses
//!   SciPy's HiGHS dual simplex. Edges on no cycle get x = 0.
//! * Weights: x divided by its median over the edges on a cycle (by its mean when that median
//!   is within 1e-4 of 0), then `exp(-x^2 / 2)`; so edges on no cycle weigh 1.

use super::network::Edge;
use crate::error::{FmError, Result};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use microlp::{ComparisonOp, OptimizationDirection, Problem};

/// Everything the ICSM weights are made of, for the report and the tests.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Icsm {
    /// The map size M the cycle costs were computed at.
    pub m: usize,
    /// The 3-cycles as node triples (i, j, k): edges (i, j), (j, k), (k, i).
    pub cycles: Vec<[usize; 3]>,
    /// The cost of each cycle.
    pub cycle_costs: Vec<f64>,
    /// Per edge (in the order given): its LP cost w_e, its LP value x_e, its final weight.
    pub edge_costs: Vec<f64>,
    pub x: Vec<f64>,
    pub weights: Vec<f64>,
    /// `w^T x` at the optimum.
    pub objective: f64,
}

/// The 3-cycles of the edges: (node triple, the three edge indices).
pub fn three_cycles(n: usize, edges: &[Edge]) -> Vec<([usize; 3], [usize; 3])> {
    let mut at = std::collections::HashMap::new();
    for (x, e) in edges.iter().enumerate() {
        at.insert((e.i, e.j), x);
    }
    let mut out = Vec::new();
    let mut take = |i: usize, j: usize, k: usize| {
        if let (Some(&a), Some(&b), Some(&c)) = (at.get(&(i, j)), at.get(&(j, k)), at.get(&(k, i))) {
            out.push(([i, j, k], [a, b, c]));
        }
    };
    for i in 0..n {
        for j in 0..i {
            for k in 0..j {
                take(i, j, k);
            }
        }
        for j in i + 1..n {
            for k in j + 1..n {
                take(i, j, k);
            }
        }
    }
    out
}

fn mul(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut c = Mat::zeros(a.nrows(), b.ncols());
    matmul(c.as_mut(), Accum::Replace, a, b, 1.0, Par::Seq);
    c
}

fn dist_id(a: &Mat<f64>) -> f64 {
    let mut s = 0.0;
    for c in 0..a.ncols() {
        for r in 0..a.nrows() {
            s += (a[(r, c)] - if r == c { 1.0 } else { 0.0 }).powi(2);
        }
    }
    s.sqrt()
}

/// pyFM's `get_cycle_weight`: the largest `||P - I||_F` of the three rotations of
/// `C_ij C_jk C_ki` (M x M blocks).
pub fn cycle_cost(c_ij: MatRef<'_, f64>, c_jk: MatRef<'_, f64>, c_ki: MatRef<'_, f64>) -> f64 {
    let a = dist_id(&mul(mul(c_ij, c_jk).as_ref(), c_ki));
    let b = dist_id(&mul(mul(c_jk, c_ki).as_ref(), c_ij));
    let c = dist_id(&mul(mul(c_ki, c_ij).as_ref(), c_jk));
    a.max(b).max(c)
}

/// Solve `min cost^T x` subject to `sum_(e in cycle) x_e >= rhs[cycle]`, `x >= 0`, over the
/// variables that appear in a cycle with a positive cost (the others are 0: an edge whose
/// cycles are all exactly consistent is blamed for nothing). Returns (x, objective).
pub fn solve_cycle_lp(n_edges: usize, cycles: &[[usize; 3]], rhs: &[f64], cost: &[f64]) -> Result<(Vec<f64>, f64)> {
    let mut on = vec![false; n_edges];
    for c in cycles {
        for &e in c {
            on[e] = cost[e] > 0.0;
        }
    }
    let mut lp = Problem::new(OptimizationDirection::Minimize);
    let vars: Vec<Option<microlp::Variable>> = (0..n_edges).map(|e| on[e].then(|| lp.add_var(cost[e], (0.0, f64::INFINITY)))).collect();
    for (c, &r) in cycles.iter().zip(rhs) {
        let terms: Vec<(microlp::Variable, f64)> = c.iter().filter_map(|&e| vars[e].map(|v| (v, 1.0))).collect();
        if r <= 0.0 {
            continue; // x >= 0 meets it
        }
        if terms.is_empty() {
            return Err(FmError::numeric("ICSM linear program: a cycle with a cost has no edge to blame"));
        }
        lp.add_constraint(&terms[..], ComparisonOp::Ge, r);
    }
    let sol = lp
        .solve()
        .map_err(|e| FmError::numeric(format!("ICSM linear program: {e}")))?
        .into_solution()
        .map_err(|_| FmError::numeric("ICSM linear program: interrupted"))?;
    let x: Vec<f64> = vars.iter().map(|v| v.map_or(0.0, |v| sol.var_value(v).max(0.0))).collect();
    let obj = x.iter().zip(cost).map(|(a, b)| a * b).sum();
    Ok((x, obj))
}

/// The ICSM weights of the edges at map size M (module docs). Fails when the graph has no
/// 3-cycle (the weights are undefined there).
pub fn icsm_weights(n: usize, edges: &[Edge], m: usize) -> Result<Icsm> {
    let cyc = three_cycles(n, edges);
    if cyc.is_empty() {
        return Err(FmError::input("--weights icsm needs 3-cycles i -> j -> k -> i among the edges, and there are none"));
    }
    let sub = |x: usize| edges[x].c.as_ref().submatrix(0, 0, m, m);
    let cycle_costs: Vec<f64> = {
        use rayon::prelude::*;
        cyc.par_iter().map(|(_, [a, b, c])| cycle_cost(sub(*a), sub(*b), sub(*c))).collect()
    };
    let mut col = vec![0.0; edges.len()];
    let mut on = vec![false; edges.len()];
    for ((_, es), &c) in cyc.iter().zip(&cycle_costs) {
        for &e in es {
            col[e] += c;
            on[e] = true;
        }
    }
    // An edge whose cycles are all exactly consistent costs nothing to blame (pyFM: 1/0).
    let edge_costs: Vec<f64> = (0..edges.len()).map(|e| if on[e] && col[e] > 0.0 { 1.0 / col[e] } else { 0.0 }).collect();
    let idx: Vec<[usize; 3]> = cyc.iter().map(|(_, e)| *e).collect();
    let (x, objective) = solve_cycle_lp(edges.len(), &idx, &cycle_costs, &edge_costs)?;
    let mut vals: Vec<f64> = (0..edges.len()).filter(|&e| on[e]).map(|e| x[e]).collect();
    vals.sort_by(f64::total_cmp);
    let l = vals.len();
    let median = if l % 2 == 1 { vals[l / 2] } else { 0.5 * (vals[l / 2 - 1] + vals[l / 2]) };
    let scale = if median.abs() <= 1e-4 { vals.iter().sum::<f64>() / l as f64 } else { median };
    let weights: Vec<f64> = x.iter().map(|&v| if scale > 0.0 { (-(v / scale).powi(2) / 2.0).exp() } else { 1.0 }).collect();
    Ok(Icsm { m, cycles: cyc.iter().map(|(c, _)| *c).collect(), cycle_costs, edge_costs, x, weights, objective })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_small_cycle_lp_by_hand() {
        // Two cycles sharing edge 0: min x0 + 2 x1 + 2 x2 + 3 x3 + 3 x4 with x0 + x1 + x2 >= 1,
        // x0 + x3 + x4 >= 2: all the blame on the shared edge, x0 = 2, objective 2.
        let (x, obj) = solve_cycle_lp(6, &[[0, 1, 2], [0, 3, 4]], &[1.0, 2.0], &[1.0, 2.0, 2.0, 3.0, 3.0, 9.0]).unwrap();
        assert!((obj - 2.0).abs() < 1e-12, "{obj}");
        assert!((x[0] - 2.0).abs() < 1e-12 && x[1..].iter().all(|&v| v.abs() < 1e-12), "{x:?}");
        // A cheap edge on the second cycle: x0 = 1 covers the first, x3 = 1 the rest (1 + 0.5 < 2).
        let (x, obj) = solve_cycle_lp(5, &[[0, 1, 2], [0, 3, 4]], &[1.0, 2.0], &[1.0, 2.0, 2.0, 0.5, 3.0]).unwrap();
        assert!((obj - 1.5).abs() < 1e-12 && (x[0] - 1.0).abs() < 1e-12 && (x[3] - 1.0).abs() < 1e-12, "{x:?} {obj}");
    }

    #[test]
    fn consistent_cycles_cost_nothing_and_a_bad_edge_is_blamed() {
        // 4 shapes, every ordered pair, C_ij = I except (0, 1) = 2 I: the cycles through (0, 1)
        // cost ||2I - I|| = sqrt(M), the others 0; (0, 1) takes all the blame (lowest weight).
        let m = 4;
        let mut edges = Vec::new();
        for i in 0..4 {
            for j in 0..4 {
                if i != j {
                    let s = if (i, j) == (0, 1) { 2.0 } else { 1.0 };
                    edges.push(Edge { i, j, c: Mat::from_fn(m, m, |a, b| if a == b { s } else { 0.0 }), w: 1.0 });
                }
            }
        }
        let r = icsm_weights(4, &edges, m).unwrap();
        assert_eq!(r.cycles.len(), 8);
        let bad = edges.iter().position(|e| (e.i, e.j) == (0, 1)).unwrap();
        for (c, &k) in r.cycles.iter().zip(&r.cycle_costs) {
            let through = (0..3).any(|a| (c[a], c[(a + 1) % 3]) == (0, 1));
            assert!((k - if through { 2.0 } else { 0.0 }).abs() < 1e-12, "{c:?} {k}");
        }
        assert!((r.x[bad] - 2.0).abs() < 1e-9, "{:?}", r.x);
        assert!(r.weights[bad] < 0.5 && r.weights.iter().enumerate().all(|(e, &w)| e == bad || w == 1.0), "{:?}", r.weights);
        assert!(icsm_weights(2, &edges[..1], m).is_err());
    }
}
