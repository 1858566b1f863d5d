//! fm-psc: a functional map from corresponding functions given in an unknown order, by permuted
//! sparse coding (Pokrass et al. 2013; course section 3.3). The maths is in
//! fmcore::fmap::solve::psc.

use clap::Parser;
use fmcore::error::{FmError, Result};
use fmcore::fmap::convert::fmap_to_p2p;
use fmcore::fmap::energy::descriptor_moments;
use fmcore::fmap::solve::psc::{self, PscOptions};
use fmcore::io::npy::npy_i64;
use fmcore::spectral::descriptors::normalize_columns;
use fmtools::{check_outputs, display_name, read_index_vec, read_matrix, read_spectrum_first, CommonArgs, Outputs, Progress};

const TOOL: &str = "fm-psc";

#[derive(Parser, Debug)]
#[command(
    name = "fm-psc",
    version,
    about = "Functional map from corresponding functions in unknown order (permuted sparse coding)",
    long_about = "Permuted sparse coding (Pokrass, Bronstein, Bronstein, Sprechmann, Sapiro 2013; course section 3.3). \
Column i of F1 corresponds to an unknown column pi(i) of F2. With A = Phi1^T M1 F1 (k x q), B = Phi2^T M2 F2 (k x r), \
the columns of F1 and F2 first scaled to unit M-norm, minimises\n  \
1/2 ||B Pi - C A - O||^2 + mu ||W o C||_1 + mu_O sum_i ||o_i||_2\n\
over C = C12 (k x k), the assignment Pi (r x q) and, with --mu-outlier, the column-sparse outlier matrix O (without it O = 0). \
W_ij = |lambda1_j - lambda2_i| / max lambda is a funnel mask. Alternates a weighted lasso for C (monotone FISTA) \
with the exact joint (Pi, O) step (a linear assignment of Huber costs; with O a column of F1 may also stay unmatched), \
from C = 0 and Pi the assignment of the columns' absolute spectral coefficients. The objective never increases.",
    after_help = "Examples:\n  \
fm-descriptors s1.npz --kind hks -n 1 --landmarks l1.txt --landmarks-only -o f1.npy\n  \
fm-psc s1.npz s2.npz --f1 f1.npy --f2 f2_shuffled.npy -k 30 -o C12.npy --perm-out perm.npy --p2p-out p2p_21.npy\n  \
fm-psc s1.npz s2.npz --f1 f1.npy --f2 f2_noisy.npy -k 30 --mu-outlier 0.2 -o C12.npy --perm-out perm.npy --report r.json\n\n\
Outputs: C12 (k x k) float64 .npy; PERM (q,) int64, PERM[i] = the column of F2 matched to column i of F1, -1 when flagged \
an outlier (unmatched, or o_i != 0); p2p_21 (n2,) int64 (nearest neighbours of the spectral embeddings); the report (objective per \
outer iteration, FISTA iterations, changed assignments, outlier column norms ||o_i||). All or none are written. \
F2 may have more columns than F1 (r >= q); r < q needs --mu-outlier."
)]
struct Args {
    /// Spectrum of shape 1 (fm-eigs .npz).
    s1: String,
    /// Spectrum of shape 2 (fm-eigs .npz).
    s2: String,
    /// Functions on shape 1, (n1, q) .npy or text.
    #[arg(long, value_name = "F1")]
    f1: String,
    /// Functions on shape 2, (n2, r), in an unknown order.
    #[arg(long, value_name = "F2")]
    f2: String,
    /// Basis size on both shapes.
    #[arg(short = 'k', long, default_value_t = 30, value_name = "K")]
    k: usize,
    /// Weight of the funnel-weighted l1 norm of C.
    #[arg(long, default_value_t = 0.1, value_name = "MU")]
    mu: f64,
    /// Weight of the outlier matrix's l1,2 norm (turns on the robust model).
    #[arg(long, value_name = "MU_O")]
    mu_outlier: Option<f64>,
    /// Outer iterations (C-step, then assignment step), at most.
    #[arg(long, default_value_t = 10, value_name = "N")]
    iters: usize,
    /// FISTA iterations per C-step, at most.
    #[arg(long, default_value_t = 3000, value_name = "N")]
    c_iters: usize,
    /// Initial assignment (q,) .npy or text: the column of F2 for each column of F1.
    #[arg(long, value_name = "PERM")]
    init_perm: Option<String>,
    /// F2's columns are in F1's order (or --init-perm's): solve C only (the known-order solve).
    #[arg(long)]
    known_order: bool,
    /// Output C12 (k x k) .npy; default stdout.
    #[arg(short, long, value_name = "C12.npy")]
    output: Option<String>,
    /// Output PERM (q,) int64 .npy.
    #[arg(long, value_name = "PERM.npy")]
    perm_out: Option<String>,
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

fn body(a: &Args) -> Result<()> {
    let mut outs = vec![a.output.as_deref()];
    outs.extend([&a.perm_out, &a.p2p_out, &a.report].iter().filter_map(|o| o.as_deref().map(Some)));
    check_outputs(&outs)?;
    if a.k < 1 {
        return Err(FmError::usage("k must be at least 1"));
    }
    if !(a.mu >= 0.0 && a.mu.is_finite()) {
        return Err(FmError::usage(format!("--mu must be finite and >= 0, got {}", a.mu)));
    }
    if let Some(m) = a.mu_outlier {
        if !(m > 0.0 && m.is_finite()) {
            return Err(FmError::usage(format!("--mu-outlier must be finite and > 0, got {m}")));
        }
    }
    if a.iters == 0 || a.c_iters == 0 {
        return Err(FmError::usage("--iters and --c-iters must be positive"));
    }
    let (s1, s2) = (read_spectrum_first(&a.s1, a.k)?, read_spectrum_first(&a.s2, a.k)?);
    let (n1, n2) = (display_name(&a.s1), display_name(&a.s2));
    for (s, name) in [(&s1, n1), (&s2, n2)] {
        if s.n() == 0 || a.k > s.k() {
            return Err(FmError::input(format!("{name}: k = {} but only {} eigenpairs are stored ({} vertices)", a.k, s.k(), s.n())));
        }
    }
    let (mut f1, mut f2) = (read_matrix(&a.f1)?, read_matrix(&a.f2)?);
    for (f, s, path, name) in [(&f1, &s1, &a.f1, n1), (&f2, &s2, &a.f2, n2)] {
        if f.nrows() != s.n() {
            return Err(FmError::input(format!("{}: {} rows but {name} has {} vertices", display_name(path), f.nrows(), s.n())));
        }
        if f.ncols() == 0 {
            return Err(FmError::input(format!("{}: no functions (0 columns)", display_name(path))));
        }
    }
    let (q, r) = (f1.ncols(), f2.ncols());
    if r < q && a.mu_outlier.is_none() {
        return Err(FmError::input(format!(
            "{}: {r} functions but {} has {q}; fewer functions on shape 2 need --mu-outlier",
            display_name(&a.f2),
            display_name(&a.f1)
        )));
    }
    for (f, s, path) in [(&mut f1, &s1, &a.f1), (&mut f2, &s2, &a.f2)] {
        normalize_columns(f, &s.mass).map_err(|e| e.context(display_name(path)))?;
    }
    let init_perm = match (&a.init_perm, a.known_order) {
        (Some(p), _) => {
            let v = read_index_vec(p)?;
            let name = display_name(p);
            if v.len() != q {
                return Err(FmError::input(format!("{name}: {} entries but {} has {q} columns", v.len(), display_name(&a.f1))));
            }
            let mut used = vec![false; r];
            let mut out = Vec::with_capacity(q);
            for (i, &j) in v.iter().enumerate() {
                if j < 0 || j as usize >= r || used[j as usize] {
                    return Err(FmError::input(format!("{name}: entry {i} ({j}) is out of range 0..{r} or repeated")));
                }
                used[j as usize] = true;
                out.push(j as usize);
            }
            Some(out)
        }
        (None, true) => {
            if r < q {
                return Err(FmError::input(format!("{}: --known-order needs at least as many columns as {}", display_name(&a.f2), display_name(&a.f1))));
            }
            Some((0..q).collect())
        }
        (None, false) => None,
    };
    let (phi1, phi2) = (s1.evecs.as_ref().subcols(0, a.k), s2.evecs.as_ref().subcols(0, a.k));
    let (am, _) = descriptor_moments(phi1, &s1.mass, f1.as_ref(), false);
    let (bm, _) = descriptor_moments(phi2, &s2.mass, f2.as_ref(), false);
    let w = psc::funnel_mask(&s1.evals[..a.k], &s2.evals[..a.k]);
    let opt = PscOptions { mu: a.mu, mu_outlier: a.mu_outlier, iters: a.iters, c_iters: a.c_iters, init_perm, fixed_perm: a.known_order, ..Default::default() };
    let prog = Progress::new(TOOL, a.common.quiet);
    prog.update("solving");
    let t0 = std::time::Instant::now();
    let res = psc::psc(am.as_ref(), bm.as_ref(), w.as_ref(), &opt)?;
    let t_solve = t0.elapsed().as_secs_f64();
    let p2p = match &a.p2p_out {
        Some(_) => {
            prog.update("point map");
            Some(fmap_to_p2p(res.c.as_ref(), phi1, phi2, false)?)
        }
        None => None,
    };
    prog.done();
    let n_out = res.perm.iter().filter(|&&p| p < 0).count();
    let report = serde_json::json!({
        "k": a.k, "q": q, "r": r, "mu": a.mu, "mu_outlier": a.mu_outlier,
        "known_order": a.known_order,
        "objective_init": res.objective_init,
        "objective": res.objective,
        "fista_iters": res.fista_iters,
        "changed": res.changed,
        "init_perm": res.init_assign,
        "outer": res.objective.len(),
        "converged": res.converged,
        "n_outliers": n_out,
        "outlier_norms": res.outlier_norms,
        "seconds_solve": t_solve,
        "seconds": t0.elapsed().as_secs_f64(),
    });
    Outputs::with(|o| {
        o.add_matrix(a.output.as_deref(), res.c.as_ref())?;
        if let Some(p) = &a.perm_out {
            o.add_bytes(Some(p), npy_i64(&[q], &res.perm))?;
        }
        if let (Some(p), Some(m)) = (&a.p2p_out, &p2p) {
            o.add_index_vec(Some(p), m)?;
        }
        match &a.report {
            Some(p) => o.add_json(Some(p), &report),
            None => Ok(()),
        }
    })
}
