//! fm-p2p, fm-icp and fm-zoomout on bad input: a one-line error naming the file and the problem,
//! exit 1 (2 for usage), and no output file left behind. Plus a few good-input smoke checks.

use faer::Mat;
use fmcore::io::npy::{npy_f64, npy_i64};
use fmcore::Spectrum;

mod common;

use common::{eye, run_in, tmpdir, tool_name, TempDir};

const P2P: &str = env!("CARGO_BIN_EXE_fm-p2p");
const ICP: &str = env!("CARGO_BIN_EXE_fm-icp");
const ZO: &str = env!("CARGO_BIN_EXE_fm-zoomout");

/// A random-looking M-orthonormal-ish "spectrum" with n vertices and k eigenpairs (the tools
/// only need well-formed arrays here).
fn spectrum(n: usize, k: usize) -> Vec<u8> {
    let evecs = Mat::from_fn(n, k, |i, j| (((i * 31 + j * 17) % 23) as f64 - 11.0) * 0.05 + if i == j { 1.0 } else { 0.0 });
    Spectrum { evals: (0..k).map(|j| j as f64).collect(), evecs, mass: vec![1.0 / n as f64; n], mesh: None }.to_npz().unwrap()
}

struct Case {
    d: TempDir,
}

impl Case {
    fn new(name: &str) -> Case {
        let d = tmpdir(name);
        std::fs::write(d.join("s1.npz"), spectrum(30, 8)).unwrap();
        std::fs::write(d.join("s2.npz"), spectrum(30, 8)).unwrap();
        std::fs::write(d.join("s3.npz"), spectrum(25, 8)).unwrap();
        std::fs::write(d.join("C4.npy"), npy_f64(&[4, 4], &eye(4))).unwrap();
        std::fs::write(d.join("C9.npy"), npy_f64(&[9, 9], &eye(9))).unwrap();
        std::fs::write(d.join("C49.npy"), npy_f64(&[4, 9], &[0.0; 36])).unwrap();
        let mut nan = eye(4);
        nan[5] = f64::NAN;
        std::fs::write(d.join("Cnan.npy"), npy_f64(&[4, 4], &nan)).unwrap();
        let id: Vec<i64> = (0..30).collect();
        std::fs::write(d.join("p.npy"), npy_i64(&[30], &id)).unwrap();
        std::fs::write(d.join("pshort.npy"), npy_i64(&[29], &id[..29])).unwrap();
        let mut bad = id.clone();
        bad[7] = 30;
        std::fs::write(d.join("prange.npy"), npy_i64(&[30], &bad)).unwrap();
        bad[7] = -1;
        std::fs::write(d.join("pneg.npy"), npy_i64(&[30], &bad)).unwrap();
        std::fs::write(d.join("garbage.npz"), b"not a zip at all").unwrap();
        Case { d }
    }

    fn run(&self, bin: &str, args: &[&str]) -> std::process::Output {
        run_in(&self.d, bin, args)
    }

    fn fails(&self, bin: &str, args: &[&str], code: i32, want: &str, outputs: &[&str]) {
        let out = self.run(bin, args);
        let err = String::from_utf8_lossy(&out.stderr);
        let tool = tool_name(bin);
        assert_eq!(out.status.code(), Some(code), "{tool} {args:?}: stderr {err}");
        if code == 1 {
            common::assert_one_line_error(&err, &tool);
        }
        assert!(err.contains(want), "{tool} {args:?}: expected '{want}' in: {err}");
        assert!(out.stdout.is_empty());
        common::assert_nothing_left(&self.d, outputs);
    }

