//! fmcore::manifold against closed forms and an independent solver (course section 3.2):
//! trace minimisation on Stiefel = the sum of the k smallest eigenvalues, Procrustes on the
//! orthogonal group = the SVD solution, the generalised eigenproblem on the generalised Stiefel
//! manifold, finite-difference checks of every manifold's Riemannian gradient, retractions on the
//! manifold, and MADMM against FISTA on a convex l2,1 problem.

use faer::{Mat, MatRef, Side};
use fmcore::manifold::{
    conjugate_gradient, frob, lbfgs, madmm, Euclidean, GeneralizedStiefel, Groups, LinearMap, MadmmOptions, Manifold, Metric, Product,
    Prox, Retraction, SolverOptions, Sphere, Stiefel, L21,
};

/// Deterministic uniform numbers in [-1, 1) (splitmix64).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
    fn mat(&mut self, r: usize, c: usize) -> Mat<f64> {
        Mat::from_fn(r, c, |_, _| self.next())
    }
}

fn orthonormal(rng: &mut Rng, n: usize, p: usize) -> Mat<f64> {
    rng.mat(n, p).qr().compute_thin_Q()
}

/// A random SPD matrix Q diag(lams) Q^T with the given spectrum.
fn spd_with_spectrum(rng: &mut Rng, lams: &[f64]) -> Mat<f64> {
    let n = lams.len();
    let q = orthonormal(rng, n, n);
    let qd = Mat::from_fn(n, n, |i, j| q[(i, j)] * lams[j]);
    let a = &qd * q.transpose();
    Mat::from_fn(n, n, |i, j| 0.5 * (a[(i, j)] + a[(j, i)]))
}

/// f = tr(X^T S X) (S symmetric), Euclidean gradient 2 S X.
fn trace_cost(s: &Mat<f64>) -> impl FnMut(MatRef<'_, f64>) -> (f64, Mat<f64>) + '_ {
    move |x| {
        let sx = s * x;
        (frob(x, sx.as_ref()), Mat::from_fn(sx.nrows(), sx.ncols(), |i, j| 2.0 * sx[(i, j)]))
    }
}

fn tight() -> SolverOptions {
    SolverOptions { max_iter: 20000, gtol: 1e-6, ..SolverOptions::default() }
}

#[test]
fn stiefel_trace_minimum_is_the_sum_of_the_smallest_eigenvalues() {
    let mut rng = Rng(7);
    let (n, k) = (100, 10);
    // A Laplacian-like spectrum: 0 then growing, with a gap-free but distinct sequence.
    let lams: Vec<f64> = (0..n).map(|i| 0.05 * i as f64 + 0.002 * (i * i) as f64).collect();
    let truth: f64 = lams[..k].iter().sum();
    let s = spd_with_spectrum(&mut rng, &lams);
    let st = Stiefel::new(n, k);
    let x0 = orthonormal(&mut rng, n, k);
    for (name, r) in [
        ("cg-pr+", conjugate_gradient(&st, trace_cost(&s), x0.clone(), &tight())),
        (
            "cg-hs+",
            conjugate_gradient(&st, trace_cost(&s), x0.clone(), &SolverOptions { beta: fmcore::manifold::Beta::HestenesStiefelPlus, ..tight() }),
        ),
        ("lbfgs", lbfgs(&st, trace_cost(&s), x0.clone(), &tight())),
        ("cg-polar", conjugate_gradient(&st.with_retraction(Retraction::Polar), trace_cost(&s), x0.clone(), &tight())),
    ] {
        eprintln!("{name}: f = {:.15} truth {truth:.15} |diff| {:.2e} iters {} grad {:.1e}", r.f, (r.f - truth).abs(), r.n_iter, r.grad_norm);
        assert!(r.converged, "{name}: {}", r.message);
        assert!((r.f - truth).abs() < 1e-10, "{name}: {} vs {truth}", r.f);
        assert!(st.violation(r.x.as_ref()) < 1e-12);
    }
    // The diagonal case (L = diag of eigenvalues, as a spectrum's): the minimiser spans e_0..e_{k-1}.
    let d = Mat::from_fn(n, n, |i, j| if i == j { lams[i] } else { 0.0 });
    let r = conjugate_gradient(&st, trace_cost(&d), x0, &tight());
    assert!((r.f - truth).abs() < 1e-10, "diagonal: {} vs {truth}", r.f);
}

#[test]
fn procrustes_on_the_orthogonal_group_matches_the_svd_solution() {
    // min ||X A - B||_F^2 over O(n): X = U V^T with B A^T = U S V^T.
    let mut rng = Rng(11);
    let (n, m) = (8, 30);
    let a = rng.mat(n, m);
    let xt = orthonormal(&mut rng, n, n);
    let noise = rng.mat(n, m);
    let b = &xt * &a + Mat::from_fn(n, m, |i, j| 0.3 * noise[(i, j)]);
    let svd = (&b * a.transpose()).thin_svd().unwrap();
    let x_star = svd.U() * svd.V().transpose();
    let cost = |x: MatRef<'_, f64>| {
        let r = x * &a - &b;
        (frob(r.as_ref(), r.as_ref()), Mat::from_fn(n, n, |i, j| 2.0 * (&r * a.transpose())[(i, j)]))
    };
    let on = Stiefel::orthogonal(n);
    assert_eq!(on.dim(), n * (n - 1) / 2);
    // Start in the connected component of the optimum (det of the same sign).
    let x0 = Mat::<f64>::identity(n, n);
    let det = |x: &Mat<f64>| x.determinant();
    let x0 = if det(&x_star) < 0.0 { Mat::from_fn(n, n, |i, j| if i == j { if i == 0 { -1.0 } else { 1.0 } } else { 0.0 }) } else { x0 };
    let f_star = cost(x_star.as_ref()).0;
    for (name, r) in [("cg", conjugate_gradient(&on, cost, x0.clone(), &tight())), ("lbfgs", lbfgs(&on, cost, x0.clone(), &tight()))] {
        let diff = (&r.x - &x_star).norm_max();
        eprintln!("procrustes {name}: f {:.12} f* {f_star:.12} max|X - X*| {diff:.2e} iters {}", r.f, r.n_iter);
        assert!(r.converged);
        assert!(diff < 1e-6, "{name}: {diff}");
        assert!((r.f - f_star).abs() < 1e-10 * f_star);
    }
}

