//! Commutativity with operators (course sections 2.4.3 and 3.6):
//! `E(C) = 1/2 sum_i ||C X_i - Y_i C||^2` for pairs of operators (X_i on shape 1, Y_i on shape
//! 2) that a good map should intertwine. [`OperatorCommutativity`] is the generic term (any
//! pairs); [`DescriptorCommutativity`] builds it from the multiplication operators of the
//! recombined descriptor pairs, `X_i = Phi1^T M1 Diag(w1_i) Phi1` (pyFM's
//! `descriptor_commutativity`); [`super::orientation`] from the orientation operators.
//!
//! pyFM's normaliser (`_oplist_trace`): with `t = sum_i k2 ||X_i||^2 + k1 ||Y_i||^2
//! (- 2 tr X_i tr Y_i unless skew)`, `tau = t min(k1, k2) / (k1 k2) / p_eff`, or 1 when
//! `t <= 1e-12` times its positive part.

use super::{fro2, trace, EnergyTerm, Form, Inputs, OperatorPairs};
use crate::error::Result;
use crate::operators::multiplication::multiplication_ops;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef};

/// `1/2 sum_i ||C X_i - Y_i C||^2` for given pairs.
pub struct OperatorCommutativity {
    name: &'static str,
    tau: f64,
    form: Form,
}

impl OperatorCommutativity {
    /// `skew`: the normaliser leaves out `tr X tr Y` (pyFM, for the orientation operators).
    pub fn new(name: &'static str, pairs: OperatorPairs, k1: usize, k2: usize, p_eff: f64, skew: bool) -> Self {
        let (mut total, mut positive) = (0.0, 0.0);
        for (a, b) in pairs.x.iter().zip(&pairs.y) {
            let pos = k2 as f64 * fro2(a.as_ref()) + k1 as f64 * fro2(b.as_ref());
            positive += pos;
            total += if skew { pos } else { pos - 2.0 * trace(a) * trace(b) };
        }
        let total = total.max(0.0);
        let m = k1.min(k2) as f64;
        let tau = if total <= 1e-12 * positive { 1.0 } else { total * m / (k1 * k2) as f64 / p_eff };
        OperatorCommutativity { name, tau, form: Form::commutativity(k1, k2, pairs) }
    }
}

impl EnergyTerm for OperatorCommutativity {
    fn name(&self) -> &'static str {
        self.name
    }
    fn tau(&self) -> f64 {
        self.tau
    }
    fn form(&self) -> &Form {
        &self.form
    }
    fn value(&self, c: MatRef<'_, f64>) -> f64 {
        let p = self.form.pairs.as_ref().expect("a commutativity form has pairs");
        let mut e = 0.0;
        for (x, y) in p.x.iter().zip(&p.y) {
            let mut d = Mat::<f64>::zeros(c.nrows(), c.ncols());
            matmul(d.as_mut(), Accum::Replace, c, x.as_ref(), 1.0, faer::Par::Seq);
            matmul(d.as_mut(), Accum::Add, y.as_ref(), c, -1.0, faer::Par::Seq);
            e += 0.5 * fro2(d.as_ref());
        }
        e
    }
}

/// Descriptor commutativity: the multiplication operators of the recombined descriptor pairs
/// with a relative singular value above `tol`.
pub struct DescriptorCommutativity;

impl DescriptorCommutativity {
    #[allow(clippy::new_ret_no_self)]
    pub fn new(inp: &Inputs<'_>, tol: f64) -> Result<OperatorCommutativity> {
        let red = inp.reduced()?;
        let r = red.rank(tol);
        let (x, y) = rayon::join(
            || multiplication_ops(inp.phi1, inp.s1.mass, red.w1.as_ref().subcols(0, r)),
            || multiplication_ops(inp.phi2, inp.s2.mass, red.w2.as_ref().subcols(0, r)),
        );
        Ok(OperatorCommutativity::new("dcomm", OperatorPairs { x, y, symmetric: true }, inp.k1, inp.k2, inp.p_eff, false))
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{check_term, rmat};
    use super::*;

    #[test]
    fn symmetric_and_general_pairs_match_finite_differences() {
        let mut seed = 3;
        let (k1, k2) = (6, 5);
        let sym = |m: Mat<f64>| Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)] + m[(j, i)]);
        let x: Vec<Mat<f64>> = (0..3).map(|_| sym(rmat(k1, k1, &mut seed))).collect();
        let y: Vec<Mat<f64>> = (0..3).map(|_| sym(rmat(k2, k2, &mut seed))).collect();
        check_term(&OperatorCommutativity::new("dcomm", OperatorPairs { x, y, symmetric: true }, k1, k2, 2.0, false), &mut seed);
        let x: Vec<Mat<f64>> = (0..2).map(|_| rmat(k1, k1, &mut seed)).collect();
        let y: Vec<Mat<f64>> = (0..2).map(|_| rmat(k2, k2, &mut seed)).collect();
        check_term(&OperatorCommutativity::new("orient", OperatorPairs { x, y, symmetric: false }, k1, k2, 2.0, true), &mut seed);
    }

    #[test]
    fn commuting_pairs_cost_nothing() {
        // C = I commutes with X_i = Y_i.
        let mut seed = 4;
        let x: Vec<Mat<f64>> = (0..2).map(|_| rmat(4, 4, &mut seed)).collect();
        let t = OperatorCommutativity::new("t", OperatorPairs { x: x.clone(), y: x, symmetric: false }, 4, 4, 1.0, true);
        assert!(t.value(Mat::<f64>::identity(4, 4).as_ref()) < 1e-28);
    }
}
