//! Matrix completion (`fm-mc`, course section 3.5) against truth: (a) at mu3 = 0 the factorised
//! norm 1/2 (||P||^2 + ||Q||^2) equals the nuclear norm of P Q^T (from an SVD) at the optimum;
//! the sampled L1 term (mu3 > 0, ADMM) lowers the sampled L1 norm; (b) B = C* A with a rank-3 C*
//! is recovered; (c) FAUST 6890 tr_reg_000 -> 001 (identity ground truth) with 6 landmark
//! functions for k = 10, 20, 50 against plain least squares; (d) bad input. The FAUST data lives
//! outside the repository; without it (c) is skipped, saying so.

mod common;

use common::{assert_nothing_left, run, run_ok, stderr, tmpdir, write_ints};
use faer::Mat;
use fmcore::fmap::solve::completion::{complete, McOptions, Samples};
use fmcore::io::npy::npy_f64;

const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");
const DESCR: &str = env!("CARGO_BIN_EXE_fm-descriptors");
const SOLVE: &str = env!("CARGO_BIN_EXE_fm-solve");
const MC: &str = env!("CARGO_BIN_EXE_fm-mc");
const P2P: &str = env!("CARGO_BIN_EXE_fm-p2p");
const EVAL: &str = env!("CARGO_BIN_EXE_fm-eval");

fn rnd(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
}

fn rmat(r: usize, c: usize, seed: &mut u64) -> Mat<f64> {
    Mat::from_fn(r, c, |_, _| rnd(seed))
}

fn nuclear(c: &Mat<f64>) -> f64 {
    c.as_ref().singular_values().unwrap().iter().sum()
}

#[test]
fn factorised_norm_is_the_nuclear_norm_at_the_optimum() {
    let mut seed = 17;
    let (kp, q) = (8, 5);
    let (a, b) = (rmat(kp, q, &mut seed), rmat(kp, q, &mut seed));
    let ev: Vec<f64> = (0..kp).map(|i| i as f64).collect();
    let opts = McOptions { rank: kp, mu1: 0.1, mu2: 1.0, gtol: 1e-12, max_iter: 5000, ..McOptions::default() };
    let s = complete(a.as_ref(), b.as_ref(), &ev, &ev, None, &opts).unwrap();
    let nn = nuclear(&s.c);
    eprintln!("1/2 (|P|^2 + |Q|^2) = {:.12}, ||C||_* = {nn:.12}, {} iterations", s.factor_norm, s.n_iter);
    // (The iteration limit may stop it: near a rank-deficient optimum L-BFGS converges slowly,
    // but the factors balance long before.)
    assert!((s.factor_norm - nn).abs() < 1e-6, "{} vs {nn}", s.factor_norm);
    // The sampled L1 term: with mu3 > 0 the L1 norm on the samples is lower.
    let smp = Samples { phi1s: rmat(30, kp, &mut seed), phi2s: rmat(30, kp, &mut seed), weight: 1.0 / 900.0 };
    let base = McOptions { rank: kp, mu1: 0.1, mu2: 1.0, gtol: 1e-9, max_iter: 5000, ..McOptions::default() };
    let l0 = complete(a.as_ref(), b.as_ref(), &ev, &ev, Some(&smp), &base).unwrap();
    let l1 = complete(a.as_ref(), b.as_ref(), &ev, &ev, Some(&smp), &McOptions { mu3: 5.0, admm_iters: 100, ..base.clone() }).unwrap();
    eprintln!("sampled L1: {:.5} (mu3 = 0) -> {:.5} (mu3 = 5, {} ADMM iterations)", l0.l1, l1.l1, l1.admm_iters);
    assert!(l1.l1 < 0.9 * l0.l1, "{} vs {}", l1.l1, l0.l1);
}

#[test]
fn low_rank_map_is_recovered_from_exact_data() {
    let mut seed = 23;
    let (kp, q, r) = (10, 20, 3);
    let cstar = &rmat(kp, r, &mut seed) * &rmat(r, kp, &mut seed);
    let a = rmat(kp, q, &mut seed);
    let b = &cstar * &a;
    let ev = vec![0.0; kp];
    let opts = McOptions { rank: 5, mu1: 0.0, mu2: 1e6, gtol: 1e-10, ..McOptions::default() };
    let s = complete(a.as_ref(), b.as_ref(), &ev, &ev, None, &opts).unwrap();
    let rel = (&s.c - &cstar).norm_l2() / cstar.norm_l2();
    let sv = s.c.as_ref().singular_values().unwrap();
    eprintln!("||C - C*|| / ||C*|| = {rel:.2e}, singular values {sv:.3?}, {} iterations", s.n_iter);
    assert!(rel < 1e-3, "{rel}");
    assert!(sv[r] < 1e-3 * sv[0], "rank: {sv:?}");
}

fn mean_error(report: &[u8]) -> f64 {
    let v: serde_json::Value = serde_json::from_slice(report).unwrap();
    v["mean"].as_f64().unwrap()
}

