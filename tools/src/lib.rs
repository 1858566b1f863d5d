//! Shared plumbing of the fm-* tools: reading inputs from a path or `-` (stdin), writing outputs
//! atomically (temporary file + rename) or to stdout, one error type mapped to exit codes,
//! thread set-up and progress on stderr. Every tool is a thin shell: parse, read, call fmcore, write.

use fmcore::array_io::{npy_f64, npy_i64, read_npy_i64};
use fmcore::error::{check_finite, FmError, Result};
use fmcore::formats::Spectrum;
use fmcore::Mesh;
use faer::{Mat, MatRef};
use std::io::{IsTerminal, Read, Write};
use std::path::Path;

pub mod plot;

/// Options every tool takes.
#[derive(clap::Args, Debug, Clone)]
pub struct CommonArgs {
    /// Worker threads (rayon and faer). 0 = all cores.
    #[arg(long, default_value_t = 0, global = true)]
    pub threads: usize,
    /// No progress or warnings on stderr.
    #[arg(short, long, global = true)]
    pub quiet: bool,
}

impl CommonArgs {
    /// Size the global rayon pool and faer's default parallelism.
    pub fn init(&self) {
        let n = if self.threads == 0 {
            std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
        } else {
            self.threads
        };
        // The main thread is worker 0 of the pool: a join or parallel loop started by the tool then
        // runs its first half in place instead of handing all of it to a sleeping worker and
        // blocking (that handoff cost fm-eigs 35 % of its Gram-Schmidt time with one thread).
        let _ = rayon::ThreadPoolBuilder::new().num_threads(n).use_current_thread().build_global();
        faer::set_global_parallelism(if n > 1 { faer::Par::rayon(n) } else { faer::Par::Seq });
    }
}

/// Run a tool's body: on error print `TOOL: MESSAGE` (one line) and exit 1 (2 for usage errors).
pub fn run(tool: &str, body: impl FnOnce() -> Result<()>) -> ! {
    match body() {
        Ok(()) => std::process::exit(0),
        Err(e) => {
            eprintln!("{tool}: {e}");
            std::process::exit(e.exit_code())
        }
    }
}

/// Print a warning (one line) unless quiet.
pub fn warn(tool: &str, quiet: bool, msg: &str) {
    if !quiet {
        eprintln!("{tool}: warning: {msg}");
    }
}

/// The name an input is reported by: the path, or `stdin` for `-`.
pub fn display_name(path: &str) -> &str {
    if path == "-" { "stdin" } else { path }
}

/// All bytes of a path, or of stdin for `-`.
pub fn read_bytes(path: &str) -> Result<Vec<u8>> {
    let mut buf = Vec::new();
    if path == "-" {
        std::io::stdin().lock().read_to_end(&mut buf).map_err(|e| FmError::input(format!("stdin: {e}")))?;
        if buf.is_empty() {
            return Err(FmError::input("stdin: no input (empty stream)"));
        }
    } else {
        buf = std::fs::read(path).map_err(|e| FmError::input(format!("{path}: cannot read ({e})")))?;
    }
    Ok(buf)
}

/// The bytes of an input: a regular file mapped read-only (its pages come from the page cache,
/// mapped in one call, instead of a copy into fresh memory: at about 1.5 us per first-touched
/// 4 KiB page here, the 2050 pages of an 8 MB spectrum's buffer cost some 3 ms), or stdin and
/// special files read into memory.
pub enum Input {
    Mapped(memmap2::Mmap),
    Read(Vec<u8>),
}

impl AsRef<[u8]> for Input {
    fn as_ref(&self) -> &[u8] {
        match self {
            Input::Mapped(m) => m,
            Input::Read(v) => v,
        }
    }
}

impl std::ops::Deref for Input {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        self.as_ref()
    }
}

