//! End-to-end tests of fm-eigs: spectra of primitives through the binary, pipes, bad inputs.

mod common;

use common::{run, run_ok, run_stdin, stderr, tmpdir, triangle_off_with_face_index, write_mesh_off};

const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");

#[test]
fn sphere_spectrum_through_a_pipe() {
    let d = tmpdir("pipe");
    let mesh = fmcore::shape::primitives::icosphere(3); // 642 vertices
    let off = d.join("s.off");
    write_mesh_off(&off, &mesh);
    let out = run_stdin(EIGS, ["-", "-k", "16", "-q"], Some(&std::fs::read(&off).unwrap()));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let spec = fmcore::Spectrum::from_npz(out.stdout).unwrap();
    assert_eq!(spec.k(), 16);
    assert_eq!(spec.n(), 642);
    assert!(spec.evals[0].abs() < 1e-9);
    // l = 1 (3 values near 2), l = 2 (5 near 6), l = 3 (7 near 12).
    for (i, &ev) in spec.evals.iter().enumerate().skip(1) {
        let l = if i < 4 { 1.0 } else if i < 9 { 2.0 } else { 3.0 };
        assert!((ev - l * (l + 1.0)).abs() / (l * (l + 1.0)) < 0.03, "{i}: {ev}");
    }
    assert!(spec.mesh.is_some());
    // Same result written to a file.
    let o = d.join("s.npz");
    run_ok(EIGS, [off.to_str().unwrap(), "-k", "16", "-o", o.to_str().unwrap()]);
    let s2 = fmcore::Spectrum::from_npz(std::fs::read(&o).unwrap()).unwrap();
    assert_eq!(s2.evals, spec.evals);
    // --check measures the result and reports it on stderr (same output file contents).
    let out = run(EIGS, [off.to_str().unwrap(), "-k", "16", "--check", "-o", o.to_str().unwrap()]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let num = |after: &str| -> f64 { err.split(after).nth(1).unwrap().split([',', '\n']).next().unwrap().trim().parse().unwrap() };
    let (res, orth) = (num("max relative residual "), num("max |Phi^T M Phi - I| "));
    assert!(res > 0.0 && res < 1e-8 && orth < 1e-10, "{err}");
}

fn fails_with(args: &[&str], code: i32, msg: &str) {
    let out = run(EIGS, args);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(code), "{err}");
    assert!(err.contains(msg), "expected '{msg}' in: {err}");
    assert_eq!(err.trim().lines().count(), 1, "one-line error: {err}");
}

#[test]
fn bad_inputs() {
    let d = tmpdir("bad");
    let off = d.join("s.off");
    write_mesh_off(&off, &fmcore::shape::primitives::icosphere(1)); // 42 vertices
    let o = d.join("o.npz");
    let (offs, os) = (off.to_str().unwrap(), o.to_str().unwrap());
    fails_with(&[offs, "-k", "42", "-o", os], 1, "k = 42 must be smaller than the number of vertices (42)");
    assert!(!o.exists());
    fails_with(&[offs, "-k", "0", "-o", os], 2, "-k must be at least 1");
    fails_with(&[offs, "-k", "5", "--mass", "bogus", "-o", os], 2, "unknown mass kind 'bogus'");
    fails_with(&[offs, "-k", "5", "--tol", "2", "-o", os], 2, "--tol 2 must be in (0, 1)");
    let missing = d.join("missing.off");
    fails_with(&[missing.to_str().unwrap(), "-k", "5", "-o", os], 1, "missing.off: cannot read");
    let bad = d.join("bad.off");
    std::fs::write(&bad, triangle_off_with_face_index(7)).unwrap();
    fails_with(&[bad.to_str().unwrap(), "-k", "1", "-o", os], 1, "bad.off");
    // A Laplacian .npz input refuses --mass.
    let lap = d.join("L.npz");
    run_ok(env!("CARGO_BIN_EXE_fm-laplace"), [offs, "-o", lap.to_str().unwrap()]);
    fails_with(&[lap.to_str().unwrap(), "-k", "3", "--mass", "full", "-o", os], 2, "--mass applies to mesh inputs only");
    // A spectrum is not a Laplacian.
    let spec = d.join("s.npz");
    run_ok(EIGS, [offs, "-k", "3", "-o", spec.to_str().unwrap()]);
    fails_with(&[spec.to_str().unwrap(), "-k", "3", "-o", os], 1, "not an fm-laplace archive");
    assert!(!o.exists());
}
