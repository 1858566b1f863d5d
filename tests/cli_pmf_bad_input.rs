//! fm-pmf and fm-geodesic on bad input: a one-line error naming the file and the problem, exit 1
//! (2 for usage), no panic, no output file left behind. Plus good-input smoke checks.

use fmcore::io::npy::{npy_f64, npy_i64, read_npy_f64, read_npy_i64};
use fmcore::io::mesh::write_off;
use fmcore::shape::primitives::{icosphere, two_spheres};
use std::path::PathBuf;

mod common;

use common::{run, tmpdir, triangle_off_with_face_index, TempDir};

const PMF: &str = env!("CARGO_BIN_EXE_fm-pmf");
const GEO: &str = env!("CARGO_BIN_EXE_fm-geodesic");

struct Case {
    d: TempDir,
}

impl Case {
    fn new(name: &str) -> Case {
        let d = tmpdir(name);
        let s2 = icosphere(2); // 162 vertices
        std::fs::write(d.join("a.off"), write_off(&s2)).unwrap();
        std::fs::write(d.join("b.off"), write_off(&icosphere(1))).unwrap(); // 42 vertices
        std::fs::write(d.join("two.off"), write_off(&two_spheres(1))).unwrap(); // 84, 2 components
        let id: Vec<i64> = (0..162).collect();
        std::fs::write(d.join("id.npy"), npy_i64(&[162], &id)).unwrap();
        let mut oob = id.clone();
        oob[7] = 500;
        std::fs::write(d.join("oob.npy"), npy_i64(&[162], &oob)).unwrap();
        let mut neg = id.clone();
        neg[3] = -1;
        std::fs::write(d.join("neg.npy"), npy_i64(&[162], &neg)).unwrap();
        std::fs::write(d.join("short.npy"), npy_i64(&[42], &id[..42])).unwrap();
        let id84: Vec<i64> = (0..84).collect();
        std::fs::write(d.join("id84.npy"), npy_i64(&[84], &id84)).unwrap();
        std::fs::write(d.join("float.npy"), npy_f64(&[162], &vec![0.5; 162])).unwrap();
        std::fs::write(d.join("bad.off"), triangle_off_with_face_index(9)).unwrap();
        std::fs::write(d.join("src_oob.npy"), npy_i64(&[2], &[0, 162])).unwrap();
        Case { d }
    }
    fn p(&self, f: &str) -> String {
        self.d.p(f)
    }
    /// Run, expect failure with `code` and a one-line stderr containing every `needle`; the
    /// output file must not exist.
    fn fails(&self, bin: &str, args: &[&str], code: i32, needles: &[&str]) {
        let out = self.p("out.npy");
        let _ = std::fs::remove_file(&out);
        let mut a: Vec<String> = args.iter().map(|s| if s.ends_with(".off") || s.ends_with(".npy") { self.p(s) } else { s.to_string() }).collect();
        a.extend(["-o".into(), out.clone()]);
        let r = run(bin, &a);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(code), "{args:?}: {err}");
        if !err.starts_with("error:") {
            // (clap's own usage errors are multi-line with a usage hint; ours are one line)
            assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: not one line: {err}");
        }
        assert!(!err.contains("panicked"), "{err}");
        for n in needles {
            assert!(err.contains(n), "{args:?}: '{n}' not in: {err}");
        }
        assert!(!PathBuf::from(&out).exists(), "{args:?}: output left behind");
    }
}

#[test]
fn pmf_bad_maps() {
    let c = Case::new("maps");
    c.fails(PMF, &["a.off", "a.off", "oob.npy"], 1, &["oob.npy", "map entry 7 is 500", "out of range"]);
    c.fails(PMF, &["a.off", "a.off", "neg.npy"], 1, &["neg.npy", "map entry 3 is -1"]);
    // Vertex counts that do not fit the map.
    c.fails(PMF, &["a.off", "a.off", "short.npy"], 1, &["short.npy", "has 42 entries", "162 vertices"]);
    c.fails(PMF, &["b.off", "a.off", "id.npy"], 1, &["id.npy", "out of range for shape 1 with 42 vertices"]);
    c.fails(PMF, &["a.off", "a.off", "float.npy"], 1, &["float.npy"]);
    c.fails(PMF, &["a.off", "a.off", "missing.npy"], 1, &["missing.npy", "cannot read"]);
}

