//! Landmark preservation (course section 2.4.2, pointwise constraints): for landmark pairs
//! (l1_j on shape 1, l2_j on shape 2), the delta functions at l1_j must map to those at l2_j:
//! `E(C) = 1/2 ||C Phi1[l1, :]^T - Phi2[l2, :]^T||^2`, a descriptor-preservation term with the
//! eigenvector rows as descriptors (so its normaliser is the descriptor one). pyFM instead
//! appends landmark kernel descriptors (fm-solve `--landmarks1/2`, which remains the default
//! way); this term is the hard-constraint form, with its own weight.

use super::descriptor::DescriptorPreservation;
use super::{EnergyTerm, Form, Inputs};
use crate::error::{FmError, Result};
use faer::{Mat, MatRef};

pub struct Landmarks(DescriptorPreservation);

impl Landmarks {
    pub fn new(inp: &Inputs<'_>, l1: &[usize], l2: &[usize]) -> Result<Landmarks> {
        if l1.len() != l2.len() || l1.is_empty() {
            return Err(FmError::input(format!("{} and {} landmarks: need the same positive number on both shapes", l1.len(), l2.len())));
        }
        for (l, phi, s) in [(l1, inp.phi1, "shape 1"), (l2, inp.phi2, "shape 2")] {
            if let Some(&v) = l.iter().find(|&&v| v >= phi.nrows()) {
                return Err(FmError::input(format!("landmark {v} out of range for {s} with {} vertices", phi.nrows())));
            }
        }
        Ok(Self::from_bases(inp.phi1, inp.phi2, l1, l2))
    }

    /// From the bases directly: A = Phi1[l1]^T (k1 x L), B = Phi2[l2]^T (k2 x L).
    pub fn from_bases(phi1: MatRef<'_, f64>, phi2: MatRef<'_, f64>, l1: &[usize], l2: &[usize]) -> Landmarks {
        let a = Mat::from_fn(phi1.ncols(), l1.len(), |i, j| phi1[(l1[j], i)]);
        let b = Mat::from_fn(phi2.ncols(), l2.len(), |i, j| phi2[(l2[j], i)]);
        let p_eff = super::effective_p(a.as_ref(), b.as_ref()).max(1e-12);
        Landmarks(DescriptorPreservation::from_coefficients(a, b, p_eff))
    }
}

impl EnergyTerm for Landmarks {
    fn name(&self) -> &'static str {
        "landmarks"
    }
    fn tau(&self) -> f64 {
        self.0.tau()
    }
    fn form(&self) -> &Form {
        self.0.form()
    }
    fn value(&self, c: MatRef<'_, f64>) -> f64 {
        self.0.value(c)
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{check_term, rmat};
    use super::*;

    #[test]
    fn an_identity_map_keeps_identical_landmarks() {
        let mut seed = 5;
        let phi = rmat(30, 6, &mut seed);
        let t = Landmarks::from_bases(phi.as_ref(), phi.as_ref(), &[1, 7, 20], &[1, 7, 20]);
        assert!(t.value(Mat::<f64>::identity(6, 6).as_ref()) < 1e-28);
        let t = Landmarks::from_bases(phi.as_ref(), phi.as_ref(), &[1, 7, 20], &[2, 7, 21]);
        assert!(t.value(Mat::<f64>::identity(6, 6).as_ref()) > 1e-3);
        check_term(&t, &mut seed);
    }
}
