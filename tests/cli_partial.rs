//! fm-partial against truth: FAUST tr_reg_001 cut by a plane (feet and shins removed) matched
//! into tr_reg_000 (same vertex order, so the ground truth is the kept indices): r/k within 0.1
//! of the area ratio, IoU of eta(v) > 1/2 with the true region >= 0.8, mean geodesic error below
//! fm-solve + fm-zoomout's from the same descriptors; and bad input.
//! The FAUST 6890 data lives outside the repository (`../shared/data/faust_6890`); without it
//! the truth test is skipped, saying so.

use fmcore::io::npy::{read_npy_f64, read_npy_i64};
use fmcore::Mesh;
use std::path::{Path, PathBuf};

mod common;

use common::{assert_nothing_left, assert_one_line_error, load_mesh, run_ok, run_code, tmpdir, write_ints, write_mesh_off};

const PARTIAL: &str = env!("CARGO_BIN_EXE_fm-partial");
const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");
const DESCR: &str = env!("CARGO_BIN_EXE_fm-descriptors");
const SOLVE: &str = env!("CARGO_BIN_EXE_fm-solve");
const ZOOM: &str = env!("CARGO_BIN_EXE_fm-zoomout");
const EVAL: &str = env!("CARGO_BIN_EXE_fm-eval");

fn faust_dir() -> PathBuf {
    common::shared_data("faust_6890")
}

/// Keep the vertices with y above `t`, the faces whose three vertices are kept; reindex.
/// Returns the part and, for each of its vertices, the original index.
fn cut_by_plane(m: &Mesh, t: f64) -> (Mesh, Vec<usize>) {
    let kept: Vec<usize> = (0..m.n_vertices()).filter(|&i| m.vertices[i][1] > t).collect();
    let mut new = vec![usize::MAX; m.n_vertices()];
    for (j, &i) in kept.iter().enumerate() {
        new[i] = j;
    }
    let faces = m.faces.iter().filter(|f| f.iter().all(|&v| new[v] != usize::MAX)).map(|f| f.map(|v| new[v])).collect();
    (Mesh::new(kept.iter().map(|&i| m.vertices[i]).collect(), faces), kept)
}

fn area(m: &Mesh) -> f64 {
    m.total_area()
}

fn mean_error(report: &[u8]) -> f64 {
    let v: serde_json::Value = serde_json::from_slice(report).unwrap();
    v["mean"].as_f64().unwrap()
}

#[test]
fn plane_cut_of_faust_against_truth() {
    let dir = faust_dir();
    if !dir.join("tr_reg_000.off").exists() || !dir.join("tr_reg_001.off").exists() {
        eprintln!("skipped: {} not found (FAUST 6890 registrations)", dir.display());
        return;
    }
    let d = tmpdir("faust-cut");
    let full = load_mesh(dir.join("tr_reg_000.off"));
    let (part, kept) = cut_by_plane(&load_mesh(dir.join("tr_reg_001.off")), -0.3);
    write_mesh_off(&d.join("part.off"), &part);
    write_ints(&d, "gt.txt", &kept.iter().map(|&i| i as i64).collect::<Vec<_>>());
    let full_off = dir.join("tr_reg_000.off").to_string_lossy().into_owned();
    run_ok(EIGS, [&full_off, "-k", "130", "-o", &d.p("full.npz"), "-q"]);
    run_ok(EIGS, [&d.p("part.off"), "-k", "130", "-o", &d.p("part.npz"), "-q"]);
    // WKS over the same band of eigenvalues on both shapes: the part's first 128 * area ratio
    // eigenpairs cover about the band of the full shape's first 128 (Weyl). 25 energies.
    let ratio = area(&part) / area(&full);
    let kd = ((128.0 * ratio).round() as usize).to_string();
    run_ok(DESCR, [&d.p("full.npz"), "--subsample-step", "4", "-o", &d.p("d1.npy"), "-q"]);
    run_ok(DESCR, [&d.p("part.npz"), "--k", &kd, "--subsample-step", "4", "-o", &d.p("d2.npy"), "-q"]);
    let t0 = std::time::Instant::now();
    run_ok(PARTIAL, [
        &d.p("full.npz"), &d.p("part.npz"), "--descr1", &d.p("d1.npy"), "--descr2", &d.p("d2.npy"),
        "-k", "90", "--outer", "2", "-o", &d.p("C12.npy"), "--p2p-out", &d.p("p21.npy"),
        "--v-out", &d.p("v.npy"), "--report", &d.p("r.json"), "-q",
    ]);
    let secs = t0.elapsed().as_secs_f64();
    let rep: serde_json::Value = serde_json::from_slice(&d.read("r.json")).unwrap();
    let slope = rep["slope"].as_f64().unwrap();
    // (1) r / k within 0.1 of the area ratio.
    assert!((slope - ratio).abs() < 0.1, "r/k = {slope}, area ratio {ratio}");
    // (2) IoU of eta(v) > 1/2 with the true region.
    let v = read_npy_f64(&d.read("v.npy")).unwrap().data;
    assert_eq!(v.len(), full.n_vertices());
    let mut truth = vec![false; v.len()];
    kept.iter().for_each(|&i| truth[i] = true);
    let inter = (0..v.len()).filter(|&i| v[i] > 0.5 && truth[i]).count();
    let union = (0..v.len()).filter(|&i| v[i] > 0.5 || truth[i]).count();
    let iou = inter as f64 / union as f64;
    let p21 = read_npy_i64(&d.read("p21.npy")).unwrap().data;
    assert_eq!(p21.len(), part.n_vertices());
    // (3) Mean geodesic error on the full shape, against fm-solve + fm-zoomout (to 90) from the
    // same descriptors (fm-solve at k = 30, its defaults).
    let ours = mean_error(&run_ok(EVAL, [&full_off, &d.p("p21.npy"), "--gt", &d.p("gt.txt"), "-q"]));
    run_ok(SOLVE, [
        &d.p("full.npz"), &d.p("part.npz"), "--descr1", &d.p("d1.npy"), "--descr2", &d.p("d2.npy"),
        "-k", "30", "-o", &d.p("C30.npy"), "-q",
    ]);
    run_ok(ZOOM, [&d.p("full.npz"), &d.p("part.npz"), &d.p("C30.npy"), "--k-final", "90", "-o", &d.p("Cz.npy"), "--p2p-out", &d.p("pz.npy"), "-q"]);
    let zoom = mean_error(&run_ok(EVAL, [&full_off, &d.p("pz.npy"), "--gt", &d.p("gt.txt"), "-q"]));
    eprintln!(
        "FAUST cut: area ratio {ratio:.3}, r = {}, r/k = {slope:.3}, area(v) {:.4} vs area(part) {:.4}, IoU {iou:.3}, \
         mean error x100: fm-partial {:.1}, fm-solve + fm-zoomout {:.1}; fm-partial {secs:.1} s",
        rep["r"],
        rep["area_v"].as_f64().unwrap(),
        rep["area_part"].as_f64().unwrap(),
        ours * 100.0,
        zoom * 100.0
    );
    assert!(iou >= 0.8, "IoU {iou}");
    assert!(ours < zoom, "fm-partial {ours} is not below fm-solve + fm-zoomout {zoom}");
}

