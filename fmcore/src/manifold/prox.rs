//! Proximal operators for the Z-step of [`super::madmm`]: prox_{t g}(Z) = argmin_Y t g(Y) +
//! 1/2 ‖Y - Z‖_F^2.
//!
//! | g | prox |
//! |---|---|
//! | [`Zero`] | Z |
//! | [`L1`] lambda ‖Z‖_1 | soft threshold sign(z) max(0, \|z\| - t lambda) |
//! | [`WeightedL1`] lambda sum_i w_i \|z_ij\| (e.g. w the vertex areas: the M-weighted l1) | soft threshold by t lambda w_i |
//! | [`L21`] lambda sum over groups ‖z_g‖_2 (rows or columns) | group shrinkage z_g max(0, 1 - t lambda / ‖z_g‖) |

use faer::{Mat, MatRef};

/// A convex function with a cheap proximal operator.
pub trait Prox {
    fn value(&self, z: MatRef<'_, f64>) -> f64;
    /// argmin_Y t g(Y) + 1/2 ‖Y - Z‖^2.
    fn prox(&self, z: MatRef<'_, f64>, t: f64) -> Mat<f64>;
}

/// g = 0.
#[derive(Debug, Clone, Copy)]
pub struct Zero;

impl Prox for Zero {
    fn value(&self, _z: MatRef<'_, f64>) -> f64 {
        0.0
    }
    fn prox(&self, z: MatRef<'_, f64>, _t: f64) -> Mat<f64> {
        z.to_owned()
    }
}

/// Soft threshold of one value.
pub fn soft_threshold(z: f64, c: f64) -> f64 {
    z.signum() * (z.abs() - c).max(0.0)
}

/// g = lambda ‖Z‖_1 (entrywise).
#[derive(Debug, Clone, Copy)]
pub struct L1 {
    pub lambda: f64,
}

impl Prox for L1 {
    fn value(&self, z: MatRef<'_, f64>) -> f64 {
        let mut s = 0.0;
        for j in 0..z.ncols() {
            for i in 0..z.nrows() {
                s += z[(i, j)].abs();
            }
        }
        self.lambda * s
    }
    fn prox(&self, z: MatRef<'_, f64>, t: f64) -> Mat<f64> {
        Mat::from_fn(z.nrows(), z.ncols(), |i, j| soft_threshold(z[(i, j)], t * self.lambda))
    }
}

/// g = lambda sum_ij w_i |z_ij| with non-negative row weights w.
#[derive(Debug, Clone)]
pub struct WeightedL1 {
    pub lambda: f64,
    pub weights: Vec<f64>,
}

impl Prox for WeightedL1 {
    fn value(&self, z: MatRef<'_, f64>) -> f64 {
        let mut s = 0.0;
        for j in 0..z.ncols() {
            for i in 0..z.nrows() {
                s += self.weights[i] * z[(i, j)].abs();
            }
        }
        self.lambda * s
    }
    fn prox(&self, z: MatRef<'_, f64>, t: f64) -> Mat<f64> {
        Mat::from_fn(z.nrows(), z.ncols(), |i, j| soft_threshold(z[(i, j)], t * self.lambda * self.weights[i]))
    }
}

/// The groups of an l2,1 norm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Groups {
    Rows,
    Columns,
}

/// g = lambda sum_g ‖z_g‖_2 over the rows (or columns) of Z.
#[derive(Debug, Clone, Copy)]
pub struct L21 {
    pub lambda: f64,
    pub groups: Groups,
}

impl L21 {
    fn group_norms(&self, z: MatRef<'_, f64>) -> Vec<f64> {
        match self.groups {
            Groups::Rows => (0..z.nrows()).map(|i| (0..z.ncols()).map(|j| z[(i, j)].powi(2)).sum::<f64>().sqrt()).collect(),
            Groups::Columns => (0..z.ncols()).map(|j| (0..z.nrows()).map(|i| z[(i, j)].powi(2)).sum::<f64>().sqrt()).collect(),
        }
    }
}

impl Prox for L21 {
    fn value(&self, z: MatRef<'_, f64>) -> f64 {
        self.lambda * self.group_norms(z).iter().sum::<f64>()
    }
    fn prox(&self, z: MatRef<'_, f64>, t: f64) -> Mat<f64> {
        let c = t * self.lambda;
        let scale: Vec<f64> = self.group_norms(z).iter().map(|&n| if n > c { 1.0 - c / n } else { 0.0 }).collect();
        match self.groups {
            Groups::Rows => Mat::from_fn(z.nrows(), z.ncols(), |i, j| scale[i] * z[(i, j)]),
            Groups::Columns => Mat::from_fn(z.nrows(), z.ncols(), |i, j| scale[j] * z[(i, j)]),
        }
    }
}
