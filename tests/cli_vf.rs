//! fm-vf end to end on the unit icosphere (analytic truth: rotations about e_z), and on bad input.

use faer::Mat;
use fmcore::io::npy::{npy_f64, npy_mat, read_npy_mat};
use fmcore::operators::vector_field as vf;
use fmcore::Geometry;
use std::path::{Path, PathBuf};
use std::process::Command;

const VF: &str = env!("CARGO_BIN_EXE_fm-vf");
const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fm_vf_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The icosphere of `sub` subdivisions as OFF and its fm-eigs spectrum (k = 16).
fn sphere(dir: &Path, sub: usize) -> (fmcore::Mesh, PathBuf) {
    let mesh = fmcore::shape::primitives::icosphere(sub);
    let off = dir.join("sphere.off");
    std::fs::write(&off, fmcore::io::mesh::write_off(&mesh)).unwrap();
    let spec = dir.join("sphere.npz");
    let st = Command::new(EIGS).args([s(&off), "-k", "16", "-q", "-o", s(&spec)]).status().unwrap();
    assert!(st.success());
    (mesh, spec)
}

fn run_ok(args: &[&str]) {
    let out = Command::new(VF).args(args).output().unwrap();
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
}

fn load(p: &Path) -> Mat<f64> {
    read_npy_mat(&std::fs::read(p).unwrap(), "test").unwrap()
}

fn rel(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    (a - b).norm_l2() / b.norm_l2()
}

#[test]
fn rotation_flow_and_transport_on_the_sphere() {
    let dir = tmpdir("rot");
    let (mesh, spec) = sphere(&dir, 5);
    let (dv, c, ft) = (dir.join("dv.npy"), dir.join("c.npy"), dir.join("ft.npy"));
    // f = x + y z / 2 (degree <= 2: in the span of the first 9 eigenfunctions).
    let f: Vec<f64> = mesh.vertices.iter().map(|p| p[0] + 0.5 * p[1] * p[2]).collect();
    let fpath = dir.join("f.npy");
    std::fs::write(&fpath, npy_f64(&[f.len()], &f)).unwrap();
    let two_pi = format!("{}", 2.0 * std::f64::consts::PI);
    run_ok(&[
        s(&spec), "--rotate-axis", "0,0,1", "-k", "16", "-o", s(&dv), "--flow", &two_pi, "--fmap-out", s(&c),
        "--transport", s(&fpath), "--times", "0.5,-1,2", "--transport-out", s(&ft),
    ]);
    let d = load(&dv);
    assert_eq!(d.shape(), (16, 16));
    let anti = (&d + d.transpose()).norm_l2() / d.norm_l2();
    assert!(anti < 1e-2, "antisymmetry {anti}");
    let cm = load(&c);
    let e = (&cm - Mat::<f64>::identity(16, 16)).norm_max();
    assert!(e < 0.05, "|exp(2 pi D) - I| = {e}");
    // Transported: f_t = f o R_{-t}.
    let ftm = load(&ft);
    assert_eq!(ftm.shape(), (mesh.n_vertices(), 3));
    for (ti, t) in [0.5f64, -1.0, 2.0].into_iter().enumerate() {
        let (co, si) = (t.cos(), t.sin());
        let truth = Mat::from_fn(mesh.n_vertices(), 1, |i, _| {
            let p = mesh.vertices[i];
            let q = [co * p[0] + si * p[1], -si * p[0] + co * p[1], p[2]];
            q[0] + 0.5 * q[1] * q[2]
        });
        let got = ftm.as_ref().subcols(ti, 1).to_owned();
        let r = rel(&got, &truth);
        assert!(r < 0.02, "t = {t}: {r}");
    }
    // The same field given as a face field, and as minus the rotated gradient of z
    // (n x grad z = x x e_z = -(e_z x x) on the unit sphere).
    let geo = Geometry::new(&mesh);
    let v = vf::rotation_field(&geo, [0.0, 0.0, 1.0]).unwrap();
    let vm = Mat::from_fn(v.len(), 3, |t, c| v[t][c]);
    let (vpath, d2) = (dir.join("v.npy"), dir.join("d2.npy"));
    std::fs::write(&vpath, npy_mat(vm.as_ref())).unwrap();
    run_ok(&[s(&spec), "--field", s(&vpath), "-o", s(&d2)]);
    assert!(rel(&load(&d2), &d) < 1e-12);
    let z: Vec<f64> = mesh.vertices.iter().map(|p| p[2]).collect();
    let zpath = dir.join("z.npy");
    std::fs::write(&zpath, npy_f64(&[z.len()], &z)).unwrap();
    run_ok(&[s(&spec), "--rot-grad", s(&zpath), "-o", s(&d2)]);
    let r = rel(&(faer::Scale(-1.0) * load(&d2)), &d);
    assert!(r < 0.02, "rot-grad z vs -rotation: {r}");
    // grad z is a gradient field: its D is far from antisymmetric (not divergence-free).
    run_ok(&[s(&spec), "--grad", s(&zpath), "-o", s(&d2)]);
    let g = load(&d2);
    assert!((&g + g.transpose()).norm_l2() > 0.5 * g.norm_l2());
    let _ = std::fs::remove_dir_all(&dir);
}

fn fails_with(args: &[&str], msg: &str, out: &Path) {
    fails(args, msg, out, true)
}

/// `one_line`: our own errors are one line; clap's usage errors carry a usage block.
fn fails(args: &[&str], msg: &str, out: &Path, one_line: bool) {
    let o = Command::new(VF).args(args).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert!(err.contains(msg), "{args:?}: '{err}' lacks '{msg}'");
    if one_line {
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists(), "{args:?} left {}", out.display());
}

