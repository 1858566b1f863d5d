//! Fuzzing of the input parsers (issue 27, part 2), on the stable toolchain: a mutation harness
//! (bit flips, interesting bytes and numbers, deletions, duplications, truncation, splices of
//! two inputs) over seeds written here, one target per parser: OFF/COFF/NOFF, OBJ, PLY (ascii
//! and binary), `.npy` (f64, i64, matrix, in-place layout), `.npz` (spectrum, Laplacian) and
//! `.vts`. A parser may return an error, never panic.
//!
//! - `replay_regression_corpus` (in `make test`): every file under tests/fuzz/corpus/TARGET/ is
//!   run through its target; the corpus holds the memory bombs (headers announcing 10^12
//!   vertices, .npy shapes of 10^12 entries, a zip entry announcing gigabytes) and every input the
//!   fuzzer ever found.
//! - `fuzz` (ignored; `make fuzz FUZZ_SECONDS=N`): N seconds per target (default 10); an input
//!   that panics is saved as tests/fuzz/corpus/TARGET/crash-HASH, one that runs over 20 s as
//!   slow-HASH, and the run fails. FUZZ_TARGETS=npy,npz picks targets.

use fmcore::io::mesh::{read_mesh, write_obj, write_off, write_ply};
use fmcore::io::npy::{npy_f64, npy_i64, npy_mat, npy_mat_layout, read_npy_f64, read_npy_i64, read_npy_mat, NpzIn};
use fmcore::shape::primitives::icosphere;
use fmcore::Spectrum;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

type Target = (&'static str, fn(&[u8]));

fn targets() -> Vec<Target> {
    vec![
        ("off", |b| drop(read_mesh(b, "x.off"))),
        ("obj", |b| drop(read_mesh(b, "x.obj"))),
        ("ply", |b| drop(read_mesh(b, "x.ply"))),
        ("npy", |b| {
            drop(read_npy_f64(b));
            drop(read_npy_i64(b));
            drop(read_npy_mat(b, "array"));
            if let Some(Ok(l)) = npy_mat_layout(b, "array") {
                let v = l.view(b);
                let _ = v.nrows() * v.ncols();
            }
        }),
        ("npz", |b| {
            drop(Spectrum::from_npz(b.to_vec()));
            drop(fmcore::io::formats::laplacian_from_npz(b.to_vec()));
            if let Ok(mut z) = NpzIn::from_bytes(b.to_vec()) {
                for n in z.names() {
                    drop(z.f64(&n));
                }
            }
        }),
        ("vts", |b| drop(fmcore::eval::parse_vts(b))),
    ]
}

fn seeds(target: &str) -> Vec<Vec<u8>> {
    let m = icosphere(0);
    let colors: Vec<[u8; 3]> = (0..m.n_vertices()).map(|i| [i as u8, 2 * i as u8, 255]).collect();
    match target {
        "off" => vec![
            write_off(&m),
            b"COFF\n3 1 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n0 1 0 0 0 255 255\n3 0 1 2\n".to_vec(),
            b"NOFF\n# comment\n3 1 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n4 0 1 2 0\n".to_vec(),
            b"OFF 4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3 1 0 0\n3 0 2 3\n".to_vec(),
        ],
        "obj" => vec![
            write_obj(&m),
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\nvt 0 0\nf 1/1/1 2/1/1 3/1/1\nf -1 -2 -3\nf 1//1 2//1 4//1 3//1\n".to_vec(),
        ],
        "ply" => vec![
            write_ply(&m, None),
            write_ply(&m, Some(&colors)),
            b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n".to_vec(),
            b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\0\0\0\0\0\0\0\0\0\0\0\0\x3f\x80\0\0\0\0\0\0\0\0\0\0\0\0\0\0\x3f\x80\0\0\0\0\0\0\x03\0\0\0\0\0\0\0\x01\0\0\0\x02".to_vec(),
        ],
        "npy" => vec![
            npy_f64(&[4, 3], &(0..12).map(|i| i as f64).collect::<Vec<_>>()),
            npy_i64(&[5], &[0, 1, 2, 3, 4]),
            npy_mat(faer::Mat::from_fn(3, 2, |i, j| (i + j) as f64).as_ref()),
            npy_f64(&[2], &[1.0, 2.0]),
        ],
        "npz" => {
            let s = Spectrum {
                evals: vec![0.0, 1.0],
                evecs: faer::Mat::from_fn(m.n_vertices(), 2, |i, j| (i * j) as f64),
                mass: vec![1.0; m.n_vertices()],
                mesh: Some(m.clone()),
            };
            let lap = fmcore::operators::laplacian::laplacian(&m, fmcore::operators::laplacian::MassKind::Barycentric).unwrap();
            vec![s.to_npz().unwrap(), fmcore::io::formats::laplacian_to_npz(&lap, &m).unwrap()]
        }
        "vts" => vec![b"1\n2\n3\n".to_vec(), b"5\n4\n\n".to_vec()],
        _ => unreachable!(),
    }
}

fn corpus_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fuzz/corpus").join(target)
}