#[test]
fn bad_input_is_one_line_and_writes_nothing() {
    let d = tmpdir("bad");
    // A grid (the "full" shape) and its left 60 % (the "part").
    let full = common::grid_mesh(12, 12, |i, j| [i as f64 / 11.0, j as f64 / 11.0, 0.0]);
    let (part, _) = {
        let kept: Vec<usize> = (0..full.n_vertices()).filter(|&i| full.vertices[i][0] < 0.6).collect();
        let mut new = vec![usize::MAX; full.n_vertices()];
        kept.iter().enumerate().for_each(|(j, &i)| new[i] = j);
        let faces = full.faces.iter().filter(|f| f.iter().all(|&v| new[v] != usize::MAX)).map(|f| f.map(|v| new[v])).collect();
        (Mesh::new(kept.iter().map(|&i| full.vertices[i]).collect(), faces), kept)
    };
    write_mesh_off(&d.join("full.off"), &full);
    write_mesh_off(&d.join("part.off"), &part);
    run_ok(EIGS, [&d.p("full.off"), "-k", "12", "-o", &d.p("full.npz"), "-q"]);
    run_ok(EIGS, [&d.p("part.off"), "-k", "12", "-o", &d.p("part.npz"), "-q"]);
    run_ok(DESCR, [&d.p("full.npz"), "--k", "12", "--n-descr", "8", "-o", &d.p("d1.npy"), "-q"]);
    run_ok(DESCR, [&d.p("part.npz"), "--k", "12", "--n-descr", "8", "-o", &d.p("d2.npy"), "-q"]);
    let outs = ["C.npy", "p.npy", "v.npy", "r.json"];
    let go = |a: &str, b: &str, da: &str, db: &str, k: &str| {
        run_code(PARTIAL, [
            &d.p(a), &d.p(b), "--descr1", &d.p(da), "--descr2", &d.p(db), "-k", k, "-o", &d.p("C.npy"),
            "--p2p-out", &d.p("p.npy"), "--v-out", &d.p("v.npy"), "--report", &d.p("r.json"),
        ])
    };
    // The part larger than the full shape (arguments swapped).
    let (code, _, err) = go("part.npz", "full.npz", "d2.npy", "d1.npy", "8");
    assert_eq!(code, 1, "{err}");
    assert_one_line_error(&err, "fm-partial");
    assert!(err.contains("full.npz") && err.contains("larger than the full shape"), "{err}");
    assert_nothing_left(&d, &outs);
    // k larger than a spectrum.
    let (code, _, err) = go("full.npz", "part.npz", "d1.npy", "d2.npy", "20");
    assert_eq!(code, 1, "{err}");
    assert_one_line_error(&err, "fm-partial");
    assert!(err.contains("full.npz") && err.contains("k = 20"), "{err}");
    assert_nothing_left(&d, &outs);
    // Descriptors of the wrong shape.
    let (code, _, err) = go("full.npz", "part.npz", "d2.npy", "d2.npy", "8");
    assert_eq!(code, 1, "{err}");
    assert_one_line_error(&err, "fm-partial");
    assert!(err.contains("d2.npy") && err.contains("descriptor rows"), "{err}");
    assert_nothing_left(&d, &outs);
    // Good input on the grid: every output, v in [0, 1], one full vertex per part vertex.
    let (code, _, err) = go("full.npz", "part.npz", "d1.npy", "d2.npy", "8");
    assert_eq!(code, 0, "{err}");
    let v = read_npy_f64(&d.read("v.npy")).unwrap().data;
    assert!(v.len() == full.n_vertices() && v.iter().all(|&x| (0.0..=1.0).contains(&x)));
    let p = read_npy_i64(&d.read("p.npy")).unwrap().data;
    assert!(p.len() == part.n_vertices() && p.iter().all(|&x| x >= 0 && (x as usize) < full.n_vertices()));
}
