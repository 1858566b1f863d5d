//! Finite-difference checks of the C-step and v-step gradients, and the pipeline on a toy part.

use super::cstep::CEnergy;
use super::vstep::VEnergy;
use super::*;

/// Deterministic pseudo-random numbers in [-1, 1).
fn rand(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// max_i |g_i - (E(x + h e_i) - E(x - h e_i)) / 2h| relative to max |g|.
fn fd_error(e: &dyn Fn(&[f64]) -> f64, g: &[f64], x: &[f64], h: f64) -> f64 {
    let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut worst = 0.0f64;
    let mut xp = x.to_vec();
    for i in 0..x.len() {
        xp[i] = x[i] + h;
        let fp = e(&xp);
        xp[i] = x[i] - h;
        let fm = e(&xp);
        xp[i] = x[i];
        worst = worst.max(((fp - fm) / (2.0 * h) - g[i]).abs());
    }
    worst / gmax
}

#[test]
fn c_step_gradient_matches_finite_differences() {
    let (k, p) = (7, 5);
    let mut sd = 3u64;
    let a = Mat::from_fn(k, p, |_, _| rand(&mut sd));
    let b = Mat::from_fn(k, p, |_, _| rand(&mut sd));
    let r = 5;
    let w = rank::slanted_mask(k, r);
    let e = CEnergy {
        a,
        b,
        w2: Mat::from_fn(k, k, |i, j| w[(i, j)] * w[(i, j)]),
        d: (0..k).map(|i| if i < r { 1.0 } else { 0.0 }).collect(),
        w_data: 3.0,
        mu1: 0.7,
        mu2: 2.0,
        eps: 1e-3,
    };
    let c: Vec<f64> = (0..k * k).map(|_| rand(&mut sd)).collect();
    let mut g = vec![0.0; k * k];
    e.eval(&c, Some(&mut g));
    let err = fd_error(&|x| e.eval(x, None).total, &g, &c, 1e-6);
    assert!(err < 1e-6, "relative gradient error {err:e}");
}

#[test]
fn v_step_gradient_matches_finite_differences() {
    let mesh = crate::shape::primitives::icosphere(1);
    let n = mesh.n_vertices();
    let geo = Geometry::new(&mesh);
    let area = geo.vertex_areas().to_vec();
    let (k, p) = (6, 4);
    let mut sd = 11u64;
    let phi = Mat::from_fn(n, k, |_, _| rand(&mut sd));
    let g = Mat::from_fn(n, p, |_, _| rand(&mut sd));
    let ca = Mat::from_fn(k, p, |_, _| rand(&mut sd));
    let total: f64 = area.iter().sum();
    let mut e = VEnergy::new(ca, phi.as_ref(), g.as_ref(), &area, &geo, 0.6 * total);
    e.w_data = 2.0;
    e.mu3 = 3.0;
    e.mu4 = 0.5;
    e.eps = 1e-3;
    e.eps_grad = 1e-2;
    // Values around 1/2, where eta, xi and the boundary term all vary.
    let v: Vec<f64> = (0..n).map(|_| 0.5 + 0.3 * rand(&mut sd)).collect();
    let mut gr = vec![0.0; n];
    e.eval(&v, Some(&mut gr));
    let err = fd_error(&|x| e.eval(x, None).total, &gr, &v, 1e-6);
    assert!(err < 1e-6, "relative gradient error {err:e}");
}