#[test]
fn generalized_stiefel_gives_the_generalized_eigenvalues() {
    // min tr(X^T L X) s.t. X^T M X = I: the sum of the k smallest eigenvalues of L v = lambda M v,
    // computed densely here from M^{-1/2} L M^{-1/2}, for a diagonal and for a sparse M.
    let mut rng = Rng(5);
    let (n, k) = (40, 5);
    let lams: Vec<f64> = (0..n).map(|i| 0.1 + 0.3 * i as f64).collect();
    let l = spd_with_spectrum(&mut rng, &lams);
    let mdiag: Vec<f64> = (0..n).map(|_| 0.5 + 0.5 * (rng.next() + 1.0)).collect();
    // A sparse tridiagonal SPD M (diagonally dominant).
    let mut trip = Vec::new();
    for i in 0..n {
        trip.push(faer::sparse::Triplet::new(i, i, mdiag[i]));
        if i + 1 < n {
            trip.push(faer::sparse::Triplet::new(i, i + 1, 0.2));
            trip.push(faer::sparse::Triplet::new(i + 1, i, 0.2));
        }
    }
    let msparse = faer::sparse::SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &trip).unwrap();
    let mdense_sparse = msparse.to_dense();
    let mdense_diag = Mat::from_fn(n, n, |i, j| if i == j { mdiag[i] } else { 0.0 });
    for (name, metric, md) in [("diagonal", Metric::Diagonal(mdiag.clone()), mdense_diag), ("sparse", Metric::sparse(msparse).unwrap(), mdense_sparse)] {
        let e = md.self_adjoint_eigen(Side::Lower).unwrap();
        let (u, s) = (e.U(), e.S().column_vector());
        let w = Mat::from_fn(n, n, |i, j| u[(i, j)] / s[j].sqrt());
        let mis = &w * u.transpose();
        let c = &mis * &l * &mis;
        let c = Mat::from_fn(n, n, |i, j| 0.5 * (c[(i, j)] + c[(j, i)]));
        let ev = c.self_adjoint_eigen(Side::Lower).unwrap();
        let truth: f64 = (0..k).map(|i| ev.S().column_vector()[i]).sum();
        let gs = GeneralizedStiefel::new(metric, k);
        let x0 = gs.retract(rng.mat(n, k).as_ref(), Mat::<f64>::zeros(n, k).as_ref());
        assert!(gs.violation(x0.as_ref()) < 1e-12);
        let r = conjugate_gradient(&gs, trace_cost(&l), x0, &tight());
        eprintln!("gen-stiefel {name}: f {:.14} truth {truth:.14} iters {}", r.f, r.n_iter);
        assert!(r.converged, "{name}: {}", r.message);
        assert!((r.f - truth).abs() < 1e-10, "{name}: {} vs {truth}", r.f);
        assert!(gs.violation(r.x.as_ref()) < 1e-12);
    }
}

