//! End-to-end tests of fm-shapediff (course 5.1; pyFM's area_SD, conformal_SD, compute_SD):
//! - scaling: shape 2 = shape 1 scaled by s (spectrum built analytically: evals / s^2, evecs / s,
//!   mass s^2) with the identity map: D_A = s^2 I and D_C = I but the constant mode's row, to 1e-8, for
//!   both types and for C12 = s I given directly;
//! - LPS FAUST `faust_all_scale_random` (same faces, scale from the areas) within 2 %, and
//!   `faust_all_rot_random` (both identities) within 1 %;
//! - the collection mode (shapes, PCA, distances);
//! - bad input: one-line errors naming the file, non-zero exit, no panic.

mod common;

use faer::Mat;
use fmcore::io::npy::NpzIn;
use fmcore::Spectrum;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_fm-shapediff");
const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fm-shapediff-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(bin: &str, args: &[&str]) -> (i32, String) {
    let o = Command::new(bin).args(args).output().unwrap();
    (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stderr).into_owned())
}

fn ok(args: &[&str]) {
    let (code, err) = run(BIN, args);
    assert_eq!(code, 0, "fm-shapediff {args:?} failed: {err}");
}

fn fails_with(args: &[&str], needle: &str) {
    let (code, err) = run(BIN, args);
    assert_ne!(code, 0, "expected failure for {args:?}");
    assert!(err.contains(needle), "stderr of {args:?} lacks {needle:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "error must be one line: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

fn eigs(mesh: &Path, k: usize, out: &Path) {
    let (code, err) = run(EIGS, &[mesh.to_str().unwrap(), "-k", &k.to_string(), "-o", out.to_str().unwrap(), "-q", "--threads", "1"]);
    assert_eq!(code, 0, "fm-eigs {mesh:?}: {err}");
}

fn read_spec(p: &Path) -> Spectrum {
    Spectrum::from_npz(std::fs::read(p).unwrap()).unwrap()
}

fn read_sd(p: &Path) -> (Mat<f64>, Mat<f64>) {
    let mut z = NpzIn::from_bytes(std::fs::read(p).unwrap()).unwrap();
    (z.mat("area").unwrap().unwrap(), z.mat("conformal").unwrap().unwrap())
}

fn identity_txt(dir: &Path, n: usize) -> PathBuf {
    let p = dir.join("id.txt");
    std::fs::write(&p, (0..n).map(|i| format!("{i}\n")).collect::<String>()).unwrap();
    p
}

fn npy(dir: &Path, name: &str, m: &Mat<f64>) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, fmcore::io::npy::npy_mat(m.as_ref())).unwrap();
    p
}

