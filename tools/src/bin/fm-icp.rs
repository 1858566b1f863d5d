//! fm-icp: refine a functional map by spectral ICP (Ovsjanikov et al. 2012, section 6.1; course
//! sections 2.5.2 and 7.3.1), as pyFM's `icp_refine`. The maths is in fmcore::fmap::refine.

use clap::Parser;
use fmcore::error::Result;
use fmcore::fmap::refine;
use fmtools::{read_fmap_for, read_spectra_pair, CommonArgs, Progress, RefinedOutputs};

const TOOL: &str = "fm-icp";

#[derive(Parser, Debug)]
#[command(
    name = "fm-icp",
    version,
    about = "Refine a functional map by spectral ICP (nearest neighbours + orthogonal Procrustes)",
    long_about = "Refine a functional map C12 (k2, k1) by spectral ICP, as pyFM's icp_refine: repeat \
{ p2p_21 = nearest neighbours of Phi2 among Phi1 C12^T; C12 = U V^T where U S V^T = Phi2^T M2 Phi1[p2p_21] } \
on the first k1 / k2 eigenvectors. --iters N runs exactly N iterations (pyFM nit, default 10); \
--iters 0 iterates until max |C_new - C_old| <= --tol (default 1e-10, at most 10000 iterations); \
giving --tol with --iters N > 0 also stops early on that test.",
    after_help = "Examples:\n  \
fm-icp s1.npz s2.npz C12.npy -o C12_icp.npy --p2p-out p2p_21.npy\n  \
fm-solve ... | fm-icp s1.npz s2.npz - --iters 0 --tol 1e-8 -o C12_icp.npy\n\n\
S1/S2 are fm-eigs spectra (.npz: evals, evecs (n, k), mass (n,)). C12 is (k2, k1) .npy or text. \
Outputs: C12 (k2, k1) .npy; p2p_21 (n2,) int64 .npy (0-based), the map of the refined C12."
)]
struct Args {
    /// Source spectrum (fm-eigs .npz), or `-`.
    s1: String,
    /// Target spectrum (fm-eigs .npz), or `-`.
    s2: String,
    /// Initial functional map C12 (k2, k1) .npy/text, or `-`.
    c12: String,
    /// Iterations (0: until converged within --tol).
    #[arg(long, default_value_t = 10, value_name = "N")]
    iters: usize,
    /// Convergence tolerance on max |C_new - C_old| (default 1e-10, used with --iters 0).
    #[arg(long, value_name = "T")]
    tol: Option<f64>,
    /// Nearest neighbours with the adjoint: Phi2 C12 against Phi1 (pyFM use_adj=True).
    #[arg(long)]
    adjoint: bool,
    #[command(flatten)]
    out: RefinedOutputs,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, body)
}

fn body(a: &Args) -> Result<()> {
    if let Some(t) = a.tol {
        if t.is_nan() || t < 0.0 {
            return Err(fmcore::FmError::usage(format!("--tol must be a non-negative number, got {t}")));
        }
    }
    a.out.check()?;
    let (s1, s2) = read_spectra_pair(&a.s1, &a.s2, &a.c12)?;
    let c = read_fmap_for(&a.c12, &s1, &s2)?;
    let opt = refine::IcpOptions { iters: a.iters, tol: a.tol.unwrap_or(1e-10), tol_always: a.tol.is_some(), adjoint: a.adjoint };
    let prog = Progress::new(TOOL, a.common.quiet);
    let r = refine::icp(c.as_ref(), &s1, &s2, opt, &mut |it| prog.update(&format!("iteration {it}")))?;
    prog.done();
    a.out.write(&r, &s1, &s2, a.adjoint)
}
