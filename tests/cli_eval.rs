//! End-to-end tests of fm-eval: exact maps give 0, a neighbour shift gives about one edge over
//! sqrt(area), plots are PNGs, and bad inputs give one-line errors with a non-zero exit.

mod common;

use common::{grid_off, run_code, tmpdir, write_ints};

const BIN: &str = env!("CARGO_BIN_EXE_fm-eval");

fn json_num(report: &str, key: &str) -> f64 {
    let v: serde_json::Value = serde_json::from_str(report).unwrap();
    v[key].as_f64().unwrap_or_else(|| panic!("no {key} in {report}"))
}

fn fails_with(args: &[&str], needle: &str) {
    let (code, out, err) = run_code(BIN, args);
    assert_ne!(code, 0, "expected failure for {args:?}, got stdout {out}");
    assert!(err.contains(needle), "stderr of {args:?} lacks {needle:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "error must be one line: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

const NX: usize = 9;
const NY: usize = 7;
const H: f64 = 0.1;

#[test]
fn exact_map_is_zero_in_every_format() {
    let d = tmpdir("exact");
    let mesh = grid_off(&d, NX, NY, H);
    let n = (NX * NY) as i64;
    let id: Vec<i64> = (0..n).collect();
    let map = write_ints(&d, "p2p.txt", &id);
    let (m, p) = (mesh.to_str().unwrap(), map.to_str().unwrap());
    // identity
    let (code, out, err) = run_code(BIN, &[m, p, "--gt", "identity"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(json_num(&out, "mean"), 0.0);
    assert_eq!(json_num(&out, "n_pairs"), n as f64);
    // index file (.map)
    let gt = write_ints(&d, "gt.map", &id);
    let (code, out, err) = run_code(BIN, &[m, p, "--gt", gt.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(json_num(&out, "mean"), 0.0);
    // vts pair: 1-based, a few sparse points, repeated
    let a = write_ints(&d, "a.vts", &[1, 5, 17, 17, 63]);
    let (code, out, err) = run_code(BIN, &[m, p, "--gt", a.to_str().unwrap(), a.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(json_num(&out, "mean"), 0.0);
    assert_eq!(json_num(&out, "n_pairs"), 5.0);
    assert_eq!(json_num(&out, "median"), 0.0);
}

#[test]
fn neighbour_shift_is_edge_over_sqrt_area_and_outputs_written() {
    let d = tmpdir("shift");
    let mesh = grid_off(&d, NX, NY, H);
    // Each vertex -> its right neighbour (left one on the last column): error = H everywhere.
    let shifted: Vec<i64> = (0..(NX * NY)).map(|i| if i % NX + 1 < NX { i + 1 } else { i - 1 } as i64).collect();
    let map = write_ints(&d, "p2p.txt", &shifted);
    let rep = d.join("r.json");
    let pv = d.join("e.npy");
    let png = d.join("c.png");
    let (code, _, err) = run_code(BIN, &[
        mesh.to_str().unwrap(),
        map.to_str().unwrap(),
        "--gt",
        "identity",
        "-o",
        rep.to_str().unwrap(),
        "--per-vertex",
        pv.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
        "--label",
        "shifted",
    ]);
    assert_eq!(code, 0, "{err}");
    let report = std::fs::read_to_string(&rep).unwrap();
    let sqrt_area = (((NX - 1) as f64 * H) * ((NY - 1) as f64 * H)).sqrt();
    let want = H / sqrt_area;
    let mean = json_num(&report, "mean");
    // The heat method is least accurate at one ring from the source (it smooths over a time
    // t = h^2): it gives 0.85 h here, so "about one edge" means within 25%.
    assert!((mean - want).abs() < 0.25 * want, "mean {mean} vs edge/sqrt(area) {want}");
    assert!((json_num(&report, "sqrt_area") - sqrt_area).abs() < 1e-12);
    assert!(std::fs::read(&pv).unwrap().starts_with(b"\x93NUMPY"));
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG\r\n\x1a\n"));
    // Plot mode over two reports.
    let png2 = d.join("two.png");
    let (code, _, err) = run_code(BIN, &["--plot", png2.to_str().unwrap(), rep.to_str().unwrap(), rep.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(std::fs::read(&png2).unwrap().len() > 1000);
}

#[test]
fn far_map_matches_euclidean_distances_on_a_flat_grid() {
    // On a flat convex grid, geodesic = Euclidean distance: map i -> n-1-i (point reflection).
    let (nx, ny, h) = (31, 21, 0.05);
    let d = tmpdir("far");
    let mesh = grid_off(&d, nx, ny, h);
    let n = nx * ny;
    let refl: Vec<i64> = (0..n as i64).rev().collect();
    let map = write_ints(&d, "p2p.txt", &refl);
    let (code, out, err) = run_code(BIN, &[mesh.to_str().unwrap(), map.to_str().unwrap(), "--gt", "identity", "--batch", "50"]);
    assert_eq!(code, 0, "{err}");
    let sqrt_area = (((nx - 1) as f64 * h) * ((ny - 1) as f64 * h)).sqrt();
    let mut want = 0.0;
    for i in 0..n {
        let j = n - 1 - i;
        let (xi, yi, xj, yj) = ((i % nx) as f64, (i / nx) as f64, (j % nx) as f64, (j / nx) as f64);
        want += h * ((xi - xj).powi(2) + (yi - yj).powi(2)).sqrt();
    }
    want /= n as f64 * sqrt_area;
    let mean = json_num(&out, "mean");
    assert!((mean - want).abs() < 0.02 * want, "mean {mean} vs exact {want}");
}

#[test]
fn bad_inputs_fail_with_one_line() {
    let d = tmpdir("bad");
    let mesh = grid_off(&d, NX, NY, H);
    let m = mesh.to_str().unwrap();
    let n = (NX * NY) as i64;
    let id: Vec<i64> = (0..n).collect();
    let map = write_ints(&d, "p2p.txt", &id);
    let p = map.to_str().unwrap();
    // Ground truth of the wrong length.
    let short = write_ints(&d, "short.txt", &id[..10]);
    fails_with(&[m, p, "--gt", short.to_str().unwrap()], "ground truth has 10 entries but the map has 63");
    // Out of range.
    let mut oob = id.clone();
    oob[4] = n;
    let oob = write_ints(&d, "oob.txt", &oob);
    fails_with(&[m, p, "--gt", oob.to_str().unwrap()], "ground truth entry 4 is 63, out of range");
    // vts: unparsable, 0 (not 1-based), out of range, different lengths.
    let good = write_ints(&d, "good.vts", &[1, 2, 3]);
    let g = good.to_str().unwrap();
    let junk = d.join("junk.vts");
    std::fs::write(&junk, "1\n2\nthree\n").unwrap();
    fails_with(&[m, p, "--gt", g, junk.to_str().unwrap()], "junk.vts: line 3: 'three' is not an integer");
    let zero = write_ints(&d, "zero.vts", &[1, 0, 3]);
    fails_with(&[m, p, "--gt", zero.to_str().unwrap(), g], "line 2: index 0 is not 1-based");
    let big = write_ints(&d, "big.vts", &[1, 2, 64]);
    fails_with(&[m, p, "--gt", big.to_str().unwrap(), g], "first .vts line 3: index 64 out of range for mesh 1 with 63 vertices");
    fails_with(&[m, p, "--gt", g, big.to_str().unwrap()], "second .vts line 3: index 64 out of range for the map with 63 entries");
    let two = write_ints(&d, "two.vts", &[1, 2]);
    fails_with(&[m, p, "--gt", g, two.to_str().unwrap()], "different lengths");
    // Mesh that does not match the map: map values beyond mesh 1, identity with different sizes.
    let far = write_ints(&d, "far.txt", &[0, 1, 100]);
    fails_with(&[m, far.to_str().unwrap(), "--gt", "identity"], "point map entry 2 is 100, out of range for shape 1 with 63 vertices");
    let few = write_ints(&d, "few.txt", &[0, 1, 2]);
    fails_with(&[m, few.to_str().unwrap(), "--gt", "identity"], "mesh 1 has 63 vertices, the map has 3 entries");
    // Unreadable files, usage errors.
    fails_with(&[m, "/nonexistent/p.npy", "--gt", "identity"], "cannot read");
    fails_with(&[m, p], "nothing to do");
    let bad_json = d.join("r.json");
    std::fs::write(&bad_json, "{\"mean\": 1}").unwrap();
    fails_with(&["--plot", d.join("x.png").to_str().unwrap(), bad_json.to_str().unwrap()], "not an fm-eval report");
    assert!(!d.join("x.png").exists());
}

#[test]
fn continuity_is_one_for_the_identity_and_zero_for_a_collapse() {
    let d = tmpdir("continuity");
    let mesh = grid_off(&d, NX, NY, H);
    let n = (NX * NY) as i64;
    let m = mesh.to_str().unwrap();
    let cont = |map: &[i64], name: &str| -> serde_json::Value {
        let p = write_ints(&d, name, map);
        let (code, out, err) = run_code(BIN, &[m, p.to_str().unwrap(), "--gt", "identity", "--continuity", m]);
        assert_eq!(code, 0, "{err}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        v["continuity"].clone()
    };
    // The identity: every edge keeps its geodesic length.
    let c = cont(&(0..n).collect::<Vec<_>>(), "id.txt");
    let edges = (NX - 1) * NY + NX * (NY - 1) + (NX - 1) * (NY - 1);
    assert_eq!(c["n_edges"].as_u64(), Some(edges as u64), "{c}");
    assert!((c["mean"].as_f64().unwrap() - 1.0).abs() < 1e-9, "{c}");
    // Everything onto one vertex: every image edge has length 0.
    let c = cont(&vec![3; n as usize], "one.txt");
    assert_eq!(c["mean"].as_f64(), Some(0.0), "{c}");
    // Shape 2's mesh must have one vertex per map entry.
    let d2 = tmpdir("continuity-small");
    let small = grid_off(&d2, 3, 3, H);
    let p = write_ints(&d, "id2.txt", &(0..n).collect::<Vec<_>>());
    fails_with(&[m, p.to_str().unwrap(), "--gt", "identity", "--continuity", small.to_str().unwrap()], "9 vertices but the map has 63 entries");
}
