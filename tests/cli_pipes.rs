//! The tools in real pipes and on real disks (issue 27, part 3), end to end:
//! - a reader of stdout that closes early ends the tool quietly, by SIGPIPE (status 141 in a
//!   shell), with no file output committed and no temporary left;
//! - `-o /dev/full`, a full disk (a 32 KiB tmpfs) and a read-only folder give a one-line error,
//!   exit 1, and leave no partial file (the tmpfs cases run in a private mount namespace,
//!   `unshare -m`, and are skipped where that is not allowed);
//! - SIGTERM/SIGINT while an output's temporary exists remove it, and the tool ends by the signal;
//! - two tools writing one path at once leave one of the two complete files.

mod common;

use common::tmpdir;
use std::io::Read;
use std::os::unix::fs::FileTypeExt;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const EIGS: &str = env!("CARGO_BIN_EXE_fm-eigs");
const TRANSFER: &str = env!("CARGO_BIN_EXE_fm-transfer");
const RENDER: &str = env!("CARGO_BIN_EXE_fm-render");


fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

fn temporaries(dir: &Path) -> Vec<String> {
    names(dir).into_iter().filter(|n| n.contains(".tmp")).collect()
}

/// The unit icosphere with `s` subdivisions (10 4^s + 2 vertices) as OFF.
fn sphere_off(dir: &Path, s: usize) -> (PathBuf, usize) {
    let m = fmcore::shape::primitives::icosphere(s);
    let p = dir.join(format!("sphere{s}.off"));
    common::write_mesh_off(&p, &m);
    (p, m.n_vertices())
}

