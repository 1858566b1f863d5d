//! Preconditioned conjugate gradient for a convex quadratic `f(x) = 1/2 x^T H x - b^T x + c`
//! given through its gradient `g(x) = H x - b` (the functional map energy of
//! [`crate::fmap::solve`] is such a quadratic; with exact line searches L-BFGS would generate the
//! same iterates, at the price of its memory). Stops when `max |g| <= tol`. The residual is
//! recomputed from the gradient every `refresh` iterations, so rounding does not drift.
//! Coordinates that must stay fixed are handled by the caller (their gradient entries zeroed).

/// What [`minimize`] did.
#[derive(Debug, Clone)]
pub struct Report {
    pub x: Vec<f64>,
    /// Iterations (products with H).
    pub n_iter: usize,
    /// Gradient evaluations (iterations plus refreshes).
    pub n_eval: usize,
    pub converged: bool,
    pub message: &'static str,
}

/// Minimise from `x0`. `grad(x, g)` writes `g(x)`; `precond(r, z)` writes `P^-1 r` (a symmetric
/// positive definite approximation of H^-1), or the identity when None.
pub fn minimize(
    mut grad: impl FnMut(&[f64], &mut [f64]),
    x0: Vec<f64>,
    precond: Option<&dyn Fn(&[f64], &mut [f64])>,
    tol: f64,
    max_iter: usize,
    refresh: usize,
) -> Report {
    let n = x0.len();
    let mut x = x0;
    let (mut r, mut z, mut p, mut hp, mut g0) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let zeros = vec![0.0; n];
    // g(0) = -b: H p = g(p) - g(0).
    grad(&zeros, &mut g0);
    grad(&x, &mut r);
    let mut n_eval = 2;
    let max_abs = |v: &[f64]| v.iter().fold(0.0f64, |m, a| m.max(a.abs()));
    let apply = |r: &[f64], z: &mut [f64]| match precond {
        Some(pc) => pc(r, z),
        None => z.copy_from_slice(r),
    };
    // r holds the gradient (= -residual).
    apply(&r, &mut z);
    p.iter_mut().zip(&z).for_each(|(p, z)| *p = -z);
    let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
    for it in 0..max_iter {
        if max_abs(&r) <= tol {
            return Report { x, n_iter: it, n_eval, converged: true, message: "max |gradient| <= tolerance" };
        }
        grad(&p, &mut hp);
        n_eval += 1;
        hp.iter_mut().zip(&g0).for_each(|(h, g)| *h -= g);
        let php: f64 = p.iter().zip(&hp).map(|(a, b)| a * b).sum();
        if !(php > 0.0) || !php.is_finite() {
            return Report { x, n_iter: it, n_eval, converged: false, message: "the Hessian is not positive definite along a search direction" };
        }
        let alpha = rz / php;
        x.iter_mut().zip(&p).for_each(|(x, p)| *x += alpha * p);
        if (it + 1) % refresh == 0 {
            grad(&x, &mut r);
            n_eval += 1;
        } else {
            r.iter_mut().zip(&hp).for_each(|(r, h)| *r += alpha * h);
        }
        apply(&r, &mut z);
        let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        let beta = rz_new / rz;
        rz = rz_new;
        p.iter_mut().zip(&z).for_each(|(p, z)| *p = -z + beta * *p);
    }
    let converged = max_abs(&r) <= tol;
    Report { x, n_iter: max_iter, n_eval, converged, message: if converged { "max |gradient| <= tolerance" } else { "iteration limit reached" } }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_spd_system_and_preconditioning_helps() {
        // H = diag(1..n) + a rank-one coupling, b = 1.
        let n = 60;
        let h = |x: &[f64], g: &mut [f64]| {
            let s: f64 = x.iter().sum();
            for i in 0..n {
                g[i] = (i + 1) as f64 * x[i] + 0.5 * s - 1.0;
            }
        };
        let plain = minimize(h, vec![0.0; n], None, 1e-12, 500, 50);
        let d: Vec<f64> = (0..n).map(|i| 1.0 / ((i + 1) as f64 + 0.5)).collect();
        let pc = |r: &[f64], z: &mut [f64]| z.iter_mut().zip(r).zip(&d).for_each(|((z, r), d)| *z = r * d);
        let pre = minimize(h, vec![0.0; n], Some(&pc), 1e-12, 500, 50);
        assert!(plain.converged && pre.converged);
        assert!(pre.n_iter < plain.n_iter, "{} vs {}", pre.n_iter, plain.n_iter);
        let mut g = vec![0.0; n];
        h(&pre.x, &mut g);
        assert!(g.iter().all(|v| v.abs() < 1e-11));
        for (a, b) in plain.x.iter().zip(&pre.x) {
            assert!((a - b).abs() < 1e-10);
        }
    }
}
