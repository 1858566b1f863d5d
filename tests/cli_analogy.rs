//! Shape analogies with `fm-shapediff --hat` and `fm-shape-from-sd --analogy` (course figure 5.4:
//! apply the difference between A and B to C), tested against shapes built to be the answer:
//! - spheres: A a sphere, B the same with a Gaussian bump, C a scaled copy of A (the analogy
//!   is then exact: X = s B) and an ellipsoid (C bumped the same way is the truth; the
//!   synthesised X has its largest displacement at the bump and is much closer to the truth than
//!   C itself). (An open cylinder was tried first: its free ends flare in the embedding, which
//!   then misses the bump even when the metric is exact.)
//! - FAUST 6890: A = tr_reg_000, B = tr_reg_00p (subject 0, pose p), C = tr_reg_010 (subject 1,
//!   pose 0): X against tr_reg_01p (subject 1 in pose p), after a rigid alignment;
//! - bad input: A and C with different faces, an SD that is not full-information.

mod common;

use common::{load_mesh, shared_data, tmpdir, write_mesh_off};
use fmcore::Mesh;
use std::path::Path;

const SFO: &str = env!("CARGO_BIN_EXE_fm-shape-from-sd");
const SD: &str = env!("CARGO_BIN_EXE_fm-shapediff");

use common::{fails_one_line as fails, ok_stderr as ok};

/// The bump: a radial factor 1 + 0.3 exp(-angle(p, (1, 0, 0))^2 / 0.35^2) on the unit sphere's
/// directions.
fn bump(p: [f64; 3]) -> f64 {
    let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    let ang = (p[0] / n).clamp(-1.0, 1.0).acos();
    0.3 * (-(ang * ang) / (0.35 * 0.35)).exp()
}

/// The icosphere (level 3, 642 vertices) mapped by `f(p, 1 + bump(p))`.
fn sphere(f: &dyn Fn([f64; 3], f64) -> [f64; 3]) -> Mesh {
    let s = fmcore::shape::primitives::icosphere(3);
    Mesh::new(s.vertices.iter().map(|&p| f(p, 1.0 + bump(p))).collect(), s.faces.clone())
}

/// RMS vertex distance of `a` to `b` after the rigid motion of `a` that best fits `b`.
fn aligned_rms(a: &Mesh, b: &Mesh) -> (f64, Vec<[f64; 3]>) {
    let w = vec![1.0; a.n_vertices()];
    let (r, t) = fmcore::fmap::extrinsic::rigid_fit(&a.vertices, &b.vertices, &w).unwrap();
    let moved: Vec<[f64; 3]> = a.vertices.iter().map(|p| std::array::from_fn(|i| (0..3).map(|j| r[i][j] * p[j]).sum::<f64>() + t[i])).collect();
    let s: f64 = moved.iter().zip(&b.vertices).map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>()).sum();
    ((s / a.n_vertices() as f64).sqrt(), moved)
}

fn write(d: &common::TempDir, name: &str, m: &Mesh) -> String {
    let p = d.path().join(name);
    write_mesh_off(&p, m);
    p.to_string_lossy().into_owned()
}

#[test]
fn sphere_bump_analogy() {
    let d = tmpdir("analogy-sphere");
    let a = sphere(&|p, _| p);
    let b = sphere(&|p, g| p.map(|v| v * g));
    let (pa, pb) = (write(&d, "a.off", &a), write(&d, "b.off", &b));
    let sd = d.p("sd.npz");
    ok(SD, &["--hat", &pa, &pb, "-o", &sd]);
    // Exact case: C = 1.3 A, X = 1.3 B.
    let pc = write(&d, "c.off", &a.scaled(1.3));
    let (x, l) = (d.p("x.off"), d.p("L.npz"));
    ok(SFO, &[&pc, &sd, "--analogy", &pa, "-o", &x, "--lengths-out", &l, "-q"]);
    let (e_exact, _) = aligned_rms(&load_mesh(&x), &b.scaled(1.3));
    let topo = fmcore::collection::shape_from_operators::EdgeTopology::new(&a).unwrap();
    let got = fmcore::io::npy::NpzIn::from_bytes(std::fs::read(&l).unwrap()).unwrap().req_f64("squared_lengths").unwrap().data;
    let want = topo.squared_lengths(&b.scaled(1.3));
    let e_len = got.iter().zip(&want).map(|(g, w)| ((g - w) / w).abs()).fold(0.0, f64::max);
    // An ellipsoid (1, 1, 1.4): the truth is C with the same relative radial bump.
    let c2 = sphere(&|p, _| [p[0], p[1], 1.4 * p[2]]);
    let truth = sphere(&|p, g| [g * p[0], g * p[1], 1.4 * g * p[2]]);
    let pc2 = write(&d, "c2.off", &c2);
    let x2 = d.p("x2.off");
    let t = std::time::Instant::now();
    let log = ok(SFO, &[&pc2, &sd, "--analogy", &pa, "-o", &x2]);
    let secs = t.elapsed().as_secs_f64();
    let xm = load_mesh(&x2);
    let (e_x, moved) = aligned_rms(&xm, &truth);
    let (e_c, _) = aligned_rms(&c2, &truth);
    // Where is the bump of X? The vertex displaced most from C (X aligned on the truth, whose
    // unbumped part is C's).
    let disp: Vec<f64> = moved.iter().zip(&c2.vertices).map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>().sqrt()).collect();
    let vmax = (0..disp.len()).max_by(|&i, &j| disp[i].total_cmp(&disp[j])).unwrap();
    let dir = a.vertices[vmax];
    let ang = dir[0].clamp(-1.0, 1.0).acos();
    eprintln!(
        "sphere analogy: C = 1.3 A: squared lengths max rel {e_len:.2e}, embedding RMS vs 1.3 B {e_exact:.2e}; C = ellipsoid (1, 1, 1.4): RMS X vs bumped C {e_x:.4}, C vs bumped C {e_c:.4} (ratio {:.3}); largest displacement {:.3} (truth 0.3) at {ang:.3} rad from the bump centre; {secs:.2} s under load; {log}",
        e_x / e_c,
        disp[vmax]
    );
    // The metric is exact; its embedding (from C's positions, a non-convex closed surface) is
    // not unique: measured 1.2e-2 RMS (bump 0.39 high) with an edge-length energy of 1e-19.
    assert!(e_len < 1e-9, "C = 1.3 A: squared lengths {e_len:e}");
    assert!(e_exact < 0.05, "C = 1.3 A: embedding {e_exact:e}");
    // Measured ratio 0.61 (the face-wise transport scales the bump's slopes with C's stretch).
    assert!(e_x < 0.75 * e_c, "X {e_x} vs C {e_c}");
    assert!(ang < 0.15, "largest displacement {ang} rad from the bump centre");
    assert!((disp[vmax] - 0.3).abs() < 0.1, "bump height {}", disp[vmax]);
}

