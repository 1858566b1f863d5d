//! The hierarchical eigensolver (`fm-eigs --method hierarchical`) against the Krylov solver and
//! analytic spectra: repeated eigenvalues (sphere), several components with an isolated vertex,
//! a boundary (the unit square, Neumann); residual and M-orthonormality of every output; the
//! same eigenpairs with 1 and 2 threads.

mod common;

use common::{run, stderr, tmpdir, write_mesh_off};
use faer::Mat;
use fmcore::operators::laplacian::{laplacian, MassKind};
use fmcore::shape::primitives::{grid, icosphere, two_spheres};
use fmcore::spectral::eigs::{laplacian_eigs, Eigen, EigsOptions, Method};
use fmcore::Mesh;

const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");

fn solve(mesh: &Mesh, k: usize, kind: MassKind, method: Method) -> (Eigen, Vec<f64>) {
    let lap = laplacian(mesh, kind).unwrap();
    let opts = EigsOptions { check: true, method, ..EigsOptions::new(k) };
    let e = laplacian_eigs(&lap, &opts, &mut |_| {}).unwrap();
    assert_eq!(e.stats.method, if method == Method::Hierarchical { "hierarchical" } else { "krylov" }, "{:?}", e.stats);
    assert!(e.stats.max_orth_error < 1e-10, "orth {}", e.stats.max_orth_error);
    assert!(e.stats.max_residual < 1e-8, "residual {}", e.stats.max_residual);
    assert!(e.evals.windows(2).all(|w| w[0] <= w[1]), "ascending");
    (e, lap.mass.lumped())
}

/// Cosines of the principal angles between span(X) and span(Y), both M-orthonormal (lumped M).
fn cosines(x: &Mat<f64>, y: &Mat<f64>, mass: &[f64]) -> Vec<f64> {
    let mx = Mat::from_fn(x.nrows(), x.ncols(), |i, j| x[(i, j)] * mass[i]);
    let g = mx.transpose() * y;
    g.singular_values().unwrap()
}

/// Hierarchical and Krylov agree: eigenvalues to 1e-8 relative (1e-8 absolute near 0) and the
/// subspaces of the first k (k ends a cluster) coincide.
fn agree(mesh: &Mesh, k: usize, kind: MassKind) -> Eigen {
    let (h, mass) = solve(mesh, k, kind, Method::Hierarchical);
    let (kr, _) = solve(mesh, k, kind, Method::Krylov);
    assert!(h.stats.levels.len() >= 2, "no coarse level: {:?}", h.stats.levels);
    for i in 0..k {
        let d = (h.evals[i] - kr.evals[i]).abs();
        assert!(d <= 1e-8 * kr.evals[i].abs().max(1.0), "{i}: {} vs {}", h.evals[i], kr.evals[i]);
    }
    let c = cosines(&h.evecs, &kr.evecs, &mass);
    let cmin = c.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(cmin > 1.0 - 1e-10, "largest principal angle: cos {cmin}");
    h
}

#[test]
fn sphere_clusters_match_krylov_and_the_analytic_spectrum() {
    // l = 0..=3: multiplicities 1, 3, 5, 7 (k = 16 ends a cluster).
    let h = agree(&icosphere(5), 16, MassKind::Barycentric);
    let mut i = 1;
    for l in 1..=3usize {
        let exact = (l * (l + 1)) as f64;
        for _ in 0..2 * l + 1 {
            assert!((h.evals[i] - exact).abs() / exact < 0.02, "{i}: {} vs {exact}", h.evals[i]);
            i += 1;
        }
    }
    assert!(h.evals[0].abs() < 1e-9);
    // The full mass matrix too.
    agree(&icosphere(5), 16, MassKind::Full);
}

#[test]
fn components_and_an_isolated_vertex() {
    // Two spheres (eigenvalue 0 twice, then l = 1 six times) and a vertex on no face.
    let mut mesh = two_spheres(4);
    mesh.vertices.push([9.0, 9.0, 9.0]);
    let n = mesh.n_vertices();
    let h = agree(&mesh, 8, MassKind::Barycentric);
    assert_eq!(h.stats.removed_vertices, 1);
    assert!(h.evals[0].abs() < 1e-9 && h.evals[1].abs() < 1e-9, "{:?}", h.evals);
    assert!(h.evals[2] > 1.5);
    assert!((0..8).all(|j| h.evecs[(n - 1, j)] == 0.0));
}

#[test]
fn square_with_boundary_neumann() {
    // (a^2 + b^2) pi^2: 0, 1, 1, 2, 4, 4, 5, 5, 8 | 9, 9 (k = 9 ends a cluster).
    let h = agree(&grid(60, 60), 9, MassKind::Barycentric);
    let exact = [0.0, 1.0, 1.0, 2.0, 4.0, 4.0, 5.0, 5.0, 8.0];
    let pi2 = std::f64::consts::PI.powi(2);
    for i in 1..9 {
        let x = exact[i] * pi2;
        assert!((h.evals[i] - x).abs() / x < 0.02, "{i}: {} vs {x}", h.evals[i]);
    }
}

#[test]
fn same_eigenpairs_with_one_and_two_threads() {
    let d = tmpdir("hier_threads");
    let off = d.path().join("s.off");
    write_mesh_off(&off, &icosphere(5));
    let mut specs = Vec::new();
    for t in ["1", "2"] {
        let o = d.p(&format!("s{t}.npz"));
        let out = run(EIGS, [off.to_str().unwrap(), "-k", "16", "--method", "hierarchical", "--threads", t, "--stats", "-q", "-o", &o]);
        assert!(out.status.success(), "{}", stderr(&out));
        assert!(stderr(&out).contains("method: \"hierarchical\""), "{}", stderr(&out));
        specs.push(fmcore::Spectrum::from_npz(std::fs::read(&o).unwrap()).unwrap());
    }
    let (a, b) = (&specs[0], &specs[1]);
    for i in 0..16 {
        assert!((a.evals[i] - b.evals[i]).abs() <= 1e-12 * a.evals[i].abs().max(1.0), "{i}");
    }
    let c = cosines(&a.evecs, &b.evecs, &a.mass);
    assert!(c.iter().all(|&c| c > 1.0 - 1e-12), "{c:?}");
    // Outside clusters the vectors themselves agree (same signs): l = 0.
    let dev = (0..a.n()).map(|i| (a.evecs[(i, 0)] - b.evecs[(i, 0)]).abs()).fold(0.0, f64::max);
    assert!(dev < 1e-10, "{dev}");
}

#[test]
fn unknown_method_is_a_usage_error() {
    let d = tmpdir("hier_bad");
    let off = d.path().join("s.off");
    write_mesh_off(&off, &icosphere(1));
    let o = d.p("o.npz");
    let out = run(EIGS, [off.to_str().unwrap(), "-k", "5", "--method", "lanczos", "-o", &o]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(err.contains("unknown method 'lanczos'"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!std::path::Path::new(&o).exists());
}
