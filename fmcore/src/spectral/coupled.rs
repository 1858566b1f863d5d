//! Coupled quasi-harmonic bases by joint approximate diagonalisation (course section 3.1;
//! Kovnatsky, Bronstein, Bronstein, Glashoff and Kimmel 2013; Eynard et al. 2015).
//!
//! Given the first k' eigenpairs (Lambda_i, Phi_i) of two shapes and q corresponding functions
//! F (on shape 1) and G (on shape 2), with A = Phi1^T M1 F and B = Phi2^T M2 G (k' x q), find
//! P, Q in St(k', k) minimising
//!
//!   E(P, Q) = D(P, Lambda1) + D(Q, Lambda2) + mu ‖P^T A - Q^T B‖_F^2
//!
//! with D(P, Lambda) = tr(P^T Lambda P) ([`Energy::Trace`]) or the off-diagonal penalty
//! sum_{i != j} (P^T Lambda P)_ij^2 ([`Energy::OffDiag`], the paper's). The coupled bases are
//! Phi1 P and Phi2 Q (still M-orthonormal): in them the map between the shapes is the identity,
//! so in the original bases C12 = Q P^T (k' x k', rank k) and p2p_21 is the nearest row of
//! Phi1 P for each row of Phi2 Q. The robust variants ([`Coupling::L1`], [`Coupling::L21`])
//! replace the squared coupling by mu ‖P^T A - Q^T B‖_1 (entrywise) or mu sum over the functions
//! of ‖(P^T A - Q^T B) e_j‖_2, solved by MADMM.
//!
//! Smooth case: Riemannian CG on St(k', k) x St(k', k) from P = Q = [I_k; 0] (Euclidean gradients
//! 2 Lambda1 P + 2 mu A R^T and 2 Lambda2 Q - 2 mu B R^T, R = P^T A - Q^T B; for the off-diagonal
//! penalty 4 Lambda P off(P^T Lambda P)).
//!
//! Scale (our choice): [`JointDiag::from_spectra`] normalises every function's projection on the
//! first k' eigenfunctions to unit M-norm (the columns of A and B to unit length: a spiky function
//! such as a short-time heat kernel keeps its weight) and each shape's eigenvalues by its
//! lambda_{k'}, so mu = 1 weighs the two parts alike whatever the shapes' size and sampling.
//!
//! Canonical form of the output: the trace energy (with squared or l2,1 coupling) is invariant
//! under P -> P O, Q -> Q O for O in O(k); the result is rotated so that
//! P^T Lambda1 P + Q^T Lambda2 Q is diagonal, then (every energy) the columns are sorted by
//! increasing mean Rayleigh quotient and signed so that the largest entry of each column of P is
//! positive. None of this changes E, C12 or p2p_21.

use crate::error::{FmError, Result};
use crate::manifold::{
    conjugate_gradient, madmm, Groups, LinearMap, MadmmOptions, Manifold, Product, Prox, SolverOptions, Stiefel, L1, L21,
};
use crate::spectral::Spectrum;
use faer::{Mat, MatRef, Side};

/// The diagonality term D.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Energy {
    /// tr(P^T Lambda P).
    Trace,
    /// sum_{i != j} (P^T Lambda P)_ij^2.
    OffDiag,
}

/// The coupling term.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Coupling {
    /// mu ‖P^T A - Q^T B‖_F^2 (smooth, Riemannian CG).
    Squared,
    /// mu ‖P^T A - Q^T B‖_1 (MADMM).
    L1,
    /// mu sum_j ‖(P^T A - Q^T B) e_j‖_2, one group per function (MADMM).
    L21,
}

/// The data of the problem: eigenvalues (k') and coefficients (k' x q) of both shapes.
#[derive(Debug, Clone)]
pub struct JointDiag {
    pub l1: Vec<f64>,
    pub l2: Vec<f64>,
    pub a: Mat<f64>,
    pub b: Mat<f64>,
    pub mu: f64,
    pub energy: Energy,
}

/// Values of the terms at a point.
#[derive(Debug, Clone, Copy, Default)]
pub struct Terms {
    pub diag1: f64,
    pub diag2: f64,
    /// mu times the coupling norm (squared Frobenius, l1 or l2,1).
    pub coupling: f64,
    pub total: f64,
}

fn check_finite(m: MatRef<'_, f64>, what: &str) -> Result<()> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            if !m[(i, j)].is_finite() {
                return Err(FmError::input(format!("{what}: non-finite value at row {i}, column {j}")));
            }
        }
    }
    Ok(())
}

