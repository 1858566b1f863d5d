//! fm-psc (permuted sparse coding, course section 3.3) against truth:
//!
//! * FAUST 6890 tr_reg_000 -> tr_reg_001 (same vertex order: the ground truth is the identity),
//!   60 landmark heat kernels at farthest-point samples of shape 1 (the same vertices on shape
//!   2), the columns of F2 shuffled (seeded): the shuffle is recovered on >= 95% of the columns,
//!   and the map's mean geodesic error (fm-eval, via --p2p-out) is within 10% of the known-order
//!   solve's (the same energy with the true order);
//! * the same with 15 of F2's columns replaced by unrelated functions (random smooth functions)
//!   and 15 more appended (r = 75), --mu-outlier: >= 80% of the 15 replaced columns flagged -1,
//!   the others' order recovered, error within 20% of the known-order solve;
//! * the objective (report) never increases over outer iterations;
//! * analytic: B = C* A with a sparse near-diagonal C* and a known permutation: both recovered;
//! * q <= 8: the assignment step equals brute force over all injections;
//! * bad input: one-line errors, nothing written.
//!
//! The FAUST data lives outside the repository (`../shared/data/faust_6890`); without it the
//! FAUST tests are skipped, saying so.

use fmcore::fmap::solve::psc::{self, PscOptions};
use fmcore::io::npy::{npy_f64, read_npy_f64, read_npy_i64};
use faer::Mat;
use std::path::PathBuf;

mod common;

use common::{assert_nothing_left, assert_one_line_error, load_mesh, run_code, run_ok, tmpdir, TempDir};

const PSC: &str = env!("CARGO_BIN_EXE_fm-psc");
const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");
const TIME: usize = 0;
const EVAL: &str = env!("CARGO_BIN_EXE_fm-eval");

fn faust_dir() -> PathBuf {
    common::shared_data("faust_6890")
}

/// A small seeded generator (SplitMix64).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^ (z >> 31)
    }
    fn unif(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.unif().max(1e-300), self.unif());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
    fn shuffle(&mut self, n: usize) -> Vec<usize> {
        let mut p: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = (self.next() % (i as u64 + 1)) as usize;
            p.swap(i, j);
        }
        p
    }
}

fn write_mat(d: &TempDir, name: &str, m: &Mat<f64>) -> String {
    let (r, c) = m.shape();
    let data: Vec<f64> = (0..r).flat_map(|i| (0..c).map(move |j| m[(i, j)])).collect();
    d.write(name, npy_f64(&[r, c], &data));
    d.p(name)
}

fn spectrum(path: &str) -> fmcore::Spectrum {
    fmcore::Spectrum::from_npz(std::fs::read(path).unwrap()).unwrap()
}

fn mean_error(report: &[u8]) -> f64 {
    let v: serde_json::Value = serde_json::from_slice(report).unwrap();
    v["mean"].as_f64().unwrap()
}

/// The FAUST pair: spectra (k = 50), the mesh path of shape 2, and the landmark functions F1, F2
/// (n x 60, same vertex indices on both shapes).
struct Faust {
    d: TempDir,
    mesh2: String,
    f1: Mat<f64>,
    f2: Mat<f64>,
    s2: fmcore::Spectrum,
}

fn faust(name: &str) -> Option<Faust> {
    let dir = faust_dir();
    if !dir.join("tr_reg_000.off").exists() || !dir.join("tr_reg_001.off").exists() {
        eprintln!("skipped: {} not found (FAUST 6890 registrations)", dir.display());
        return None;
    }
    let d = tmpdir(name);
    let m1 = dir.join("tr_reg_000.off").to_string_lossy().into_owned();
    let mesh2 = dir.join("tr_reg_001.off").to_string_lossy().into_owned();
    run_ok(EIGS, [&m1, "-k", "50", "-o", &d.p("s1.npz"), "-q"]);
    run_ok(EIGS, [&mesh2, "-k", "50", "-o", &d.p("s2.npz"), "-q"]);
    let (s1, s2) = (spectrum(&d.p("s1.npz")), spectrum(&d.p("s2.npz")));
    let g = fmcore::geodesic::graph::EdgeGraph::new(&load_mesh(&m1));
    let (lms, _) = fmcore::geodesic::graph::farthest_point_sampling(&g, 60, 0);
    // Landmark heat kernels (fm-descriptors' landmark HKS) at the middle of the 3 automatic times.
    let lhks = |s: &fmcore::Spectrum| {
        let all = fmcore::spectral::descriptors::landmark_signature(fmcore::spectral::descriptors::Kind::Hks, &s.evals, s.evecs.as_ref(), &lms, 3).unwrap();
        Mat::from_fn(all.nrows(), lms.len(), |i, l| all[(i, 3 * l + TIME)])
    };
    let (f1, f2) = (lhks(&s1), lhks(&s2));
    Some(Faust { d, mesh2, f1, f2, s2 })
}

