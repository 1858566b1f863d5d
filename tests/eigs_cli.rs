//! End-to-end tests of fm-eigs: spectra of primitives through the binary, pipes, bad inputs.

use std::io::Write;
use std::process::{Command, Stdio};

const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("fm_eigs_cli_{name}_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write_off(path: &std::path::Path, mesh: &fmcore::Mesh) {
    let mut s = format!("OFF\n{} {} 0\n", mesh.n_vertices(), mesh.n_faces());
    for p in &mesh.vertices {
        s.push_str(&format!("{:?} {:?} {:?}\n", p[0], p[1], p[2]));
    }
    for f in &mesh.faces {
        s.push_str(&format!("3 {} {} {}\n", f[0], f[1], f[2]));
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn sphere_spectrum_through_a_pipe() {
    let d = tmpdir("pipe");
    let mesh = fmcore::primitives::icosphere(3); // 642 vertices
    let off = d.join("s.off");
    write_off(&off, &mesh);
    let mut child = Command::new(EIGS)
        .args(["-", "-k", "16", "-q"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(&std::fs::read(&off).unwrap()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let spec = fmcore::formats::Spectrum::from_npz(out.stdout).unwrap();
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
    let st = Command::new(EIGS).args([off.to_str().unwrap(), "-k", "16", "-o", o.to_str().unwrap()]).status().unwrap();
    assert!(st.success());
    let s2 = fmcore::formats::Spectrum::from_npz(std::fs::read(&o).unwrap()).unwrap();
    assert_eq!(s2.evals, spec.evals);
    // --check measures the result and reports it on stderr (same output file contents).
    let out = Command::new(EIGS).args([off.to_str().unwrap(), "-k", "16", "--check", "-o", o.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let num = |after: &str| -> f64 { err.split(after).nth(1).unwrap().split([',', '\n']).next().unwrap().trim().parse().unwrap() };
    let (res, orth) = (num("max relative residual "), num("max |Phi^T M Phi - I| "));
    assert!(res > 0.0 && res < 1e-8 && orth < 1e-10, "{err}");
    let _ = std::fs::remove_dir_all(&d);
}

fn fails_with(args: &[&str], code: i32, msg: &str) {
    let out = Command::new(EIGS).args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{err}");
    assert!(err.contains(msg), "expected '{msg}' in: {err}");
    assert_eq!(err.trim().lines().count(), 1, "one-line error: {err}");
}

#[test]
fn bad_inputs() {
    let d = tmpdir("bad");
    let off = d.join("s.off");
    write_off(&off, &fmcore::primitives::icosphere(1)); // 42 vertices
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
    std::fs::write(&bad, "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n").unwrap();
    fails_with(&[bad.to_str().unwrap(), "-k", "1", "-o", os], 1, "bad.off");
    // A Laplacian .npz input refuses --mass.
    let lap = d.join("L.npz");
    let st = Command::new(env!("CARGO_BIN_EXE_fm-laplace")).args([offs, "-o", lap.to_str().unwrap()]).status().unwrap();
    assert!(st.success());
    fails_with(&[lap.to_str().unwrap(), "-k", "3", "--mass", "full", "-o", os], 2, "--mass applies to mesh inputs only");
    // A spectrum is not a Laplacian.
    let spec = d.join("s.npz");
    assert!(Command::new(EIGS).args([offs, "-k", "3", "-o", spec.to_str().unwrap()]).status().unwrap().success());
    fails_with(&[spec.to_str().unwrap(), "-k", "3", "-o", os], 1, "not an fm-laplace archive");
    assert!(!o.exists());
    let _ = std::fs::remove_dir_all(&d);
}
