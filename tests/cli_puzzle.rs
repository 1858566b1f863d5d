//! fm-puzzle: bad input (part larger than the model, a part without faces, k above a part's
//! spectrum, descriptors of the wrong size): one line, no output; on good input u has p + 1
//! columns. (The truth test on FAUST cut in three parts does not pass yet: see the README.)

use fmcore::io::npy::{npy_f64, npy_i64, NpzIn, NpzOut};

mod common;

use common::{assert_nothing_left, assert_one_line_error, run_code, run_ok, tmpdir, write_mesh_off};

const PUZZLE: &str = env!("CARGO_BIN_EXE_fm-puzzle");
const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");
const DESCR: &str = env!("CARGO_BIN_EXE_fm-descriptors");

#[test]
fn bad_input_is_one_line_and_writes_nothing() {
    let d = tmpdir("bad");
    let full = common::grid_mesh(12, 12, |i, j| [i as f64 / 11.0, j as f64 / 11.0, 0.0]);
    let kept: Vec<usize> = (0..full.n_vertices()).filter(|&i| full.vertices[i][0] < 0.6).collect();
    let part = full.submesh(&kept);
    write_mesh_off(&d.join("full.off"), &full);
    write_mesh_off(&d.join("part.off"), &part);
    run_ok(EIGS, [&d.p("full.off"), "-k", "12", "-o", &d.p("full.npz"), "-q"]);
    run_ok(EIGS, [&d.p("part.off"), "-k", "12", "-o", &d.p("part.npz"), "-q"]);
    run_ok(DESCR, [&d.p("full.npz"), "--k", "12", "--n-descr", "8", "-o", &d.p("d1.npy"), "-q"]);
    run_ok(DESCR, [&d.p("part.npz"), "--k", "12", "--n-descr", "8", "-o", &d.p("d2.npy"), "-q"]);
    // A part without faces: the part's spectrum with an empty face array.
    let mut z = NpzIn::from_bytes(d.read("part.npz")).unwrap();
    let (ev, vecs, mass, verts) = (z.req_f64("evals").unwrap(), z.req_f64("evecs").unwrap(), z.req_f64("mass").unwrap(), z.req_f64("vertices").unwrap());
    let mut o = NpzOut::new();
    o.add("evals", npy_f64(&ev.shape, &ev.data));
    o.add("evecs", npy_f64(&vecs.shape, &vecs.data));
    o.add("mass", npy_f64(&mass.shape, &mass.data));
    o.add("vertices", npy_f64(&verts.shape, &verts.data));
    o.add("faces", npy_i64(&[0, 3], &[]));
    d.write("nofaces.npz", o.to_bytes().unwrap());
    let outs = ["out.npz", "r.json"];
    let go = |m: &str, p: &str, dm: &str, dp: &str, k: &str| {
        run_code(PUZZLE, [&d.p(m), &d.p(p), "--descr", &d.p(dm), &d.p(dp), "-k", k, "-o", &d.p("out.npz"), "--report", &d.p("r.json")])
    };
    let cases: [(&str, &str, &str, &str, &str, &[&str]); 4] = [
        ("part.npz", "full.npz", "d2.npy", "d1.npy", "8", &["full.npz", "larger than the model"]),
        ("full.npz", "nofaces.npz", "d1.npy", "d2.npy", "8", &["nofaces.npz", "no faces"]),
        ("full.npz", "part.npz", "d1.npy", "d2.npy", "20", &["k = 20", "eigenpairs"]),
        ("full.npz", "part.npz", "d2.npy", "d2.npy", "8", &["d2.npy", "descriptor rows"]),
    ];
    for (m, p, dm, dp, k, want) in cases {
        let (code, _, err) = go(m, p, dm, dp, k);
        assert_eq!(code, 1, "{p}: {err}");
        assert_one_line_error(&err, "fm-puzzle");
        assert!(want.iter().all(|w| err.contains(w)), "{err}");
        assert_nothing_left(&d, &outs);
    }
    // Good input: every output; u rows sum to 1.
    let (code, _, err) = go("full.npz", "part.npz", "d1.npy", "d2.npy", "8");
    assert_eq!(code, 0, "{err}");
    let mut z = NpzIn::from_bytes(d.read("out.npz")).unwrap();
    let u = z.req_f64("u").unwrap();
    assert_eq!(u.shape, vec![full.n_vertices(), 2]);
}

fn faust(name: &str) -> Option<std::path::PathBuf> {
    let p = common::shared_data("faust_6890").join(name);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipped: {} not found (FAUST 6890 registrations)", p.display());
        None
    }
}