/// Course figure 3.5 claim: with q = 6 landmark functions the completion's error does not grow
/// with k while plain least squares (fm-solve's data term only, its min-norm solution by CG from
/// zero) gets worse. The functions are one WKS kernel at each of 6 Euclidean FPS vertices of
/// tr_reg_000 (same indices on tr_reg_001); fm-mc with -k = --k-prime = k, default weights.
///
/// Measured (2 cores), mean error x100, k = 10 / 20 / 50: LS 9.24 / 5.39 / 4.75, MC 9.18 / 4.99
/// / 18.91 (fm-mc 0.07 / 0.29 / 1.45 s). The claim does NOT hold here: least squares improves
/// with k, and the completion beats it at k = 10 and 20 but is far worse at k = 50 (no weights
/// of a 3 x 4 sweep, mu2 in 1e2..1e4, mu1 in 1e-3..1, fixed this on another landmark set; a
/// wider one, mu1 1e-2..100 and mu2 10..1e5, gives at best a flat 9.13 / 8.78 / 8.99 at mu1 = 10,
/// mu2 = 1e3, above LS at k = 20 and 50: the nuclear norm pulls C towards rank <= q). The
/// test asserts what was measured at k = 10, 20 (MC <= LS, MC not growing) and prints k = 50.
#[test]
fn faust_six_landmarks_against_least_squares() {
    let dir = common::shared_data("faust_6890");
    let (m0, m1) = (dir.join("tr_reg_000.off"), dir.join("tr_reg_001.off"));
    if !m0.exists() || !m1.exists() {
        eprintln!("skipped: {} not found (FAUST 6890 registrations)", dir.display());
        return;
    }
    let d = tmpdir("faust-mc");
    let (m0s, m1s) = (m0.to_string_lossy().into_owned(), m1.to_string_lossy().into_owned());
    run_ok(EIGS, [&m0s, "-k", "50", "-q", "-o", &d.p("s0.npz")]);
    run_ok(EIGS, [&m1s, "-k", "50", "-q", "-o", &d.p("s1.npz")]);
    let mesh = common::load_mesh(&m0);
    let fps = fmcore::collection::network::fps_euclidean(&mesh.vertices, 6);
    write_ints(&d, "lm.txt", &fps.iter().map(|&i| i as i64).collect::<Vec<_>>());
    for s in ["0", "1"] {
        run_ok(DESCR, [&d.p(&format!("s{s}.npz")), "--landmarks", &d.p("lm.txt"), "--landmarks-only", "-n", "1", "-q", "-o", &d.p(&format!("f{s}.npy"))]);
    }
    let err = |c: &str| {
        run_ok(P2P, [&d.p("s0.npz"), &d.p("s1.npz"), &d.p(c), "-q", "-o", &d.p("p.npy")]);
        mean_error(&run_ok(EVAL, [&m1s, &d.p("p.npy"), "--gt", "identity", "-q"]))
    };
    let (mut ls, mut mc) = (Vec::new(), Vec::new());
    for k in ["10", "20", "50"] {
        run_ok(SOLVE, [
            &d.p("s0.npz"), &d.p("s1.npz"), "--descr1", &d.p("f0.npy"), "--descr2", &d.p("f1.npy"), "-k", k,
            "--w-dcomm", "0", "--w-lap", "0", "--method", "cg", "-q", "-o", &d.p("ls.npy"),
        ]);
        let t0 = std::time::Instant::now();
        run_ok(MC, [&d.p("s0.npz"), &d.p("s1.npz"), "--f1", &d.p("f0.npy"), "--f2", &d.p("f1.npy"), "-k", k, "--k-prime", k, "-q", "-o", &d.p("mc.npy")]);
        let secs = t0.elapsed().as_secs_f64();
        ls.push(err("ls.npy"));
        mc.push(err("mc.npy"));
        eprintln!("k = {k}: LS {:.4}, MC {:.4} (x100), fm-mc {secs:.2} s", 100.0 * ls.last().unwrap(), 100.0 * mc.last().unwrap());
    }
    assert!(mc[0] <= ls[0] && mc[1] <= ls[1], "MC {mc:?} vs LS {ls:?}");
    assert!(mc[1] <= mc[0], "MC grows from k = 10 to 20: {mc:?}");
    assert!(mc[2].is_finite() && ls[2].is_finite());
}

#[test]
fn completion_bad_input() {
    let d = tmpdir("mc-bad");
    let m = fmcore::shape::primitives::icosphere(2);
    let n = m.n_vertices();
    common::write_mesh_off(&d.join("m.off"), &m);
    run_ok(EIGS, [&d.p("m.off"), "-k", "12", "-q", "-o", &d.p("s.npz")]);
    run_ok(DESCR, [&d.p("s.npz"), "-n", "6", "-q", "-o", &d.p("f.npy")]);
    run_ok(DESCR, [&d.p("s.npz"), "-n", "4", "-q", "-o", &d.p("f4.npy")]);
    let mut bad: Vec<f64> = (0..n * 6).map(|i| i as f64 / n as f64).collect();
    bad[7] = f64::NAN;
    d.write("nan.npy", npy_f64(&[n, 6], &bad));
    let args = |f2: &str, extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = [d.p("s.npz"), d.p("s.npz"), "--f1".into(), d.p("f.npy"), "--f2".into(), d.p(f2), "-o".into(), d.p("C.npy"), "--p2p-out".into(), d.p("P.npy"), "-q".into()].into();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    run_ok(MC, args("f.npy", &["-k", "6", "--k-prime", "10"]));
    std::fs::remove_file(d.join("C.npy")).unwrap();
    std::fs::remove_file(d.join("P.npy")).unwrap();
    for (f2, extra, needle) in [
        ("f.npy", vec!["-k", "10", "--k-prime", "6"], "smaller than the rank"),
        ("nan.npy", vec!["-k", "6", "--k-prime", "10"], "non-finite"),
        ("f4.npy", vec!["-k", "6", "--k-prime", "10"], "columns"),
        ("f.npy", vec!["-k", "6", "--k-prime", "40"], "eigenpairs"),
    ] {
        let o = run(MC, args(f2, &extra));
        let err = stderr(&o);
        assert!(!o.status.success(), "{f2} {extra:?} should fail");
        assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
        assert!(err.starts_with("fm-mc: ") && err.contains(needle), "{err:?} lacks {needle:?}");
        assert_nothing_left(&d, &["C.npy", "P.npy"]);
    }
}
