//! fm-flowmap end to end: on the unit icosphere against analytic truth (a rotation about e_z),
//! the fixed point C12 = C_T0, and bad input.

mod common;

use common::*;
use fmcore::io::npy::{npy_i64, npy_mat, read_npy_i64, NpzIn};
use fmcore::shape::mesh::{norm, sub};
use std::path::Path;

const FLOW: &str = env!("CARGO_BIN_EXE_fm-flowmap");
const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");

/// The icosphere (4 subdivisions) and its fm-eigs spectrum (k = 16) in `dir`.
fn sphere(dir: &TempDir) -> (fmcore::Mesh, fmcore::Spectrum) {
    let mesh = fmcore::shape::primitives::icosphere(4);
    dir.write("sphere.off", fmcore::io::mesh::write_off(&mesh));
    run_ok(EIGS, [dir.p("sphere.off"), "-k".into(), "16".into(), "-q".into(), "-o".into(), dir.p("sphere.npz")]);
    let spec = fmcore::Spectrum::from_npz(dir.read("sphere.npz")).unwrap();
    (mesh, spec)
}

fn rotated(mesh: &fmcore::Mesh, angle: f64) -> Vec<[f64; 3]> {
    let (c, s) = (angle.cos(), angle.sin());
    mesh.vertices.iter().map(|p| [c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]]).collect()
}

fn write_p2p(dir: &TempDir, name: &str, p: &[usize]) {
    let v: Vec<i64> = p.iter().map(|&x| x as i64).collect();
    dir.write(name, npy_i64(&[v.len()], &v));
}

fn read_p2p(p: &Path) -> Vec<usize> {
    read_npy_i64(&std::fs::read(p).unwrap()).unwrap().data.iter().map(|&x| x as usize).collect()
}

/// The image positions of a --bary-out file on `mesh`.
fn bary_positions(p: &Path, mesh: &fmcore::Mesh) -> Vec<[f64; 3]> {
    let mut z = NpzIn::from_bytes(std::fs::read(p).unwrap()).unwrap();
    let faces = z.req_i64("faces").unwrap();
    let bary = z.req_f64("bary").unwrap();
    assert_eq!(faces.shape, vec![mesh.n_vertices()]);
    assert_eq!(bary.shape, vec![mesh.n_vertices(), 3]);
    faces
        .data
        .iter()
        .enumerate()
        .map(|(i, &t)| {
            let f = mesh.faces[t as usize];
            let b = &bary.data[3 * i..3 * i + 3];
            assert!(b.iter().all(|&x| x >= -1e-12) && (b.iter().sum::<f64>() - 1.0).abs() < 1e-9, "{b:?}");
            [0, 1, 2].map(|d| (0..3).map(|c| b[c] * mesh.vertices[f[c]][d]).sum())
        })
        .collect()
}

#[test]
fn rotation_of_the_sphere_is_recovered() {
    let dir = tmpdir("rot");
    let (mesh, spec) = sphere(&dir);
    let angle = std::f64::consts::PI / 6.0;
    let truth = rotated(&mesh, angle);
    let near = fmcore::knn::kdtree::nearest_kdtree3(&mesh.vertices, &truth);
    let c12 = fmcore::fmap::convert::p2p_to_fmap(&near, spec.evecs.as_ref(), spec.evecs.as_ref(), &spec.mass).unwrap();
    dir.write("c12.npy", npy_mat(c12.as_ref()));
    write_p2p(&dir, "id.npy", &(0..mesh.n_vertices()).collect::<Vec<_>>());
    let sp = dir.p("sphere.npz");
    run_ok(FLOW, [&sp, &sp, &dir.p("c12.npy"), "--init", &dir.p("id.npy"), "-o", &dir.p("out.npy"), "--bary-out", &dir.p("b.npz"), "--report", &dir.p("r.json")]);
    let pos = bary_positions(&dir.join("b.npz"), &mesh);
    let err = pos.iter().zip(&truth).map(|(a, b)| norm(sub(*a, *b))).sum::<f64>() / pos.len() as f64;
    let sqrt_area = fmcore::Geometry::new(&mesh).total_area().sqrt();
    eprintln!("mean error {err:.3e} = {:.3e} sqrt(area)", err / sqrt_area);
    assert!(err < 0.01 * sqrt_area, "{err}");
    let p2p = read_p2p(&dir.join("out.npy"));
    let agree = p2p.iter().zip(&near).filter(|(a, b)| a == b).count();
    assert!(agree as f64 > 0.9 * p2p.len() as f64, "{agree}");
    let r: serde_json::Value = serde_json::from_slice(&dir.read("r.json")).unwrap();
    assert!(r["energy"].as_f64().unwrap() < 0.1 * r["energy_init"].as_f64().unwrap(), "{r}");
    assert_eq!(r["coeffs"].as_array().unwrap().len(), 30);
}

