//! End-to-end tests of fm-network (course 5.2; pyFM's FMN):
//! - repair: 5 copies of the FAUST_r mesh tr_reg_000, each with its vertices permuted (the
//!   permutations are the exact maps), every ordered pair an edge given as a point map, one
//!   edge's map replaced by a random permutation. The network's point maps are the true ones on
//!   every pair, the corrupted edge included, and its functional maps are cycle-consistent;
//!   the same with Consistent ZoomOut;
//! - bad input: an edge naming a missing shape, a C_ij of the wrong size, a disconnected graph:
//!   one-line errors naming the file, exit 1, no outputs.

mod common;

use common::{assert_one_line_error, load_mesh, tmpdir, MESH0};
use faer::Mat;
use fmcore::io::npy::{npy_i64, npy_mat, read_npy_i64, read_npy_mat};
use fmcore::{Mesh, Spectrum};
use std::path::Path;

const BIN: &str = env!("CARGO_BIN_EXE_fm-network");
const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");

fn rnd(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64
}

fn perm(n: usize, seed: &mut u64) -> Vec<usize> {
    let mut p: Vec<usize> = (0..n).collect();
    for a in (1..n).rev() {
        let b = (rnd(seed) * (a + 1) as f64) as usize % (a + 1);
        p.swap(a, b);
    }
    p
}

/// The spectrum of the mesh with its vertices reordered: new vertex v is old vertex sig[v].
fn permuted(s: &Spectrum, sig: &[usize]) -> Spectrum {
    let mut inv = vec![0; sig.len()];
    for (v, &u) in sig.iter().enumerate() {
        inv[u] = v;
    }
    let mesh = s.mesh.as_ref().map(|m| {
        Mesh::new(sig.iter().map(|&u| m.vertices[u]).collect(), m.faces.iter().map(|f| [inv[f[0]], inv[f[1]], inv[f[2]]]).collect())
    });
    Spectrum {
        evals: s.evals.clone(),
        evecs: Mat::from_fn(s.n(), s.k(), |v, c| s.evecs[(sig[v], c)]),
        mass: sig.iter().map(|&u| s.mass[u]).collect(),
        mesh,
    }
}

/// p2p_ij (for each vertex of j, a vertex of i) between permuted copies.
fn true_p2p(sig: &[Vec<usize>], i: usize, j: usize) -> Vec<usize> {
    let mut inv = vec![0; sig[i].len()];
    for (v, &u) in sig[i].iter().enumerate() {
        inv[u] = v;
    }
    sig[j].iter().map(|&u| inv[u]).collect()
}

fn write_i64(p: &Path, v: &[usize]) {
    let d: Vec<i64> = v.iter().map(|&x| x as i64).collect();
    std::fs::write(p, npy_i64(&[d.len()], &d)).unwrap();
}

fn read_p2p(p: &Path) -> Vec<usize> {
    read_npy_i64(&std::fs::read(p).unwrap()).unwrap().into_vec1("p2p").unwrap().into_iter().map(|x| x as usize).collect()
}

fn run(args: &[&str]) -> (i32, String) {
    let o = std::process::Command::new(BIN).args(args).output().unwrap();
    (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stderr).into_owned())
}

struct Copies {
    dir: common::TempDir,
    mesh: Mesh,
    sig: Vec<Vec<usize>>,
    n: usize,
}

