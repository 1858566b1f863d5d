//! fm-jointdiag: coupled quasi-harmonic bases of two shapes by joint approximate
//! diagonalisation (course section 3.1). The maths is in fmcore::spectral::coupled, the
//! optimisation in fmcore::manifold.

use clap::Parser;
use fmcore::error::FmError;
use fmcore::io::npy::{npy_f64, npy_mat, NpzOut};
use fmcore::manifold::{MadmmOptions, SolverOptions};
use fmcore::spectral::coupled::{self as cp, Coupling, Energy, JointDiag, JointDiagOptions};
use fmtools::{check_binary_stdout, display_name, read_matrix, read_spectrum_first, warn, CommonArgs, Outputs};

const TOOL: &str = "fm-jointdiag";

#[derive(Parser, Debug)]
#[command(
    name = "fm-jointdiag",
    version,
    about = "Coupled quasi-harmonic bases of two shapes by joint diagonalisation (course 3.1)",
    long_about = "Coupled quasi-harmonic bases (Kovnatsky et al. 2013): P, Q in St(k', k) minimising\n  \
D(P, L1) + D(Q, L2) + mu ||P^T A - Q^T B||_F^2\n\
with L the first k' eigenvalues, A = Phi1^T M1 F, B = Phi2^T M2 G for corresponding functions F, G \
(columns), and D = tr(P^T L P) (--energy trace) or the off-diagonal penalty sum_{i!=j} (P^T L P)_ij^2 \
(--energy offdiag). --robust replaces the squared coupling by its l1 (entrywise) or l2,1 (one group per \
function) norm, solved by MADMM. By default every function's projection on the first k' eigenfunctions is scaled to unit M-norm (the columns of A, B to unit length) and each shape's \
eigenvalues are divided by its lambda_k', so mu = 1 is scale-free. Riemannian L-BFGS (or conjugate \
gradient, --solver cg) on St(k', k)^2 from P = Q = [I_k; 0].\n\n\
The coupled bases Phi1 P and Phi2 Q are M-orthonormal; in them the map is the identity. In the original \
bases the map of functions 1 -> 2 is C12 = Q P^T (k' x k'), and p2p_21 matches each vertex of shape 2 \
to the vertex of shape 1 with the nearest row of Phi1 P.",
    after_help = "Examples:\n  \
fm-descriptors s1.npz --kind hks -n 5 --landmarks l1.txt --landmarks-only -o f1.npy  (and f2.npy)\n  \
fm-jointdiag s1.npz s2.npz --f1 f1.npy --f2 f2.npy -k 20 --k-prime 40 -o bases.npz --p2p-out p21.npy\n  \
fm-jointdiag s1.npz s2.npz --f1 f1.npy --f2 f2.npy -k 20 --k-prime 40 --spectra-out c1.npz c2.npz\n  \
fm-solve c1.npz c2.npz --descr1 d1.npy --descr2 d2.npy -k 20 -o C.npy   (any tool runs on c1/c2)\n\n\
Outputs: -o BASES.npz holds P, Q (k' x k), energy [total, diag1, diag2, coupling] (in the normalised \
units of the solve), rayleigh1, rayleigh2 (diag(P^T L P) in each shape's own eigenvalue units) and \
C12 (k' x k'). --spectra-out C1.npz C2.npz writes the coupled bases as two fm-eigs spectra \
(evecs = Phi P, evals = the Rayleigh quotients, same mass and mesh), which fm-solve, fm-p2p, \
fm-zoomout and the other tools read unchanged; between them the map is the identity."
)]
struct Args {
    /// Spectrum of shape 1 (fm-eigs .npz).
    s1: String,
    /// Spectrum of shape 2.
    s2: String,
    /// Functions on shape 1, (n1, q) .npy or text.
    #[arg(long, value_name = "F1.npy")]
    f1: String,
    /// The corresponding functions on shape 2, (n2, q).
    #[arg(long, value_name = "F2.npy")]
    f2: String,
    /// Size k of the coupled bases.
    #[arg(short = 'k', long, default_value_t = 20, value_name = "K")]
    k: usize,
    /// Eigenpairs k' of each shape the coupled bases combine (k' >= k).
    #[arg(long = "k-prime", default_value_t = 40, value_name = "K'")]
    k_prime: usize,
    /// Coupling weight mu.
    #[arg(long, default_value_t = 1.0, value_name = "MU")]
    mu: f64,
    /// Diagonality term.
    #[arg(long, value_enum, default_value_t = EnergyArg::Trace)]
    energy: EnergyArg,
    /// Robust coupling by MADMM: l1 (entrywise, the default) or l21 (one group per function).
    #[arg(long, value_enum, num_args = 0..=1, default_missing_value = "l1", value_name = "NORM")]
    robust: Option<RobustArg>,
    /// MADMM penalty rho (--robust).
    #[arg(long, default_value_t = 10.0, value_name = "RHO")]
    rho: f64,
    /// Keep the functions and eigenvalues as given (no unit-norm columns of A, B, no division by lambda_k').
    #[arg(long)]
    no_normalize: bool,
    /// Stop at this Riemannian gradient norm.
    #[arg(long, default_value_t = 1e-6, value_name = "TOL")]
    gtol: f64,
    /// Solver of the smooth problem: Riemannian conjugate gradient (PR+) or L-BFGS.
    #[arg(long, value_enum, default_value_t = SolverArg::Lbfgs)]
    solver: SolverArg,
    /// Iteration limit (outer MADMM iterations with --robust).
    #[arg(long, default_value_t = 2000, value_name = "N")]
    max_iter: usize,
    /// Output: P, Q, energies, Rayleigh quotients and C12 (.npz).
    #[arg(short, long, value_name = "BASES.npz")]
    output: Option<String>,
    /// Write the coupled bases as two spectra (fm-eigs .npz) for the other tools.
    #[arg(long, num_args = 2, value_names = ["C1.npz", "C2.npz"])]
    spectra_out: Option<Vec<String>>,
    /// Write C12 = Q P^T (k' x k', maps functions 1 -> 2 in the original bases) .npy.
    #[arg(long, value_name = "C12.npy")]
    c12_out: Option<String>,
    /// Write p2p_21 (n2,) int64 .npy.
    #[arg(long, value_name = "P21.npy")]
    p2p_out: Option<String>,
    /// Write a JSON report (energies, iterations, convergence).
    #[arg(long, value_name = "JSON")]
    report: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum EnergyArg {
    Trace,
    Offdiag,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
enum SolverArg {
    Cg,
    Lbfgs,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum RobustArg {
    L1,
    L21,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, |args| {
        let (s1o, s2o) = match &args.spectra_out {
            Some(v) => (Some(v[0].as_str()), Some(v[1].as_str())),
            None => (None, None),
        };
        let outs = [args.output.as_deref(), s1o, s2o, args.c12_out.as_deref(), args.p2p_out.as_deref(), args.report.as_deref()];
        if outs.iter().all(|o| o.is_none()) {
            return Err(FmError::usage("nothing to write: give -o, --spectra-out, --c12-out, --p2p-out or --report"));
        }
        for o in &outs[..5] {
            check_binary_stdout(*o)?;
        }
        let given: Vec<&str> = outs.iter().flatten().copied().collect();
        if given.iter().filter(|p| **p == "-").count() > 1 {
            return Err(FmError::usage("two outputs would go to stdout: give file names"));
        }
        for (i, p) in given.iter().enumerate() {
            if *p != "-" && given[..i].contains(p) {
                return Err(FmError::usage(format!("{p}: given for two outputs")));
            }
        }
        let (k, kp) = (args.k, args.k_prime);
        if k < 1 {
            return Err(FmError::usage("-k must be at least 1"));
        }
        if kp < k {
            return Err(FmError::usage(format!("--k-prime {kp} is smaller than -k {k}")));
        }
        if !(args.mu >= 0.0 && args.mu.is_finite()) {
            return Err(FmError::usage(format!("--mu {} must be finite and non-negative", args.mu)));
        }
        if !(args.rho > 0.0 && args.rho.is_finite()) {
            return Err(FmError::usage(format!("--rho {} must be positive", args.rho)));
        }
        let (n1s, n2s) = (display_name(&args.s1).to_string(), display_name(&args.s2).to_string());
        let s1 = read_spectrum_first(&args.s1, kp)?;
        let s2 = read_spectrum_first(&args.s2, kp)?;
        for (s, name) in [(&s1, &n1s), (&s2, &n2s)] {
            if kp > s.k() {
                return Err(FmError::input(format!("{name}: --k-prime {kp} but only {} eigenpairs are stored", s.k())));
            }
        }
        let f = read_matrix(&args.f1)?;
        let g = read_matrix(&args.f2)?;
        let (f1n, f2n) = (display_name(&args.f1), display_name(&args.f2));
        for (m, s, fname, sname) in [(&f, &s1, f1n, &n1s), (&g, &s2, f2n, &n2s)] {
            if m.nrows() != s.n() {
                return Err(FmError::input(format!("{fname}: {} rows but {sname} has {} vertices", m.nrows(), s.n())));
            }
            for j in 0..m.ncols() {
                if let Some(i) = (0..m.nrows()).find(|&i| !m[(i, j)].is_finite()) {
                    return Err(FmError::input(format!("{fname}: non-finite value at row {i}, column {j}")));
                }
                if !args.no_normalize && (0..m.nrows()).all(|i| m[(i, j)] == 0.0) {
                    return Err(FmError::input(format!("{fname}: column {j} is zero (cannot be normalised)")));
                }
            }
        }
        if f.ncols() != g.ncols() {
            return Err(FmError::input(format!("{f2n}: {} functions (columns) but {f1n} has {}", g.ncols(), f.ncols())));
        }
        if f.ncols() == 0 {
            return Err(FmError::input(format!("{f1n}: no functions (0 columns)")));
        }
        let energy = match args.energy {
            EnergyArg::Trace => Energy::Trace,
            EnergyArg::Offdiag => Energy::OffDiag,
        };
        let coupling = match args.robust {
            None => Coupling::Squared,
            Some(RobustArg::L1) => Coupling::L1,
            Some(RobustArg::L21) => Coupling::L21,
        };
        let pb = JointDiag::from_spectra(&s1, &s2, f.as_ref(), g.as_ref(), kp, args.mu, energy, !args.no_normalize)?;
        let solver = SolverOptions { max_iter: args.max_iter, gtol: args.gtol, ..SolverOptions::default() };
        // MADMM stops when both residuals are below 1e-5 (the functions are unit vectors in A, B).
        let madmm = MadmmOptions { rho: args.rho, max_iter: args.max_iter, tol_primal: 1e-5, tol_dual: 1e-5, ..MadmmOptions::default() };
        let opts = JointDiagOptions { k, coupling, solver, lbfgs: args.solver == SolverArg::Lbfgs, madmm };
        let t0 = std::time::Instant::now();
        let r = cp::solve(&pb, &opts)?;
        let secs = t0.elapsed().as_secs_f64();
        if !r.converged {
            warn(TOOL, args.common.quiet, &format!("did not converge in {} iterations (gradient norm {:.2e})", r.iterations, r.grad_norm));
        }
        let c1 = cp::coupled_spectrum(&s1, r.p.as_ref());
        let c2 = cp::coupled_spectrum(&s2, r.q.as_ref());
        let c12 = cp::coupled_fmap(r.p.as_ref(), r.q.as_ref());
        let p2p = if args.p2p_out.is_some() { Some(cp::coupled_p2p(c1.evecs.as_ref(), c2.evecs.as_ref())) } else { None };
        let t = r.terms;
        let e = [t.total, t.diag1, t.diag2, t.coupling];
        let report = serde_json::json!({
            "k": k, "k_prime": kp, "n_functions": f.ncols(), "mu": args.mu,
            "energy_kind": format!("{:?}", args.energy).to_lowercase(),
            "coupling": match coupling { Coupling::Squared => "squared", Coupling::L1 => "l1", Coupling::L21 => "l21" },
            "normalized": !args.no_normalize,
            "energy": t.total, "diag1": t.diag1, "diag2": t.diag2, "coupling_term": t.coupling,
            "initial_energy": r.initial.total,
            "trace1": cp::rayleigh(&s1.evals[..kp], r.p.as_ref()).iter().sum::<f64>(),
            "trace2": cp::rayleigh(&s2.evals[..kp], r.q.as_ref()).iter().sum::<f64>(),
            "iterations": r.iterations, "grad_norm": r.grad_norm, "converged": r.converged,
            "primal_residual": r.residuals.0, "dual_residual": r.residuals.1, "seconds": secs,
        });
        Outputs::with(|o| {
            if let Some(path) = args.output.as_deref() {
                let mut z = NpzOut::new();
                z.add("P", npy_mat(r.p.as_ref()))
                    .add("Q", npy_mat(r.q.as_ref()))
                    .add("energy", npy_f64(&[4], &e))
                    .add("rayleigh1", npy_f64(&[k], &c1.evals))
                    .add("rayleigh2", npy_f64(&[k], &c2.evals))
                    .add("C12", npy_mat(c12.as_ref()));
                o.add_bytes(Some(path), z.to_bytes()?)?;
            }
            if let (Some(a), Some(b)) = (s1o, s2o) {
                o.add_bytes(Some(a), c1.to_npz()?)?;
                o.add_bytes(Some(b), c2.to_npz()?)?;
            }
            if let Some(path) = args.c12_out.as_deref() {
                o.add_matrix(Some(path), c12.as_ref())?;
            }
            if let (Some(path), Some(p)) = (args.p2p_out.as_deref(), &p2p) {
                o.add_index_vec(Some(path), p)?;
            }
            match &args.report {
                Some(p) => o.add_json(Some(p), &report),
                None => Ok(()),
            }
        })
    })
}