/// Every manifold of the module, with a random point on it.
fn all_manifolds(rng: &mut Rng) -> Vec<(&'static str, Box<dyn Manifold>)> {
    let (n, p) = (12, 4);
    let diag: Vec<f64> = (0..n).map(|i| 0.5 + 0.1 * i as f64).collect();
    let mut trip = Vec::new();
    for i in 0..n {
        trip.push(faer::sparse::Triplet::new(i, i, 1.0 + 0.05 * i as f64));
        if i + 1 < n {
            trip.push(faer::sparse::Triplet::new(i, i + 1, -0.3));
            trip.push(faer::sparse::Triplet::new(i + 1, i, -0.3));
        }
    }
    let sp = faer::sparse::SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &trip).unwrap();
    let _ = rng;
    vec![
        ("euclidean", Box::new(Euclidean::new(n, p)) as Box<dyn Manifold>),
        ("sphere", Box::new(Sphere::new(n, p))),
        ("stiefel", Box::new(Stiefel::new(n, p))),
        ("stiefel-polar", Box::new(Stiefel::new(n, p).with_retraction(Retraction::Polar))),
        ("orthogonal", Box::new(Stiefel::orthogonal(p))),
        ("gen-stiefel-diag", Box::new(GeneralizedStiefel::new(Metric::Diagonal(diag), p))),
        ("gen-stiefel-sparse", Box::new(GeneralizedStiefel::new(Metric::sparse(sp).unwrap(), p))),
        (
            "product",
            Box::new(Product::new(vec![Box::new(Stiefel::new(n, p)), Box::new(Euclidean::new(3, p)), Box::new(Sphere::new(5, p))])),
        ),
    ]
}

#[test]
fn riemannian_gradients_match_finite_differences_on_every_manifold() {
    let mut rng = Rng(3);
    for (name, m) in all_manifolds(&mut rng) {
        let (r, c) = m.shape();
        // A non-quadratic smooth cost: sum sin(X) o W + tr(X^T S X).
        let w = rng.mat(r, c);
        let s0 = rng.mat(r, r);
        let s = &s0 + s0.transpose();
        let cost = |x: MatRef<'_, f64>| {
            let sx = &s * x;
            let f = frob(x, sx.as_ref()) + (0..c).flat_map(|j| (0..r).map(move |i| (i, j))).map(|(i, j)| x[(i, j)].sin() * w[(i, j)]).sum::<f64>();
            let g = Mat::from_fn(r, c, |i, j| 2.0 * sx[(i, j)] + x[(i, j)].cos() * w[(i, j)]);
            (f, g)
        };
        let x = m.retract(rng.mat(r, c).as_ref(), Mat::<f64>::zeros(r, c).as_ref());
        let xi = m.project(x.as_ref(), rng.mat(r, c).as_ref());
        let (_, eg) = cost(x.as_ref());
        let rg = m.egrad_to_rgrad(x.as_ref(), eg.as_ref());
        // The gradient is tangent.
        let back = m.project(x.as_ref(), rg.as_ref());
        assert!((&back - &rg).norm_max() < 1e-12, "{name}: gradient not tangent");
        let h = 1e-5;
        let fp = cost(m.retract(x.as_ref(), Mat::from_fn(r, c, |i, j| h * xi[(i, j)]).as_ref()).as_ref()).0;
        let fm = cost(m.retract(x.as_ref(), Mat::from_fn(r, c, |i, j| -h * xi[(i, j)]).as_ref()).as_ref()).0;
        let fd = (fp - fm) / (2.0 * h);
        let an = m.inner(x.as_ref(), rg.as_ref(), xi.as_ref());
        let rel = (fd - an).abs() / an.abs().max(1e-3);
        eprintln!("{name}: fd {fd:.10} <grad, xi> {an:.10} rel {rel:.1e}");
        assert!(rel < 1e-7, "{name}: finite difference {fd} vs {an}");
    }
}