impl JointDiag {
    /// From the two spectra and the corresponding functions (n1 x q and n2 x q), on the first
    /// `kp` eigenpairs; `normalize` as in the module docs.
    pub fn from_spectra(s1: &Spectrum, s2: &Spectrum, f: MatRef<'_, f64>, g: MatRef<'_, f64>, kp: usize, mu: f64, energy: Energy, normalize: bool) -> Result<Self> {
        if f.ncols() != g.ncols() {
            return Err(FmError::input(format!("{} functions on shape 1 but {} on shape 2", f.ncols(), g.ncols())));
        }
        if f.ncols() == 0 {
            return Err(FmError::input("no functions"));
        }
        check_finite(f, "functions on shape 1")?;
        check_finite(g, "functions on shape 2")?;
        let coef = |s: &Spectrum, x: MatRef<'_, f64>, name: &str| -> Result<(Vec<f64>, Mat<f64>)> {
            if x.nrows() != s.n() {
                return Err(FmError::input(format!("functions on {name} have {} rows but the shape has {} vertices", x.nrows(), s.n())));
            }
            if kp > s.k() {
                return Err(FmError::input(format!("k' = {kp} but {name} stores only {} eigenpairs", s.k())));
            }
            let mx = Mat::from_fn(x.nrows(), x.ncols(), |i, j| s.mass[i] * x[(i, j)]);
            let mut a = s.evecs.as_ref().subcols(0, kp).transpose() * &mx;
            if normalize {
                for j in 0..a.ncols() {
                    let nrm = (0..kp).map(|i| a[(i, j)] * a[(i, j)]).sum::<f64>().sqrt();
                    if !(nrm > 0.0) {
                        return Err(FmError::input(format!("function {j} on {name} has no component in the first {kp} eigenfunctions")));
                    }
                    for i in 0..kp {
                        a[(i, j)] /= nrm;
                    }
                }
            }
            let mut l = s.evals[..kp].to_vec();
            if normalize {
                let top = l[kp - 1].abs();
                if !(top > 0.0) {
                    return Err(FmError::input(format!("{name}: lambda_k' is zero")));
                }
                l.iter_mut().for_each(|v| *v /= top);
            }
            Ok((l, a))
        };
        let (l1, a) = coef(s1, f, "shape 1")?;
        let (l2, b) = coef(s2, g, "shape 2")?;
        Ok(JointDiag { l1, l2, a, b, mu, energy })
    }

    pub fn kp(&self) -> usize {
        self.l1.len()
    }

    /// R = P^T A - Q^T B (k x q).
    pub fn residual(&self, p: MatRef<'_, f64>, q: MatRef<'_, f64>) -> Mat<f64> {
        p.transpose() * &self.a - q.transpose() * &self.b
    }

    /// D(P, Lambda) and its Euclidean gradient.
    fn diag_term(&self, l: &[f64], p: MatRef<'_, f64>) -> (f64, Mat<f64>) {
        let lp = Mat::from_fn(p.nrows(), p.ncols(), |i, j| l[i] * p[(i, j)]);
        match self.energy {
            Energy::Trace => (crate::manifold::frob(p, lp.as_ref()), Mat::from_fn(p.nrows(), p.ncols(), |i, j| 2.0 * lp[(i, j)])),
            Energy::OffDiag => {
                let mut s = p.transpose() * &lp;
                let mut v = 0.0;
                for j in 0..s.ncols() {
                    for i in 0..s.nrows() {
                        if i == j {
                            s[(i, j)] = 0.0;
                        } else {
                            v += s[(i, j)] * s[(i, j)];
                        }
                    }
                }
                let g = &lp * &s;
                (v, Mat::from_fn(g.nrows(), g.ncols(), |i, j| 4.0 * g[(i, j)]))
            }
        }
    }

    /// The smooth part D1 + D2 at X = [P; Q] and its Euclidean gradient.
    pub fn diag_value_grad(&self, x: MatRef<'_, f64>) -> (f64, Mat<f64>) {
        let kp = self.kp();
        let (v1, g1) = self.diag_term(&self.l1, x.subrows(0, kp));
        let (v2, g2) = self.diag_term(&self.l2, x.subrows(kp, kp));
        let mut g = Mat::zeros(x.nrows(), x.ncols());
        g.as_mut().subrows_mut(0, kp).copy_from(&g1);
        g.as_mut().subrows_mut(kp, kp).copy_from(&g2);
        (v1 + v2, g)
    }

    /// The smooth energy (squared coupling) at X = [P; Q] and its Euclidean gradient.
    pub fn value_grad(&self, x: MatRef<'_, f64>) -> (f64, Mat<f64>) {
        let kp = self.kp();
        let (v, mut g) = self.diag_value_grad(x);
        let (p, q) = (x.subrows(0, kp), x.subrows(kp, kp));
        let r = self.residual(p, q);
        let gp = &self.a * r.transpose();
        let gq = &self.b * r.transpose();
        for j in 0..x.ncols() {
            for i in 0..kp {
                g[(i, j)] += 2.0 * self.mu * gp[(i, j)];
                g[(kp + i, j)] -= 2.0 * self.mu * gq[(i, j)];
            }
        }
        (v + self.mu * crate::manifold::frob(r.as_ref(), r.as_ref()), g)
    }

    /// The terms at (P, Q) for a coupling norm.
    pub fn terms(&self, p: MatRef<'_, f64>, q: MatRef<'_, f64>, coupling: Coupling) -> Terms {
        let diag1 = self.diag_term(&self.l1, p).0;
        let diag2 = self.diag_term(&self.l2, q).0;
        let r = self.residual(p, q);
        let rt = r.transpose();
        let c = match coupling {
            Coupling::Squared => crate::manifold::frob(r.as_ref(), r.as_ref()),
            Coupling::L1 => L1 { lambda: 1.0 }.value(rt),
            Coupling::L21 => L21 { lambda: 1.0, groups: Groups::Rows }.value(rt),
        };
        let coupling = self.mu * c;
        Terms { diag1, diag2, coupling, total: diag1 + diag2 + coupling }
    }
}