/// 5 permuted copies of tr_reg_000 (k = 40 eigenpairs) and a complete edge list of point
/// maps with edge `bad` corrupted.
fn copies(name: &str, bad: (usize, usize)) -> Copies {
    let dir = tmpdir(name);
    let base = dir.p("base.npz");
    let o = std::process::Command::new(EIGS).args([MESH0, "-k", "40", "-o", &base, "-q"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = Spectrum::from_npz(std::fs::read(&base).unwrap()).unwrap();
    let n = s.n();
    assert_eq!(n, load_mesh(MESH0).n_vertices());
    let mut seed = 42;
    let mut sig = vec![(0..n).collect::<Vec<usize>>()];
    for _ in 1..5 {
        sig.push(perm(n, &mut seed));
    }
    let mut list = String::new();
    for (i, sg) in sig.iter().enumerate() {
        std::fs::write(dir.join(format!("s{i}.npz")), permuted(&s, sg).to_npz().unwrap()).unwrap();
        list.push_str(&format!("s{i}.npz\n"));
    }
    std::fs::write(dir.join("shapes.txt"), list).unwrap();
    let mut edges = String::from("# i j p2p_ij\n");
    for i in 0..5 {
        for j in 0..5 {
            if i != j {
                let p = if (i, j) == bad { perm(n, &mut seed) } else { true_p2p(&sig, i, j) };
                write_i64(&dir.join(format!("in_{i}_{j}.npy")), &p);
                edges.push_str(&format!("{i} {j} in_{i}_{j}.npy\n"));
            }
        }
    }
    std::fs::write(dir.join("edges.txt"), edges).unwrap();
    Copies { dir, sig, n, mesh: load_mesh(MESH0) }
}

/// The mean Euclidean distance (relative to the bounding-box diagonal of the mesh) between
/// the images of the network's p2p_ij and the true ones (the copies share their geometry), and
/// the fraction of exactly right vertices.
fn error(c: &Copies, p: &[usize], i: usize, j: usize) -> (f64, f64) {
    let t = true_p2p(&c.sig, i, j);
    assert_eq!(p.len(), c.n);
    let v = &c.mesh.vertices;
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for x in v {
        for a in 0..3 {
            lo[a] = lo[a].min(x[a]);
            hi[a] = hi[a].max(x[a]);
        }
    }
    let diag = ((0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>()).sqrt();
    let base = |u: usize| v[c.sig[i][u]];
    let d: f64 = p.iter().zip(&t).map(|(&a, &b)| (0..3).map(|x| (base(a)[x] - base(b)[x]).powi(2)).sum::<f64>().sqrt()).sum();
    (d / c.n as f64 / diag, p.iter().zip(&t).filter(|(a, b)| a == b).count() as f64 / c.n as f64)
}

fn out_error(c: &Copies, out: &Path, i: usize, j: usize) -> (f64, f64) {
    error(c, &read_p2p(&out.join(format!("p2p_{i}_{j}.npy"))), i, j)
}

fn report(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap()
}

#[test]
fn the_network_repairs_a_corrupted_edge_between_permuted_copies() {
    let bad = (1, 3);
    let c = copies("repair", bad);
    let (sh, ed, out) = (c.dir.p("shapes.txt"), c.dir.p("edges.txt"), c.dir.p("out"));
    let (code, err) = run(&["--shapes", &sh, "--edges", &ed, "-k", "20", "-o", &out]);
    assert_eq!(code, 0, "{err}");
    let out = Path::new(&out);
    // The input edge was wrong almost everywhere; every output map is right on (nearly) every
    // vertex, the corrupted pair and pairs in the opposite direction included.
    let before = error(&c, &read_p2p(&c.dir.join("in_1_3.npy")), 1, 3);
    assert!(before.0 > 0.2 && before.1 < 0.01, "{before:?}");
    let mut worst = (0.0f64, 1.0f64);
    for i in 0..5 {
        for j in 0..5 {
            if i != j {
                let e = out_error(&c, out, i, j);
                worst = (worst.0.max(e.0), worst.1.min(e.1));
            }
        }
    }
    eprintln!("corrupted edge before {before:?}; network: worst pair {worst:?}, edge (1,3) {:?}", out_error(&c, out, 1, 3));
    assert!(worst.0 < 0.02, "worst pair error {worst:?}");
    // Latent maps (CCLB of full size): exactly cycle-consistent, and the identity here
    // up to the corruption's pull (C_ij = I for permuted copies).
    let r = report(out);
    assert!(r["output_cycles"]["max"].as_f64().unwrap() < 1e-8, "{}", r["output_cycles"]);
    assert!(r["input_cycles"]["mean"].as_f64().unwrap() > 0.01, "{}", r["input_cycles"]);
    assert_eq!(r["output_cycles"]["count"].as_u64().unwrap(), 20); // 10 triples, 2 orientations
    let cij = read_npy_mat(&std::fs::read(out.join("C_3_1.npy")).unwrap(), "C").unwrap();
    assert_eq!(cij.shape(), (20, 20));
    let bad_edge = r["edges"].as_array().unwrap().iter().find(|e| e["i"] == 1 && e["j"] == 3).unwrap();
    assert!(bad_edge["p2p_changed"].as_f64().unwrap() > 0.99, "{bad_edge}");
    let cz = fmcore::io::npy::NpzIn::from_bytes(std::fs::read(out.join("cclb.npz")).unwrap()).unwrap();
    assert!(cz.has("cclb") && cz.has("evals") && cz.has("clb"));
    assert!(out.join("csd.npz").exists());

    // Consistent ZoomOut 10 -> 30 (step 5, FPS subsample of 1000 vertices): the same repair,
    // the maps at size 30 and nearly the identity.
    let out2 = c.dir.p("out2");
    let (code, err) = run(&["--shapes", &sh, "--edges", &ed, "-k", "10", "--zoomout-iters", "4", "--step", "5", "--subsample", "1000", "-o", &out2]);
    assert_eq!(code, 0, "{err}");
    let out2 = Path::new(&out2);
    for (i, j) in [(1, 3), (3, 1), (0, 4), (2, 1)] {
        let e = out_error(&c, out2, i, j);
        eprintln!("Consistent ZoomOut ({i},{j}): {e:?}");
        assert!(e.0 < 0.005 && e.1 > 0.8, "({i},{j}) {e:?}");
    }
    let c13 = read_npy_mat(&std::fs::read(out2.join("C_1_3.npy")).unwrap(), "C").unwrap();
    assert_eq!(c13.shape(), (30, 30));
    let dev = (0..30).flat_map(|a| (0..30).map(move |b| (a, b))).map(|(a, b)| (c13[(a, b)] - if a == b { 1.0 } else { 0.0 }).abs()).fold(0.0, f64::max);
    assert!(dev < 0.05, "C_1_3 deviates from I by {dev}");
    let r2 = report(out2);
    assert_eq!(r2["zoomout"].as_array().unwrap().len(), 4);
    assert_eq!(r2["k_out"].as_u64().unwrap(), 30);
}

#[test]
fn bad_networks_fail_with_one_line_and_write_nothing() {
    let d = tmpdir("bad");
    let base = d.p("s0.npz");
    let o = std::process::Command::new(EIGS).args([common::data_path("faust_r/tr_reg_000.off").to_str().unwrap(), "-k", "12", "-o", &base, "-q"]).output().unwrap();
    assert!(o.status.success());
    std::fs::copy(&base, d.join("s1.npz")).unwrap();
    std::fs::copy(&base, d.join("s2.npz")).unwrap();
    std::fs::copy(&base, d.join("s3.npz")).unwrap();
    std::fs::write(d.join("shapes.txt"), "s0.npz\ns1.npz\ns2.npz\ns3.npz\n").unwrap();
    let eye = Mat::<f64>::identity(10, 10);
    std::fs::write(d.join("c.npy"), npy_mat(eye.as_ref())).unwrap();
    std::fs::write(d.join("small.npy"), npy_mat(Mat::<f64>::identity(6, 6).as_ref())).unwrap();
    let cases: [(&str, &str, &str); 7] = [
        ("e6.txt", "0 1 c.npy -2\n", "line 1: weight '-2' is not a finite non-negative number"),
        ("e7.txt", "0 1 c.npy\n0 1 c.npy\n", "line 2: edge 0 1 is given twice"),
        ("e1.txt", "0 1 c.npy\n1 7 c.npy\n", "line 2: shape 7 does not exist"),
        ("e2.txt", "0 1 c.npy\n1 2 small.npy\n2 3 c.npy\n", "small.npy: the map is 6x6 but 10x10 is needed"),
        ("e3.txt", "0 1 c.npy\n1 0 c.npy\n2 3 c.npy\n", "the graph is disconnected: 2 components {0,1} {2,3}"),
        ("e4.txt", "0 1 missing.npy\n", "missing.npy"),
        ("e5.txt", "0 1\n", "line 1: expected `i j FILE [WEIGHT]`"),
    ];
    for (name, text, needle) in cases {
        std::fs::write(d.join(name), text).unwrap();
        let out = d.p(&format!("out_{name}"));
        let (code, err) = run(&["--shapes", &d.p("shapes.txt"), "--edges", &d.p(name), "-k", "10", "-o", &out]);
        assert_eq!(code, 1, "{name}: {err}");
        assert_one_line_error(&err, "fm-network");
        assert!(err.contains(needle), "{name}: {err}");
        assert!(!Path::new(&out).exists(), "{name}: output folder created");
    }
    // A valid one works, and writes every ordered pair.
    std::fs::write(d.join("ok.txt"), "0 1 c.npy\n1 2 c.npy\n2 3 c.npy\n3 0 c.npy\n").unwrap();
    let out = d.p("out_ok");
    let (code, err) = run(&["--shapes", &d.p("shapes.txt"), "--edges", &d.p("ok.txt"), "-k", "10", "-o", &out]);
    assert_eq!(code, 0, "{err}");
    let files = std::fs::read_dir(&out).unwrap().count();
    assert_eq!(files, 12 * 2 + 3);
    // --weights icsm: a 4-cycle has no 3-cycle to weigh the edges by; weights given in the
    // edge list and computed ones exclude each other.
    std::fs::write(d.join("w.txt"), "0 1 c.npy 2\n1 2 c.npy\n2 0 c.npy\n2 3 c.npy\n").unwrap();
    for (edges, code_want, needle) in [("ok.txt", 1, "ok.txt: --weights icsm needs 3-cycles"), ("w.txt", 2, "edge 0 1 has a weight, and --weights icsm computes them")] {
        for extra in [&[][..], &["--zoomout-iters", "1"][..]] {
            let out = d.p(&format!("out_icsm_{edges}"));
            let (sh, ed) = (d.p("shapes.txt"), d.p(edges));
            let mut args = vec!["--shapes", &sh, "--edges", &ed, "-k", "10", "--weights", "icsm", "-o", &out];
            args.extend_from_slice(extra);
            let (code, err) = run(&args);
            assert_eq!(code, code_want, "{edges} {extra:?}: {err}");
            assert_one_line_error(&err, "fm-network");
            assert!(err.contains(needle), "{edges}: {err}");
            assert!(!Path::new(&out).exists());
        }
    }
    // --lowrank: a bad lambda, and no Consistent ZoomOut with it; a valid run writes every pair.
    for (extra, needle) in [(&["--lowrank", "--lowrank-lambda", "0"][..], "--lowrank-lambda must be a positive number"), (&["--lowrank", "--zoomout-iters", "2"][..], "cannot be used with")] {
        let (sh, ed, out) = (d.p("shapes.txt"), d.p("ok.txt"), d.p("out_lowrank_bad"));
        let mut args = vec!["--shapes", &sh, "--edges", &ed, "-k", "10", "-o", &out];
        args.extend_from_slice(extra);
        let (code, err) = run(&args);
        assert_eq!(code, 2, "{extra:?}: {err}");
        assert!(err.contains(needle), "{err}");
        assert!(!Path::new(&out).exists());
    }
    let out = d.p("out_lowrank");
    let (code, err) = run(&["--shapes", &d.p("shapes.txt"), "--edges", &d.p("ok.txt"), "-k", "10", "--lowrank", "-o", &out]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 12 * 2 + 3);
}