/// Run `f` on `input`; Err(message) if it panicked.
fn run_one(f: fn(&[u8]), input: &[u8]) -> Result<(), String> {
    catch_unwind(AssertUnwindSafe(|| f(input))).map_err(|e| {
        e.downcast_ref::<String>().cloned().or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default()
    })
}

#[test]
fn replay_regression_corpus() {
    let mut n = 0;
    let mut failures = Vec::new();
    for (name, f) in targets() {
        for s in seeds(name) {
            run_one(f, &s).unwrap_or_else(|e| failures.push(format!("{name} seed: {e}")));
        }
        let Ok(dir) = std::fs::read_dir(corpus_dir(name)) else { continue };
        for e in dir {
            let p = e.unwrap().path();
            let bytes = std::fs::read(&p).unwrap();
            n += 1;
            if let Err(e) = run_one(f, &bytes) {
                failures.push(format!("{}: {e}", p.display()));
            }
        }
    }
    assert!(failures.is_empty(), "panics:\n{}", failures.join("\n"));
    assert!(n >= 8, "only {n} corpus files found");
}

/// The corpus's memory bombs give errors that say so, quickly and without allocating.
#[test]
fn memory_bombs_are_refused() {
    let t0 = Instant::now();
    let read = |t: &str, f: &str| std::fs::read(corpus_dir(t).join(f)).unwrap();
    let e = read_mesh(&read("off", "bomb-1e12-vertices.off"), "x.off").unwrap_err().to_string();
    assert!(e.contains("1000000000000"), "{e}");
    let e = read_npy_f64(&read("npy", "bomb-1e12-f8.npy")).unwrap_err().to_string();
    assert!(e.contains("truncated"), "{e}");
    let e = Spectrum::from_npz(read("npz", "bomb-announces-4GB.npz")).unwrap_err().to_string();
    assert!(e.contains("zip bomb"), "{e}");
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const NUMBERS: &[&str] = &["0", "-1", "1000000000000", "4294967296", "18446744073709551615", "9223372036854775808", "nan", "inf", "1e308", "-0", "3"];
const BYTES: &[u8] = &[0, 0xff, 0x7f, 0x80, b'-', b'9', b'\n', b' ', b'#', b'/', b'.', b'e'];

fn mutate(rng: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
    let mut v = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        let len = v.len();
        match rng.below(8) {
            0 if len > 0 => {
                let i = rng.below(len);
                v[i] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let i = rng.below(len);
                v[i] = BYTES[rng.below(BYTES.len())];
            }
            2 if len > 0 => {
                let (a, n) = (rng.below(len), 1 + rng.below(16));
                v.drain(a..(a + n).min(len));
            }
            3 if len > 0 => {
                let (a, n) = (rng.below(len), 1 + rng.below(64));
                let chunk = v[a..(a + n).min(len)].to_vec();
                let at = rng.below(len + 1);
                v.splice(at..at, chunk);
            }
            4 => {
                // Replace a run of digits by an interesting number.
                let digits: Vec<usize> = (0..len).filter(|&i| v[i].is_ascii_digit()).collect();
                if !digits.is_empty() {
                    let s = digits[rng.below(digits.len())];
                    let e = (s..len).find(|&i| !v[i].is_ascii_digit()).unwrap_or(len);
                    v.splice(s..e, NUMBERS[rng.below(NUMBERS.len())].bytes());
                }
            }
            5 if len > 0 => v.truncate(rng.below(len)),
            6 if !other.is_empty() => {
                let (a, b) = (rng.below(len + 1), rng.below(other.len()));
                v.truncate(a);
                v.extend_from_slice(&other[b..]);
            }
            _ => {
                // A little-endian integer field overwritten by an extreme value.
                if len >= 8 {
                    let i = rng.below(len - 7);
                    let x: u64 = [u64::MAX, 1 << 40, 1 << 31, 0x7fff_ffff, 0][rng.below(5)];
                    v[i..i + 8].copy_from_slice(&x.to_le_bytes());
                }
            }
        }
    }
    v
}