#[test]
fn the_fixed_point_keeps_the_initial_map() {
    let dir = tmpdir("fixed");
    let (mesh, spec) = sphere(&dir);
    // T0: a rough map (nearest vertices of a 0.3 rad rotation); C12 = C_T0.
    let t0 = fmcore::knn::kdtree::nearest_kdtree3(&mesh.vertices, &rotated(&mesh, 0.3));
    let c = fmcore::fmap::convert::p2p_to_fmap(&t0, spec.evecs.as_ref(), spec.evecs.as_ref(), &spec.mass).unwrap();
    dir.write("c.npy", npy_mat(c.as_ref()));
    write_p2p(&dir, "t0.npy", &t0);
    let sp = dir.p("sphere.npz");
    run_ok(FLOW, [&sp, &sp, &dir.p("c.npy"), "--init", &dir.p("t0.npy"), "--refine", "none", "-o", &dir.p("out.npy"), "--bary-out", &dir.p("b.npz")]);
    assert_eq!(read_p2p(&dir.join("out.npy")), t0);
    let pos = bary_positions(&dir.join("b.npz"), &mesh);
    let worst = pos.iter().zip(&t0).map(|(p, &v)| norm(sub(*p, mesh.vertices[v]))).fold(0.0, f64::max);
    assert!(worst < 1e-12, "{worst}");
}

#[test]
fn bad_input() {
    let dir = tmpdir("bad");
    let (mesh, spec) = sphere(&dir);
    let n = mesh.n_vertices();
    let sp = dir.p("sphere.npz");
    dir.write("c.npy", npy_mat(faer::Mat::<f64>::identity(16, 16).as_ref()));
    dir.write("big.npy", npy_mat(faer::Mat::<f64>::identity(20, 20).as_ref()));
    write_p2p(&dir, "short.npy", &(0..n - 1).collect::<Vec<_>>());
    let mut bad: Vec<usize> = (0..n).collect();
    bad[7] = n + 3;
    write_p2p(&dir, "range.npy", &bad);
    write_p2p(&dir, "id.npy", &(0..n).collect::<Vec<_>>());
    let mut bare = spec.clone();
    bare.mesh = None;
    dir.write("bare.npz", bare.to_npz().unwrap());
    let outs = ["out.npy", "b.npz", "r.json"];
    let check = |args: Vec<String>, want: &str| {
        let mut a = args;
        a.extend(["-o".into(), dir.p("out.npy"), "--bary-out".into(), dir.p("b.npz"), "--report".into(), dir.p("r.json")]);
        let o = run(FLOW, &a);
        assert_eq!(o.status.code(), Some(1), "{a:?}: {}", stderr(&o));
        let err = stderr(&o);
        assert_one_line_error(&err, "fm-flowmap");
        assert!(err.contains(want), "{err} lacks {want}");
        assert_nothing_left(&dir, &outs);
    };
    let c = dir.p("c.npy");
    check(vec![sp.clone(), sp.clone(), c.clone(), "--init".into(), dir.p("short.npy")], "short.npy: point map has");
    check(vec![sp.clone(), sp.clone(), c.clone(), "--init".into(), dir.p("range.npy")], "range.npy: point map entry 7");
    check(vec![sp.clone(), sp.clone(), dir.p("big.npy"), "--init".into(), dir.p("id.npy")], "big.npy");
    check(vec![dir.p("bare.npz"), sp.clone(), c.clone(), "--init".into(), dir.p("id.npy")], "bare.npz: the spectrum stores no mesh");
    check(vec![sp.clone(), sp.clone(), dir.p("missing.npy"), "--init".into(), dir.p("id.npy")], "missing.npy: cannot read");
    check(vec![sp.clone(), sp.clone(), c.clone(), "--init".into(), dir.p("id.npy"), "--basis".into(), "40".into()], "sphere.npz: 16 eigenpairs stored");
}

const DESCR: &str = env!("CARGO_BIN_EXE_fm-descriptors");
const SOLVE: &str = env!("CARGO_BIN_EXE_fm-solve");
const P2P: &str = env!("CARGO_BIN_EXE_fm-p2p");
const ZOOMOUT: &str = env!("CARGO_BIN_EXE_fm-zoomout");
const EVAL: &str = env!("CARGO_BIN_EXE_fm-eval");

/// fm-eval's mean geodesic error (/ sqrt(area)) of a map of the bundled FAUST_r pair.
fn faust_error(map: &str) -> f64 {
    let gt0 = data_path("faust_r/corres/tr_reg_000.vts");
    let gt1 = data_path("faust_r/corres/tr_reg_001.vts");
    let out = run_ok(EVAL, [MESH0, map, "--gt", gt0.to_str().unwrap(), gt1.to_str().unwrap()]);
    let r: serde_json::Value = serde_json::from_slice(&out).unwrap();
    r["mean"].as_f64().unwrap()
}

