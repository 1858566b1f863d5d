//! Golden outputs: the demo pair through the whole pipeline (fm-laplace, fm-eigs, fm-descriptors,
//! fm-solve, fm-zoomout), run exactly as `tests/golden/README.md` says, with `--threads 1` and
//! `--threads 2`, compared with the outputs recorded before the fmcore refactor:
//!
//! - p2p_21: exactly, and the two thread counts give the same map;
//! - the 100 eigenvalues of each shape and ZoomOut's 100 x 100 C12: to 1e-12 relative
//!   (max abs difference over max abs of the golden);
//! - fm-solve's 50 x 50 C12: to 1e-5 (the optimum of an iterative solve to a gradient tolerance;
//!   1 and 2 threads differ by 1.6e-6 there).
//!
//! Each thread count's pipeline runs once (about 5 s in release) and is shared by the tests.

mod common;

use common::{rel_diff, run_ok, tmpdir, GOLDEN, MESH0, MESH1};
use fmcore::io::npy::{read_npy_f64, read_npy_i64, Array};
use fmcore::Spectrum;
use std::path::Path;
use std::sync::OnceLock;

const LAPLACE: &str = env!("CARGO_BIN_EXE_fm-laplace");
const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");
const DESCR: &str = env!("CARGO_BIN_EXE_fm-descriptors");
const SOLVE: &str = env!("CARGO_BIN_EXE_fm-solve");
const ZOOMOUT: &str = env!("CARGO_BIN_EXE_fm-zoomout");

/// What one run of the pipeline produced.
struct Outputs {
    evals: [Vec<f64>; 2],
    c12_50: Array<f64>,
    c12: Array<f64>,
    p2p_21: Array<i64>,
}

fn f64_npy(path: &Path) -> Array<f64> {
    read_npy_f64(&std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn i64_npy(path: &Path) -> Array<i64> {
    read_npy_i64(&std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn golden(name: &str) -> std::path::PathBuf {
    Path::new(GOLDEN).join(name)
}

/// The README's commands, into a scratch folder, with `--threads threads`.
fn pipeline(threads: usize) -> Outputs {
    let d = tmpdir(&format!("threads{threads}"));
    let t = threads.to_string();
    let th = ["--threads", t.as_str()];
    let mut evals: [Vec<f64>; 2] = Default::default();
    for (i, mesh) in [MESH0, MESH1].into_iter().enumerate() {
        let (l, s, desc) = (d.p(&format!("L{}.npz", i + 1)), d.p(&format!("S{}.npz", i + 1)), d.p(&format!("D{}.npy", i + 1)));
        run_ok(LAPLACE, [mesh, "-o", l.as_str()].iter().chain(&th));
        run_ok(EIGS, [l.as_str(), "-k", "100", "-o", s.as_str()].iter().chain(&th));
        run_ok(DESCR, [s.as_str(), "--kind", "wks", "-n", "100", "--k", "100", "-o", desc.as_str()].iter().chain(&th));
        evals[i] = Spectrum::from_npz(d.read(&format!("S{}.npz", i + 1))).unwrap().evals;
    }
    let (s1, s2, d1, d2) = (d.p("S1.npz"), d.p("S2.npz"), d.p("D1.npy"), d.p("D2.npy"));
    let (c50, c, p) = (d.p("C12_50.npy"), d.p("C12.npy"), d.p("p2p_21.npy"));
    run_ok(SOLVE, [s1.as_str(), s2.as_str(), "--descr1", d1.as_str(), "--descr2", d2.as_str(), "-k", "50", "-o", c50.as_str()].iter().chain(&th));
    run_ok(ZOOMOUT, [s1.as_str(), s2.as_str(), c50.as_str(), "--k-final", "100", "-o", c.as_str(), "--p2p-out", p.as_str()].iter().chain(&th));
    Outputs {
        evals,
        c12_50: f64_npy(Path::new(&c50)),
        c12: f64_npy(Path::new(&c)),
        p2p_21: i64_npy(Path::new(&p)),
    }
}

/// The pipeline's outputs with `threads` threads, computed once per test binary.
fn outputs(threads: usize) -> &'static Outputs {
    static ONE: OnceLock<Outputs> = OnceLock::new();
    static TWO: OnceLock<Outputs> = OnceLock::new();
    match threads {
        1 => ONE.get_or_init(|| pipeline(1)),
        2 => TWO.get_or_init(|| pipeline(2)),
        _ => unreachable!(),
    }
}

/// None when `got` is within `tol` (relative) of `want`, else what is wrong.
fn close(what: &str, got: &Array<f64>, want: &Array<f64>, tol: f64) -> Option<String> {
    if got.shape != want.shape {
        return Some(format!("{what}: shape {:?}, golden {:?}", got.shape, want.shape));
    }
    let r = rel_diff(&got.data, &want.data);
    (r > tol).then(|| format!("{what}: relative difference {r:e} to the golden output exceeds {tol:e}"))
}

/// None when the point maps are equal, else where they differ.
fn same_map(what: &str, got: &Array<i64>, want: &Array<i64>) -> Option<String> {
    if got.shape != want.shape {
        return Some(format!("{what}: shape {:?}, expected {:?}", got.shape, want.shape));
    }
    let diff: Vec<usize> = (0..want.data.len()).filter(|&v| got.data[v] != want.data[v]).collect();
    (!diff.is_empty()).then(|| {
        format!("{what}: differs at {} of {} vertices (first: {:?})", diff.len(), want.data.len(), &diff[..diff.len().min(10)])
    })
}

/// Every output of the `threads` run against its golden file; all mismatches are reported.
fn matches_golden(threads: usize) {
    let o = outputs(threads);
    let mut bad = Vec::new();
    for (i, name) in ["tr_reg_000", "tr_reg_001"].into_iter().enumerate() {
        let want = f64_npy(&golden(&format!("{name}.evals.npy")));
        let got = Array::new(vec![o.evals[i].len()], o.evals[i].clone());
        bad.extend(close(&format!("eigenvalues of {name}"), &got, &want, 1e-12));
    }
    bad.extend(close("fm-solve C12_50", &o.c12_50, &f64_npy(&golden("C12_50.npy")), 1e-5));
    bad.extend(close("fm-zoomout C12", &o.c12, &f64_npy(&golden("C12.npy")), 1e-12));
    bad.extend(same_map("fm-zoomout p2p_21", &o.p2p_21, &i64_npy(&golden("p2p_21.npy"))));
    assert!(bad.is_empty(), "--threads {threads} differs from tests/golden:\n  {}", bad.join("\n  "));
}

#[test]
fn one_thread_matches_golden() {
    matches_golden(1);
}

#[test]
fn two_threads_match_golden() {
    matches_golden(2);
}

#[test]
fn thread_counts_give_the_same_point_map() {
    let (a, b) = (outputs(1), outputs(2));
    if let Some(e) = same_map("p2p_21 of --threads 2 against --threads 1", &b.p2p_21, &a.p2p_21) {
        panic!("{e}");
    }
}
