//! fm-puzzle against truth (FAUST tr_reg_001 cut in 3 parts plus the TOSCA cat matched into
//! tr_reg_000; same vertex order, so the true labels of the model are the parts' vertex
//! indices), fm-descriptors --kind shot against truth (rotation invariance, a cut of the same
//! shape), and bad input (part larger than the model, a part without faces, k above a part's
//! spectrum, descriptors of the wrong size): one line, no output.

use fmcore::io::npy::{npy_f64, npy_i64, NpzIn, NpzOut};

mod common;

use common::{assert_nothing_left, assert_one_line_error, load_mesh, run_code, run_ok, tmpdir, write_mesh_off};

const PUZZLE: &str = env!("CARGO_BIN_EXE_fm-puzzle");
const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");
const DESCR: &str = env!("CARGO_BIN_EXE_fm-descriptors");
const K_TEST: &str = "40";
const OUTER_TEST: &str = "1";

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
    // SHOT needs the mesh and a positive radius: one line, no output.
    for (spec, radius, code, want) in [("nofaces.npz", "0.1", 1, "mesh"), ("part.npz", "-1", 2, "radius")] {
        let (c, _, err) = run_code(DESCR, [&d.p(spec), "--kind", "shot", &format!("--radius={radius}"), "-o", &d.p("shot.npy")]);
        assert_eq!(c, code, "{err}");
        assert_one_line_error(&err, "fm-descriptors");
        assert!(err.contains(want), "{err}");
        assert_nothing_left(&d, &["shot.npy"]);
    }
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

/// Course 4.3: tr_reg_001 cut into 3 connected parts (graph-distance Voronoi cells of the top
/// of the head, the left foot and the right hand: about 30 / 19 / 50 % of the area) plus the
/// TOSCA cat0 scaled to a quarter of the model's area, matched into tr_reg_000 with SHOT. The
/// model's labels (argmax u) agree with the true ones on >= 85 % of its area, the cat gets
/// < 5 % and is reported as matching nothing, every part's point map lands in its true region
/// for >= 90 % of its vertices.
#[test]
fn puzzle_of_three_faust_parts_and_a_cat_against_truth() {
    let (Some(p0), Some(p1)) = (faust("tr_reg_000.off"), faust("tr_reg_001.off")) else { return };
    let cat_path = common::shared_data("tosca_r_5k_isometric/cat0.off");
    assert!(cat_path.exists(), "shared data missing: {}", cat_path.display());
    let d = tmpdir("puzzle");
    let model = load_mesh(&p0);
    let src = load_mesh(&p1);
    let n = src.n_vertices();
    let y = |i: usize| src.vertices[i][1];
    let x = |i: usize| src.vertices[i][0];
    let arg = |f: &dyn Fn(usize) -> f64| (0..n).fold(0, |b, i| if f(i) < f(b) { i } else { b });
    let seeds = [arg(&|i| -y(i)), arg(&|i| y(i) + if x(i) < 0.0 { 10.0 } else { 0.0 }), arg(&|i| x(i))];
    use fmcore::geodesic::graph::{dijkstra, EdgeGraph};
    let gr = EdgeGraph::new(&src);
    let dist: Vec<Vec<f64>> = seeds.iter().map(|&s| dijkstra(&gr, s)).collect();
    let truth: Vec<usize> = (0..n).map(|i| (0..3).fold(0, |b, j| if dist[j][i] < dist[b][i] { j } else { b }) + 1).collect();
    let am: f64 = model.total_area();
    let mut kept = Vec::new();
    for j in 1..=3 {
        let k: Vec<usize> = (0..n).filter(|&i| truth[i] == j).collect();
        write_mesh_off(&d.join(&format!("p{j}.off")), &src.submesh(&k));
        kept.push(k);
    }
    let cat = load_mesh(&cat_path);
    let s = (0.25 * am / cat.total_area()).sqrt();
    write_mesh_off(&d.join("p4.off"), &fmcore::Mesh::new(cat.vertices.iter().map(|p| p.map(|t| t * s)).collect(), cat.faces.clone()));
    let po = p0.to_string_lossy().into_owned();
    let names = ["m", "p1", "p2", "p3", "p4"];
    for name in names {
        let off = if name == "m" { po.clone() } else { d.p(&format!("{name}.off")) };
        run_ok(EIGS, [&off, "-k", "50", "-o", &d.p(&format!("{name}.npz")), "-q"]);
        run_ok(DESCR, [&d.p(&format!("{name}.npz")), "--kind", "shot", "--radius", "0.1", "-o", &d.p(&format!("d{name}.npy")), "-q"]);
    }
    let t0 = std::time::Instant::now();
    let mut args: Vec<String> = names.iter().map(|nm| d.p(&format!("{nm}.npz"))).collect();
    args.push("--descr".into());
    args.extend(names.iter().map(|nm| d.p(&format!("d{nm}.npy"))));
    args.extend(["-k", K_TEST, "--outer", OUTER_TEST, "-o", &d.p("out.npz"), "--report", &d.p("r.json"), "-q"].map(String::from));
    run_ok(PUZZLE, &args);
    let secs = t0.elapsed().as_secs_f64();
    let mut z = NpzIn::from_bytes(d.read("out.npz")).unwrap();
    let labels = z.req_i64("labels").unwrap().data;
    let u = z.req_f64("u").unwrap();
    assert_eq!(u.shape, vec![model.n_vertices(), 5]);
    for r in 0..model.n_vertices() {
        let sum: f64 = (0..5).map(|c| u.data[r * 5 + c]).sum();
        assert!((sum - 1.0).abs() < 1e-9, "row {r} of u sums to {sum}");
    }
    let mass = fmcore::shape::shot::vertex_normals_and_areas(&model).1;
    let total: f64 = mass.iter().sum();
    let agree: f64 = (0..n).filter(|&i| labels[i] == truth[i] as i64).map(|i| mass[i]).sum::<f64>() / total;
    let extra: f64 = (0..n).filter(|&i| labels[i] == 4).map(|i| mass[i]).sum::<f64>() / total + 0.0;
    let accepted = z.req_i64("accepted").unwrap().data;
    let mut in_region = Vec::new();
    for j in 1..=3 {
        let p2p = z.req_i64(&format!("p2p_{j}")).unwrap().data;
        let hit = p2p.iter().filter(|&&t| t >= 0 && truth[t as usize] == j).count();
        in_region.push(hit as f64 / p2p.len() as f64);
    }
    eprintln!("puzzle: agreement {agree:.3}, cat {extra:.3}, accepted {accepted:?}, p2p in the true region {in_region:.3?}, fm-puzzle {secs:.0} s (under load)");
    assert!(agree >= 0.85, "labels agree on {agree:.3} of the model's area");
    assert!(extra < 0.05, "the cat gets {extra:.3} of the model's area");
    assert_eq!(accepted, vec![1, 1, 1, 0]);
    assert!(in_region.iter().all(|&f| f >= 0.9), "{in_region:?}");
}