/// max |D - c I| over the entries, skipping row 0 (the constant mode) when asked: there D_C is
/// pyFM's `pinv(diag(evals1))` row, 1/lambda_0 times round-off unless numpy's cutoff
/// (1e-15 max |lambda|) zeroes it, so it is not 0 nor 1 in general.
fn dev(d: &Mat<f64>, c: f64, skip_row0: bool) -> f64 {
    let mut m = 0.0f64;
    for i in 0..d.nrows() {
        for j in 0..d.ncols() {
            if !(skip_row0 && i == 0) {
                m = m.max((d[(i, j)] - if i == j { c } else { 0.0 }).abs());
            }
        }
    }
    m
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The bundled FAUST_r shape and its spectrum (k = 30).
fn bundled(dir: &Path) -> PathBuf {
    let s1 = dir.join("s1.npz");
    eigs(&root().join("data/faust_r/tr_reg_000.off"), 30, &s1);
    s1
}

#[test]
fn analytic_scaling_gives_s2_identity_and_identity() {
    let dir = tmpdir("scale");
    let s1p = bundled(&dir);
    let s1 = read_spec(&s1p);
    let id = identity_txt(&dir, s1.n());
    for sc in [2.0f64, 0.37] {
        let s2 = Spectrum {
            evals: s1.evals.iter().map(|l| l / (sc * sc)).collect(),
            evecs: Mat::from_fn(s1.n(), s1.k(), |i, j| s1.evecs[(i, j)] / sc),
            mass: s1.mass.iter().map(|m| m * sc * sc).collect(),
            mesh: s1.mesh.as_ref().map(|m| m.scaled(sc)),
        };
        let s2p = dir.join("s2.npz");
        std::fs::write(&s2p, s2.to_npz().unwrap()).unwrap();
        let out = dir.join("sd.npz");
        for args in [
            vec!["--p2p", s(&id), "-k", "10"],
            vec!["--p2p", s(&id), "-k", "10", "--type", "semican"],
            vec!["--p2p", s(&id), "-k", "10", "--k2", "30"],
        ] {
            let mut all = vec![s(&s1p), s(&s2p)];
            all.extend(&args);
            all.extend(["-o", s(&out), "-q"]);
            ok(&all);
            let (a, c) = read_sd(&out);
            assert_eq!((a.nrows(), a.ncols()), (10, 10));
            assert!(dev(&a, sc * sc, false) < 1e-8 * sc * sc, "s {sc} {args:?}: D_A off by {}", dev(&a, sc * sc, false));
            assert!(dev(&c, 1.0, true) < 1e-8, "s {sc} {args:?}: D_C off by {}", dev(&c, 1.0, true));
        }
        // C12 = s I given directly.
        let c12 = npy(&dir, "c.npy", &Mat::from_fn(12, 12, |i, j| if i == j { sc } else { 0.0 }));
        ok(&[s(&s1p), s(&s2p), s(&c12), "-o", s(&out)]);
        let (a, c) = read_sd(&out);
        assert!(dev(&a, sc * sc, false) < 1e-12 * sc * sc && dev(&c, 1.0, true) < 1e-12);
    }
}

fn shared() -> Option<PathBuf> {
    let d = common::shared_data("");
    if d.join("lps_faust_multires").exists() && d.join("faust_6890").exists() {
        Some(d)
    } else {
        eprintln!("NOTE: ../shared/data missing: LPS scale / rotation tests not run");
        None
    }
}

#[test]
fn lps_scaled_and_rotated_faust() {
    let Some(data) = shared() else { return };
    let dir = tmpdir("lps");
    let out = dir.join("sd.npz");
    for name in ["tr_reg_000", "tr_reg_001", "tr_reg_010"] {
        let s1p = dir.join(format!("{name}.npz"));
        eigs(&data.join(format!("faust_6890/{name}.off")), 30, &s1p);
        let s1 = read_spec(&s1p);
        let id = identity_txt(&dir, s1.n());
        for (variant, tol) in [("faust_all_scale_random", 0.02), ("faust_all_rot_random", 0.01)] {
            let s2p = dir.join(format!("{variant}_{name}.npz"));
            eigs(&data.join(format!("lps_faust_multires/{variant}/{name}.off")), 30, &s2p);
            let s2 = read_spec(&s2p);
            let s2_known = s2.mass.iter().sum::<f64>() / s1.mass.iter().sum::<f64>();
            for ty in ["spectral", "semican"] {
                ok(&[s(&s1p), s(&s2p), "--p2p", s(&id), "-k", "10", "--type", ty, "-o", s(&out), "-q"]);
                let (a, c) = read_sd(&out);
                let (ea, ec) = (dev(&a, s2_known, false) / s2_known, dev(&c, 1.0, true));
                eprintln!("{variant} {name} {ty}: s^2 = {s2_known:.5}, max |D_A / s^2 - I| = {ea:.2e}, max |D_C - I| = {ec:.2e}");
                assert!(ea < tol && ec < tol, "{variant} {name} {ty}: {ea} {ec}");
                if variant.contains("rot") {
                    assert!((s2_known - 1.0).abs() < 1e-6);
                }
            }
        }
    }
}

#[test]
fn collection_mode() {
    let dir = tmpdir("coll");
    let s1p = bundled(&dir);
    let s1 = read_spec(&s1p);
    // Three "shapes": the base and two analytic scalings (C_0_j = s_j I).
    let mut list = String::from("# base\ns1.npz\n");
    let maps = dir.join("maps");
    std::fs::create_dir_all(&maps).unwrap();
    for (j, sc) in [(1, 2.0f64), (2, 3.0)] {
        let s2 = Spectrum {
            evals: s1.evals.iter().map(|l| l / (sc * sc)).collect(),
            evecs: Mat::from_fn(s1.n(), s1.k(), |i, k| s1.evecs[(i, k)] / sc),
            mass: s1.mass.iter().map(|m| m * sc * sc).collect(),
            mesh: None,
        };
        std::fs::write(dir.join(format!("s{}.npz", j + 1)), s2.to_npz().unwrap()).unwrap();
        list += &format!("s{}.npz\n", j + 1);
        npy(&maps, &format!("C_0_{j}.npy"), &Mat::from_fn(20, 20, |a, b| if a == b { sc } else { 0.0 }));
    }
    let lp = dir.join("shapes.txt");
    std::fs::write(&lp, list).unwrap();
    let (out, emb) = (dir.join("sds.npz"), dir.join("e.json"));
    let png = dir.join("e.png");
    ok(&["--collection", s(&lp), "--maps", s(&maps), "--base", "0", "-k", "8", "-o", s(&out), "--embed-out", s(&emb), "--plot", s(&png)]);
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    let mut z = NpzIn::from_bytes(std::fs::read(&out).unwrap()).unwrap();
    let area = z.f64("area").unwrap().unwrap();
    assert_eq!(area.shape, vec![3, 8, 8]);
    // D_A of shape 2 (s = 3) is 9 I: entry [2, 3, 3] in C order.
    assert!((area.data[2 * 64 + 3 * 8 + 3] - 9.0).abs() < 1e-12 && area.data[64 + 8 + 1] - 4.0 < 1e-12);
    let d = z.mat("dist_area").unwrap().unwrap();
    // ||(4 - 1) I_8||_F = 3 sqrt(8).
    assert!((d[(0, 1)] - 3.0 * 8f64.sqrt()).abs() < 1e-9 && d[(1, 1)] == 0.0);
    let p = z.mat("pca_area").unwrap().unwrap();
    assert_eq!((p.nrows(), p.ncols()), (3, 2));
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&emb).unwrap()).unwrap();
    assert_eq!(j["k"], 8);
    assert!(j["area"]["explained"][0].as_f64().unwrap() > 0.999);
    // A missing map names its file.
    std::fs::remove_file(maps.join("C_0_2.npy")).unwrap();
    fails_with(&["--collection", s(&lp), "--maps", s(&maps), "-o", s(&out)], "C_0_2.npy");
    fails_with(&["--collection", s(&lp), "--maps", s(&maps), "--base", "5", "-o", s(&out)], "--base 5");
}

