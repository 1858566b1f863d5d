//! fm-descriptors / fm-solve on bad input: one-line error naming the file, non-zero exit, no
//! output file left behind. Also a baseline success run on the same small inputs.

use faer::Mat;
use fmcore::io::npy::{npy_f64, npy_mat};
use fmcore::Spectrum;
use std::path::Path;

mod common;

use common::{grid_mesh, run, stderr, tmpdir, TempDir, TRIANGLE_OFF};

const SOLVE: &str = env!("CARGO_BIN_EXE_fm-solve");
const DESCR: &str = env!("CARGO_BIN_EXE_fm-descriptors");

/// A 4x3 grid mesh (12 vertices) and a fake spectrum of 6 pairs on it (M-orthonormality does not
/// matter for these checks).
fn spectrum(nx: usize, ny: usize, k: usize, shift: f64) -> Spectrum {
    let mesh = grid_mesh(nx, ny, |i, j| [i as f64, j as f64 * 1.1, 0.1 * ((i * j) as f64 + shift).sin()]);
    let n = nx * ny;
    let evecs = Mat::from_fn(n, k, |i, c| if c == 0 { 0.3 } else { ((i * (c + 1)) as f64 * 0.7 + shift).sin() });
    Spectrum {
        evals: (0..k).map(|c| c as f64 * 0.5 + if c > 0 { shift } else { 0.0 }).collect(),
        evecs,
        mass: vec![0.5; n],
        mesh: Some(mesh),
    }
}

struct Setup {
    dir: TempDir,
}

impl Setup {
    fn new(name: &str) -> Setup {
        let dir = tmpdir(name);
        let s1 = spectrum(4, 3, 6, 0.0);
        let s2 = spectrum(4, 3, 6, 0.2);
        dir.write("s1.npz", s1.to_npz().unwrap());
        dir.write("s2.npz", s2.to_npz().unwrap());
        let d = |s: f64| Mat::from_fn(12, 4, |i, j| ((i + 2 * j) as f64 * 0.37 + s).cos() + 1.5);
        dir.write("d1.npy", npy_mat(d(0.0).as_ref()));
        dir.write("d2.npy", npy_mat(d(0.1).as_ref()));
        Setup { dir }
    }
    fn p(&self, name: &str) -> String {
        self.dir.p(name)
    }
}

/// Run, expect failure with a one-line message containing every `needles`, and no output.
fn fails(bin: &str, args: &[String], out: &str, needles: &[&str]) {
    let r = run(bin, args);
    let err = stderr(&r);
    assert!(!r.status.success(), "{args:?} should fail");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    for n in needles {
        assert!(err.contains(n), "stderr {err:?} lacks {n:?}");
    }
    assert!(!Path::new(out).exists(), "{out} left behind");
}

fn base(s: &Setup, extra: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = vec![
        s.p("s1.npz"),
        s.p("s2.npz"),
        "--descr1".into(),
        s.p("d1.npy"),
        "--descr2".into(),
        s.p("d2.npy"),
        "-k".into(),
        "5".into(),
        "-o".into(),
        s.p("C.npy"),
    ];
    v.extend(extra.iter().map(|x| x.to_string()));
    v
}

