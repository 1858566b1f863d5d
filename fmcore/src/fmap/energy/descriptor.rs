//! Descriptor preservation (course section 2.4.2): `E(C) = 1/2 ||C A - B||^2` with the
//! descriptors in the bases, `A = Phi1^T M1 D1` (k1 x p) and `B = Phi2^T M2 D2` (k2 x p).
//! As a form: `Q1 = A A^T`, `R = B A^T`, `c0 = 1/2 ||B||^2`. pyFM's normaliser:
//! `tau = min(k1, k2) ||A[1:]||^2 / k1 / p_eff`.

use super::{fro2, mm, EnergyTerm, Form, Inputs};
use faer::{Mat, MatRef};

pub struct DescriptorPreservation {
    a: Mat<f64>,
    b: Mat<f64>,
    tau: f64,
    form: Form,
}

impl DescriptorPreservation {
    pub fn new(inp: &Inputs<'_>) -> Self {
        Self::from_coefficients(inp.a.clone(), inp.b.clone(), inp.p_eff)
    }

    /// From the coefficients A (k1 x p) and B (k2 x p) directly.
    pub fn from_coefficients(a: Mat<f64>, b: Mat<f64>, p_eff: f64) -> Self {
        let (k1, k2) = (a.nrows(), b.nrows());
        let m = k1.min(k2) as f64;
        let tau = m * fro2(a.as_ref().subrows(1, k1 - 1)) / k1 as f64 / p_eff;
        let form = Form {
            q1: Some(mm(a.as_ref(), a.transpose())),
            r: Some(mm(b.as_ref(), a.transpose())),
            c0: 0.5 * fro2(b.as_ref()),
            ..Form::zero(k1, k2)
        };
        DescriptorPreservation { a, b, tau: if tau > 0.0 { tau } else { 1.0 }, form }
    }

    /// The coefficients (A, B), for the closed-form solve.
    pub fn coefficients(&self) -> (MatRef<'_, f64>, MatRef<'_, f64>) {
        (self.a.as_ref(), self.b.as_ref())
    }
}

impl EnergyTerm for DescriptorPreservation {
    fn name(&self) -> &'static str {
        "descr"
    }
    fn tau(&self) -> f64 {
        self.tau
    }
    fn form(&self) -> &Form {
        &self.form
    }
    fn value(&self, c: MatRef<'_, f64>) -> f64 {
        let ca = mm(c, self.a.as_ref());
        0.5 * fro2((&ca - &self.b).as_ref())
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{check_term, rmat};
    use super::*;

    #[test]
    fn gradient_and_diagonal_match_finite_differences() {
        let mut seed = 1;
        let t = DescriptorPreservation::from_coefficients(rmat(6, 7, &mut seed), rmat(5, 7, &mut seed), 3.0);
        check_term(&t, &mut seed);
        // The minimiser of ||C A - B|| with A = I is B.
        let b = rmat(4, 4, &mut seed);
        let t = DescriptorPreservation::from_coefficients(Mat::identity(4, 4), b.clone(), 1.0);
        assert!(t.value(b.as_ref()) < 1e-28);
    }
}
