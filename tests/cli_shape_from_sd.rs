//! End-to-end tests of `fm-shapediff --hat` and fm-shape-from-sd (course 5.3, full information;
//! Corman et al. 2017):
//! - FAUST 6890 tr_reg_000 -> tr_reg_010 (same faces): squared edge lengths to 1e-8 relative (max
//!   over edges), face areas to 1e-10, the embedding's edge lengths within 1 % of the truth;
//! - a scaled copy (s = 2): squared lengths x 4;
//! - bad input: different faces, wrong sizes, a file without the flag: one-line errors.

mod common;

use common::{load_mesh, run_code, shared_data, tmpdir, write_mesh_off};
use fmcore::collection::shape_from_operators::EdgeTopology;
use fmcore::io::npy::NpzIn;
use fmcore::Mesh;
use std::path::Path;

const SFO: &str = env!("CARGO_BIN_EXE_fm-shape-from-sd");
const SD: &str = env!("CARGO_BIN_EXE_fm-shapediff");

use common::{fails_one_line as fails, ok_stderr as ok};

fn read_lengths(p: &str) -> (Vec<i64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut z = NpzIn::from_bytes(std::fs::read(p).unwrap()).unwrap();
    let e = z.req_i64("edges").unwrap();
    assert_eq!(e.shape[1], 2);
    (e.data, z.req_f64("lengths").unwrap().data, z.req_f64("squared_lengths").unwrap().data, z.req_f64("areas").unwrap().data)
}

fn max_rel(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| ((x - y) / y).abs()).fold(0.0, f64::max)
}

#[test]
fn faust_000_to_010_full_information() {
    let faust = shared_data("faust_6890");
    let (p1, p2) = (faust.join("tr_reg_000.off").display().to_string(), faust.join("tr_reg_010.off").display().to_string());
    if !Path::new(&p1).exists() || !Path::new(&p2).exists() {
        eprintln!("skipped: {} is absent", faust.display());
        return;
    }
    let d = tmpdir("faust");
    let (sd, l, out) = (d.p("sd.npz"), d.p("L.npz"), d.p("rec.off"));
    let t = std::time::Instant::now();
    ok(SD, &["--hat", &p1, &p2, "-o", &sd]);
    let t_sd = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    ok(SFO, &[&p1, &sd, "--lengths-out", &l]);
    let t_lin = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let log = ok(SFO, &[&p1, &sd, "--lengths-out", &l, "-o", &out]);
    let t_emb = t.elapsed().as_secs_f64();
    let (m1, m2) = (load_mesh(&p1), load_mesh(&p2));
    let topo = EdgeTopology::new(&m1).unwrap();
    let (edges, lengths, x, areas) = read_lengths(&l);
    let want: Vec<i64> = topo.edges.iter().flat_map(|&[i, j]| [i as i64, j as i64]).collect();
    assert_eq!(edges, want);
    let x2 = topo.squared_lengths(&m2);
    let g2 = fmcore::Geometry::new(&m2);
    let (ex, ea) = (max_rel(&x, &x2), max_rel(&areas, g2.face_areas()));
    let l2: Vec<f64> = x2.iter().map(|v| v.sqrt()).collect();
    assert!(max_rel(&lengths, &l2) < 1e-8);
    let rec = load_mesh(&out);
    let lr: Vec<f64> = topo.squared_lengths(&rec).iter().map(|v| v.sqrt()).collect();
    let rel: Vec<f64> = lr.iter().zip(&l2).map(|(a, b)| ((a - b) / b).abs()).collect();
    let mean = rel.iter().sum::<f64>() / rel.len() as f64;
    let emax = rel.iter().cloned().fold(0.0, f64::max);
    let verr = vertex_error(&rec, &m2);
    eprintln!(
        "FAUST 6890 000->010: squared lengths max rel {ex:.2e}, areas {ea:.2e}; embedding edge lengths mean rel {mean:.2e}, max {emax:.2e}; vertex error after centring {verr:.3e} (diag {:.3}); times: --hat {t_sd:.2} s, metric {t_lin:.2} s, metric+embedding {t_emb:.2} s; {log}",
        diag(&m2)
    );
    assert!(ex < 1e-8, "squared lengths {ex:e}");
    assert!(ea < 1e-10, "areas {ea:e}");
    assert!(mean < 1e-2, "embedding edge lengths: mean relative error {mean:e}");
}

