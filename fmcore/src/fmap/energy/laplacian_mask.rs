//! Laplacian commutativity (course section 2.4.4) as a mask on C:
//! `E(C) = 1/2 sum_ij mask_ij C_ij^2`.
//!
//! * pyFM's resolvent mask (Ren et al. 2019; default): `mask_ij = |R(lambda1_j) - R(lambda2_i)|^2`,
//!   `R(x) = (x^g - i)^-1` on eigenvalues divided by the largest of both spectra, g = 0.5; i.e.
//!   `sum mask o C^2 = ||C R1 - R2 C||^2` with the complex diagonal R (a bounded Laplacian
//!   function).
//! * the plain `(lambda1_j - lambda2_i)^2`, i.e. `||C Delta1 - Delta2 C||^2`.
//!
//! pyFM's normaliser: `tau = min(k1, k2) sum(mask) / (k1 k2)`.

use super::{EnergyTerm, Form, Inputs};
use faer::{Mat, MatRef};

/// pyFM's `resolvent_mask(evals1, evals2, gamma)`: (k2 x k1).
pub fn resolvent_mask(ev1: &[f64], ev2: &[f64], gamma: f64) -> Mat<f64> {
    let scale = ev1.iter().chain(ev2).fold(0.0f64, |m, v| m.max(v.abs()));
    let f = |x: f64| {
        let lg = (x.abs() / scale).powf(gamma);
        let d = lg * lg + 1.0;
        (lg / d, 1.0 / d)
    };
    let r1: Vec<(f64, f64)> = ev1.iter().map(|&x| f(x)).collect();
    let r2: Vec<(f64, f64)> = ev2.iter().map(|&x| f(x)).collect();
    Mat::from_fn(ev2.len(), ev1.len(), |i, j| (r1[j].0 - r2[i].0).powi(2) + (r1[j].1 - r2[i].1).powi(2))
}

/// The plain Laplacian mask `(lambda1_j - lambda2_i)^2`: (k2 x k1).
pub fn sqdiff_mask(ev1: &[f64], ev2: &[f64]) -> Mat<f64> {
    Mat::from_fn(ev2.len(), ev1.len(), |i, j| (ev1[j] - ev2[i]).powi(2))
}

pub struct LaplacianMask {
    tau: f64,
    form: Form,
}

impl LaplacianMask {
    pub fn new(inp: &Inputs<'_>, resolvent: bool, gamma: f64) -> Self {
        let (e1, e2) = (&inp.s1.evals[..inp.k1], &inp.s2.evals[..inp.k2]);
        Self::from_mask(if resolvent { resolvent_mask(e1, e2, gamma) } else { sqdiff_mask(e1, e2) })
    }

    pub fn from_mask(mask: Mat<f64>) -> Self {
        let (k2, k1) = mask.shape();
        let mut msum = 0.0;
        for j in 0..k1 {
            for i in 0..k2 {
                msum += mask[(i, j)];
            }
        }
        let tau = k1.min(k2) as f64 * msum / (k1 * k2) as f64;
        LaplacianMask { tau: if tau > 0.0 { tau } else { 1.0 }, form: Form { mask: Some(mask), ..Form::zero(k1, k2) } }
    }

    pub fn mask(&self) -> MatRef<'_, f64> {
        self.form.mask.as_ref().expect("built with a mask").as_ref()
    }
}

impl EnergyTerm for LaplacianMask {
    fn name(&self) -> &'static str {
        "lap"
    }
    fn tau(&self) -> f64 {
        self.tau
    }
    fn form(&self) -> &Form {
        &self.form
    }
    fn value(&self, c: MatRef<'_, f64>) -> f64 {
        let m = self.mask();
        let mut e = 0.0;
        for j in 0..c.ncols() {
            for i in 0..c.nrows() {
                e += 0.5 * m[(i, j)] * c[(i, j)] * c[(i, j)];
            }
        }
        e
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::check_term;
    use super::*;

    #[test]
    fn masks_and_derivatives() {
        let ev1: Vec<f64> = (0..6).map(|i| i as f64 * 1.3).collect();
        let ev2: Vec<f64> = (0..5).map(|i| i as f64 * 1.1 + 0.05).collect();
        let mut seed = 2;
        check_term(&LaplacianMask::from_mask(resolvent_mask(&ev1, &ev2, 0.5)), &mut seed);
        // Equal spectra: the mask vanishes on the diagonal (an isometry commutes).
        let m = sqdiff_mask(&ev1, &ev1);
        assert!((0..6).all(|i| m[(i, i)] == 0.0) && m[(1, 0)] > 0.0);
        let r = resolvent_mask(&ev1, &ev1, 0.5);
        assert!((0..6).all(|i| r[(i, i)] == 0.0) && r[(1, 0)] > 0.0);
    }
}
