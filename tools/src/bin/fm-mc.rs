//! fm-mc: correspondence by matrix completion (Kovnatsky, Bronstein, Bresson, Vandergheynst
//! 2015; course section 3.5). The maths is in fmcore::fmap::solve::completion.

use clap::Parser;
use fmcore::error::{FmError, Result};
use fmcore::fmap::convert::fmap_to_p2p;
use fmcore::fmap::energy::descriptor_moments;
use fmcore::fmap::solve::completion::{self as mc, McOptions, Samples};
use fmcore::Spectrum;
use fmtools::{check_binary_stdout, check_report_stdout, display_name, read_matrix_in_place, read_spectrum_first, warn, CommonArgs, Outputs};

const TOOL: &str = "fm-mc";

#[derive(Parser, Debug)]
#[command(
    name = "fm-mc",
    version,
    about = "Functional map by matrix completion: C12 = P Q^T, low rank (course 3.5)",
    long_about = "Correspondence by matrix completion (Kovnatsky, Bronstein, Bresson, Vandergheynst 2015; course \
section 3.5, eq. 3.16). C12 (K' x K') = P Q^T with P, Q (K' x K) minimising\n  \
1/2 (||P||^2 + ||Q||^2) + mu1 (tr(C^T L2 C) + tr(C L1 C^T)) + mu2 ||C A - B||^2 + mu3 ||Phi2 C Phi1^T||_1\n\
with A = Phi1^T M1 F1, B = Phi2^T M2 F2 the corresponding functions in the bases, L the eigenvalues \
scaled by area / (4 pi) (Weyl: about 0, 1, 2, ...), 1/2 (||P||^2 + ||Q||^2) the factorised nuclear norm. \
The L1 term (mu3 > 0) is evaluated on --samples vertices of each shape (farthest points when the \
meshes are stored, else evenly strided) and split off by ADMM; no n2 x n1 matrix is formed.",
    after_help = "Examples:\n  \
fm-descriptors s1.npz --landmarks lm.txt --landmarks-only -n 1 -o f1.npy\n  \
fm-descriptors s2.npz --landmarks lm.txt --landmarks-only -n 1 -o f2.npy\n  \
fm-mc s1.npz s2.npz --f1 f1.npy --f2 f2.npy -k 20 --k-prime 50 -o C12.npy --p2p-out p2p_21.npy\n\n\
Outputs: C12 (K' x K') float64 .npy, p2p_21 (n2,) int64 (nearest neighbours of Phi2 among Phi1 C12^T), \
the JSON report (energies, iterations, the rank and singular values of C12). All or none are written."
)]
struct Args {
    /// Source spectrum .npz (fm-eigs).
    s1: String,
    /// Target spectrum .npz (fm-eigs).
    s2: String,
    /// Functions on shape 1, (n1, q) .npy or text.
    #[arg(long, value_name = "F1")]
    f1: String,
    /// The corresponding functions on shape 2, (n2, q).
    #[arg(long, value_name = "F2")]
    f2: String,
    /// Rank bound: the factors' width K.
    #[arg(short = 'k', long, default_value_t = 20, value_name = "K")]
    k: usize,
    /// Basis size K' (>= K) on both shapes.
    #[arg(long, default_value_t = 50, value_name = "K'")]
    k_prime: usize,
    /// Dirichlet (smoothness) weight.
    #[arg(long, default_value_t = 1e-3, value_name = "W")]
    mu1: f64,
    /// Data term weight.
    #[arg(long, default_value_t = 1e3, value_name = "W")]
    mu2: f64,
    /// L1 (localisation) weight of the map's kernel; 0 turns ADMM off.
    #[arg(long, default_value_t = 0.0, value_name = "W")]
    mu3: f64,
    /// Vertex samples per shape for the L1 term.
    #[arg(long, default_value_t = 300, value_name = "S")]
    samples: usize,
    /// ADMM penalty rho.
    #[arg(long, default_value_t = 1.0, value_name = "RHO")]
    rho: f64,
    /// ADMM iterations at most.
    #[arg(long, default_value_t = 50, value_name = "N")]
    admm_iters: usize,
    /// L-BFGS stop: max |gradient|.
    #[arg(long, default_value_t = 1e-8, value_name = "TOL")]
    gtol: f64,
    /// L-BFGS iteration limit (per ADMM step).
    #[arg(long, default_value_t = 20000, value_name = "N")]
    max_iter: usize,
    /// Output C12 (K' x K') .npy; default stdout.
    #[arg(short, long, value_name = "C12.npy")]
    output: Option<String>,
    /// Output p2p_21 (n2,) int64 .npy.
    #[arg(long, value_name = "P21.npy")]
    p2p_out: Option<String>,
    /// JSON report.
    #[arg(long, value_name = "JSON")]
    report: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, body)
}

fn samples_of(s: &Spectrum, count: usize) -> Vec<usize> {
    match &s.mesh {
        Some(m) => fmcore::collection::network::fps_euclidean(&m.vertices, count.min(s.n())),
        None => mc::stride_samples(s.n(), count),
    }
}