fn report(d: &TempDir, name: &str) -> serde_json::Value {
    serde_json::from_slice(&d.read(name)).unwrap()
}

fn assert_monotone(rep: &serde_json::Value) {
    let obj: Vec<f64> = rep["objective"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let init = rep["objective_init"].as_f64().unwrap();
    let mut prev = init;
    for (i, &o) in obj.iter().enumerate() {
        assert!(o <= prev * (1.0 + 1e-12) + 1e-15, "objective went up at outer iteration {i}: {prev} -> {o} ({obj:?})");
        prev = o;
    }
}

/// Run fm-psc and fm-eval; returns (perm, mean error, report).
fn run_psc(fx: &Faust, f2: &str, tag: &str, extra: &[&str]) -> (Vec<i64>, f64, serde_json::Value, f64) {
    let d = &fx.d;
    let f1 = d.p("f1.npy");
    let (c, perm, p2p, rep) = (d.p(&format!("C_{tag}.npy")), d.p(&format!("perm_{tag}.npy")), d.p(&format!("p2p_{tag}.npy")), format!("r_{tag}.json"));
    let t0 = std::time::Instant::now();
    let mut args: Vec<String> = vec![d.p("s1.npz"), d.p("s2.npz"), "--f1".into(), f1, "--f2".into(), f2.into(), "-k".into(), "30".into()];
    args.extend(extra.iter().map(|s| s.to_string()));
    args.extend(["-o".into(), c, "--perm-out".into(), perm.clone(), "--p2p-out".into(), p2p.clone(), "--report".into(), d.p(&rep), "-q".into()]);
    run_ok(PSC, &args);
    let secs = t0.elapsed().as_secs_f64();
    let perm = read_npy_i64(&std::fs::read(&perm).unwrap()).unwrap().data;
    let err = mean_error(&run_ok(EVAL, [&fx.mesh2, &p2p, "--gt", "identity", "-q"]));
    // p2p_21 maps shape 2 to shape 1; fm-eval measures on the mesh given, and for the identity
    // ground truth the two meshes share their connectivity.
    (perm, err, report(d, &rep), secs)
}

#[test]
fn faust_shuffled_landmark_functions() {
    let Some(fx) = faust("shuffled") else { return };
    let d = &fx.d;
    write_mat(d, "f1.npy", &fx.f1);
    let known = write_mat(d, "f2.npy", &fx.f2);
    let (q, n2) = (fx.f2.ncols(), fx.f2.nrows());
    // Shuffled: column j of F2s is column s[j] of F2, so column i of F1 belongs at s^-1(i).
    let s = Rng(2013).shuffle(q);
    let f2s = Mat::from_fn(n2, q, |v, j| fx.f2[(v, s[j])]);
    let shuffled = write_mat(d, "f2s.npy", &f2s);
    let mut truth = vec![0i64; q];
    for (j, &i) in s.iter().enumerate() {
        truth[i] = j as i64;
    }
    let (_, e_known, r_known, _) = run_psc(&fx, &known, "known", &["--known-order"]);
    let (perm, e, rep, secs) = run_psc(&fx, &shuffled, "shuffled", &[]);
    let init: Vec<i64> = rep["init_perm"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
    eprintln!("init right on {}/60, changed {:?}", init.iter().zip(&truth).filter(|(a, b)| a == b).count(), rep["changed"]);
    let right = perm.iter().zip(&truth).filter(|(a, b)| a == b).count();
    eprintln!(
        "FAUST 000->001, 60 landmark heat kernels, k = 30: order recovered on {right}/{q}, mean error x100 {:.2} \
         (known order {:.2}), {} outer iterations, objective {:?}, fm-psc {secs:.2} s (solve {:.2} s)",
        e * 100.0,
        e_known * 100.0,
        rep["outer"],
        rep["objective"],
        rep["seconds_solve"].as_f64().unwrap()
    );
    assert_monotone(&rep);
    assert_monotone(&r_known);
    assert!(right as f64 >= 0.95 * q as f64, "order recovered on {right}/{q}");
    assert!(e <= 1.10 * e_known, "error {e} vs known order {e_known}");
}

#[test]
fn faust_with_outlier_functions() {
    let Some(fx) = faust("outliers") else { return };
    let d = &fx.d;
    write_mat(d, "f1.npy", &fx.f1);
    let known = write_mat(d, "f2.npy", &fx.f2);
    let (q, n2) = (fx.f2.ncols(), fx.f2.nrows());
    let mut rng = Rng(310);
    // Unrelated functions: random combinations of the first 20 eigenfunctions of shape 2.
    let unrelated = |rng: &mut Rng| {
        let c: Vec<f64> = (0..20).map(|_| rng.normal()).collect();
        (0..n2).map(|v| (1..20).map(|l| c[l] * fx.s2.evecs[(v, l)]).sum::<f64>()).collect::<Vec<f64>>()
    };
    let replaced: Vec<usize> = rng.shuffle(q)[..15].to_vec();
    let mut cols: Vec<Vec<f64>> = (0..q).map(|j| (0..n2).map(|v| fx.f2[(v, j)]).collect()).collect();
    for &j in &replaced {
        cols[j] = unrelated(&mut rng);
    }
    for _ in 0..15 {
        cols.push(unrelated(&mut rng));
    }
    let r = cols.len();
    let s = rng.shuffle(r);
    let f2o = Mat::from_fn(n2, r, |v, j| cols[s[j]][v]);
    let noisy = write_mat(d, "f2o.npy", &f2o);
    // truth[i] = the shuffled position of column i, or -1 when it was replaced.
    let mut truth = vec![-1i64; q];
    for (j, &c) in s.iter().enumerate() {
        if c < q && !replaced.contains(&c) {
            truth[c] = j as i64;
        }
    }
    let (_, e_known, _, _) = run_psc(&fx, &known, "known", &["--known-order"]);
    let (perm, e, rep, secs) = run_psc(&fx, &noisy, "outliers", &["--mu-outlier", "0.2"]);
    let init: Vec<i64> = rep["init_perm"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
    eprintln!("init right on {}/45 inliers, changed {:?}", (0..q).filter(|&i| truth[i] >= 0 && init[i] == truth[i]).count(), rep["changed"]);
    let flagged = replaced.iter().filter(|&&i| perm[i] == -1).count();
    let inl_right = (0..q).filter(|&i| truth[i] >= 0 && perm[i] == truth[i]).count();
    let inl_flagged = (0..q).filter(|&i| truth[i] >= 0 && perm[i] == -1).count();
    let norms: Vec<f64> = rep["outlier_norms"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    eprintln!(
        "FAUST outliers (q = 60, r = 75, 15 replaced): flagged {flagged}/15, inliers right {inl_right}/45 (flagged {inl_flagged}), \
         mean error x100 {:.2} (known order {:.2}), objective {:?}, outlier norms of replaced {:?}, fm-psc {secs:.2} s",
        e * 100.0,
        e_known * 100.0,
        rep["objective"],
        replaced.iter().map(|&i| (norms[i] * 100.0).round() / 100.0).collect::<Vec<_>>()
    );
    assert_monotone(&rep);
    assert!(flagged >= 12, "only {flagged}/15 replaced columns flagged as outliers");
    assert!(inl_right >= 40, "inliers recovered on {inl_right}/45");
    assert!(e <= 1.20 * e_known, "error {e} vs known order {e_known}");
}

#[test]
fn analytic_sparse_map_and_permutation_recovered() {
    // A (k x q) random, C* near-diagonal sparse (diagonal +-1 with a few small off-diagonal
    // entries next to it), B = C* A with its columns permuted; W the funnel mask of eigenvalues
    // 1..k on both sides (0 on the diagonal, so mu small recovers C* almost unbiased).
    let (k, q) = (12, 40);
    let mut rng = Rng(7);
    let a = Mat::from_fn(k, q, |_, _| rng.normal());
    let cstar = Mat::from_fn(k, k, |i, j| {
        if i == j {
            if i % 3 == 1 { -1.0 } else { 1.0 }
        } else if (i == j + 1 || j == i + 1) && (i + j) % 4 == 1 {
            0.2
        } else {
            0.0
        }
    });
    let ev: Vec<f64> = (0..k).map(|l| l as f64).collect();
    let w = psc::funnel_mask(&ev, &ev);
    let mut ca = Mat::<f64>::zeros(k, q);
    faer::linalg::matmul::matmul(ca.as_mut(), faer::Accum::Replace, cstar.as_ref(), a.as_ref(), 1.0, faer::Par::Seq);
    let s = rng.shuffle(q);
    let b = Mat::from_fn(k, q, |l, j| ca[(l, s[j])]);
    let opts = PscOptions { mu: 1e-6, iters: 20, c_iters: 20000, c_tol: 1e-13, ..Default::default() };
    let res = psc::psc(a.as_ref(), b.as_ref(), w.as_ref(), &opts).unwrap();
    let mut truth = vec![0i64; q];
    for (j, &i) in s.iter().enumerate() {
        truth[i] = j as i64;
    }
    assert_eq!(res.perm, truth, "objective {:?}", res.objective);
    let mut err = 0.0f64;
    for i in 0..k {
        for j in 0..k {
            err = err.max((res.c[(i, j)] - cstar[(i, j)]).abs());
        }
    }
    eprintln!("analytic: permutation exact, max |C - C*| = {err:.2e}, objective {:?}", res.objective);
    assert!(err < 1e-4, "max |C - C*| = {err}");
    for w2 in res.objective.windows(2) {
        assert!(w2[1] <= w2[0] * (1.0 + 1e-12));
    }
}

/// Brute force over all injections of q rows into m columns: the minimum total.
fn brute(cost: &dyn Fn(usize, usize) -> f64, q: usize, m: usize) -> f64 {
    fn rec(cost: &dyn Fn(usize, usize) -> f64, i: usize, q: usize, m: usize, used: &mut Vec<bool>) -> f64 {
        if i == q {
            return 0.0;
        }
        let mut best = f64::INFINITY;
        for j in 0..m {
            if !used[j] {
                used[j] = true;
                best = best.min(cost(i, j) + rec(cost, i + 1, q, m, used));
                used[j] = false;
            }
        }
        best
    }
    rec(cost, 0, q, m, &mut vec![false; m])
}

#[test]
fn assignment_step_equals_brute_force() {
    let mut rng = Rng(99);
    for (q, r, robust) in [(3, 3, false), (5, 5, false), (6, 8, false), (8, 8, false), (4, 6, true), (7, 8, true), (6, 4, true)] {
        let k = 6;
        let a = Mat::from_fn(k, q, |_, _| rng.normal());
        let b = Mat::from_fn(k, r, |_, _| rng.normal());
        let c = Mat::from_fn(k, k, |_, _| 0.5 * rng.normal());
        let mu_o = if robust { Some(1.5) } else { None };
        let (assign, o) = psc::assignment_step(a.as_ref(), b.as_ref(), c.as_ref(), mu_o).unwrap();
        let w = Mat::<f64>::zeros(k, k);
        // The objective (mu = 0) at the step's (Pi, O) against brute force over all assignments
        // of the Huber costs (robust: each row may also stay unmatched, one extra column per row).
        let got = psc::objective(a.as_ref(), b.as_ref(), w.as_ref(), c.as_ref(), o.as_ref(), &assign, 0.0, mu_o);
        let mut ca = Mat::<f64>::zeros(k, q);
        faer::linalg::matmul::matmul(ca.as_mut(), faer::Accum::Replace, c.as_ref(), a.as_ref(), 1.0, faer::Par::Seq);
        let cost = |i: usize, j: usize| {
            let rho = (0..k).map(|l| (if j < r { b[(l, j)] } else { 0.0 } - ca[(l, i)]).powi(2)).sum::<f64>().sqrt();
            match mu_o {
                Some(m) if rho > m => m * rho - 0.5 * m * m,
                _ => 0.5 * rho * rho,
            }
        };
        let m = if robust { r + q } else { r };
        let best = brute(&cost, q, m);
        assert!((got - best).abs() <= 1e-10 * best.max(1.0), "q = {q}, r = {r}, robust {robust}: step {got}, brute force {best}");
        if !robust {
            // A full permutation (q = r) or an injection: every row matched, all distinct.
            let mut seen = vec![false; r];
            for x in &assign {
                let j = x.expect("matched");
                assert!(!seen[j]);
                seen[j] = true;
            }
        }
    }
}

#[test]
fn bad_input_is_one_line_and_writes_nothing() {
    let d = tmpdir("bad");
    let m = fmcore::shape::primitives::icosphere(2);
    let n = m.n_vertices();
    d.write("m.off", fmcore::io::mesh::write_off(&m));
    run_ok(EIGS, [&d.p("m.off"), "-k", "12", "-o", &d.p("S.npz"), "-q"]);
    let mut rng = Rng(5);
    let f = Mat::from_fn(n, 6, |_, _| rng.unif());
    write_mat(&d, "F.npy", &f);
    write_mat(&d, "F5.npy", &Mat::from_fn(n, 5, |i, j| f[(i, j)]));
    write_mat(&d, "Fshort.npy", &Mat::from_fn(n - 1, 6, |i, j| f[(i, j)]));
    let mut bad = f.clone();
    bad[(3, 2)] = f64::NAN;
    write_mat(&d, "Fnan.npy", &bad);
    bad[(3, 2)] = f64::INFINITY;
    write_mat(&d, "Finf.npy", &bad);
    write_mat(&d, "Fzero.npy", &Mat::from_fn(n, 6, |i, j| if j == 4 { 0.0 } else { f[(i, j)] }));
    let outs = ["C.npy", "perm.npy", "p.npy", "r.json"];
    let go = |f1: &str, f2: &str, extra: &[&str]| {
        let mut args: Vec<String> = vec![d.p("S.npz"), d.p("S.npz"), "--f1".into(), d.p(f1), "--f2".into(), d.p(f2), "-k".into(), "10".into()];
        args.extend(extra.iter().map(|s| s.to_string()));
        args.extend(["-o".into(), d.p("C.npy"), "--perm-out".into(), d.p("perm.npy"), "--p2p-out".into(), d.p("p.npy"), "--report".into(), d.p("r.json")]);
        run_code(PSC, &args)
    };
    // The working call first.
    let (code, _, err) = go("F.npy", "F.npy", &[]);
    assert_eq!(code, 0, "{err}");
    let perm = read_npy_i64(&d.read("perm.npy")).unwrap().data;
    assert_eq!(perm, (0..6).collect::<Vec<i64>>(), "the same functions on the same shape");
    let c = read_npy_f64(&d.read("C.npy")).unwrap();
    assert_eq!(c.shape, vec![10, 10]);
    for o in outs {
        std::fs::remove_file(d.join(o)).unwrap();
    }
    let cases: Vec<(&str, &str, Vec<&str>, &str)> = vec![
        ("Fshort.npy", "F.npy", vec![], "Fshort.npy: 161 rows but"),
        ("F.npy", "Fshort.npy", vec![], "Fshort.npy: 161 rows"),
        ("Fnan.npy", "F.npy", vec![], "Fnan.npy"),
        ("F.npy", "Finf.npy", vec![], "Finf.npy"),
        ("F.npy", "F5.npy", vec![], "5 functions but"),
        ("Fzero.npy", "F.npy", vec![], "Fzero.npy"),
        ("F.npy", "F.npy", vec!["--mu=-1"], "--mu"),
        ("F.npy", "F.npy", vec!["--mu-outlier", "0"], "--mu-outlier"),
        ("F.npy", "missing.npy", vec![], "missing.npy"),
    ];
    for (f1, f2, extra, want) in cases {
        let (code, out, err) = go(f1, f2, &extra);
        assert_ne!(code, 0, "{f1} {f2} {extra:?} should fail");
        assert!(out.is_empty());
        assert_one_line_error(&err, "fm-psc");
        assert!(err.contains(want), "{f1} {f2} {extra:?}: {err:?} lacks {want:?}");
        assert_nothing_left(&d, &outs);
    }
    // r < q with --mu-outlier is allowed (unmatched columns are outliers).
    let (code, _, err) = go("F.npy", "F5.npy", &["--mu-outlier", "0.2"]);
    assert_eq!(code, 0, "{err}");
    let perm = read_npy_i64(&d.read("perm.npy")).unwrap().data;
    assert!(perm.iter().filter(|&&p| p == -1).count() >= 1, "{perm:?}");
}