/// [`Input`] of a path, or of stdin for `-`; the errors of [`read_bytes`].
pub fn read_input(path: &str) -> Result<Input> {
    if path != "-" {
        let file = std::fs::File::open(path).map_err(|e| FmError::input(format!("{path}: cannot read ({e})")))?;
        if file.metadata().is_ok_and(|m| m.is_file() && m.len() > 0) {
            // SAFETY: a private read-only map. Were another process to truncate the file while we
            // read it, the access would fault (as for any tool that maps its input); writers of
            // our formats replace files by rename, which leaves a mapped file intact.
            // Populated: the pages are mapped in one call rather than fault by fault (fm-solve's
            // two spectra read side by side: 6.6 -> 5.1 ms, median of 20; read one after the
            // other it made no difference).
            if let Ok(map) = unsafe { memmap2::MmapOptions::new().populate().map(&file) } {
                return Ok(Input::Mapped(map));
            }
        }
    }
    read_bytes(path).map(Input::Read)
}

/// A mesh (OFF, OBJ, PLY; from the extension, or sniffed for stdin).
pub fn read_mesh(path: &str) -> Result<Mesh> {
    let bytes = read_input(path)?;
    fmcore::mesh_io::read_mesh(&bytes, path).map_err(|e| e.context(display_name(path)))
}

/// An fm-eigs spectrum `.npz`.
pub fn read_spectrum(path: &str) -> Result<Spectrum> {
    read_spectrum_first(path, usize::MAX)
}

/// [`read_spectrum`] of the first `max_k` eigenpairs only (for a tool that uses no more).
pub fn read_spectrum_first(path: &str, max_k: usize) -> Result<Spectrum> {
    Spectrum::from_npz_first(read_input(path)?, max_k).map_err(|e| e.context(display_name(path)))
}

/// A 2-D (or 1-D, as one column) finite f64 matrix from `.npy` (or whitespace-separated text).
pub fn read_matrix(path: &str) -> Result<Mat<f64>> {
    read_matrix_1d(path).map(|(m, _)| m)
}

/// Like [`read_matrix`], also telling whether the input was a 1-D `.npy` array (so a tool can
/// write its result back with the same dimensionality).
pub fn read_matrix_1d(path: &str) -> Result<(Mat<f64>, bool)> {
    matrix_from_bytes(&read_input(path)?, path)
}

/// [`read_matrix_1d`] of bytes read from `path`.
fn matrix_from_bytes(bytes: &[u8], path: &str) -> Result<(Mat<f64>, bool)> {
    let name = display_name(path);
    if fmcore::array_io::is_npy(bytes) {
        // Straight from the bytes into the columns (one pass; see read_npy_mat).
        let m = fmcore::array_io::read_npy_mat(bytes, "array").map_err(|e| e.context(name))?;
        fmcore::array_io::check_finite_mat(m.as_ref(), "array").map_err(|e| e.context(name))?;
        return Ok((m, fmcore::array_io::npy_ndim(bytes) == Some(1)));
    }
    let arr = parse_text_matrix(bytes).map_err(|e| e.context(name))?;
    check_finite(&arr.data, "array").map_err(|e| e.context(name))?;
    let one_d = arr.ndim() == 1;
    Ok((arr.to_mat("array").map_err(|e| e.context(name))?, one_d))
}

/// A matrix input used in place when it can be: a 2-D f64 `.npy` file is viewed in its mapped
/// pages ([`fmcore::array_io::npy_mat_layout`]; row-major for C order) instead of converted into
/// fresh memory (for a 4 MB descriptor file, some 1000 first-touched pages and a copy); anything
/// else is read as [`read_matrix`] does.
pub struct MatInput {
    bytes: Input,
    layout: Option<fmcore::array_io::NpyMatLayout>,
    owned: Mat<f64>,
}

impl MatInput {
    pub fn view(&self) -> MatRef<'_, f64> {
        match &self.layout {
            Some(l) => l.view(&self.bytes),
            None => self.owned.as_ref(),
        }
    }

    /// Replace the matrix by `m` (e.g. with columns appended).
    pub fn replace(&mut self, m: Mat<f64>) {
        (self.layout, self.owned) = (None, m);
    }
}

/// [`read_matrix`] as a [`MatInput`] (same checks and messages).
pub fn read_matrix_in_place(path: &str) -> Result<MatInput> {
    let bytes = read_input(path)?;
    if fmcore::array_io::is_npy(&bytes) {
        match fmcore::array_io::npy_mat_layout(&bytes, "array") {
            Some(Ok(l)) => return Ok(MatInput { bytes, layout: Some(l), owned: Mat::zeros(0, 0) }),
            Some(Err(e)) => return Err(e.context(display_name(path))),
            None => {}
        }
    }
    let (owned, _) = matrix_from_bytes(&bytes, path)?;
    Ok(MatInput { bytes, layout: None, owned })
}

