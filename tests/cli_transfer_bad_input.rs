//! fm-transfer on bad input: one-line error naming the file and the problem, exit 1 (2 for
//! usage), and no output file left behind.

use faer::Mat;
use fmcore::io::npy::{npy_f64, npy_i64};
use fmcore::Spectrum;
use fmcore::Mesh;
use std::path::Path;

mod common;

use common::{run_in, stderr, tmpdir, TempDir, TRIANGLE_OFF};

const BIN: &str = env!("CARGO_BIN_EXE_fm-transfer");

/// A 4-vertex square (two triangles) with a 3-vector "spectrum" (values need not be a real
/// eigenbasis for input validation).
fn spectrum(with_mesh: bool, nan: bool) -> Vec<u8> {
    let mut evecs = Mat::from_fn(4, 3, |i, j| ((i + 1) * (j + 2)) as f64 * 0.1);
    if nan {
        evecs[(2, 1)] = f64::NAN;
    }
    let mesh = Mesh::new(
        vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
        vec![[0, 1, 2], [0, 2, 3]],
    );
    Spectrum { evals: vec![0.0, 1.0, 2.0], evecs, mass: vec![0.25; 4], mesh: with_mesh.then_some(mesh) }
        .to_npz()
        .unwrap()
}

struct Case {
    d: TempDir,
}

impl Case {
    fn new(name: &str) -> Case {
        let d = tmpdir(name);
        std::fs::write(d.join("s1.npz"), spectrum(true, false)).unwrap();
        std::fs::write(d.join("s2.npz"), spectrum(true, false)).unwrap();
        std::fs::write(d.join("bare.npz"), spectrum(false, false)).unwrap();
        std::fs::write(d.join("nan.npz"), spectrum(true, true)).unwrap();
        std::fs::write(d.join("C.npy"), npy_f64(&[3, 3], &[1., 0., 0., 0., 1., 0., 0., 0., 1.])).unwrap();
        std::fs::write(d.join("F1.npy"), npy_f64(&[4, 2], &[1., 2., 3., 4., 5., 6., 7., 8.])).unwrap();
        std::fs::write(d.join("p.npy"), npy_i64(&[4], &[0, 1, 2, 3])).unwrap();
        std::fs::write(d.join("L1.txt"), "0\n1\n1\n2\n").unwrap();
        Case { d }
    }
    fn p(&self, f: &str) -> String {
        self.d.p(f)
    }
    fn write(&self, f: &str, bytes: &[u8]) {
        self.d.write(f, bytes);
    }
    /// Run with arguments (file names are resolved in the case folder when they exist or are
    /// outputs); expect failure with `code`, a one-line message containing `want`, and none of
    /// `outputs` created.
    fn fails(&self, args: &[&str], code: i32, want: &str, outputs: &[&str]) {
        let out = run_in(&self.d, BIN, args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(code), "args {args:?}: stderr {err}");
        common::assert_one_line_error(&err, "fm-transfer");
        assert!(err.contains(want), "args {args:?}: expected '{want}' in: {err}");
        assert!(out.stdout.is_empty());
        common::assert_nothing_left(&self.d, outputs);
    }
    fn ok(&self, args: &[&str]) {
        let out = run_in(&self.d, BIN, args);
        assert!(out.status.success(), "{args:?}: {}", stderr(&out));
    }
}

#[test]
fn good_inputs_work() {
    // The fixtures themselves are valid: every failure below is caused by the one change made.
    let c = Case::new("good");
    c.ok(&["s1.npz", "s2.npz", "--fmap", "C.npy", "F1.npy", "-o", "F2.npy"]);
    c.ok(&["s1.npz", "s2.npz", "--p2p", "p.npy", "--labels", "L1.txt", "-o", "L2.npy", "--colors-out", "o.ply"]);
    assert!(Path::new(&c.p("F2.npy")).exists() && Path::new(&c.p("o.ply")).exists());
}

