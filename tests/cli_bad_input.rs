//! Bad input to fm-laplace (and fm-eigs when it is built): one line on stderr naming the file and
//! the problem, exit 1 (2 for usage errors), no output file and no temporary file left behind.
//! Degenerate-but-usable meshes succeed with one warning line per problem.

mod common;

use common::{assert_only, run_stdin as run, stderr, tmpdir, MESH0, TETRAHEDRON_OFF};
use fmcore::io::mesh::write_ply;
use std::path::Path;
use std::process::Command;

const LAPLACE: &str = env!("CARGO_BIN_EXE_fm-laplace");
const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");

/// Write `content` to `dir/name`, run `fm-laplace FILE -o dir/out.npz`, check the failure.
fn expect_fail(dir: &Path, name: &str, content: &[u8], code: i32, message: &str) {
    let p = dir.join(name);
    std::fs::write(&p, content).unwrap();
    let out_path = dir.join("out.npz");
    let o = run(LAPLACE, &[p.to_str().unwrap(), "-o", out_path.to_str().unwrap()], None);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(code), "{name}: {e}");
    assert_eq!(e.lines().count(), 1, "{name}: one line expected: {e:?}");
    assert!(e.ends_with('\n'));
    let want = format!("fm-laplace: {}: {message}", p.display());
    assert!(e.trim_end().starts_with(&want), "{name}:\n  got  {e}  want {want}");
    assert!(o.stdout.is_empty());
    assert_only(dir, &[name]);
    std::fs::remove_file(&p).unwrap();
}

fn mesh0() -> String {
    std::fs::read_to_string(MESH0).unwrap()
}