/// A 1-D integer vector from `.npy` or text (one or more integers per line).
pub fn read_index_vec(path: &str) -> Result<Vec<i64>> {
    let bytes = read_input(path)?;
    let name = display_name(path);
    if fmcore::array_io::is_npy(&bytes) {
        let a = read_npy_i64(&bytes).map_err(|e| e.context(name))?;
        a.into_vec1("array").map_err(|e| e.context(name))
    } else {
        let text = std::str::from_utf8(&bytes).map_err(|_| FmError::input(format!("{name}: neither .npy nor text")))?;
        text.split_whitespace()
            .enumerate()
            .map(|(i, t)| {
                t.parse::<i64>().map_err(|_| FmError::input(format!("{name}: entry {} ('{t}') is not an integer", i + 1)))
            })
            .collect()
    }
}

fn parse_text_matrix(bytes: &[u8]) -> Result<fmcore::array_io::Array<f64>> {
    let text = std::str::from_utf8(bytes).map_err(|_| FmError::input("neither .npy nor text"))?;
    let mut data = Vec::new();
    let mut cols = None;
    let mut rows = 0;
    for (ln, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let vals: Vec<f64> = line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|t| !t.is_empty())
            .map(|t| t.parse::<f64>().map_err(|_| FmError::input(format!("line {}: '{t}' is not a number", ln + 1))))
            .collect::<Result<_>>()?;
        match cols {
            None => cols = Some(vals.len()),
            Some(c) if c != vals.len() => {
                return Err(FmError::input(format!("line {}: {} values, expected {c}", ln + 1, vals.len())))
            }
            _ => {}
        }
        data.extend(vals);
        rows += 1;
    }
    let c = cols.ok_or_else(|| FmError::input("empty file"))?;
    Ok(fmcore::array_io::Array::new(vec![rows, c], data))
}

/// Write bytes to `path` atomically (temporary file in the same folder, then rename), or to
/// stdout when `path` is None or `-`. Nothing is left behind on failure. A reader sees either the
/// old file or the whole new one, also when the tool is killed midway. There is no fsync (as
/// `np.save`): it cost 10-30 ms per output file, more than the work of most tools at 5k vertices,
/// and only matters for a power loss, where the last output may be lost but is never half there.
pub fn write_output(path: Option<&str>, bytes: &[u8]) -> Result<()> {
    write_output_with(path, |w| w.write_all(bytes))
}

/// [`write_output`] of what `fill` writes (streamed: no copy of the whole output in memory).
pub fn write_output_with(path: Option<&str>, fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<()> {
    match path {
        None | Some("-") => {
            let mut out = std::io::stdout().lock();
            fill(&mut out).and_then(|_| out.flush()).map_err(|e| FmError::output(format!("stdout: {e}")))
        }
        Some(p) => write_atomic_with(Path::new(p), fill),
    }
}

pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Write a file by `fill` into a temporary beside it, then rename (never half-written).
pub fn write_atomic_with(path: &Path, fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<()> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let fname = path.file_name().ok_or_else(|| FmError::output(format!("{}: not a file name", path.display())))?;
    let tmp = dir.join(format!(".{}.tmp{}", fname.to_string_lossy(), std::process::id()));
    let res = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        fill(&mut f)?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(FmError::output(format!("{}: cannot write ({e})", path.display())));
    }
    Ok(())
}

/// Write a matrix as `.npy` (Fortran order).
pub fn write_matrix(path: Option<&str>, m: MatRef<'_, f64>) -> Result<()> {
    write_output_with(path, |mut w| fmcore::array_io::write_npy_mat(&mut w, m))
}

/// Write an index vector as `.npy` int64.
pub fn write_index_vec(path: Option<&str>, v: &[usize]) -> Result<()> {
    let d: Vec<i64> = v.iter().map(|&x| x as i64).collect();
    write_output(path, &npy_i64(&[d.len()], &d))
}

/// Write an f64 vector as `.npy`.
pub fn write_vec(path: Option<&str>, v: &[f64]) -> Result<()> {
    write_output(path, &npy_f64(&[v.len()], v))
}