fn body(a: &Args) -> Result<()> {
    check_binary_stdout(a.output.as_deref())?;
    check_report_stdout(a.output.as_deref(), a.report.as_deref())?;
    if a.k < 1 {
        return Err(FmError::usage("k must be at least 1"));
    }
    if a.k_prime < a.k {
        return Err(FmError::usage(format!("--k-prime {} is smaller than the rank bound k = {}", a.k_prime, a.k)));
    }
    for (name, v) in [("mu1", a.mu1), ("mu2", a.mu2), ("mu3", a.mu3)] {
        if !(v >= 0.0 && v.is_finite()) {
            return Err(FmError::usage(format!("--{name} must be finite and non-negative")));
        }
    }
    if !(a.mu2 > 0.0) {
        return Err(FmError::usage("--mu2 (the data term) must be positive"));
    }
    if a.mu3 > 0.0 && (a.samples < 1 || !(a.rho > 0.0 && a.rho.is_finite())) {
        return Err(FmError::usage("--samples must be at least 1 and --rho positive"));
    }
    let kp = a.k_prime;
    let (s1, s2) = (read_spectrum_first(&a.s1, kp)?, read_spectrum_first(&a.s2, kp)?);
    let (n1s, n2s) = (display_name(&a.s1), display_name(&a.s2));
    for (s, name) in [(&s1, n1s), (&s2, n2s)] {
        if kp > s.k() {
            return Err(FmError::input(format!("{name}: --k-prime {kp} but only {} eigenpairs are stored", s.k())));
        }
    }
    let (f1, f2) = (read_matrix_in_place(&a.f1)?, read_matrix_in_place(&a.f2)?);
    for (f, s, path, name) in [(&f1, &s1, &a.f1, n1s), (&f2, &s2, &a.f2, n2s)] {
        let v = f.view();
        if v.nrows() != s.n() {
            return Err(FmError::input(format!("{}: {} rows but {name} has {} vertices", display_name(path), v.nrows(), s.n())));
        }
        if !(0..v.ncols()).all(|j| (0..v.nrows()).all(|i| v[(i, j)].is_finite())) {
            return Err(FmError::input(format!("{}: the functions are not finite", display_name(path))));
        }
    }
    if f1.view().ncols() != f2.view().ncols() {
        return Err(FmError::input(format!(
            "{}: {} columns but {} has {}",
            display_name(&a.f2),
            f2.view().ncols(),
            display_name(&a.f1),
            f1.view().ncols()
        )));
    }
    let (phi1, phi2) = (s1.evecs.as_ref().subcols(0, kp), s2.evecs.as_ref().subcols(0, kp));
    let (am, _) = descriptor_moments(phi1, &s1.mass, f1.view(), false);
    let (bm, _) = descriptor_moments(phi2, &s2.mass, f2.view(), false);
    let l1 = mc::scaled_eigenvalues(&s1.evals[..kp], &s1.mass);
    let l2 = mc::scaled_eigenvalues(&s2.evals[..kp], &s2.mass);
    let samples = if a.mu3 > 0.0 {
        let (i1, i2) = (samples_of(&s1, a.samples), samples_of(&s2, a.samples));
        let (a1, a2): (f64, f64) = (s1.mass.iter().sum(), s2.mass.iter().sum());
        Some(Samples {
            phi1s: mc::sample_rows(phi1, &i1),
            phi2s: mc::sample_rows(phi2, &i2),
            weight: (a1 / i1.len() as f64) * (a2 / i2.len() as f64),
        })
    } else {
        None
    };
    let opts = McOptions {
        rank: a.k,
        mu1: a.mu1,
        mu2: a.mu2,
        mu3: a.mu3,
        rho: a.rho,
        admm_iters: a.admm_iters,
        gtol: a.gtol,
        max_iter: a.max_iter,
        ..McOptions::default()
    };
    let t0 = std::time::Instant::now();
    let sol = mc::complete(am.as_ref(), bm.as_ref(), &l1, &l2, samples.as_ref(), &opts)?;
    let secs = t0.elapsed().as_secs_f64();
    if !sol.converged {
        warn(TOOL, a.common.quiet, "the completion did not converge to the tolerance");
    }
    let p2p = if a.p2p_out.is_some() { Some(fmap_to_p2p(sol.c.as_ref(), phi1, phi2, false)?) } else { None };
    let sv: Vec<f64> = sol.c.as_ref().singular_values().map(|v| v.to_vec()).unwrap_or_default();
    let report = serde_json::json!({
        "k": a.k, "k_prime": kp, "n_functions": f1.view().ncols(),
        "weights": {"mu1": a.mu1, "mu2": a.mu2, "mu3": a.mu3},
        "energy": sol.energy, "factor_norm": sol.factor_norm, "nuclear_norm": sv.iter().sum::<f64>(),
        "dirichlet": sol.dirichlet, "data": sol.data, "l1": sol.l1,
        "singular_values": sv, "iterations": sol.n_iter, "admm_iterations": sol.admm_iters,
        "converged": sol.converged, "seconds": secs,
    });
    Outputs::with(|o| {
        o.add_matrix(a.output.as_deref(), sol.c.as_ref())?;
        if let Some(p) = &p2p {
            o.add_index_vec(a.p2p_out.as_deref(), p)?;
        }
        match &a.report {
            Some(p) => o.add_json(Some(p), &report),
            None => Ok(()),
        }
    })
}