    fn ok(&self, bin: &str, args: &[&str]) {
        let out = self.run(bin, args);
        assert!(out.status.success(), "{bin} {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    }
}

#[test]
fn fmap_shape_must_fit_the_spectra() {
    let c = Case::new("shape");
    for bin in [P2P, ICP] {
        c.fails(bin, &["s1.npz", "s2.npz", "C9.npy", "-o", "out.npy"], 1, "C9.npy: the functional map is 9x9 (k2 x k1) but the source spectrum has only 8", &["out.npy"]);
    }
    c.fails(ZO, &["s1.npz", "s2.npz", "C9.npy", "--k-final", "9", "-o", "out.npy"], 1, "C9.npy: the functional map is 9x9", &["out.npy"]);
    c.fails(P2P, &["s1.npz", "s2.npz", "C49.npy", "-o", "out.npy"], 1, "C49.npy: the functional map is 4x9 (k2 x k1) but the source spectrum has only 8", &["out.npy"]);
    c.fails(P2P, &["s1.npz", "s2.npz", "Cnan.npy", "-o", "out.npy"], 1, "Cnan.npy: array contains a non-finite value", &["out.npy"]);
    c.fails(P2P, &["s1.npz", "s2.npz", "missing.npy", "-o", "out.npy"], 1, "missing.npy: cannot read", &["out.npy"]);
    c.fails(P2P, &["garbage.npz", "s2.npz", "C4.npy", "-o", "out.npy"], 1, "garbage.npz:", &["out.npy"]);
    c.fails(P2P, &["-", "-", "C4.npy", "-o", "out.npy"], 2, "only one input can be read from stdin", &["out.npy"]);
}

#[test]
fn zoomout_k_above_stored_eigenpairs() {
    let c = Case::new("kfinal");
    c.fails(ZO, &["s1.npz", "s2.npz", "C4.npy", "--k-final", "12", "-o", "out.npy", "--p2p-out", "p.out.npy"], 1, "--k-final: ZoomOut to 12 needs 12 eigenvectors on shape 1 but only 8 are stored", &["out.npy", "p.out.npy"]);
    c.fails(ZO, &["s1.npz", "s2.npz", "C4.npy", "--k-final", "3", "-o", "out.npy"], 2, "--k-final 3 is smaller than the functional map (4x4)", &["out.npy"]);
    c.fails(ZO, &["s1.npz", "s2.npz", "C4.npy", "--k-final", "8", "--step", "0", "-o", "out.npy"], 2, "--step must be at least 1", &["out.npy"]);
    c.fails(ZO, &["s1.npz", "s2.npz", "C4.npy", "--k-final", "8", "-o", "-", "--p2p-out", "-"], 2, "two outputs would go to stdout", &[]);
    c.ok(ZO, &["s1.npz", "s2.npz", "C4.npy", "--k-final", "8", "--step", "3", "-o", "zo.npy", "--p2p-out", "zo_p.npy"]);
    let z = fmcore::io::npy::read_npy_f64(&std::fs::read(c.d.join("zo.npy")).unwrap()).unwrap();
    assert_eq!(z.shape, vec![8, 8]);
}

#[test]
fn point_maps_are_checked() {
    let c = Case::new("p2p");
    c.fails(P2P, &["--to-fmap", "s1.npz", "s2.npz", "pshort.npy", "--k1", "4", "--k2", "4", "-o", "out.npy"], 1, "pshort.npy: point map has 29 entries but shape 2 has 30 vertices", &["out.npy"]);
    c.fails(P2P, &["--to-fmap", "s1.npz", "s2.npz", "prange.npy", "--k1", "4", "--k2", "4", "-o", "out.npy"], 1, "prange.npy: point map entry 7 is 30, out of range for shape 1 with 30 vertices", &["out.npy"]);
    c.fails(P2P, &["--to-fmap", "s1.npz", "s2.npz", "pneg.npy", "-o", "out.npy"], 1, "pneg.npy: point map entry 7 is -1", &["out.npy"]);
    c.fails(P2P, &["--to-fmap", "s3.npz", "s2.npz", "p.npy", "-o", "out.npy"], 1, "out of range for shape 1 with 25 vertices", &["out.npy"]);
    c.fails(P2P, &["--to-fmap", "s1.npz", "s2.npz", "p.npy", "--k1", "9", "-o", "out.npy"], 1, "s1.npz (--k1): 9 eigenpairs asked for but only 8 are stored", &["out.npy"]);
    c.fails(P2P, &["--to-fmap", "s1.npz", "s2.npz", "p.npy", "--k2", "0", "-o", "out.npy"], 2, "--k1 and --k2 must be at least 1", &["out.npy"]);
    c.fails(P2P, &["--to-fmap", "s1.npz", "s2.npz", "C4.npy", "-o", "out.npy"], 1, "C4.npy:", &["out.npy"]);
    c.fails(P2P, &["s3.npz", "s2.npz", "C4.npy", "--bijective", "-o", "out.npy"], 2, "--bijective needs shapes with the same number of vertices", &["out.npy"]);
    c.fails(P2P, &["s1.npz", "s2.npz", "C4.npy", "--to-fmap", "--adjoint"], 2, "cannot be used with", &[]);
    c.ok(P2P, &["--to-fmap", "s1.npz", "s2.npz", "p.npy", "--k1", "4", "--k2", "5", "-o", "C.npy"]);
    let m = fmcore::io::npy::read_npy_f64(&std::fs::read(c.d.join("C.npy")).unwrap()).unwrap();
    assert_eq!(m.shape, vec![5, 4]);
    c.ok(P2P, &["s1.npz", "s2.npz", "C4.npy", "-o", "q.npy"]);
    c.ok(P2P, &["s1.npz", "s2.npz", "C4.npy", "--bijective", "-o", "qb.npy"]);
    let q = fmcore::io::npy::read_npy_i64(&std::fs::read(c.d.join("qb.npy")).unwrap()).unwrap();
    let mut v = q.data.clone();
    v.sort();
    assert_eq!(v, (0..30).collect::<Vec<i64>>());
}

#[test]
fn icp_options_are_checked() {
    let c = Case::new("icp");
    c.fails(ICP, &["s1.npz", "s2.npz", "C4.npy", "--tol=-1", "-o", "out.npy"], 2, "--tol must be a non-negative number", &["out.npy"]);
    c.fails(ICP, &["s1.npz", "s2.npz", "C4.npy", "--tol", "nan", "-o", "out.npy"], 2, "--tol must be a non-negative number", &["out.npy"]);
    c.ok(ICP, &["s1.npz", "s2.npz", "C4.npy", "--iters", "3", "-o", "icp.npy", "--p2p-out", "icp_p.npy"]);
    let m = fmcore::io::npy::read_npy_f64(&std::fs::read(c.d.join("icp.npy")).unwrap()).unwrap();
    assert_eq!(m.shape, vec![4, 4]);
    // Orthogonal: C^T C = I (column-major data in the .npy or not, C^T C is symmetric).
    let cm = m.to_mat("C").unwrap();
    for i in 0..4 {
        for j in 0..4 {
            let s: f64 = (0..4).map(|k| cm[(k, i)] * cm[(k, j)]).sum();
            assert!((s - if i == j { 1.0 } else { 0.0 }).abs() < 1e-10);
        }
    }
}