/// Refuse to dump binary data on a terminal.
pub fn check_binary_stdout(path: Option<&str>) -> Result<()> {
    if matches!(path, None | Some("-")) && std::io::stdout().is_terminal() {
        return Err(FmError::usage("refusing to write binary output to a terminal: use -o FILE or a pipe"));
    }
    Ok(())
}

/// Progress messages on stderr, shown only when stderr is a terminal (quiet in pipes and CI).
pub struct Progress {
    enabled: bool,
    tool: String,
}

impl Progress {
    pub fn new(tool: &str, quiet: bool) -> Self {
        Progress { enabled: !quiet && std::io::stderr().is_terminal(), tool: tool.to_string() }
    }
    pub fn enabled(&self) -> bool {
        self.enabled
    }
    /// Overwrite the current status line.
    pub fn update(&self, msg: &str) {
        if self.enabled {
            eprint!("\r\x1b[2K{}: {msg}", self.tool);
            let _ = std::io::stderr().flush();
        }
    }
    pub fn done(&self) {
        if self.enabled {
            eprint!("\r\x1b[2K");
            let _ = std::io::stderr().flush();
        }
    }
}

/// The `S1.npz S2.npz X` inputs of the map tools (fm-p2p, fm-icp, fm-zoomout): two fm-eigs
/// spectra and a third file (a functional map or a point map). At most one of the three may be
/// `-` (stdin), so `fm-solve ... | fm-zoomout s1.npz s2.npz - ...` works.
pub fn read_spectra_pair(s1: &str, s2: &str, third: &str) -> Result<(Spectrum, Spectrum)> {
    if [s1, s2, third].iter().filter(|p| **p == "-").count() > 1 {
        return Err(FmError::usage("only one input can be read from stdin ('-')"));
    }
    let read = |p: &str| -> Result<Spectrum> {
        let s = read_spectrum(p)?;
        if s.n() == 0 || s.k() == 0 {
            return Err(FmError::input(format!("{}: the spectrum is empty ({} vertices, {} eigenpairs)", display_name(p), s.n(), s.k())));
        }
        Ok(s)
    };
    Ok((read(s1)?, read(s2)?))
}

/// A functional map C12 (k2 x k1) that fits the spectra: k1 <= stored eigenpairs of S1 and
/// k2 <= those of S2, else a one-line error naming `path`.
pub fn read_fmap_for(path: &str, s1: &Spectrum, s2: &Spectrum) -> Result<Mat<f64>> {
    let c = read_matrix(path)?;
    fmcore::transfer::check_fmap_fits(c.as_ref(), s1.k(), s2.k()).map_err(|e| e.context(display_name(path)))?;
    Ok(c)
}

/// fm-icp and fm-zoomout: check the refined map's output and the optional `--p2p-out` before any
/// work ([`check_outputs`]).
pub fn check_refined_outputs(out: Option<&str>, p2p_out: Option<&str>) -> Result<()> {
    let mut outs = vec![out];
    if let Some(p) = p2p_out {
        outs.push(Some(p));
    }
    check_outputs(&outs)
}

/// fm-icp and fm-zoomout: write the refined C12 to `out` and, with `--p2p-out`, its point map
/// p2p_21 (computed before anything is written, with the refinement's own search index).
pub fn write_refined(
    out: Option<&str>,
    p2p_out: Option<&str>,
    r: &fmcore::refine::Refined,
    s1: &Spectrum,
    s2: &Spectrum,
    adjoint: bool,
) -> Result<()> {
    let p = p2p_out.map(|_| r.p2p(s1.evecs.as_ref(), s2.evecs.as_ref(), adjoint)).transpose()?;
    if let (Some(path), Some(p)) = (p2p_out, &p) {
        write_index_vec(Some(path), p)?;
    }
    write_matrix(out, r.c12.as_ref())
}

/// Refuse two outputs on stdout, and binary data on a terminal.
pub fn check_outputs(outs: &[Option<&str>]) -> Result<()> {
    let on_stdout = outs.iter().filter(|o| matches!(o, None | Some("-"))).count();
    if on_stdout > 1 {
        return Err(FmError::usage("two outputs would go to stdout: give file names (-o, --p2p-out)"));
    }
    for o in outs {
        check_binary_stdout(*o)?;
    }
    Ok(())
}
