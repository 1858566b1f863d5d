//! End-to-end tests of fm-render: a red unit sphere is red at the centre and background at the
//! corners, front and back views of an asymmetric mesh differ, the identity map on one mesh gives
//! two identical panels, the PNG has the stated size, and bad inputs give one-line errors.

mod common;

use common::tmpdir;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_fm-render");


fn run(args: &[&str]) -> (i32, String) {
    let o = Command::new(BIN).args(args).output().unwrap();
    (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stderr).into_owned())
}

fn ok(args: &[&str]) {
    let (code, err) = run(args);
    assert_eq!(code, 0, "{args:?}: {err}");
}

fn fails_with(args: &[&str], needle: &str) {
    let (code, err) = run(args);
    assert_ne!(code, 0, "expected failure for {args:?}");
    assert!(err.starts_with("fm-render: ") && err.contains(needle), "stderr of {args:?} lacks {needle:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "error must be one line: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// A decoded PNG: width, height, RGB bytes.
fn decode(p: &Path) -> (usize, usize, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width as usize, info.height as usize, buf)
}

fn px(img: &(usize, usize, Vec<u8>), x: usize, y: usize) -> [u8; 3] {
    let i = 3 * (y * img.0 + x);
    [img.2[i], img.2[i + 1], img.2[i + 2]]
}

/// The unit icosphere (2 subdivisions) as OFF.
fn sphere_off(dir: &Path) -> PathBuf {
    let p = dir.join("sphere.off");
    common::write_mesh_off(&p, &fmcore::shape::primitives::icosphere(2));
    p
}

fn write_off(dir: &Path, name: &str, v: &[[f64; 3]], f: &[[usize; 3]]) -> PathBuf {
    let mut s = format!("OFF\n{} {} 0\n", v.len(), f.len());
    v.iter().for_each(|p| s += &format!("{} {} {}\n", p[0], p[1], p[2]));
    f.iter().for_each(|t| s += &format!("3 {} {} {}\n", t[0], t[1], t[2]));
    let p = dir.join(name);
    std::fs::write(&p, s).unwrap();
    p
}

fn n_vertices(off: &Path) -> usize {
    let s = std::fs::read_to_string(off).unwrap();
    s.lines().nth(1).unwrap().split_whitespace().next().unwrap().parse().unwrap()
}

/// An (n, 3) float64 .npy (C order).
fn npy_f64(p: &Path, rows: &[[f64; 3]]) {
    npy(p, "<f8", &format!("({}, 3)", rows.len()), &rows.iter().flatten().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>())
}

fn npy(p: &Path, descr: &str, shape: &str, body: &[u8]) {
    let mut h = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + h.len() + 1) % 64 != 0 {
        h.push(' ');
    }
    h.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&(h.len() as u16).to_le_bytes());
    b.extend_from_slice(h.as_bytes());
    b.extend_from_slice(body);
    std::fs::write(p, b).unwrap();
}