#[test]
fn bad_input() {
    let dir = tmpdir("bad");
    let (mesh, spec) = sphere(&dir, 2);
    let out = dir.join("dv.npy");
    let m = mesh.n_faces();
    // A face field of the wrong length.
    let short = dir.join("short.npy");
    std::fs::write(&short, npy_mat(Mat::<f64>::zeros(m - 1, 3).as_ref())).unwrap();
    fails_with(&[s(&spec), "--field", s(&short), "-o", s(&out)], "short.npy", &out);
    fails_with(&[s(&spec), "--field", s(&short), "-o", s(&out)], &format!("{m} faces"), &out);
    // Non-finite values.
    let mut v = Mat::<f64>::zeros(m, 3);
    v[(5, 1)] = f64::NAN;
    let nan = dir.join("nan.npy");
    std::fs::write(&nan, npy_mat(v.as_ref())).unwrap();
    fails_with(&[s(&spec), "--field", s(&nan), "-o", s(&out)], "nan.npy", &out);
    // A zero axis, a malformed axis.
    fails_with(&[s(&spec), "--rotate-axis", "0,0,0", "-o", s(&out)], "zero length", &out);
    fails_with(&[s(&spec), "--rotate-axis", "0,1", "-o", s(&out)], "--rotate-axis", &out);
    fails_with(&[s(&spec), "--rotate-axis", "0,nan,1", "-o", s(&out)], "--rotate-axis", &out);
    // A function of the wrong length; a missing file; no field; too large a k.
    let f = dir.join("f.npy");
    std::fs::write(&f, npy_f64(&[3], &[1.0, 2.0, 3.0])).unwrap();
    fails_with(&[s(&spec), "--grad", s(&f), "-o", s(&out)], "f.npy", &out);
    fails_with(&[s(&spec), "--rot-grad", s(&dir.join("missing.npy")), "-o", s(&out)], "missing.npy", &out);
    fails_with(&[s(&spec), "-o", s(&out)], "--rotate-axis", &out);
    fails_with(&[s(&spec), "--rotate-axis", "0,0,1", "-k", "40", "-o", s(&out)], "sphere.npz", &out);
    // A spectrum without its mesh.
    let mut sp = fmcore::Spectrum::from_npz(std::fs::read(&spec).unwrap()).unwrap();
    sp.mesh = None;
    let bare = dir.join("bare.npz");
    std::fs::write(&bare, sp.to_npz().unwrap()).unwrap();
    fails_with(&[s(&bare), "--rotate-axis", "0,0,1", "-o", s(&out)], "bare.npz", &out);
    // A transport without --times, --flow without --fmap-out: usage errors.
    fails(&[s(&spec), "--rotate-axis", "0,0,1", "--flow", "1", "-o", s(&out)], "fmap-out", &out, false);
    // Nothing written when the later output fails: transport of a wrong-length function.
    let c = dir.join("c.npy");
    let ft = dir.join("ft.npy");
    fails_with(
        &[s(&spec), "--rotate-axis", "0,0,1", "-o", s(&out), "--flow", "1", "--fmap-out", s(&c), "--transport", s(&f), "--times", "1", "--transport-out", s(&ft)],
        "f.npy",
        &c,
    );
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

const DESIGN: &str = env!("CARGO_BIN_EXE_fm-vf-design");

/// The `name` entry of an .npz as (shape, values).
fn npz_entry(p: &Path, name: &str) -> (Vec<usize>, Vec<f64>) {
    let mut z = fmcore::io::npy::NpzIn::from_bytes(std::fs::read(p).unwrap()).unwrap();
    let a = z.req_f64(name).unwrap();
    (a.shape.clone(), a.data.clone())
}

#[test]
fn killing_fields_on_the_sphere() {
    let dir = tmpdir("killing");
    let mesh = fmcore::shape::primitives::icosphere(4);
    let off = dir.join("sphere.off");
    std::fs::write(&off, fmcore::io::mesh::write_off(&mesh)).unwrap();
    let spec = dir.join("sphere.npz");
    assert!(Command::new(EIGS).args([s(&off), "-k", "30", "-q", "-o", s(&spec)]).status().unwrap().success());
    let out = dir.join("k.npz");
    let o = Command::new(DESIGN).args([s(&spec), "-k", "16", "--basis", "30", "--killing", "4", "-o", s(&out)]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (sh, e) = npz_entry(&out, "energies");
    assert_eq!(sh, vec![4]);
    assert!(e[2] < 1e-3 * e[3], "{e:?}");
    let (sh, _) = npz_entry(&out, "fields");
    assert_eq!(sh, vec![4, mesh.n_faces(), 3]);
    let (sh, _) = npz_entry(&out, "coeffs");
    assert_eq!(sh, vec![4, 30]);
    // Bad input: too large a basis for the stored spectrum; no mode; a symmetry map of the wrong size.
    let o = Command::new(DESIGN).args([s(&spec), "--basis", "80", "--killing", "3", "-o", s(&out)]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("sphere.npz"));
    let o = Command::new(DESIGN).args([s(&spec), "-o", s(&out)]).output().unwrap();
    assert!(!o.status.success());
    let c = dir.join("c.npy");
    std::fs::write(&c, npy_mat(Mat::<f64>::identity(5, 5).as_ref())).unwrap();
    let o = Command::new(DESIGN).args([s(&spec), "-k", "16", "--basis", "30", "--sym", s(&c), "-o", s(&out)]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("c.npy") && err.trim_end().lines().count() == 1, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