#[test]
fn shape_and_length_mismatches() {
    let c = Case::new("shapes");
    c.write("F3.npy", &npy_f64(&[3, 1], &[1., 2., 3.]));
    c.fails(&["s1.npz", "s2.npz", "--fmap", "C.npy", "F3.npy", "-o", "o.npy"], 1, "F3.npy: 3 rows but the source shape s1.npz has 4 vertices", &["o.npy"]);
    c.write("C5.npy", &npy_f64(&[2, 5], &[0.; 10]));
    c.fails(&["s1.npz", "s2.npz", "--fmap", "C5.npy", "F1.npy", "-o", "o.npy"], 1, "C5.npy: the functional map is 2x5 (k2 x k1) but the source spectrum has only 3 eigenvectors", &["o.npy"]);
    c.write("C52.npy", &npy_f64(&[5, 2], &[0.; 10]));
    c.fails(&["s1.npz", "s2.npz", "--fmap", "C52.npy", "F1.npy", "-o", "o.npy"], 1, "target spectrum has only 3 eigenvectors", &["o.npy"]);
    c.write("p3.npy", &npy_i64(&[3], &[0, 1, 2]));
    c.fails(&["s1.npz", "s2.npz", "--p2p", "p3.npy", "F1.npy", "-o", "o.npy"], 1, "p3.npy: point map has 3 entries but shape 2 has 4 vertices", &["o.npy"]);
    c.write("p9.npy", &npy_i64(&[4], &[0, 9, 2, 3]));
    c.fails(&["s1.npz", "s2.npz", "--p2p", "p9.npy", "F1.npy", "-o", "o.npy"], 1, "p9.npy: point map entry 1 is 9, out of range for shape 1 with 4 vertices", &["o.npy"]);
    // -1 is "unmatched" (fm-partial --clutter); other negatives are errors.
    c.write("pneg.txt", b"0\n-2\n2\n3\n");
    c.fails(&["s1.npz", "s2.npz", "--p2p", "pneg.txt", "F1.npy", "-o", "o.npy"], 1, "pneg.txt: point map entry 1 is -2", &["o.npy"]);
    c.write("L5.txt", b"0\n1\n1\n2\n2\n");
    c.fails(&["s1.npz", "s2.npz", "--fmap", "C.npy", "--labels", "L5.txt", "-o", "o.npy"], 1, "L5.txt: 5 labels but the source shape s1.npz has 4 vertices", &["o.npy"]);
    c.write("L2d.npy", &npy_i64(&[2, 2], &[0, 1, 1, 2]));
    c.fails(&["s1.npz", "s2.npz", "--fmap", "C.npy", "--labels", "L2d.npy", "-o", "o.npy"], 1, "L2d.npy: array: expected a 1-D array, got shape [2, 2]", &["o.npy"]);
    // Composition.
    c.write("C34.npy", &npy_f64(&[3, 4], &[0.; 12]));
    c.fails(&["--compose", "C.npy", "C34.npy", "-o", "o.npy"], 1, "the second must have 3 columns, but it is 3x4", &["o.npy"]);
    c.fails(&["--compose-p2p", "p.npy", "p9.npy", "-o", "o.npy"], 1, "p9.npy: cannot compose: the second map sends vertex 1 to 9, but the first map has only 4 entries", &["o.npy"]);
    // The colour mesh does not match the spectrum.
    c.write("tri.off", TRIANGLE_OFF.as_bytes());
    c.fails(&["s1.npz", "s2.npz", "--fmap", "C.npy", "--colors-out", "o.ply", "--mesh2", "tri.off"], 1, "tri.off: the mesh has 3 vertices but s2.npz has 4", &["o.ply"]);
}

#[test]
fn non_integer_labels_and_maps() {
    let c = Case::new("ints");
    c.write("Lf.npy", &npy_f64(&[4], &[0., 1.5, 1., 2.]));
    c.fails(&["s1.npz", "s2.npz", "--fmap", "C.npy", "--labels", "Lf.npy", "-o", "o.npy"], 1, "Lf.npy: expected integers, found the value 1.5", &["o.npy"]);
    c.write("Lf.txt", b"0\n1.5\n1\n2\n");
    c.fails(&["s1.npz", "s2.npz", "--fmap", "C.npy", "--labels", "Lf.txt", "-o", "o.txt"], 1, "Lf.txt: entry 2 ('1.5') is not an integer", &["o.txt"]);
    c.write("Lnan.npy", &npy_f64(&[4], &[0., f64::NAN, 1., 2.]));
    c.fails(&["s1.npz", "s2.npz", "--fmap", "C.npy", "--labels", "Lnan.npy", "-o", "o.npy"], 1, "Lnan.npy: expected integers, found the value NaN", &["o.npy"]);
    c.write("pf.npy", &npy_f64(&[4], &[0., 1., 2.5, 3.]));
    c.fails(&["s1.npz", "s2.npz", "--p2p", "pf.npy", "F1.npy", "-o", "o.npy"], 1, "pf.npy: expected integers, found the value 2.5", &["o.npy"]);
}