#[test]
fn malformed_meshes() {
    let dir = tmpdir("malformed");
    let off = mesh0();
    // Line 3 is the first vertex.
    let bad_token = off.replacen("0.2707430124282837", "0.27O7", 1);
    expect_fail(&dir, "bad.off", bad_token.as_bytes(), 1, "line 3: vertex 0: '0.27O7' is not a number");
    let truncated: String = off.lines().take(14).map(|l| format!("{l}\n")).collect();
    expect_fail(&dir, "trunc.off", truncated.as_bytes(), 1, "truncated: expected 4999 vertices, file ends after 12");
    let no_faces: String = off.lines().take(2 + 4999 + 100).map(|l| format!("{l}\n")).collect();
    expect_fail(&dir, "trunc2.off", no_faces.as_bytes(), 1, "truncated: expected 9994 faces, file ends after 100");
    let nan = off.replacen("0.934916615486145", "NaN", 1);
    expect_fail(&dir, "nan.off", nan.as_bytes(), 1, "line 3: vertex 0 has a non-finite coordinate (NaN)");
    // Face lines start at line 5002; make the first face point past the last vertex.
    let mut lines: Vec<String> = off.lines().map(String::from).collect();
    lines[5001] = "3 0 1 4999".into();
    expect_fail(&dir, "range.off", (lines.join("\n") + "\n").as_bytes(), 1,
        "line 5002: face 0 has vertex index 4999 out of range (mesh has 4999 vertices)");
    expect_fail(&dir, "empty.off", b"OFF\n0 0 0\n", 1, "empty mesh (0 vertices, 0 faces)");
    expect_fail(&dir, "zero.off", b"", 1, "empty file (no OFF header)");
    expect_fail(&dir, "header.off", b"OFX\n3 1 0\n", 1, "line 1: not an OFF file (header is 'OFX'");

    // Binary PLY cut in the middle of the faces.
    let mesh = fmcore::io::mesh::read_mesh(off.as_bytes(), "a.off").unwrap();
    let ply = write_ply(&mesh, None);
    expect_fail(&dir, "trunc.ply", &ply[..ply.len() - 1000], 1, "truncated: expected 9994 faces, data ends after 9917");
    expect_fail(&dir, "trunc2.ply", &ply[..ply.len() / 3], 1, "truncated: expected 4999 vertices, data ends after");
    expect_fail(&dir, "head.ply", b"ply\nformat ascii 1.0\nelement vertex 3\n", 1, "truncated PLY header (no end_header line)");

    // OBJ garbage: text and binary.
    expect_fail(&dir, "garbage.obj", b"this is not a mesh\n", 1, "line 1: unknown OBJ statement 'this'");
    expect_fail(&dir, "binary.obj", &[0x7f, 0x45, 0x4c, 0x46, 0xff, 0x00], 1, "line 1: not a text OBJ file (invalid UTF-8 at byte 4)");
    expect_fail(&dir, "points.obj", b"v 0 0 0\nv 1 0 0\n", 1, "empty mesh (2 vertices, 0 faces)");

    // Unknown extension with unrecognisable content; a known mesh with an unknown extension is fine.
    // .xyz is a point cloud (issue 26): two points are too few for 30 neighbours.
    expect_fail(&dir, "mesh.xyz", b"1 2 3\n4 5 6\n", 1, "the point cloud has 2 points, too few for 30 neighbours");
    expect_fail(&dir, "mesh.vrml", b"#VRML V2.0\n", 1, "unknown mesh format (expected .off, .obj or .ply)");
    let p = dir.join("mesh.data");
    std::fs::write(&p, &ply).unwrap();
    let o = run(LAPLACE, &[p.to_str().unwrap(), "-o", dir.join("L.npz").to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn missing_file_stdin_and_usage() {
    let dir = tmpdir("misc");
    let out = dir.join("out.npz");
    let missing = dir.join("nope.off");
    let o = run(LAPLACE, &[missing.to_str().unwrap(), "-o", out.to_str().unwrap()], None);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(e.lines().count(), 1);
    assert!(e.starts_with(&format!("fm-laplace: {}: cannot read (", missing.display())), "{e}");
    assert_only(&dir, &[]);

    // An .npz (the tool's own output) on stdin is not a mesh.
    let npz = run(LAPLACE, &[MESH0], None).stdout;
    assert!(npz.starts_with(b"PK"));
    let o = run(LAPLACE, &["-", "-o", out.to_str().unwrap()], Some(&npz));
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(stderr(&o), "fm-laplace: stdin: unknown mesh format (expected .off, .obj or .ply); this looks like a NumPy .npz/.npy file\n");
    let o = run(LAPLACE, &["-", "-o", out.to_str().unwrap()], Some(b"hello\n"));
    assert_eq!(stderr(&o), "fm-laplace: stdin: unknown mesh format (expected .off, .obj or .ply)\n");
    let o = run(LAPLACE, &["-", "-o", out.to_str().unwrap()], Some(b""));
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(stderr(&o), "fm-laplace: stdin: no input (empty stream)\n");
    assert_only(&dir, &[]);

    // Usage errors: exit 2, one line.
    let o = run(LAPLACE, &[MESH0, "--mass", "lumpy", "-o", out.to_str().unwrap()], None);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(stderr(&o), "fm-laplace: unknown mass kind 'lumpy' (expected barycentric, voronoi or full)\n");
    let o = run(LAPLACE, [""; 0], None);
    assert_eq!(o.status.code(), Some(2));
    assert_only(&dir, &[]);

    // An output folder that does not exist.
    let o = run(LAPLACE, &[MESH0, "-o", dir.join("no/such/L.npz").to_str().unwrap()], None);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(stderr(&o).lines().count(), 1);
    assert!(stderr(&o).contains("cannot write"));
}

#[test]
fn degenerate_but_usable_meshes_warn() {
    let dir = tmpdir("degenerate");
    // A closed tetrahedron plus: a zero-area face on a collinear extra vertex (4), an isolated
    // vertex (5), a duplicate face (reversed), and a face with a repeated index.
    let base = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n";
    let faces = "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";
    let cases: [(&str, String, &[&str]); 4] = [
        ("zero_area.off", format!("OFF\n5 5 0\n{base}2 0 0\n{faces}3 0 1 4\n"),
            &["1 zero-area face(s) are left out of the Laplacian and the mass", "1 vertex(es) only in zero-area faces have zero mass"]),
        ("isolated.off", format!("OFF\n5 4 0\n{base}5 5 5\n{faces}"),
            &["1 isolated vertex(es) (in no face, first: 4) have zero mass and are left out of the eigenproblem"]),
        ("duplicate.off", format!("OFF\n4 5 0\n{base}{faces}3 1 3 2\n"),
            &["removed 1 duplicate face(s) (same vertices as an earlier face; the first is kept)"]),
        ("repeated.off", format!("OFF\n4 5 0\n{base}{faces}3 1 1 2\n"),
            &["removed 1 face(s) with a repeated vertex index"]),
    ];
    for (name, content, warnings) in cases {
        let p = dir.join(name);
        std::fs::write(&p, &content).unwrap();
        let out = dir.join("L.npz");
        let o = run(LAPLACE, &[p.to_str().unwrap(), "-o", out.to_str().unwrap()], None);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(0), "{name}: {e}");
        assert_eq!(e.lines().count(), warnings.len(), "{name}: {e}");
        for (line, w) in e.lines().zip(warnings) {
            let want = format!("fm-laplace: warning: {}: {w}", p.display());
            assert!(line.starts_with(&want), "{name}:\n  got  {line}\n  want {want}");
        }
        let (lap, mesh) = fmcore::io::formats::laplacian_from_npz(std::fs::read(&out).unwrap()).unwrap();
        let mesh = mesh.unwrap();
        assert_eq!(mesh.n_faces(), if name == "zero_area.off" { 5 } else { 4 }, "{name}");
        let total: f64 = lap.mass.lumped().iter().sum();
        assert!((total - (1.5 + 3f64.sqrt() / 2.0)).abs() < 1e-14, "{name}: area {total}");
        // --quiet silences the warnings.
        let o = run(LAPLACE, &[p.to_str().unwrap(), "-q", "-o", out.to_str().unwrap()], None);
        assert!(o.status.success() && o.stderr.is_empty());
        std::fs::remove_file(&out).unwrap();
    }
}

/// fm-eigs is written by another helper; these cases run once it is more than a stub.
fn eigs_ready() -> bool {
    let src = concat!(env!("CARGO_MANIFEST_DIR"), "/src/bin/fm-eigs.rs");
    std::fs::read_to_string(src).map(|s| s.lines().count() > 20).unwrap_or(false)
}

#[test]
fn fm_eigs_bad_input_and_pipe() {
    if !eigs_ready() {
        eprintln!("fm-eigs is still a stub: skipped");
        return;
    }
    let dir = tmpdir("eigs");
    let out = dir.join("s.npz");
    // k >= n.
    let tiny = dir.join("tet.off");
    std::fs::write(&tiny, TETRAHEDRON_OFF).unwrap();
    let o = run(EIGS, &[tiny.to_str().unwrap(), "-k", "4", "-o", out.to_str().unwrap()], None);
    let e = stderr(&o);
    assert_ne!(o.status.code(), Some(0), "{e}");
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(e.contains("k = 4") && e.contains("must be smaller"), "{e}");
    // Not an npz / mesh on stdin.
    let o = run(EIGS, &["-", "-k", "3", "-o", out.to_str().unwrap()], Some(b"\x93NUMPY garbage"));
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(e.contains("stdin"), "{e}");
    assert_only(&dir, &["tet.off"]);
    // End-to-end pipe: fm-laplace | fm-eigs.
    let cmd = format!("'{LAPLACE}' '{MESH0}' | '{EIGS}' - -k 20");
    let o = Command::new("sh").arg("-c").arg(&cmd).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s = fmcore::Spectrum::from_npz(o.stdout).unwrap();
    assert_eq!((s.n(), s.k()), (4999, 20));
    assert!(s.evals[0].abs() < 1e-8, "first eigenvalue {}", s.evals[0]);
    assert!(s.evals.windows(2).all(|w| w[0] <= w[1]));
}

/// Binary output to a terminal is refused (usage error); the JSON report is fine. Needs
/// util-linux `script` to provide a pseudo-terminal; skipped without it.
#[test]
fn refuses_binary_on_a_terminal() {
    if Command::new("script").arg("--version").output().is_err() {
        eprintln!("no `script`: skipped");
        return;
    }
    let o = Command::new("script").args(["-qec", &format!("'{LAPLACE}' '{MESH0}'"), "/dev/null"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("fm-laplace: refusing to write binary output to a terminal"), "{text}");
    assert!(!text.contains("PK"), "no binary written");
    let o = Command::new("script").args(["-qec", &format!("'{LAPLACE}' --check '{MESH0}'"), "/dev/null"]).output().unwrap();
    assert_eq!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stdout).contains("\"euler_characteristic\": 2"));
}