#[test]
fn baseline_runs() {
    let s = Setup::new("ok");
    for extra in [&["--w-orient", "0"][..], &[][..], &["--w-dcomm", "0", "--w-orient", "0"][..]] {
        let r = run(SOLVE, base(&s, extra));
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let c = std::fs::read(s.p("C.npy")).unwrap();
        let a = fmcore::io::npy::read_npy_f64(&c).unwrap();
        assert_eq!(a.shape, vec![5, 5]);
        assert!(a.data.iter().all(|v| v.is_finite()));
    }
    let out = s.p("D.npy");
    let r = run(DESCR, [s.p("s1.npz"), "-n".into(), "5".into(), "-o".into(), out.clone()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(fmcore::io::npy::read_npy_f64(&std::fs::read(&out).unwrap()).unwrap().shape, vec![12, 5]);
}

#[test]
fn solve_bad_inputs() {
    let s = Setup::new("solve");
    let out = s.p("C.npy");
    // Descriptor rows not matching the vertex count.
    s.dir.write("d_short.npy", npy_mat(Mat::from_fn(9, 4, |i, j| (i + j) as f64).as_ref()));
    let mut a = base(&s, &[]);
    a[5] = s.p("d_short.npy");
    fails(SOLVE, &a, &out, &["d_short.npy", "9 descriptor rows", "12 vertices"]);
    // Column counts differ.
    s.dir.write("d_cols.npy", npy_mat(Mat::from_fn(12, 3, |i, j| (i + j) as f64).as_ref()));
    let mut a = base(&s, &[]);
    a[5] = s.p("d_cols.npy");
    fails(SOLVE, &a, &out, &["d_cols.npy", "3 descriptor columns"]);
    // k larger than the stored eigenpairs.
    let mut a = base(&s, &[]);
    a[7] = "20".into();
    fails(SOLVE, &a, &out, &["s1.npz", "k = 20", "only 6 eigenpairs"]);
    // NaN in the descriptors and in a spectrum.
    let mut dn = Mat::from_fn(12, 4, |i, j| (i + j) as f64);
    dn[(3, 2)] = f64::NAN;
    s.dir.write("d_nan.npy", npy_mat(dn.as_ref()));
    let mut a = base(&s, &[]);
    a[3] = s.p("d_nan.npy");
    fails(SOLVE, &a, &out, &["d_nan.npy", "non-finite"]);
    let mut sp = spectrum(4, 3, 6, 0.0);
    sp.evals[2] = f64::NAN;
    s.dir.write("s_nan.npz", sp.to_npz().unwrap());
    let mut a = base(&s, &[]);
    a[1] = s.p("s_nan.npz");
    fails(SOLVE, &a, &out, &["s_nan.npz", "non-finite"]);
    // Landmarks out of range, and lists of unequal length.
    s.dir.write("l1.txt", b"0\n99\n3\n");
    s.dir.write("l2.txt", b"0\n5\n3\n");
    s.dir.write("l3.txt", b"0\n5\n");
    let lm = |x: &str, y: &str| base(&s, &["--landmarks1", &s.p(x), "--landmarks2", &s.p(y), "--lm-n", "4"]);
    fails(SOLVE, &lm("l1.txt", "l2.txt"), &out, &["l1.txt", "landmark 1 = 99 out of range"]);
    fails(SOLVE, &lm("l2.txt", "l3.txt"), &out, &["l3.txt", "2 landmarks", "has 3"]);
    // An initial C of the wrong shape.
    s.dir.write("c0.npy", npy_mat(Mat::<f64>::zeros(3, 3).as_ref()));
    fails(SOLVE, &base(&s, &["--init-map", &s.p("c0.npy")]), &out, &["c0.npy", "3x3", "5x5"]);
    // Orientation term without meshes.
    let mut nm = spectrum(4, 3, 6, 0.0);
    nm.mesh = None;
    s.dir.write("s_nomesh.npz", nm.to_npz().unwrap());
    let mut a = base(&s, &["--w-orient", "1"]);
    a[0] = s.p("s_nomesh.npz");
    fails(SOLVE, &a, &out, &["s_nomesh.npz", "--w-orient needs both meshes"]);
    // A mesh override with the wrong vertex count.
    s.dir.write("m.off", TRIANGLE_OFF);
    fails(SOLVE, &base(&s, &["--mesh1", &s.p("m.off")]), &out, &["m.off", "3 vertices"]);
    // Not a spectrum at all.
    s.dir.write("junk.npz", b"hello");
    let mut a = base(&s, &[]);
    a[1] = s.p("junk.npz");
    fails(SOLVE, &a, &out, &["junk.npz"]);
}

#[test]
fn descriptors_bad_inputs() {
    let s = Setup::new("descr");
    let out = s.p("D.npy");
    let args = |extra: &[&str]| {
        let mut v = vec![s.p("s1.npz"), "-o".into(), out.clone(), "-n".into(), "5".into()];
        v.extend(extra.iter().map(|x| x.to_string()));
        v
    };
    fails(DESCR, &args(&["--k", "7"]), &out, &["s1.npz", "--k 7", "only 6"]);
    s.dir.write("lm.txt", b"1 12\n");
    fails(DESCR, &args(&["--landmarks", &s.p("lm.txt")]), &out, &["lm.txt", "landmark 1 = 12 out of range"]);
    s.dir.write("seg.txt", b"0 1 0 1\n");
    fails(DESCR, &args(&["--segments", &s.p("seg.txt")]), &out, &["seg.txt", "4 labels", "12 vertices"]);
    let mut sp = spectrum(4, 3, 6, 0.0);
    sp.mass[0] = f64::NAN;
    s.dir.write("s_nan.npz", sp.to_npz().unwrap());
    let mut a = args(&[]);
    a[0] = s.p("s_nan.npz");
    fails(DESCR, &a, &out, &["s_nan.npz", "non-finite"]);
    let _ = npy_f64;
}