#[test]
fn nan_inputs() {
    let c = Case::new("nan");
    c.write("Fnan.npy", &npy_f64(&[4, 1], &[1., f64::NAN, 3., 4.]));
    c.fails(&["s1.npz", "s2.npz", "--fmap", "C.npy", "Fnan.npy", "-o", "o.npy"], 1, "Fnan.npy: array contains a non-finite value (NaN) at flat index 1", &["o.npy"]);
    c.write("Cinf.npy", &npy_f64(&[3, 3], &[1., 0., 0., 0., f64::INFINITY, 0., 0., 0., 1.]));
    c.fails(&["s1.npz", "s2.npz", "--fmap", "Cinf.npy", "F1.npy", "-o", "o.npy"], 1, "Cinf.npy: array contains a non-finite value (inf)", &["o.npy"]);
    c.fails(&["--invert", "Cinf.npy", "-o", "o.npy"], 1, "Cinf.npy: array contains a non-finite value", &["o.npy"]);
    c.fails(&["nan.npz", "s2.npz", "--fmap", "C.npy", "F1.npy", "-o", "o.npy"], 1, "nan.npz: evecs contains a non-finite value (NaN)", &["o.npy"]);
    // An archive without 'mass' is no spectrum, in both modes.
    let mut z = fmcore::io::npy::NpzOut::new();
    z.add("evals", npy_f64(&[1], &[0.0]));
    z.add("evecs", npy_f64(&[4, 1], &[0.5; 4]));
    c.write("nomass.npz", &z.to_bytes().unwrap());
    c.fails(&["nomass.npz", "s2.npz", "--fmap", "C.npy", "F1.npy", "-o", "o.npy"], 1, "nomass.npz: missing array 'mass'", &["o.npy"]);
    c.fails(&["nomass.npz", "s2.npz", "--p2p", "p.npy", "F1.npy", "-o", "o.npy"], 1, "nomass.npz: not an fm-eigs spectrum (no 'mass' array)", &["o.npy"]);
    c.write("garbage.off", b"OFF\n3 1 0\n0 0\n");
    c.fails(&["garbage.off", "s2.npz", "--p2p", "p.npy", "F1.npy", "-o", "o.npy"], 1, "garbage.off: ", &["o.npy"]);
}

#[test]
fn no_partial_output() {
    let c = Case::new("partial");
    // The target spectrum has no mesh: --colors-out fails after the labels were computed; neither
    // the labels nor the soft values may be written.
    c.fails(
        &["s1.npz", "bare.npz", "--fmap", "C.npy", "--labels", "L1.txt", "-o", "L2.npy", "--soft-out", "soft.npy", "--colors-out", "o.ply"],
        2,
        "bare.npz: stores no vertices/faces; give the mesh with --mesh2 MESH",
        &["L2.npy", "soft.npy", "o.ply"],
    );
    // A later output cannot be written: the earlier ones of this run are removed again.
    c.fails(
        &["s1.npz", "s2.npz", "--fmap", "C.npy", "--labels", "L1.txt", "-o", "L2.npy", "--soft-out", "missing_dir/soft.npy"],
        1,
        "missing_dir/soft.npy: cannot write",
        &["L2.npy"],
    );
    // Usage errors.
    c.fails(&["s1.npz", "s2.npz", "--fmap", "C.npy", "--p2p", "p.npy", "F1.npy", "-o", "o.npy"], 2, "either --fmap or --p2p", &["o.npy"]);
    c.fails(&["s1.npz", "s2.npz", "--fmap", "C.npy", "--soft-out", "s.npy", "F1.npy", "-o", "o.npy"], 2, "--soft-out needs --labels", &["o.npy", "s.npy"]);
    c.fails(&["--invert", "C.npy", "s1.npz", "-o", "o.npy"], 2, "take no shapes", &["o.npy"]);
}
