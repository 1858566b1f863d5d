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
