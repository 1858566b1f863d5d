//! fm-search: a flip-robust initial functional map, by searching the sign ambiguity of the
//! first eigenfunctions and scoring each candidate by orientation. The maths is in
//! fmcore::fmap::search.

use clap::Parser;
use fmcore::error::{FmError, Result};
use fmcore::fmap::search::{sign_search, SearchOptions};
use fmtools::{check_report_stdout, read_spectrum, CommonArgs, Outputs, Progress};

const TOOL: &str = "fm-search";

#[derive(Parser, Debug)]
#[command(
    name = "fm-search",
    version,
    about = "Initial functional map without descriptors and without symmetric flips: search the signs of the first eigenfunctions",
    long_about = "For every sign pattern of eigenfunctions 1..M-1 (2^(M-1) candidates C0 = diag(1, ±1, ...)), \
refine C0 by ZoomOut on farthest-point samples of both shapes up to size K, convert it to a point map and score \
it by orientation agreement: the area-weighted fraction of the faces of shape 2 whose image triangle on shape 1 \
is oriented like shape 1 (about 0.9 for a correct map of two consistently oriented meshes, near 0 for the \
mirror image, in between for a partial flip). Writes the best candidate's C12 (K, K), ready for fm-zoomout.",
    after_help = "Examples:\n  \
fm-search s1.npz s2.npz -o C12_30.npy\n  \
fm-search s1.npz s2.npz | fm-zoomout s1.npz s2.npz - --k-final 100 -o C12.npy --p2p-out p2p_21.npy\n\n\
S1/S2 are fm-eigs spectra of triangle meshes (.npz with vertices and faces) with at least K eigenpairs; \
both meshes must be consistently oriented (the same outward side). Not for point clouds. The report \
(--report) lists every candidate: its signs, orientation agreement and sampled residual, best first."
)]
struct Args {
    /// Source spectrum (fm-eigs .npz, with its mesh).
    s1: String,
    /// Target spectrum (fm-eigs .npz, with its mesh).
    s2: String,
    /// Searched eigenfunctions M (the constant one included): 2^(M-1) candidates.
    #[arg(short = 'm', long, default_value_t = 6, value_name = "M")]
    m: usize,
    /// Size K of the sampled ZoomOut and of the output map.
    #[arg(short, long, default_value_t = 30, value_name = "K")]
    k: usize,
    /// Farthest-point samples per shape.
    #[arg(long, default_value_t = 1000, value_name = "N")]
    samples: usize,
    /// Output: C12 (K, K) .npy; default stdout.
    #[arg(short, long, value_name = "C12")]
    output: Option<String>,
    /// Report (JSON): every candidate, best first.
    #[arg(long, value_name = "JSON")]
    report: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, body)
}

#[derive(serde::Serialize)]
struct CandidateReport {
    signs: Vec<i8>,
    orientation: f64,
    residual: f64,
}

#[derive(serde::Serialize)]
struct Report {
    tool: &'static str,
    m: usize,
    k: usize,
    samples: usize,
    seconds: f64,
    candidates: Vec<CandidateReport>,
}

fn body(a: &Args) -> Result<()> {
    check_report_stdout(a.output.as_deref(), a.report.as_deref())?;
    let mut outs = vec![a.output.as_deref()];
    if a.report.is_some() {
        outs.push(a.report.as_deref());
    }
    fmtools::check_outputs(&outs)?;
    let t0 = std::time::Instant::now();
    if a.s1 == "-" && a.s2 == "-" {
        return Err(FmError::usage("only one input can be read from stdin ('-')"));
    }
    let s1 = read_spectrum(&a.s1)?;
    let s2 = read_spectrum(&a.s2)?;
    for (s, p) in [(&s1, &a.s1), (&s2, &a.s2)] {
        if s.mesh.is_none() {
            return Err(FmError::input(format!("{}: the spectrum has no mesh (vertices, faces): fm-search scores orientation on triangle meshes", fmtools::display_name(p))));
        }
    }
    let opts = SearchOptions { m: a.m, samples: a.samples, k_search: a.k };
    let prog = Progress::new(TOOL, a.common.quiet);
    let search = sign_search(&s1, &s2, &opts, &mut |i, n| prog.update(&format!("candidate {i}/{n}")))?;
    prog.done();
    let best = search.best();
    let report = Report {
        tool: TOOL,
        m: a.m,
        k: a.k,
        samples: a.samples,
        seconds: t0.elapsed().as_secs_f64(),
        candidates: search.candidates.iter().map(|c| CandidateReport { signs: c.signs.clone(), orientation: c.orientation, residual: c.residual }).collect(),
    };
    Outputs::with(|o| {
        if let Some(r) = a.report.as_deref() {
            o.add_json(Some(r), &report)?;
        }
        o.add_matrix(a.output.as_deref(), best.c12.as_ref())
    })
}