/// Basis size, coupling norm and solver settings of [`solve`].
#[derive(Debug, Clone, Copy)]
pub struct JointDiagOptions {
    pub k: usize,
    pub coupling: Coupling,
    pub solver: SolverOptions,
    /// L-BFGS instead of conjugate gradient for the smooth solve.
    pub lbfgs: bool,
    pub madmm: MadmmOptions,
}

impl JointDiagOptions {
    pub fn new(k: usize) -> Self {
        JointDiagOptions { k, coupling: Coupling::Squared, solver: SolverOptions::default(), lbfgs: false, madmm: MadmmOptions::default() }
    }
}

/// The coupled bases' rotations and how the solve went.
#[derive(Debug, Clone)]
pub struct JointDiagResult {
    /// k' x k.
    pub p: Mat<f64>,
    pub q: Mat<f64>,
    pub terms: Terms,
    /// E at P = Q = [I_k; 0].
    pub initial: Terms,
    pub iterations: usize,
    pub grad_norm: f64,
    pub converged: bool,
    /// Primal / dual residuals of MADMM (0 for the smooth solve).
    pub residuals: (f64, f64),
}

/// [I_k; 0] (k' x k).
pub fn initial_rotation(kp: usize, k: usize) -> Mat<f64> {
    Mat::from_fn(kp, k, |i, j| if i == j { 1.0 } else { 0.0 })
}

/// Minimise the energy of `pb` over St(k', k)^2 from P = Q = [I_k; 0] (module docs).
pub fn solve(pb: &JointDiag, opts: &JointDiagOptions) -> Result<JointDiagResult> {
    let (kp, k) = (pb.kp(), opts.k);
    if k == 0 || k > kp {
        return Err(FmError::usage(format!("k = {k} must be between 1 and k' = {kp}")));
    }
    if !(pb.mu >= 0.0) || !pb.mu.is_finite() {
        return Err(FmError::usage(format!("mu = {} must be finite and non-negative", pb.mu)));
    }
    let m = Product::new(vec![Box::new(Stiefel::new(kp, k)), Box::new(Stiefel::new(kp, k))]);
    let i0 = initial_rotation(kp, k);
    let x0 = m.stack(&[i0.as_ref(), i0.as_ref()]);
    let initial = pb.terms(i0.as_ref(), i0.as_ref(), opts.coupling);
    let (x, iterations, grad_norm, converged, residuals) = match opts.coupling {
        Coupling::Squared => {
            let r = if opts.lbfgs {
                crate::manifold::lbfgs(&m, |x| pb.value_grad(x), x0, &opts.solver)
            } else {
                conjugate_gradient(&m, |x| pb.value_grad(x), x0, &opts.solver)
            };
            (r.x, r.n_iter, r.grad_norm, r.converged, (0.0, 0.0))
        }
        Coupling::L1 | Coupling::L21 => {
            // Z = R^T = [A; -B]^T [P; Q] (q x k).
            let q = pb.a.ncols();
            let at = Mat::from_fn(q, 2 * kp, |i, j| if j < kp { pb.a[(j, i)] } else { -pb.b[(j - kp, i)] });
            let l1 = L1 { lambda: pb.mu };
            let l21 = L21 { lambda: pb.mu, groups: Groups::Rows };
            let g: &dyn Prox = if opts.coupling == Coupling::L1 { &l1 } else { &l21 };
            let r = madmm(&m, |x| pb.diag_value_grad(x), g, &LinearMap::Left(at), x0, &opts.madmm);
            let (_, eg) = pb.diag_value_grad(r.x.as_ref());
            let gn = m.norm(r.x.as_ref(), m.egrad_to_rgrad(r.x.as_ref(), eg.as_ref()).as_ref());
            (r.x, r.n_iter, gn, r.converged, (r.primal_residual, r.dual_residual))
        }
    };
    let mut p = m.block(x.as_ref(), 0).to_owned();
    let mut q = m.block(x.as_ref(), 1).to_owned();
    canonicalize(pb, opts.coupling, &mut p, &mut q)?;
    let terms = pb.terms(p.as_ref(), q.as_ref(), opts.coupling);
    Ok(JointDiagResult { p, q, terms, initial, iterations, grad_norm, converged, residuals })
}