#[test]
fn red_sphere_is_red_at_the_centre_and_background_at_the_corners() {
    let d = tmpdir("red");
    let sphere = sphere_off(&d);
    let n = n_vertices(&sphere);
    let cf = d.join("red.npy");
    npy_f64(&cf, &vec![[1.0, 0.0, 0.0]; n]);
    let out = d.join("red.png");
    ok(&[sphere.to_str().unwrap(), "--colors", cf.to_str().unwrap(), "--size", "120,90", "-o", out.to_str().unwrap()]);
    let img = decode(&out);
    assert_eq!((img.0, img.1), (120, 90));
    let c = px(&img, 60, 45);
    assert!(c[0] > 180 && c[1] < 20 && c[2] < 20, "centre {c:?}");
    for (x, y) in [(0, 0), (119, 0), (0, 89), (119, 89)] {
        assert_eq!(px(&img, x, y), [255, 255, 255], "corner ({x}, {y})");
    }
    // The same colours as uint8 0..255.
    let cu = d.join("red_u8.npy");
    npy(&cu, "|u1", &format!("({n}, 3)"), &[255u8, 0, 0].repeat(n));
    let out2 = d.join("red_u8.png");
    ok(&[sphere.to_str().unwrap(), "--colors", cu.to_str().unwrap(), "--size", "120,90", "-o", out2.to_str().unwrap()]);
    assert_eq!(decode(&out2), img);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn front_and_back_of_an_asymmetric_mesh_differ() {
    let d = tmpdir("views");
    // A tetrahedron with a corner pulled towards +z and off-centre: not symmetric front/back.
    let v = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.2, 1.0, 0.0], [0.7, 0.3, 0.9]];
    let f = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]];
    let m = write_off(&d, "tet.off", &v, &f);
    let (front, back) = (d.join("front.png"), d.join("back.png"));
    ok(&[m.to_str().unwrap(), "--view", "front", "--size", "64,64", "-o", front.to_str().unwrap()]);
    ok(&[m.to_str().unwrap(), "--view", "back", "--size", "64,64", "-o", back.to_str().unwrap()]);
    let (a, b) = (decode(&front), decode(&back));
    let differ = a.2.iter().zip(&b.2).filter(|(x, y)| x != y).count();
    assert!(differ > 64 * 64 * 3 / 20, "only {differ} bytes differ");
    // An explicit AZ,EL equal to a named view gives the same picture.
    let back2 = d.join("back2.png");
    ok(&[m.to_str().unwrap(), "--view", "180,0", "--size", "64,64", "-o", back2.to_str().unwrap()]);
    assert_eq!(decode(&back2), b);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn identity_map_gives_two_identical_panels() {
    let d = tmpdir("pair");
    let sphere = sphere_off(&d);
    let n = n_vertices(&sphere);
    let p21 = d.join("id.txt");
    std::fs::write(&p21, (0..n).map(|i| format!("{i}\n")).collect::<String>()).unwrap();
    let out = d.join("pair.png");
    let s = sphere.to_str().unwrap();
    ok(&["--pair", s, s, p21.to_str().unwrap(), "--view", "30,20", "--size", "200,80", "-o", out.to_str().unwrap()]);
    let img = decode(&out);
    assert_eq!((img.0, img.1), (200, 80));
    let row = 3 * img.0;
    for y in 0..img.1 {
        let r = &img.2[y * row..(y + 1) * row];
        assert_eq!(r[..row / 2], r[row / 2..], "row {y}");
    }
    // Not a blank picture: the centre of a panel is coloured.
    assert_ne!(px(&img, 50, 40), [255, 255, 255]);

    // A third panel with --error: 3 equal panels, the stated size (remainder columns background).
    let e = d.join("err.txt");
    std::fs::write(&e, (0..n).map(|i| format!("{}\n", i as f64 / n as f64)).collect::<String>()).unwrap();
    let out3 = d.join("pair3.png");
    ok(&["--pair", s, s, p21.to_str().unwrap(), "--error", e.to_str().unwrap(), "--size", "301,100", "-o", out3.to_str().unwrap()]);
    let img3 = decode(&out3);
    assert_eq!((img3.0, img3.1), (301, 100));
    assert_eq!(px(&img3, 300, 50), [255, 255, 255]);
    assert_ne!(px(&img3, 250, 50), [255, 255, 255]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn point_clouds_render_as_splats() {
    let d = tmpdir("points");
    let pts: Vec<[f64; 3]> = (0..2000)
        .map(|i| {
            let (t, p) = (i as f64 * 2.399963, (1.0 - 2.0 * (i as f64 + 0.5) / 2000.0).acos());
            [p.sin() * t.cos(), p.sin() * t.sin(), p.cos()]
        })
        .collect();
    let p = d.join("pts.npy");
    npy_f64(&p, &pts);
    let out = d.join("pts.png");
    ok(&[p.to_str().unwrap(), "--size", "80,60", "-o", out.to_str().unwrap()]);
    let img = decode(&out);
    assert_eq!((img.0, img.1), (80, 60));
    assert_ne!(px(&img, 40, 30), [255, 255, 255]);
    assert_eq!(px(&img, 0, 0), [255, 255, 255]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn bad_inputs_give_one_line_errors() {
    let d = tmpdir("bad");
    let sphere = sphere_off(&d);
    let s = sphere.to_str().unwrap();
    let out = d.join("o.png");
    let o = out.to_str().unwrap();
    let short = d.join("short.txt");
    std::fs::write(&short, "0\n1\n").unwrap();
    let sh = short.to_str().unwrap();
    fails_with(&["--pair", s, s, sh, "-o", o], "point map has 2 entries");
    fails_with(&[s, "--function", sh, "-o", o], "2 values but the shape has");
    fails_with(&[s, "--view", "sideways", "-o", o], "--view 'sideways'");
    fails_with(&[s, "--size", "0,10", "-o", o], "--size");
    fails_with(&[d.join("missing.off").to_str().unwrap(), "-o", o], "missing.off: cannot read");
    let bad = d.join("bad.off");
    std::fs::write(&bad, "OFF\n3 1 0\n0 0 0\n1 0 0\n").unwrap();
    fails_with(&[bad.to_str().unwrap(), "-o", o], "bad.off: ");
    let big = d.join("big.txt");
    std::fs::write(&big, "2 0 0\n".repeat(n_vertices(&sphere))).unwrap();
    fails_with(&[s, "--colors", big.to_str().unwrap(), "-o", o], "outside [0, 1]");
    assert!(!out.exists());
    std::fs::remove_dir_all(&d).unwrap();
}