#[test]
fn pmf_bad_meshes_and_options() {
    let c = Case::new("meshes");
    c.fails(PMF, &["two.off", "two.off", "id84.npy"], 1, &["two.off", "2 connected components"]);
    c.fails(PMF, &["bad.off", "a.off", "id.npy"], 1, &["bad.off"]);
    c.fails(PMF, &["a.off", "a.off", "id.npy", "--sigma", "0"], 2, &["--sigma"]);
    c.fails(PMF, &["a.off", "a.off", "id.npy", "--sigma-decay", "1.5"], 2, &["--sigma-decay"]);
    c.fails(PMF, &["a.off", "a.off", "id.npy", "--iters", "0"], 2, &["--iters"]);
    c.fails(PMF, &["a.off", "a.off", "id.npy", "--samples", "0"], 2, &["--samples"]);
}

#[test]
fn geodesic_bad_input() {
    let c = Case::new("geo");
    c.fails(GEO, &["a.off", "--sources", "src_oob.npy"], 1, &["src_oob.npy", "vertex 162, out of range"]);
    c.fails(GEO, &["a.off", "--sources", "float.npy"], 1, &["float.npy"]);
    c.fails(GEO, &["bad.off", "--all"], 1, &["bad.off"]);
    c.fails(GEO, &["a.off"], 2, &["--sources"]);
}

#[test]
fn good_inputs() {
    let c = Case::new("good");
    // PMF from the identity on a sphere stays a permutation; the report says full mode.
    let (out, rep) = (c.p("o.npy"), c.p("r.json"));
    let r = run(PMF, [&c.p("a.off"), &c.p("a.off"), &c.p("id.npy"), "-o", &out, "--report", &rep]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let p = read_npy_i64(&std::fs::read(&out).unwrap()).unwrap().data;
    let mut s = p.clone();
    s.sort();
    assert_eq!(s, (0..162).collect::<Vec<i64>>());
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&rep).unwrap()).unwrap();
    assert_eq!(j["mode"], "full");
    assert_eq!(j["bijective"], true);
    // Samples mode on unequal meshes: a map of the right length and range.
    let r = run(PMF, [&c.p("b.off"), &c.p("a.off"), &c.p("id.npy"), "-o", &out, "--report", &rep]);
    // id.npy has values up to 161 but b.off has 42 vertices: must fail cleanly...
    assert_eq!(r.status.code(), Some(1));
    let m: Vec<i64> = (0..162).map(|i| i % 42).collect();
    std::fs::write(c.p("m.npy"), npy_i64(&[162], &m)).unwrap();
    let r = run(PMF, [&c.p("b.off"), &c.p("a.off"), &c.p("m.npy"), "-o", &out, "--report", &rep]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let p = read_npy_i64(&std::fs::read(&out).unwrap()).unwrap().data;
    assert_eq!(p.len(), 162);
    assert!(p.iter().all(|&v| (0..42).contains(&v)));
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&rep).unwrap()).unwrap();
    assert_eq!(j["mode"], "samples");
    assert_eq!(j["points"], 42);
    // Geodesics on two spheres: +inf across components, shape (n, s).
    let r = run(GEO, [&c.p("two.off"), "--all", "--quiet", "-o", &out]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let d = read_npy_f64(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(d.shape, vec![84, 84]);
    assert_eq!(d.data[0], 0.0);
    assert!(d.data[50].is_infinite()); // D[0, 50]: different spheres
    assert!(d.data[5].is_finite() && d.data[5] > 0.0);
}
