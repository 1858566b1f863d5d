//! The v-step energy of partial functional maps (course section 4.1): the soft indicator of the
//! part on the full shape, one value per vertex, `u = eta(v) = (tanh(6 (v - 1/2)) + 1) / 2`,
//!
//! `E(v) = w ||C A - Phi^T S diag(u) G||_{2,1} + mu3 (area(N) - sum_i a_i u_i)^2
//!        + mu4 sum_t area_t (xi(u_a) + xi(u_b) + xi(u_c)) / 3 |grad_t u|`
//!
//! with `xi(u) = exp(-(u - 1/2)^2 / (2 sigma^2))` (the Mumford-Shah-type length of the soft
//! boundary: |grad u| counted where u is undecided), `a = S` the lumped vertex areas, and the
//! gradient of the piecewise-linear u on face t from the hat-function gradients of the mesh.
//! The norms are smoothed as in [`super::cstep`]. Every evaluation costs O(n k p) (two tall
//! products) plus O(faces); nothing n x n is formed.

use crate::shape::Geometry;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef};

pub fn eta(v: f64) -> f64 {
    0.5 * (6.0 * (v - 0.5)).tanh() + 0.5
}

fn eta_prime(v: f64) -> f64 {
    let t = (6.0 * (v - 0.5)).tanh();
    3.0 * (1.0 - t * t)
}

/// The v-step energy.
pub struct VEnergy<'a> {
    /// C A, (k x p).
    pub ca: Mat<f64>,
    /// Full-shape basis, (n x k).
    pub phi: MatRef<'a, f64>,
    /// Full-shape descriptors, (n x p).
    pub g: MatRef<'a, f64>,
    /// Vertex areas of the full shape, (n,).
    pub area: &'a [f64],
    pub faces: &'a [[usize; 3]],
    /// Hat-function gradients and face areas of the full shape.
    pub hat: &'a [[[f64; 3]; 3]],
    pub face_area: &'a [f64],
    pub area_part: f64,
    pub w_data: f64,
    pub mu3: f64,
    pub mu4: f64,
    pub sigma: f64,
    pub eps: f64,
    pub eps_grad: f64,
}

/// Terms of one evaluation (unweighted except `total`).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct VTerms {
    pub data: f64,
    pub area: f64,
    pub ms: f64,
    pub total: f64,
    /// sum_i a_i u_i.
    pub area_u: f64,
}

impl<'a> VEnergy<'a> {
    /// Build from the geometry of the full mesh (vertex areas from the spectrum's mass).
    #[allow(clippy::too_many_arguments)]
    pub fn new(ca: Mat<f64>, phi: MatRef<'a, f64>, g: MatRef<'a, f64>, area: &'a [f64], geo: &'a Geometry<'a>, area_part: f64) -> Self {
        let eps_grad = 1e-3 / geo.mean_edge_length().max(1e-300);
        VEnergy {
            ca,
            phi,
            g,
            area,
            faces: &geo.mesh().faces,
            hat: geo.hat_gradients(),
            face_area: geo.face_areas(),
            area_part,
            w_data: 1.0,
            mu3: 1.0,
            mu4: 1.0,
            sigma: 0.2,
            eps: 1e-9,
            eps_grad,
        }
    }

    pub fn eval(&self, v: &[f64], grad: Option<&mut [f64]>) -> VTerms {
        let u: Vec<f64> = v.iter().map(|&x| eta(x)).collect();
        match grad {
            Some(g) => {
                let t = self.eval_u(&u, Some(&mut *g));
                for i in 0..v.len() {
                    g[i] *= eta_prime(v[i]);
                }
                t
            }
            None => self.eval_u(&u, None),
        }
    }

    /// The energy as a function of the indicator u itself (the puzzle's u-step, where u lives
    /// on the simplex); when `grad` is given, dE/du into it.
    pub fn eval_u(&self, u: &[f64], grad: Option<&mut [f64]>) -> VTerms {
        let (n, p) = self.g.shape();
        let par = crate::numerics::threads::par();
        // H = diag(a u) G; R = C A - Phi^T H.
        let h = Mat::from_fn(n, p, |i, j| self.area[i] * u[i] * self.g[(i, j)]);
        let mut r = self.ca.clone();
        matmul(r.as_mut(), Accum::Add, self.phi.transpose(), h.as_ref(), -1.0, par);
        drop(h);
        let data = super::cstep::l21_smooth(&mut r, self.eps);
        let area_u: f64 = u.iter().zip(self.area).map(|(u, a)| u * a).sum();
        let da = self.area_part - area_u;
        let s2 = 2.0 * self.sigma * self.sigma;
        let xi = |x: f64| (-(x - 0.5) * (x - 0.5) / s2).exp();
        let mut ms = 0.0;
        let mut gu = grad.as_ref().map(|_| vec![0.0; n]);
        for (t, f) in self.faces.iter().enumerate() {
            let hg = &self.hat[t];
            let gr = [0, 1, 2].map(|d| u[f[0]] * hg[0][d] + u[f[1]] * hg[1][d] + u[f[2]] * hg[2][d]);
            let nrm = (gr[0] * gr[0] + gr[1] * gr[1] + gr[2] * gr[2] + self.eps_grad * self.eps_grad).sqrt();
            let xs = [xi(u[f[0]]), xi(u[f[1]]), xi(u[f[2]])];
            let xbar = (xs[0] + xs[1] + xs[2]) / 3.0;
            let at = self.face_area[t];
            ms += at * xbar * nrm;
            if let Some(gu) = gu.as_mut() {
                for c in 0..3 {
                    let dxi = -xs[c] * (u[f[c]] - 0.5) / (s2 * 0.5);
                    let dn = (gr[0] * hg[c][0] + gr[1] * hg[c][1] + gr[2] * hg[c][2]) / nrm;
                    gu[f[c]] += self.mu4 * at * (dxi / 3.0 * nrm + xbar * dn);
                }
            }
        }
        let total = self.w_data * data + self.mu3 * da * da + self.mu4 * ms;
        if let (Some(g), Some(mut gu)) = (grad, gu) {
            // d data / d u_i = -a_i sum_j (Phi Rhat)_ij G_ij.
            let mut pr = Mat::<f64>::zeros(n, p);
            matmul(pr.as_mut(), Accum::Replace, self.phi, r.as_ref(), 1.0, par);
            for i in 0..n {
                let mut s = 0.0;
                for j in 0..p {
                    s += pr[(i, j)] * self.g[(i, j)];
                }
                gu[i] += -self.w_data * self.area[i] * s - 2.0 * self.mu3 * da * self.area[i];
            }
            g[..n].copy_from_slice(&gu);
        }
        VTerms { data, area: da * da, ms, total, area_u }
    }
}