/// The mean edge stretch |T(u) - T(v)| / |u - v| over the edges of `mesh2` of a vertex map into
/// `mesh1` (computed here, independently of fm-flowmap's report).
fn vertex_stretch(mesh1: &fmcore::Mesh, mesh2: &fmcore::Mesh, p2p: &[usize]) -> f64 {
    let mut e: Vec<(usize, usize)> = mesh2.faces.iter().flat_map(|f| (0..3).map(move |i| (f[i].min(f[(i + 1) % 3]), f[i].max(f[(i + 1) % 3])))).collect();
    e.sort_unstable();
    e.dedup();
    let r: Vec<f64> = e.iter().map(|&(u, v)| norm(sub(mesh1.vertices[p2p[u]], mesh1.vertices[p2p[v]])) / norm(sub(mesh2.vertices[u], mesh2.vertices[v]))).collect();
    r.iter().sum::<f64>() / r.len() as f64
}

/// The bundled FAUST_r pair with T0 = fm-p2p of a ZoomOut map (k = 50 -> 100) and C12 = that
/// ZoomOut map (the fixed point of ZoomOut, where the flow alone has almost nothing to move):
/// the output is not less accurate than T0 (fm-eval, no tolerance) and more continuous (edge
/// stretch of the vertex map; pyFM's geodesic `continuity` in tests/python/test_flowmap_continuity.py).
#[test]
fn faust_pair_is_not_made_worse_and_more_continuous() {
    let dir = tmpdir("faust");
    let p = |n: &str| dir.p(n);
    run_ok(EIGS, [MESH0, "-k", "100", "-q", "-o", &p("s1.npz")]);
    run_ok(EIGS, [MESH1, "-k", "100", "-q", "-o", &p("s2.npz")]);
    run_ok(DESCR, [&p("s1.npz"), "--kind", "wks", "-o", &p("d1.npy")]);
    run_ok(DESCR, [&p("s2.npz"), "--kind", "wks", "-o", &p("d2.npy")]);
    run_ok(SOLVE, [&p("s1.npz"), &p("s2.npz"), "--descr1", &p("d1.npy"), "--descr2", &p("d2.npy"), "-k", "50", "-o", &p("c50.npy")]);
    run_ok(ZOOMOUT, [&p("s1.npz"), &p("s2.npz"), &p("c50.npy"), "--k-final", "100", "-o", &p("c12.npy")]);
    run_ok(P2P, [&p("s1.npz"), &p("s2.npz"), &p("c12.npy"), "-o", &p("t0.npy")]);
    let t = std::time::Instant::now();
    run_ok(FLOW, [&p("s1.npz"), &p("s2.npz"), &p("c12.npy"), "--init", &p("t0.npy"), "-o", &p("out.npy"), "--report", &p("r.json")]);
    let secs = t.elapsed().as_secs_f64();
    run_ok(FLOW, [&p("s1.npz"), &p("s2.npz"), &p("c12.npy"), "--init", &p("t0.npy"), "--refine", "none", "-o", &p("outv.npy")]);
    let (e0, e1, ev) = (faust_error(&p("t0.npy")), faust_error(&p("out.npy")), faust_error(&p("outv.npy")));
    let m1 = fmcore::io::mesh::read_mesh(&std::fs::read(MESH0).unwrap(), MESH0).unwrap();
    let m2 = fmcore::io::mesh::read_mesh(&std::fs::read(MESH1).unwrap(), MESH1).unwrap();
    let (t0, out, outv) = (read_p2p(&dir.join("t0.npy")), read_p2p(&dir.join("out.npy")), read_p2p(&dir.join("outv.npy")));
    let (s0, s1, sv) = (vertex_stretch(&m1, &m2, &t0), vertex_stretch(&m1, &m2, &out), vertex_stretch(&m1, &m2, &outv));
    let r: serde_json::Value = serde_json::from_slice(&dir.read("r.json")).unwrap();
    eprintln!(
        "FAUST_r 000 <- 001: mean error {e0:.5} -> {e1:.5} (--refine none {ev:.5}); edge stretch {s0:.4} -> {s1:.4} (--refine none {sv:.4}); \
energy {:.4} -> {:.4} (realised {:.4}); report stretch {} / {} / {}; {secs:.2} s under load",
        r["energy_init"], r["energy"], r["energy_realised"], r["edge_stretch_init"], r["edge_stretch_advected"], r["edge_stretch"]
    );
    assert!(e1 <= e0, "{e0} -> {e1}");
    assert!(s1 < s0 - 0.02, "{s0} -> {s1}");
    // The report's stretch of T0 is the one computed here.
    assert!((r["edge_stretch_init"]["mean"].as_f64().unwrap() - s0).abs() < 1e-9 * s0, "{r}");
    // --refine none is Algorithm 4 on the vertex map: it cannot undo T0's jitter.
    assert!(ev <= e0 + 1e-3 && (sv - s0).abs() < 0.02, "{ev} {sv}");
}