#[test]
fn faust_pose_analogy() {
    let faust = shared_data("faust_6890");
    let p = |i: usize| faust.join(format!("tr_reg_{i:03}.off")).display().to_string();
    let pose = 3;
    let (pa, pb, pc, pt) = (p(0), p(pose), p(10), p(10 + pose));
    if ![&pa, &pb, &pc, &pt].iter().all(|f| Path::new(f).exists()) {
        eprintln!("skipped: {} is absent", faust.display());
        return;
    }
    let d = tmpdir("analogy-faust");
    let sd = d.p("sd.npz");
    ok(SD, &["--hat", &pa, &pb, "-o", &sd]);
    let (xc, xb) = (d.p("x_from_c.off"), d.p("x_from_b.off"));
    let t = std::time::Instant::now();
    let (log_c, log_b) = std::thread::scope(|sc| {
        let h = sc.spawn(|| ok(SFO, &[&pc, &sd, "--analogy", &pa, "-o", &xc, "--threads", "1"]));
        let lb = ok(SFO, &[&pc, &sd, "--analogy", &pa, "--init", &pb, "-o", &xb, "--threads", "1"]);
        (h.join().unwrap(), lb)
    });
    let t_c = t.elapsed().as_secs_f64();
    let (mb, mc, mt) = (load_mesh(&pb), load_mesh(&pc), load_mesh(&pt));
    let (e_xc, _) = aligned_rms(&load_mesh(&xc), &mt);
    let (e_xb, _) = aligned_rms(&load_mesh(&xb), &mt);
    let (e_c, _) = aligned_rms(&mc, &mt);
    let (e_b, _) = aligned_rms(&mb, &mt);
    eprintln!(
        "FAUST analogy 000 : 00{pose} :: 010 : X vs 01{pose} (RMS after rigid alignment, m): X from C {e_xc:.4}, X from B (--init) {e_xb:.4}; C {e_c:.4}, B {e_b:.4}; {t_c:.1} s for both in parallel under load; {log_c} {log_b}"
    );
    assert!(e_xb < e_b && e_xb < e_c, "X (init B) {e_xb} vs B {e_b}, C {e_c}");
    assert!(e_xc < e_c, "X (init C) {e_xc} vs C {e_c}");
    // Bad input: C on other faces than A.
    let mut other = mc.clone();
    other.faces.swap(0, 1);
    let po = write(&d, "other.off", &other);
    let e = fails(SFO, &[&pc, &sd, "--analogy", &po, "-o", &d.p("y.off")]);
    assert!(e.contains("faces differ"), "{e}");
    assert!(!Path::new(&d.p("y.off")).exists());
}

#[test]
fn analogy_bad_input() {
    let d = tmpdir("analogy-bad");
    let a = sphere(&|p, _| p);
    let pa = write(&d, "a.off", &a);
    let sd = d.p("sd.npz");
    ok(SD, &["--hat", &pa, &pa, "-o", &sd]);
    // A on other faces than C (and the SD).
    let mut other = a.clone();
    other.faces.swap(0, 1);
    let po = write(&d, "other.off", &other);
    let e = fails(SFO, &[&pa, &sd, "--analogy", &po, "-o", &d.p("x.off")]);
    assert!(e.contains("faces differ") && e.contains("other.off"), "{e}");
    // C on other faces than the SD.
    let e = fails(SFO, &[&po, &sd, "--analogy", &pa, "-o", &d.p("x.off")]);
    assert!(e.contains("faces differ"), "{e}");
    // --init on other faces.
    let e = fails(SFO, &[&pa, &sd, "--analogy", &pa, "--init", &po, "-o", &d.p("x.off")]);
    assert!(e.contains("--init"), "{e}");
    // Not a full-information SD.
    let mut z = fmcore::io::npy::NpzOut::new();
    z.add("area", fmcore::io::npy::npy_f64(&[1, 1], &[1.0]));
    z.add("conformal", fmcore::io::npy::npy_f64(&[1, 1], &[1.0]));
    std::fs::write(d.p("plain.npz"), z.to_bytes().unwrap()).unwrap();
    let e = fails(SFO, &[&pa, &d.p("plain.npz"), "--analogy", &pa, "-o", &d.p("x.off")]);
    assert!(e.contains("--hat"), "{e}");
    assert!(!Path::new(&d.p("x.off")).exists());
}