#[test]
fn bad_inputs_fail_with_one_line() {
    let dir = tmpdir("bad");
    let s1p = bundled(&dir);
    let n = read_spec(&s1p).n();
    let out = dir.join("sd.npz");
    let o = s(&out);
    // Point map of the wrong length.
    let short = dir.join("short.txt");
    std::fs::write(&short, "0\n1\n2\n").unwrap();
    fails_with(&[s(&s1p), s(&s1p), "--p2p", s(&short), "-o", o], "short.txt");
    // Out of range entry.
    let far = dir.join("far.txt");
    std::fs::write(&far, (0..n).map(|i| format!("{}\n", if i == 7 { n + 3 } else { i })).collect::<String>()).unwrap();
    fails_with(&[s(&s1p), s(&s1p), "--p2p", s(&far), "-o", o], "far.txt");
    // C12 wider / taller than the spectra store.
    let wide = npy(&dir, "wide.npy", &Mat::zeros(10, 40));
    fails_with(&[s(&s1p), s(&s1p), s(&wide), "-o", o], "s1.npz");
    let tall = npy(&dir, "tall.npy", &Mat::zeros(40, 10));
    fails_with(&[s(&s1p), s(&s1p), s(&tall), "-o", o], "s1.npz");
    // -k beyond the map's columns; beyond the spectrum.
    let c = npy(&dir, "c.npy", &Mat::zeros(10, 10));
    fails_with(&[s(&s1p), s(&s1p), s(&c), "-k", "12", "-o", o], "c.npy");
    let id = identity_txt(&dir, n);
    fails_with(&[s(&s1p), s(&s1p), "--p2p", s(&id), "-k", "31", "-o", o], "s1.npz");
    // semican from C12; unknown type; no map.
    fails_with(&[s(&s1p), s(&s1p), s(&c), "--type", "semican", "-o", o], "semican");
    // (clap's usage error: exit 2, its own multi-line message.)
    let (code, err) = run(BIN, &[s(&s1p), s(&s1p), "--p2p", s(&id), "--type", "both", "-o", o]);
    assert!(code == 2 && err.contains("both") && !err.contains("panicked"), "{err}");
    fails_with(&[s(&s1p), s(&s1p), "-o", o], "C12");
    // A missing / broken spectrum.
    fails_with(&[s(&dir.join("nope.npz")), s(&s1p), s(&c), "-o", o], "nope.npz");
    let junk = dir.join("junk.npz");
    std::fs::write(&junk, b"not a zip").unwrap();
    fails_with(&[s(&junk), s(&s1p), s(&c), "-o", o], "junk.npz");
    // semican needs shape 2's mesh.
    let mut sp = read_spec(&s1p);
    sp.mesh = None;
    let nomesh = dir.join("nomesh.npz");
    std::fs::write(&nomesh, sp.to_npz().unwrap()).unwrap();
    fails_with(&[s(&s1p), s(&nomesh), "--p2p", s(&id), "--type", "semican", "-o", o], "nomesh.npz");
    assert!(!out.exists());
}