fn one_line_error(stderr: &[u8], tool: &str, needle: &str) {
    let err = String::from_utf8_lossy(stderr);
    assert!(err.starts_with(&format!("{tool}: ")) && err.contains(needle), "stderr lacks {needle:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "error must be one line: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_reader_that_closes_early_ends_the_tool_quietly() {
    let d = tmpdir("epipe");
    let (mesh, _) = sphere_off(&d, 4);
    // fm-eigs a.off -k 20 | head -c 10: the spectrum (~0.5 MB) is larger than the pipe buffer.
    let mut child = Command::new(EIGS)
        .args([mesh.to_str().unwrap(), "-k", "20", "-q"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = child.stdout.take().unwrap();
    let mut head = [0u8; 10];
    out.read_exact(&mut head).unwrap();
    drop(out);
    let o = child.wait_with_output().unwrap();
    assert_eq!(&head[..4], b"PK\x03\x04");
    assert!(o.stderr.is_empty(), "stderr: {}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(o.status.signal(), Some(13), "{:?}", o.status);

    // In a shell with pipefail: status 141, as for any filter killed by SIGPIPE.
    let sh = Command::new("bash")
        .args(["-c", "set -o pipefail; \"$0\" \"$1\" -k 20 -q | head -c 10 >/dev/null; echo $?", EIGS, mesh.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&sh.stdout).trim(), "141");
    assert!(sh.stderr.is_empty(), "{}", String::from_utf8_lossy(&sh.stderr));

    // With a file output as well: nothing committed, no temporary left (one transaction).
    let (f1, ply) = (d.join("f1.txt"), d.join("c.ply"));
    let n = 2562;
    std::fs::write(&f1, (0..n).map(|i| format!("{i} 1 2 3 4 5 6 7\n")).collect::<String>()).unwrap();
    let id = d.join("id.txt");
    std::fs::write(&id, (0..n).map(|i| format!("{i}\n")).collect::<String>()).unwrap();
    let m = mesh.to_str().unwrap();
    let sh = Command::new("bash")
        .args([
            "-c",
            "set -o pipefail; \"$0\" \"$1\" \"$1\" --p2p \"$2\" \"$3\" -o - --colors-out \"$4\" | head -c 10 >/dev/null; echo $?",
            TRANSFER,
            m,
            id.to_str().unwrap(),
            f1.to_str().unwrap(),
            ply.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&sh.stdout).trim(), "141", "{}", String::from_utf8_lossy(&sh.stderr));
    assert!(sh.stderr.is_empty(), "{}", String::from_utf8_lossy(&sh.stderr));
    assert!(!ply.exists());
    assert!(temporaries(&d).is_empty(), "{:?}", names(&d));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn dev_full_gives_one_line_error_and_leaves_the_device() {
    let d = tmpdir("full");
    let (mesh, _) = sphere_off(&d, 2);
    for (bin, tool, args) in [
        (RENDER, "fm-render", vec![mesh.to_str().unwrap(), "--size", "64,64", "-o", "/dev/full"]),
        (EIGS, "fm-eigs", vec![mesh.to_str().unwrap(), "-k", "5", "-o", "/dev/full"]),
    ] {
        let o = Command::new(bin).args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(1), "{tool}");
        one_line_error(&o.stderr, tool, "/dev/full: cannot write (No space left on device");
        let m = std::fs::metadata("/dev/full").unwrap();
        assert!(m.file_type().is_char_device(), "/dev/full was replaced");
        assert!(temporaries(Path::new("/dev")).is_empty(), "{:?}", temporaries(Path::new("/dev")));
    }
    // /dev/null takes the output (written in place, not renamed over).
    let o = Command::new(RENDER).args([mesh.to_str().unwrap(), "--size", "32,32", "-o", "/dev/null"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device());
    std::fs::remove_dir_all(&d).unwrap();
}

/// Run `script` (sh, with $1 = a folder) in a private mount namespace; None if not allowed here.
fn in_mount_namespace(dir: &Path, script: &str, args: &[&str]) -> Option<std::process::Output> {
    let probe = Command::new("unshare").args(["-m", "sh", "-c", "mount -t tmpfs tmpfs \"$0\"", dir.to_str().unwrap()]).output().ok()?;
    if !probe.status.success() {
        eprintln!("skipped: no private mount namespace here ({})", String::from_utf8_lossy(&probe.stderr).trim());
        return None;
    }
    let mut a = vec!["-m", "sh", "-c", script, "sh", dir.to_str().unwrap()];
    a.extend_from_slice(args);
    Some(Command::new("unshare").args(&a).output().unwrap())
}

#[test]
fn full_disk_and_read_only_folder() {
    let d = tmpdir("disk");
    let (mesh, _) = sphere_off(&d, 4);
    let mnt = d.join("mnt");
    std::fs::create_dir(&mnt).unwrap();
    let m = mesh.to_str().unwrap();
    // A 32 KiB tmpfs: the spectrum (~0.5 MB) does not fit; the error is one line and the folder
    // is left empty (the temporary is removed). The folder is listed from inside the namespace.
    let script = "mount -t tmpfs -o size=32k tmpfs \"$1\" || exit 99; \"$2\" \"$3\" -k 20 -o \"$1/s.npz\" 2>\"$1/../err\"; \
                  echo \"rc=$?\"; ls -A \"$1\"";
    if let Some(o) = in_mount_namespace(&mnt, script, &[EIGS, m]) {
        let out = String::from_utf8_lossy(&o.stdout);
        assert_eq!(out.trim(), "rc=1", "a full disk: {out} {}", String::from_utf8_lossy(&o.stderr));
        one_line_error(&std::fs::read(d.join("err")).unwrap(), "fm-eigs", "s.npz: cannot write (No space left on device");
    }
    // A read-only folder (a read-only tmpfs: also for root, whom chmod does not stop).
    let script = "mount -t tmpfs -o ro tmpfs \"$1\" || exit 99; \"$2\" \"$3\" --size 32,32 -o \"$1/x.png\" 2>\"$1/../err\"; \
                  echo \"rc=$?\"; ls -A \"$1\"";
    if let Some(o) = in_mount_namespace(&mnt, script, &[RENDER, m]) {
        let out = String::from_utf8_lossy(&o.stdout);
        assert_eq!(out.trim(), "rc=1", "a read-only folder: {out}");
        one_line_error(&std::fs::read(d.join("err")).unwrap(), "fm-render", "x.png: cannot write (Read-only file system");
    }
    // chmod 555, where it binds (not root).
    let ro = d.join("ro");
    std::fs::create_dir(&ro).unwrap();
    let mut p = std::fs::metadata(&ro).unwrap().permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut p, 0o555);
    std::fs::set_permissions(&ro, p).unwrap();
    if std::fs::File::create(ro.join("probe")).is_err() {
        let o = Command::new(RENDER).args([m, "--size", "32,32", "-o", ro.join("x.png").to_str().unwrap()]).output().unwrap();
        assert_eq!(o.status.code(), Some(1));
        one_line_error(&o.stderr, "fm-render", "x.png: cannot write (Permission denied");
    }
    let mut p = std::fs::metadata(&ro).unwrap().permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut p, 0o755);
    std::fs::set_permissions(&ro, p).unwrap();
    std::fs::remove_dir_all(&d).unwrap();
}

/// fm-transfer with its PLY output's temporary written and stdout blocked on a pipe nobody
/// reads: the moment a signal must clean up after. Returns the child once the temporary exists.
fn blocked_with_a_temporary(d: &Path) -> std::process::Child {
    let (mesh, n) = sphere_off(d, 4);
    let (f1, id) = (d.join("f1.txt"), d.join("id.txt"));
    std::fs::write(&f1, (0..n).map(|i| format!("{i} 1 2 3 4 5 6 7\n")).collect::<String>()).unwrap();
    std::fs::write(&id, (0..n).map(|i| format!("{i}\n")).collect::<String>()).unwrap();
    let m = mesh.to_str().unwrap();
    let child = Command::new(TRANSFER)
        .args([m, m, "--p2p", id.to_str().unwrap(), f1.to_str().unwrap(), "-o", "-", "--colors-out", d.join("c.ply").to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while temporaries(d).is_empty() {
        assert!(t0.elapsed() < Duration::from_secs(60), "no temporary appeared: {:?}", names(d));
        std::thread::sleep(Duration::from_millis(5));
    }
    // Give the tool the time to reach the blocked write (the temporary is complete by then).
    std::thread::sleep(Duration::from_millis(200));
    child
}

#[test]
fn signals_remove_the_temporaries() {
    for (sig, num) in [("TERM", 15), ("INT", 2)] {
        let d = tmpdir(&format!("sig{sig}"));
        let child = blocked_with_a_temporary(&d);
        assert!(Command::new("kill").args([&format!("-{sig}"), &child.id().to_string()]).status().unwrap().success());
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.signal(), Some(num), "SIG{sig}: {:?} {} ({} bytes out)", o.status, String::from_utf8_lossy(&o.stderr), o.stdout.len());
        assert!(temporaries(&d).is_empty(), "SIG{sig} left {:?}", names(&d));
        assert!(!d.join("c.ply").exists());
        std::fs::remove_dir_all(&d).unwrap();
    }

    // SIGINT during a long fm-eigs: nothing at all is left (ended by the signal, or done).
    let d = tmpdir("sig-eigs");
    let (mesh, _) = sphere_off(&d, 5);
    let child = Command::new(EIGS)
        .args([mesh.to_str().unwrap(), "-k", "150", "-q", "-o", d.join("s.npz").to_str().unwrap()])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(400));
    Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.signal() == Some(2) || o.status.success(), "{:?}", o.status);
    assert!(o.stderr.is_empty(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(temporaries(&d).is_empty(), "{:?}", names(&d));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn two_writers_of_one_path_leave_one_complete_file() {
    let d = tmpdir("race");
    let (mesh, _) = sphere_off(&d, 3);
    let m = mesh.to_str().unwrap();
    let out = d.join("x.png");
    let o = out.to_str().unwrap();
    let (a, b) = (d.join("a.png"), d.join("b.png"));
    for (view, p) in [("front", &a), ("top", &b)] {
        assert!(Command::new(RENDER).args([m, "--view", view, "--size", "300,300", "-o", p.to_str().unwrap()]).status().unwrap().success());
    }
    let (a, b) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_ne!(a, b);
    for _ in 0..5 {
        let c1 = Command::new(RENDER).args([m, "--view", "front", "--size", "300,300", "-o", o]).spawn().unwrap();
        let c2 = Command::new(RENDER).args([m, "--view", "top", "--size", "300,300", "-o", o]).spawn().unwrap();
        for mut c in [c1, c2] {
            assert!(c.wait().unwrap().success());
        }
        let got = std::fs::read(&out).unwrap();
        assert!(got == a || got == b, "a mix of two outputs ({} bytes)", got.len());
        assert!(temporaries(&d).is_empty(), "{:?}", names(&d));
    }
    std::fs::remove_dir_all(&d).unwrap();
}
