//! End-to-end tests of fm-laplace on the bundled FAUST_r meshes: W symmetric with W 1 = 0,
//! sum(M) = area for all three mass kinds, file and pipe output agree, OFF/OBJ/PLY/stdin inputs
//! give the same matrices, cotangent weights are scale-invariant and M scales by s^2, and the
//! --check report.

mod common;

use common::{load_mesh, run, run_stdin, stderr, tmpdir, MESH0, MESH1};
use fmcore::io::formats::laplacian_from_npz;
use fmcore::operators::laplacian::{row_sums, Mass};
use fmcore::io::mesh::{write_obj, write_off, write_ply};
use fmcore::Mesh;
use faer::sparse::SparseColMat;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

const BIN: &str = env!("CARGO_BIN_EXE_fm-laplace");

/// Run fm-laplace, require success without warnings; its stdout.
fn run_ok(args: &[&str]) -> Vec<u8> {
    let out = run(BIN, args);
    assert!(out.status.success(), "{args:?}: {}", stderr(&out));
    assert!(out.stderr.is_empty(), "no warnings expected: {}", stderr(&out));
    out.stdout
}

/// Sparse matrix as a map (i, j) -> value, duplicates summed.
fn entries(a: &SparseColMat<usize, f64>) -> HashMap<(usize, usize), f64> {
    let mut m = HashMap::new();
    let (cp, ri, v) = (a.symbolic().col_ptr(), a.symbolic().row_idx(), a.val());
    for j in 0..a.ncols() {
        for p in cp[j]..cp[j + 1] {
            *m.entry((ri[p], j)).or_insert(0.0) += v[p];
        }
    }
    m
}

fn check_archive(bytes: Vec<u8>, mesh: &Mesh, full: bool) -> (HashMap<(usize, usize), f64>, Vec<f64>) {
    let (lap, stored) = laplacian_from_npz(bytes).unwrap();
    assert_eq!(stored.as_ref(), Some(mesh), "the npz stores the input mesh");
    let n = mesh.n_vertices();
    assert_eq!((lap.stiffness.nrows(), lap.stiffness.ncols()), (n, n));
    let w = entries(&lap.stiffness);
    let scale = w.iter().filter(|(k, _)| k.0 == k.1).map(|(_, v)| v.abs()).fold(0.0, f64::max);
    for (&(i, j), &v) in &w {
        let t = w.get(&(j, i)).copied().unwrap_or(0.0);
        assert!((v - t).abs() <= 1e-15 * scale, "W not symmetric at ({i},{j}): {v} vs {t}");
        if i != j {
            assert!(v.is_finite());
        }
    }
    // W 1 = 0.
    let rs = row_sums(&lap.stiffness);
    let worst = rs.iter().map(|v| v.abs()).fold(0.0, f64::max);
    assert!(worst <= 1e-12 * scale, "W 1 != 0: {worst}");
    // Every edge of the mesh has an entry, nothing else off the diagonal.
    let mut edges = std::collections::HashSet::new();
    for f in &mesh.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            edges.insert((a.min(b), a.max(b)));
        }
    }
    assert_eq!(w.keys().filter(|k| k.0 < k.1).count(), edges.len());
    let area = mesh.total_area();
    let lumped = lap.mass.lumped();
    let total: f64 = lumped.iter().sum();
    assert!((total - area).abs() <= 1e-12 * area, "sum(M) = {total}, area = {area}");
    assert!(lumped.iter().all(|&m| m > 0.0));
    assert_eq!(matches!(lap.mass, Mass::Full(_)), full);
    (w, lumped)
}