#[test]
fn retractions_stay_on_the_manifold() {
    let mut rng = Rng(9);
    for (name, m) in all_manifolds(&mut rng) {
        let (r, c) = m.shape();
        let mut x = m.retract(rng.mat(r, c).as_ref(), Mat::<f64>::zeros(r, c).as_ref());
        for step in [1e-6, 0.1, 1.0, 10.0, 100.0] {
            let xi = m.project(x.as_ref(), rng.mat(r, c).as_ref());
            x = m.retract(x.as_ref(), Mat::from_fn(r, c, |i, j| step * xi[(i, j)]).as_ref());
            let v = m.violation(x.as_ref());
            assert!(v < 1e-12, "{name}: step {step}: violation {v:.2e}");
            // The transported vector is tangent at the new point.
            let t = m.transport(x.as_ref(), x.as_ref(), xi.as_ref());
            assert!((&m.project(x.as_ref(), t.as_ref()) - &t).norm_max() < 1e-12, "{name}");
        }
        // R_X(0) = X.
        let x0 = m.retract(x.as_ref(), Mat::<f64>::zeros(r, c).as_ref());
        assert!((&x0 - &x).norm_max() < 1e-12, "{name}: R_X(0) != X");
    }
}

/// min 1/2 ||A X - B||^2 + lambda ||X||_2,1 (row groups) by FISTA (Beck and Teboulle 2009) to
/// machine precision: the exact optimum of this convex problem.
fn fista(a: &Mat<f64>, b: &Mat<f64>, g: &L21) -> (Mat<f64>, f64) {
    let ata = a.transpose() * a;
    let lip = ata.self_adjoint_eigen(Side::Lower).unwrap().S().column_vector().iter().cloned().fold(0.0, f64::max);
    let (n, m) = (a.ncols(), b.ncols());
    let mut x = Mat::<f64>::zeros(n, m);
    let mut y = x.clone();
    let mut t: f64 = 1.0;
    let obj = |x: &Mat<f64>| {
        let r = a * x - b;
        0.5 * frob(r.as_ref(), r.as_ref()) + g.value(x.as_ref())
    };
    for _ in 0..200000 {
        let grad = a.transpose() * (a * &y - b);
        let xn = g.prox(Mat::from_fn(n, m, |i, j| y[(i, j)] - grad[(i, j)] / lip).as_ref(), 1.0 / lip);
        let tn = 0.5 * (1.0 + (1.0 + 4.0 * t * t).sqrt());
        y = Mat::from_fn(n, m, |i, j| xn[(i, j)] + (t - 1.0) / tn * (xn[(i, j)] - x[(i, j)]));
        let step = (&xn - &x).norm_max();
        x = xn;
        t = tn;
        if step < 1e-15 {
            break;
        }
    }
    let f = obj(&x);
    (x, f)
}

#[test]
fn madmm_matches_fista_on_a_convex_l21_problem() {
    // The test_simple.m setting of manifold_L21: N = M = 10, lambda = 10, rho = 50.
    let mut rng = Rng(21);
    let (nn, mm) = (10, 10);
    let a = rng.mat(nn, nn);
    let b = Mat::from_fn(nn, mm, |_, _| 5.0 * rng.next());
    let g = L21 { lambda: 10.0, groups: Groups::Rows };
    let (x_star, f_star) = fista(&a, &b, &g);
    let zero_rows = (0..nn).filter(|&i| (0..mm).all(|j| x_star[(i, j)] == 0.0)).count();
    let f = |x: MatRef<'_, f64>| {
        let r = &a * x - &b;
        (0.5 * frob(r.as_ref(), r.as_ref()), a.transpose() * &r)
    };
    let opts = MadmmOptions {
        rho: 50.0,
        max_iter: 2000,
        inner: SolverOptions { max_iter: 30, gtol: 1e-12, ..SolverOptions::default() },
        tol_primal: 1e-10,
        tol_dual: 1e-10,
    };
    let r = madmm(&Euclidean::new(nn, mm), f, &g, &LinearMap::Identity, Mat::zeros(nn, mm), &opts);
    eprintln!(
        "madmm: objective {:.12} fista {f_star:.12} diff {:.2e} iters {} inner {} primal {:.1e} dual {:.1e}; {zero_rows} zero rows",
        r.objective,
        (r.objective - f_star).abs(),
        r.n_iter,
        r.inner_iter,
        r.primal_residual,
        r.dual_residual
    );
    assert!(r.converged);
    assert!((r.objective - f_star).abs() <= 1e-6 * f_star.abs().max(1.0), "{} vs {f_star}", r.objective);
    // The objective of Z (the exactly sparse split variable) too, and the minimiser itself.
    assert!((r.x.as_ref() - x_star.as_ref()).norm_max() < 1e-5);
    assert!(zero_rows > 0 && zero_rows < nn, "the test problem should have some but not all rows zero: {zero_rows}");
}