/// Rayleigh quotients diag(P^T Lambda P).
pub fn rayleigh(l: &[f64], p: MatRef<'_, f64>) -> Vec<f64> {
    (0..p.ncols()).map(|j| (0..p.nrows()).map(|i| l[i] * p[(i, j)] * p[(i, j)]).sum()).collect()
}

fn canonicalize(pb: &JointDiag, coupling: Coupling, p: &mut Mat<f64>, q: &mut Mat<f64>) -> Result<()> {
    let k = p.ncols();
    if pb.energy == Energy::Trace && coupling != Coupling::L1 {
        let lp = Mat::from_fn(p.nrows(), k, |i, j| pb.l1[i] * p[(i, j)]);
        let lq = Mat::from_fn(q.nrows(), k, |i, j| pb.l2[i] * q[(i, j)]);
        let s = p.transpose() * &lp + q.transpose() * &lq;
        let s = crate::manifold::sym(s.as_ref());
        let e = s.self_adjoint_eigen(Side::Lower).map_err(|e| FmError::numeric(format!("coupled bases: eigen-decomposition failed ({e:?})")))?;
        *p = &*p * e.U();
        *q = &*q * e.U();
    }
    let r1 = rayleigh(&pb.l1, p.as_ref());
    let r2 = rayleigh(&pb.l2, q.as_ref());
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| (r1[a] + r2[a]).total_cmp(&(r1[b] + r2[b])).then(a.cmp(&b)));
    let (po, qo) = (p.clone(), q.clone());
    for (new, &old) in order.iter().enumerate() {
        let mut best = 0;
        for i in 0..po.nrows() {
            if po[(i, old)].abs() > po[(best, old)].abs() {
                best = i;
            }
        }
        let s = if po[(best, old)] < 0.0 { -1.0 } else { 1.0 };
        for i in 0..po.nrows() {
            p[(i, new)] = s * po[(i, old)];
            q[(i, new)] = s * qo[(i, old)];
        }
    }
    Ok(())
}

/// The coupled basis of one shape as a spectrum: evecs = Phi P (n x k), evals = the Rayleigh
/// quotients diag(P^T Lambda P) in the shape's own eigenvalue units, the same mass and mesh.
pub fn coupled_spectrum(s: &Spectrum, p: MatRef<'_, f64>) -> Spectrum {
    let kp = p.nrows();
    let evecs = s.evecs.as_ref().subcols(0, kp) * p;
    let evals = rayleigh(&s.evals[..kp], p);
    Spectrum { evals, evecs, mass: s.mass.clone(), mesh: s.mesh.clone() }
}

/// p2p_21: for each vertex of shape 2 the vertex of shape 1 whose row of Phi1 P is nearest its
/// row of Phi2 Q.
pub fn coupled_p2p(phi1p: MatRef<'_, f64>, phi2q: MatRef<'_, f64>) -> Vec<usize> {
    crate::knn::nearest(phi1p, phi2q)
}

/// C12 = Q P^T (k' x k'): the map of functions 1 -> 2 in the original bases.
pub fn coupled_fmap(p: MatRef<'_, f64>, q: MatRef<'_, f64>) -> Mat<f64> {
    q * p.transpose()
}