#[test]
fn three_mass_kinds_to_file_and_pipe() {
    let dir = tmpdir("kinds");
    let mesh = load_mesh(MESH0);
    for kind in ["barycentric", "voronoi", "full"] {
        let out = dir.join(format!("{kind}.npz"));
        run_ok(&[MESH0, "--mass", kind, "-o", out.to_str().unwrap()]);
        let (w_file, m_file) = check_archive(std::fs::read(&out).unwrap(), &mesh, kind == "full");
        // The same to stdout (a pipe).
        let piped = run_ok(&[MESH0, "--mass", kind]);
        let (w_pipe, m_pipe) = check_archive(piped, &mesh, kind == "full");
        assert_eq!(w_file, w_pipe);
        assert_eq!(m_file, m_pipe);
        if kind == "barycentric" {
            // pyFM's dia_area_mat: a third of the area of the faces at each vertex.
            let areas = fmcore::Geometry::new(&mesh).face_areas().to_vec();
            let mut m = vec![0.0; mesh.n_vertices()];
            for (f, a) in mesh.faces.iter().zip(&areas) {
                for &v in f {
                    m[v] += a / 3.0;
                }
            }
            for (x, y) in m.iter().zip(&m_file) {
                assert!((x - y).abs() <= 1e-15 * x.abs().max(1e-300) * 10.0);
            }
        }
    }
    let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names.len(), 3, "no temporary files left: {names:?}");
}

#[test]
fn same_result_from_off_obj_ply_and_stdin() {
    let dir = tmpdir("formats");
    let mesh = load_mesh(MESH1);
    let reference = check_archive(run_ok(&[MESH1]), &mesh, false);
    let files: [(&str, Vec<u8>); 3] =
        [("m.OBJ", write_obj(&mesh)), ("m.ply", write_ply(&mesh, None)), ("m.off", write_off(&mesh))];
    for (name, bytes) in files {
        let p = dir.join(name);
        std::fs::write(&p, &bytes).unwrap();
        assert_eq!(check_archive(run_ok(&[p.to_str().unwrap()]), &mesh, false), reference, "{name}");
        // The same bytes on stdin (format sniffed).
        let out = run_stdin(BIN, ["-"], Some(&bytes));
        assert!(out.status.success(), "{name} on stdin: {}", String::from_utf8_lossy(&out.stderr));
        assert_eq!(check_archive(out.stdout, &mesh, false), reference, "{name} on stdin");
    }
}

#[test]
fn cotangents_are_scale_invariant_and_mass_scales_by_s_squared() {
    let dir = tmpdir("scale");
    let mesh = load_mesh(MESH0);
    let s = 3.7;
    let big = mesh.scaled(s);
    let p: PathBuf = dir.join("big.off");
    std::fs::write(&p, write_off(&big)).unwrap();
    for kind in ["barycentric", "voronoi", "full"] {
        let (w0, m0) = check_archive(run_ok(&[MESH0, "--mass", kind]), &mesh, kind == "full");
        let (w1, m1) = check_archive(run_ok(&[p.to_str().unwrap(), "--mass", kind]), &big, kind == "full");
        assert_eq!(w0.len(), w1.len());
        for (k, v) in &w0 {
            let u = w1[k];
            assert!((u - v).abs() <= 1e-9 * v.abs().max(1.0), "W{k:?}: {v} vs {u}");
        }
        for (a, b) in m0.iter().zip(&m1) {
            assert!((b - s * s * a).abs() <= 1e-12 * b.abs(), "M: {a} * s^2 vs {b}");
        }
    }
}

#[test]
fn check_report_as_json() {
    let out = run_ok(&["--check", MESH0]);
    let r: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert_eq!(r["vertices"], 4999);
    assert_eq!(r["faces"], 9994);
    assert_eq!(r["euler_characteristic"], 2);
    assert_eq!(r["closed"], true);
    assert_eq!(r["connected_components"], 1);
    assert_eq!(r["boundary_loops"], 0);
    let area = load_mesh(MESH0).total_area();
    assert!((r["total_area"].as_f64().unwrap() - area).abs() < 1e-12);
    // An open square (two triangles) with a duplicate face and an isolated vertex.
    let dir = tmpdir("check");
    let p = dir.join("sq.off");
    std::fs::write(&p, "OFF\n5 3 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n7 7 7\n3 0 1 2\n3 0 2 3\n3 2 1 0\n").unwrap();
    let o = dir.join("r.json");
    run_ok(&["--check", p.to_str().unwrap(), "-o", o.to_str().unwrap()]);
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&o).unwrap()).unwrap();
    assert_eq!(r["boundary_loops"], 1);
    assert_eq!(r["duplicate_faces"], 1);
    assert_eq!(r["isolated_vertices"], 1);
    assert_eq!(r["closed"], false);
    let _ = Path::new(&o);
}