/// RMS vertex distance after removing the translation (no rotation: both meshes start in the
/// same frame).
fn vertex_error(a: &Mesh, b: &Mesh) -> f64 {
    let c = |m: &Mesh| {
        let mut s = [0.0; 3];
        for p in &m.vertices {
            for k in 0..3 {
                s[k] += p[k] / m.n_vertices() as f64;
            }
        }
        s
    };
    let (ca, cb) = (c(a), c(b));
    let s: f64 = a.vertices.iter().zip(&b.vertices).map(|(p, q)| (0..3).map(|k| (p[k] - ca[k] - q[k] + cb[k]).powi(2)).sum::<f64>()).sum();
    (s / a.n_vertices() as f64).sqrt()
}

fn diag(m: &Mesh) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in &m.vertices {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn scaled_copy_gives_four_times_the_squared_lengths() {
    let d = tmpdir("scaled");
    let m1 = fmcore::shape::primitives::icosphere(3);
    let m2 = m1.scaled(2.0);
    let (a, b) = (d.path().join("a.off"), d.path().join("b.off"));
    write_mesh_off(&a, &m1);
    write_mesh_off(&b, &m2);
    let (a, b) = (a.to_string_lossy().into_owned(), b.to_string_lossy().into_owned());
    let (sd, l) = (d.p("sd.npz"), d.p("L.npz"));
    ok(SD, &["--hat", &a, &b, "-o", &sd]);
    ok(SFO, &[&a, &sd, "--lengths-out", &l]);
    let (_, _, x, _) = read_lengths(&l);
    let topo = EdgeTopology::new(&m1).unwrap();
    let x4: Vec<f64> = topo.squared_lengths(&m1).iter().map(|v| 4.0 * v).collect();
    let e = max_rel(&x, &x4);
    assert!(e < 1e-10, "{e:e}");
}

#[test]
fn bad_input_is_one_line() {
    let d = tmpdir("bad");
    let (s2, s3) = (fmcore::shape::primitives::icosphere(2), fmcore::shape::primitives::icosphere(3));
    let (a, b) = (d.path().join("a.off"), d.path().join("b.off"));
    write_mesh_off(&a, &s2);
    write_mesh_off(&b, &s3);
    let (a, b) = (a.to_string_lossy().into_owned(), b.to_string_lossy().into_owned());
    let sd = d.p("sd.npz");
    let e = fails(SD, &["--hat", &a, &b, "-o", &sd]);
    assert!(e.contains("faces differ"), "{e}");
    assert!(!Path::new(&sd).exists());
    // Same vertex count, other faces.
    let mut flipped = s2.clone();
    flipped.faces.swap(0, 1);
    let c = d.path().join("c.off");
    write_mesh_off(&c, &flipped);
    let c = c.to_string_lossy().into_owned();
    fails(SD, &["--hat", &a, &c, "-o", &sd]);
    // Wrong sizes and wrong faces for fm-shape-from-sd.
    ok(SD, &["--hat", &a, &a, "-o", &sd]);
    let e = fails(SFO, &[&b, &sd, "--lengths-out", &d.p("L.npz")]);
    assert!(e.contains("vertices"), "{e}");
    let e = fails(SFO, &[&c, &sd, "--lengths-out", &d.p("L.npz")]);
    assert!(e.contains("faces differ"), "{e}");
    // Not a full-information file.
    let mut z = fmcore::io::npy::NpzOut::new();
    z.add("area", fmcore::io::npy::npy_f64(&[1, 1], &[1.0]));
    std::fs::write(d.p("plain.npz"), z.to_bytes().unwrap()).unwrap();
    let e = fails(SFO, &[&a, &d.p("plain.npz"), "--lengths-out", &d.p("L.npz")]);
    assert!(e.contains("hat"), "{e}");
    assert!(!Path::new(&d.p("L.npz")).exists());
    // No output asked.
    let (code, _, _) = run_code(SFO, [&a, &sd]);
    assert_ne!(code, 0);
}

/// Reduced basis (Boscaini et al. 2015): FAUST 6890 tr_reg_000 -> tr_reg_010 (identity map),
/// semican operators at k = 10, 20, 40, 100 L-BFGS iterations with the default pull towards
/// shape 1: the mean relative edge-length error decreases as k grows, and stays below shape 1's.
#[test]
fn faust_000_to_010_reduced_basis() {
    let faust = shared_data("faust_6890");
    let (p1, p2) = (faust.join("tr_reg_000.off").display().to_string(), faust.join("tr_reg_010.off").display().to_string());
    if !Path::new(&p1).exists() || !Path::new(&p2).exists() {
        eprintln!("skipped: {} is absent", faust.display());
        return;
    }
    const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");
    let d = tmpdir("reduced");
    let (s1, s2) = (d.p("s1.npz"), d.p("s2.npz"));
    ok(EIGS, &[&p1, "-k", "40", "-q", "-o", &s1]);
    ok(EIGS, &[&p2, "-k", "4", "-q", "-o", &s2]);
    let (m1, m2) = (load_mesh(&p1), load_mesh(&p2));
    let n = m1.n_vertices();
    let ids: Vec<i64> = (0..n as i64).collect();
    d.write("id.npy", fmcore::io::npy::npy_i64(&[n], &ids));
    let topo = EdgeTopology::new(&m1).unwrap();
    let truth: Vec<f64> = topo.squared_lengths(&m2).iter().map(|v| v.sqrt()).collect();
    let mean_rel = |l: &[f64]| l.iter().zip(&truth).map(|(a, b)| ((a - b) / b).abs()).sum::<f64>() / l.len() as f64;
    let start = mean_rel(&topo.squared_lengths(&m1).iter().map(|v| v.sqrt()).collect::<Vec<_>>());
    let ks = [10usize, 20, 40];
    for k in ks {
        ok(SD, &[&s1, &s2, "--p2p", &d.p("id.npy"), "--type", "semican", "-k", &k.to_string(), "-q", "-o", &d.p(&format!("sd{k}.npz"))]);
    }
    let t = std::time::Instant::now();
    let logs: Vec<String> = std::thread::scope(|sc| {
        let hs: Vec<_> = ks
            .iter()
            .map(|&k| {
                let (sd, l, s1, p1) = (d.p(&format!("sd{k}.npz")), d.p(&format!("L{k}.npz")), s1.clone(), p1.clone());
                sc.spawn(move || ok(SFO, &[&p1, &sd, "--spectrum", &s1, "--fit-iters", "100", "--lengths-out", &l, "--threads", "1"]))
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let secs = t.elapsed().as_secs_f64();
    let errs: Vec<f64> = ks.iter().map(|k| mean_rel(&read_lengths(&d.p(&format!("L{k}.npz"))).1)).collect();
    eprintln!("FAUST 6890 000->010 reduced basis: mean rel edge error shape 1 {start:.5}, k = {ks:?}: {errs:.5?} ({secs:.1} s for the three fits in parallel); {}", logs.join(" "));
    assert!(errs[0] < start, "{errs:?} vs start {start}");
    for w in errs.windows(2) {
        assert!(w[1] < w[0], "the error does not decrease with k: {errs:?}");
    }
    // A reduced SD without --spectrum: a one-line error.
    let err = fails(SFO, &[&p1, &d.p("sd10.npz"), "--lengths-out", &d.p("x.npz")]);
    assert!(err.contains("--spectrum"), "{err}");
}
