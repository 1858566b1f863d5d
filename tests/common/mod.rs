//! Checks shared by the end-to-end tests (each test file is its own crate and includes this
//! module with `mod common;`).

use std::path::Path;

/// A failed run's stderr is one line starting with `tool: ` (our error format).
pub fn assert_one_line_error(err: &str, tool: &str) {
    assert!(err.starts_with(&format!("{tool}: ")), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
}

/// None of `outputs` exists in `dir`, and no temporary file (`*.tmp*`) was left there.
pub fn assert_nothing_left(dir: &Path, outputs: &[&str]) {
    for o in outputs {
        assert!(!dir.join(o).exists(), "{o} was left behind");
    }
    for e in std::fs::read_dir(dir).unwrap() {
        let n = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!n.contains(".tmp"), "temporary {n} left behind");
    }
}