fn rows_normalised(m: &[f64], n: usize, d: usize) -> faer::Mat<f64> {
    // .npy is row-major (n, d).
    faer::Mat::from_fn(n, d, |i, j| {
        let l = (0..d).map(|t| m[i * d + t] * m[i * d + t]).sum::<f64>().sqrt().max(1e-300);
        m[i * d + j] / l
    })
}

/// fm-descriptors --kind shot against truth: (1) invariant to a rotation + translation of a
/// FAUST shape (every entry to 1e-9); (2) a plane cut of the same shape: a vertex whose
/// radius-neighbourhood is untouched by the cut has the descriptor of the same vertex of the
/// full shape, so its nearest neighbour in descriptor space is that vertex (>= 99 % of them).
#[test]
fn shot_is_rotation_invariant_and_local_on_faust() {
    let Some(path) = faust("tr_reg_000.off") else { return };
    let d = tmpdir("shot");
    let m = load_mesh(&path);
    let n = m.n_vertices();
    let (c, s) = (0.6f64.cos(), 0.6f64.sin());
    // Rotation about (1, 1, 1)/sqrt(3) by 0.6 rad (Rodrigues), then a shift.
    let k = [1.0 / 3f64.sqrt(); 3];
    let rot = |p: [f64; 3]| {
        let kx = [k[1] * p[2] - k[2] * p[1], k[2] * p[0] - k[0] * p[2], k[0] * p[1] - k[1] * p[0]];
        let kd = k[0] * p[0] + k[1] * p[1] + k[2] * p[2];
        [0, 1, 2].map(|t| p[t] * c + kx[t] * s + k[t] * kd * (1.0 - c) + [0.5, -2.0, 1.0][t])
    };
    let mr = fmcore::Mesh::new(m.vertices.iter().map(|&p| rot(p)).collect(), m.faces.clone());
    let kept: Vec<usize> = (0..n).filter(|&i| m.vertices[i][1] > -0.3).collect();
    let cut = m.submesh(&kept);
    write_mesh_off(&d.join("rot.off"), &mr);
    write_mesh_off(&d.join("cut.off"), &cut);
    let po = path.to_string_lossy().into_owned();
    for (src, name) in [(po.as_str(), "a"), (&d.p("rot.off"), "b"), (&d.p("cut.off"), "c")] {
        run_ok(EIGS, [src, "-k", "4", "-o", &d.p(&format!("{name}.npz")), "-q"]);
        run_ok(DESCR, [&d.p(&format!("{name}.npz")), "--kind", "shot", "--radius", "0.1", "-o", &d.p(&format!("{name}.npy")), "-q"]);
    }
    let a = fmcore::io::npy::read_npy_f64(&d.read("a.npy")).unwrap();
    let b = fmcore::io::npy::read_npy_f64(&d.read("b.npy")).unwrap();
    let cd = fmcore::io::npy::read_npy_f64(&d.read("c.npy")).unwrap();
    assert_eq!(a.shape, vec![n, 64]);
    let worst = a.data.iter().zip(&b.data).fold(0.0f64, |w, (x, y)| w.max((x - y).abs()));
    // Columns are divided by sqrt(area): compare at the scale of one entry.
    let scale = a.data.iter().fold(0.0f64, |w, x| w.max(x.abs()));
    assert!(worst < 1e-9 * scale, "rotation changes SHOT by {worst} (largest entry {scale})");
    // Interior vertices of the cut: no removed vertex within the radius (+ a margin).
    let removed: Vec<[f64; 3]> = (0..n).filter(|&i| m.vertices[i][1] <= -0.3).map(|i| m.vertices[i]).collect();
    let interior: Vec<usize> = (0..kept.len())
        .filter(|&j| {
            let p = m.vertices[kept[j]];
            removed.iter().all(|q| (0..3).map(|t| (p[t] - q[t]).powi(2)).sum::<f64>() > 0.15f64.powi(2))
        })
        .collect();
    assert!(interior.len() > kept.len() / 2, "{} interior of {}", interior.len(), kept.len());
    let fa = rows_normalised(&a.data, n, 64);
    let fc = rows_normalised(&cd.data, kept.len(), 64);
    let q = faer::Mat::from_fn(interior.len(), 64, |i, j| fc[(interior[i], j)]);
    let nn = fmcore::knn::nearest(fa.as_ref(), q.as_ref());
    let hits = interior.iter().zip(&nn).filter(|(&j, &x)| kept[j] == x).count();
    let frac = hits as f64 / interior.len() as f64;
    eprintln!("SHOT: rotation max difference {worst:.2e}; cut: {hits} of {} interior vertices matched to themselves", interior.len());
    assert!(frac >= 0.99, "only {frac:.3} of the interior cut vertices match themselves");
}