fn fnv(b: &[u8]) -> u64 {
    b.iter().fold(0xcbf29ce484222325u64, |h, &x| (h ^ x as u64).wrapping_mul(0x100000001b3))
}

/// Seconds one input may take before the fuzzer calls it a hang.
const SLOW: u64 = 20;

#[test]
#[ignore]
fn fuzz() {
    let secs: u64 = std::env::var("FUZZ_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(10);
    let seed: u64 = std::env::var("FUZZ_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0x9e3779b97f4a7c15);
    std::panic::set_hook(Box::new(|_| {}));
    // A watchdog: an input that keeps a parser busy for SLOW seconds is a bug too (a hang that
    // a panic hook cannot see). It is saved as slow-HASH in the corpus and the run fails.
    let current: std::sync::Arc<std::sync::Mutex<Option<(&'static str, Vec<u8>, Instant)>>> = Default::default();
    {
        let current = current.clone();
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(500));
            let g = current.lock().unwrap_or_else(|e| e.into_inner());
            if let Some((name, input, t)) = g.as_ref() {
                if t.elapsed() > Duration::from_secs(SLOW) {
                    let dir = corpus_dir(name);
                    std::fs::create_dir_all(&dir).unwrap();
                    let p = dir.join(format!("slow-{:016x}", fnv(input)));
                    std::fs::write(&p, input).unwrap();
                    eprintln!("fuzz {name}: an input ran over {SLOW} s, saved as {}", p.display());
                    std::process::exit(1);
                }
            }
        });
    }
    let mut crashes = Vec::new();
    let only: Option<Vec<String>> = std::env::var("FUZZ_TARGETS").ok().map(|v| v.split(',').map(str::to_string).collect());
    for (name, f) in targets().into_iter().filter(|(n, _)| only.as_ref().is_none_or(|o| o.iter().any(|x| x == n))) {
        let mut pool = seeds(name);
        if let Ok(dir) = std::fs::read_dir(corpus_dir(name)) {
            pool.extend(dir.filter_map(|e| std::fs::read(e.ok()?.path()).ok()).filter(|b| b.len() < 1 << 20));
        }
        let mut rng = Rng(seed ^ fnv(name.as_bytes()));
        let (t0, mut runs) = (Instant::now(), 0u64);
        while t0.elapsed() < Duration::from_secs(secs) {
            let a = rng.below(pool.len());
            let b = rng.below(pool.len());
            let input = mutate(&mut rng, &pool[a], &pool[b]);
            runs += 1;
            *current.lock().unwrap_or_else(|e| e.into_inner()) = Some((name, input.clone(), Instant::now()));
            let result = run_one(f, &input);
            *current.lock().unwrap_or_else(|e| e.into_inner()) = None;
            if let Err(msg) = result {
                let dir = corpus_dir(name);
                std::fs::create_dir_all(&dir).unwrap();
                let p = dir.join(format!("crash-{:016x}", fnv(&input)));
                std::fs::write(&p, &input).unwrap();
                crashes.push(format!("{name}: {msg} ({})", p.display()));
            } else if pool.len() < 4096 && rng.below(16) == 0 {
                pool.push(input);
            }
        }
        eprintln!("fuzz {name}: {runs} inputs in {secs} s, {} crashes so far", crashes.len());
    }
    let _ = std::panic::take_hook();
    assert!(crashes.is_empty(), "panics (inputs saved to the corpus):\n{}", crashes.join("\n"));
}
