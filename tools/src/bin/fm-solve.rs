//! fm-solve: the functional map C12 from two spectra and their descriptors (pyFM 1.3.1's
//! `FunctionalMapping.fit`). The maths is in fmcore::fmap::solve.

use clap::Parser;
use fmcore::spectral::descriptors::{self as ds, Kind};
use fmcore::error::{FmError, Result};
use fmcore::fmap::energy::{TermOptions, Weights};
use fmcore::fmap::solve::coupled::{self, CoupledOptions};
use fmcore::fmap::solve::{self as fs, Init, Method, ShapeData, SolveOptions};
use fmcore::Spectrum;
use fmcore::Mesh;
use fmtools::{
    check_binary_stdout, check_report_stdout, display_name, hstack, read_landmarks, read_matrix, read_matrix_in_place, read_mesh, read_spectrum_first, warn,
    CommonArgs, Outputs,
};

const TOOL: &str = "fm-solve";

#[derive(Parser, Debug)]
#[command(
    name = "fm-solve",
    version,
    about = "Solve for the functional map C12 (pyFM FunctionalMapping.fit compatible)",
    long_about = "Solve for the functional map C12 (k2 x k1, maps coefficients of functions on shape 1 to \
shape 2) minimising, as pyFM 1.3.1's FunctionalMapping.fit,\n  \
w_descr ||C A - B||^2 + w_lap sum mask o C^2 + w_dcomm sum_i ||C X_i - Y_i C||^2 + w_orient sum_i ||C O1_i - O2_i C||^2\n\
(each term halved and divided by pyFM's canonical normaliser; only the ratios of the weights matter), \
with A, B the descriptors projected on the bases, mask the resolvent Laplacian mask, X_i, Y_i the \
descriptor multiplication operators and O_i the orientation-preserving operators (needs the meshes). \
The first column of C is fixed to sign * sqrt(area2/area1) e_0 as in pyFM. With only the descriptor \
and Laplacian terms the solve is closed-form row by row; otherwise L-BFGS.",
    after_help = "Examples:\n  \
fm-descriptors s1.npz -o d1.npy && fm-descriptors s2.npz -o d2.npy\n  \
fm-solve s1.npz s2.npz --descr1 d1.npy --descr2 d2.npy -k 50 -o C12.npy\n  \
fm-solve s1.npz s2.npz --descr1 d1.npy --descr2 d2.npy -k 30 --w-descr 1 --w-lap 0.1 --w-dcomm 1 --w-orient 1 -o C12.npy\n  \
fm-solve s1.npz s2.npz --descr1 d1.npy --descr2 d2.npy --landmarks1 l1.txt --landmarks2 l2.txt -o C12.npy\n\n\
Defaults are pyFM's fit defaults (K = 50, w_descr 0.1, w_lap 1e-3, w_dcomm 1), except w_orient: 1 when \
both meshes are known (stored in the spectra or given with --mesh1/--mesh2), else 0 (pyFM: always 0, \
which usually gives left-right flipped maps). Output: C12 (k2 x k1) float64 .npy."
)]
struct Args {
    /// Source spectrum .npz (fm-eigs).
    s1: String,
    /// Target spectrum .npz (fm-eigs).
    s2: String,
    /// Descriptors on shape 1, (n1, p) .npy or text (e.g. from fm-descriptors).
    #[arg(long, value_name = "D1")]
    descr1: String,
    /// Descriptors on shape 2, (n2, p).
    #[arg(long, value_name = "D2")]
    descr2: String,
    /// Basis size on both shapes (pyFM K).
    #[arg(short = 'k', long, default_value_t = 50, value_name = "K")]
    k: usize,
    /// Basis size on shape 1 (overrides -k).
    #[arg(long, value_name = "K1")]
    k1: Option<usize>,
    /// Basis size on shape 2 (overrides -k).
    #[arg(long, value_name = "K2")]
    k2: Option<usize>,
    /// Descriptor preservation weight.
    #[arg(long, default_value_t = 1e-1, value_name = "W")]
    w_descr: f64,
    /// Laplacian commutativity weight.
    #[arg(long, default_value_t = 1e-3, value_name = "W")]
    w_lap: f64,
    /// Descriptor commutativity weight.
    #[arg(long, default_value_t = 1.0, value_name = "W")]
    w_dcomm: f64,
    /// Orientation term weight; default 1 when both meshes are known, else 0.
    #[arg(long, value_name = "W")]
    w_orient: Option<f64>,
    /// Use orientation-reversing operators (for symmetric maps).
    #[arg(long)]
    orient_reversing: bool,
    /// Mesh of shape 1 (OFF/OBJ/PLY) when S1 stores none, or to override it.
    #[arg(long, value_name = "MESH")]
    mesh1: Option<String>,
    /// Mesh of shape 2.
    #[arg(long, value_name = "MESH")]
    mesh2: Option<String>,
    /// Landmark vertices on shape 1 (0-based, .npy or text); their kernels become descriptors.
    #[arg(long, value_name = "FILE", requires = "landmarks2")]
    landmarks1: Option<String>,
    /// Corresponding landmark vertices on shape 2 (same length).
    #[arg(long, value_name = "FILE", requires = "landmarks1")]
    landmarks2: Option<String>,
    /// Landmark descriptor family (pyFM uses the same family as the plain descriptors).
    #[arg(long, value_enum, default_value_t = Kernel::Wks)]
    lm_kind: Kernel,
    /// Energies/times per landmark (pyFM n_descr).
    #[arg(long, default_value_t = 100, value_name = "N")]
    lm_n: usize,
    /// Eigenpairs used for the landmark descriptors; default 128 or all stored.
    #[arg(long, value_name = "K")]
    lm_k: Option<usize>,
    /// Use the plain Laplacian mask (lambda1_j - lambda2_i)^2 instead of pyFM's resolvent mask.
    #[arg(long)]
    no_resolvent: bool,
    /// Resolvent mask exponent gamma.
    #[arg(long, default_value_t = 0.5, value_name = "G")]
    resolvent_gamma: f64,
    /// Initial map: zeros or identity (pyFM optinit); the first column is always fixed.
    #[arg(long, value_enum, default_value_t = InitArg::Zeros)]
    init: InitArg,
    /// Initial map from a file (k2 x k1 .npy or text) instead of --init.
    #[arg(long, value_name = "C0")]
    init_map: Option<String>,
    /// Solver: auto (closed form when only descr+lap are on), cg (preconditioned conjugate gradient; `lbfgs` is accepted as its old name), closed.
    #[arg(long, value_enum, default_value_t = MethodArg::Auto)]
    method: MethodArg,
    /// Solver stop: max |gradient| (pyFM/SciPy use 1e-5; tighter here so the energy is never above pyFM's).
    #[arg(long, default_value_t = 1e-6, value_name = "TOL")]
    pgtol: f64,
    /// Drop descriptor recombinations with singular value below TOL * the largest (TOL / 3
    /// for the orientation operators): the operator energies change by about TOL^2 relative,
    /// the minimiser far less; 0 keeps all.
    #[arg(long, default_value_t = 3e-6, value_name = "TOL")]
    reduce_tol: f64,
    /// Iteration limit of the conjugate gradient.
    #[arg(long, default_value_t = 20000, value_name = "N")]
    max_iter: usize,
    /// Coupled maps (Eynard et al. 2016; course 3.4): solve C12 and C21 together with C12 C21 = I
    /// (needs k1 = k2), each direction with the energy above.
    #[arg(long)]
    coupled: bool,
    /// Initial coupling weight mu_c of the penalty continuation (x10 while ||C12 C21 - I|| stalls).
    #[arg(long, default_value_t = 0.1, value_name = "MU")]
    mu_coup: f64,
    /// With --coupled: stop when ||C12 C21 - I||_F is below TOL.
    #[arg(long, default_value_t = 1e-6, value_name = "TOL")]
    coupled_tol: f64,
    /// With --coupled: write C21 (k1 x k2) .npy here.
    #[arg(long, value_name = "C21.npy")]
    c21_out: Option<String>,
    /// Learned descriptor weights (fm-learn WEIGHTS.npz): both shapes' descriptor columns are
    /// scaled by its `weights` (one per column, landmark kernels not included).
    #[arg(long, value_name = "WEIGHTS.npz")]
    weights: Option<String>,
    /// With --weights: restrict the map to the first P functions of the learned subspace Y
    /// (C12 Y_P Y_P^T; needs k1 = the K fm-learn used).
    #[arg(long, value_name = "P", requires = "weights")]
    subspace: Option<usize>,
    /// Write a JSON report (energies, weights, iterations) to this file.
    #[arg(long, value_name = "JSON")]
    report: Option<String>,
    /// Output C12 (k2 x k1) .npy; default stdout.
    #[arg(short, long, value_name = "C12.npy")]
    output: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

/// `--lm-kind`: the landmark kernel family.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum Kernel {
    Hks,
    Wks,
}

impl From<Kernel> for Kind {
    fn from(k: Kernel) -> Kind {
        match k {
            Kernel::Hks => Kind::Hks,
            Kernel::Wks => Kind::Wks,
        }
    }
}

/// `--init`: the initial map.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum InitArg {
    Zeros,
    Identity,
}

impl From<InitArg> for Init {
    fn from(i: InitArg) -> Init {
        match i {
            InitArg::Zeros => Init::Zeros,
            InitArg::Identity => Init::Identity,
        }
    }
}

/// `--method`: the solver.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum MethodArg {
    /// Closed form when only the descriptor and Laplacian terms are on, else CG.
    Auto,
    /// Preconditioned conjugate gradient on the whole (quadratic) energy.
    #[value(alias = "lbfgs")]
    Cg,
    /// Closed form, row by row.
    Closed,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Method {
        match m {
            MethodArg::Auto => Method::Auto,
            MethodArg::Cg => Method::Cg,
            MethodArg::Closed => Method::ClosedForm,
        }
    }
}

fn shape_mesh(spec: &Spectrum, flag: &Option<String>, sname: &str) -> Result<Option<Mesh>> {
    match flag {
        Some(p) => {
            let m = read_mesh(p)?;
            if m.n_vertices() != spec.n() {
                return Err(FmError::input(format!(
                    "{}: {} vertices but {sname} has {}",
                    display_name(p),
                    m.n_vertices(),
                    spec.n()
                )));
            }
            Ok(Some(m))
        }
        None => Ok(spec.mesh.clone()),
    }
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, |args| {
        check_binary_stdout(args.output.as_deref())?;
        check_report_stdout(args.output.as_deref(), args.report.as_deref())?;
        let (n1s, n2s) = (display_name(&args.s1).to_string(), display_name(&args.s2).to_string());
        let k1 = args.k1.unwrap_or(args.k);
        let k2 = args.k2.unwrap_or(args.k);
        if args.c21_out.is_some() && !args.coupled {
            return Err(FmError::usage("--c21-out needs --coupled"));
        }
        if args.coupled && k1 != k2 {
            return Err(FmError::usage(format!("--coupled needs k1 = k2 (got k1 = {k1}, k2 = {k2})")));
        }
        if args.coupled && !(args.mu_coup > 0.0 && args.mu_coup.is_finite()) {
            return Err(FmError::usage("--mu-coup must be positive and finite"));
        }
        if args.coupled && !(args.coupled_tol > 0.0) {
            return Err(FmError::usage("--coupled-tol must be positive"));
        }
        if args.c21_out.is_some() && args.c21_out.as_deref() == args.output.as_deref() {
            return Err(FmError::usage("--c21-out and -o name the same file"));
        }
        // Only the eigenpairs used are read: k1 / k2, and the landmark kernels' (at most 128
        // unless --lm-k says otherwise).
        let lm = if args.landmarks1.is_some() { args.lm_k.unwrap_or(128) } else { 0 };
        // The two shapes' inputs are independent: read side by side (errors in argument order).
        let (s1, s2) = rayon::join(|| read_spectrum_first(&args.s1, k1.max(lm)), || read_spectrum_first(&args.s2, k2.max(lm)));
        let (s1, s2) = (s1?, s2?);
        for (k, s, name) in [(k1, &s1, &n1s), (k2, &s2, &n2s)] {
            if k < 2 {
                return Err(FmError::usage("k must be at least 2"));
            }
            if k > s.k() {
                return Err(FmError::input(format!("{name}: k = {k} but only {} eigenpairs are stored", s.k())));
            }
        }
        // The descriptors are used in place (a view of the mapped .npy, no copy).
        let (d1, d2) = rayon::join(|| read_matrix_in_place(&args.descr1), || read_matrix_in_place(&args.descr2));
        let (mut d1, mut d2) = (d1?, d2?);
        for (d, s, path, sname) in [(&d1, &s1, &args.descr1, &n1s), (&d2, &s2, &args.descr2, &n2s)] {
            let d = d.view();
            if d.nrows() != s.n() {
                return Err(FmError::input(format!(
                    "{}: {} descriptor rows but {sname} has {} vertices",
                    display_name(path),
                    d.nrows(),
                    s.n()
                )));
            }
        }
        if d1.view().ncols() != d2.view().ncols() {
            return Err(FmError::input(format!(
                "{}: {} descriptor columns but {} has {}",
                display_name(&args.descr2),
                d2.view().ncols(),
                display_name(&args.descr1),
                d1.view().ncols()
            )));
        }
        // Learned weights (fm-learn): scale the descriptor columns of both shapes.
        let learned = match &args.weights {
            Some(p) => Some(read_learned(p, d1.view().ncols(), k1, args.subspace)?),
            None => None,
        };
        if let Some((w, _)) = &learned {
            for d in [&mut d1, &mut d2] {
                let v = d.view();
                let scaled = faer::Mat::from_fn(v.nrows(), v.ncols(), |i, j| v[(i, j)] * w[j]);
                d.replace(scaled);
            }
        }
        // Landmarks enter as landmark kernel descriptors (pyFM preprocess(landmarks=...)).
        if let (Some(l1), Some(l2)) = (&args.landmarks1, &args.landmarks2) {
            let lm1 = read_landmarks(l1, s1.n(), &n1s)?;
            let lm2 = read_landmarks(l2, s2.n(), &n2s)?;
            if lm1.len() != lm2.len() {
                return Err(FmError::input(format!(
                    "{}: {} landmarks but {} has {}",
                    display_name(l2),
                    lm2.len(),
                    display_name(l1),
                    lm1.len()
                )));
            }
            let kind = Kind::from(args.lm_kind);
            for (d, s, lm, name) in [(&mut d1, &s1, &lm1, &n1s), (&mut d2, &s2, &lm2, &n2s)] {
                let k = match args.lm_k {
                    Some(k) if k > s.k() => {
                        return Err(FmError::input(format!("{name}: --lm-k {k} but only {} eigenpairs are stored", s.k())))
                    }
                    Some(k) => k,
                    None => s.k().min(128),
                };
                let mut l = ds::landmark_signature(kind, &s.evals[..k], s.evecs.as_ref().subcols(0, k), lm, args.lm_n)
                    .map_err(|e| e.context(name))?;
                ds::normalize_columns(&mut l, &s.mass).map_err(|e| e.context(name))?;
                let joined = hstack(d.view(), l.as_ref());
                d.replace(joined);
            }
        }
        let m1 = shape_mesh(&s1, &args.mesh1, &n1s)?;
        let m2 = shape_mesh(&s2, &args.mesh2, &n2s)?;
        let have_meshes = m1.is_some() && m2.is_some();
        let w_orient = args.w_orient.unwrap_or(if have_meshes { 1.0 } else { 0.0 });
        if w_orient > 0.0 && !have_meshes {
            return Err(FmError::usage(format!(
                "--w-orient needs both meshes: {} stores no vertices/faces (give --mesh1/--mesh2)",
                if m1.is_none() { &n1s } else { &n2s }
            )));
        }
        let init_c = match &args.init_map {
            Some(p) => {
                let c = read_matrix(p)?;
                if c.nrows() != k2 || c.ncols() != k1 {
                    return Err(FmError::input(format!(
                        "{}: initial map is {}x{}, expected k2 x k1 = {k2}x{k1}",
                        display_name(p),
                        c.nrows(),
                        c.ncols()
                    )));
                }
                Some(c)
            }
            None => None,
        };
        let opts = SolveOptions {
            weights: Weights { descr: args.w_descr, lap: args.w_lap, dcomm: args.w_dcomm, orient: w_orient, landmarks: 0.0 },
            terms: TermOptions {
                orient_reversing: args.orient_reversing,
                resolvent: !args.no_resolvent,
                gamma: args.resolvent_gamma,
                reduce_tol: args.reduce_tol,
                landmarks: None,
            },
            init: args.init.into(),
            method: args.method.into(),
            pgtol: args.pgtol,
            max_iter: args.max_iter,
            init_c,
            ..SolveOptions::default()
        };
        let sh1 = ShapeData { evals: &s1.evals, evecs: s1.evecs.as_ref(), mass: &s1.mass, descr: d1.view(), mesh: m1.as_ref() };
        let sh2 = ShapeData { evals: &s2.evals, evecs: s2.evecs.as_ref(), mass: &s2.mass, descr: d2.view(), mesh: m2.as_ref() };
        let t0 = std::time::Instant::now();
        if args.coupled {
            return coupled(args, &sh1, &sh2, k1, &opts, d1.view().ncols(), w_orient, t0);
        }
        let mut sol = fs::solve(&sh1, &sh2, k1, k2, &opts)?;
        if let Some((_, Some(yp))) = &learned {
            // C12 Y_P Y_P^T
            let cy = &sol.c * yp;
            sol.c = &cy * yp.transpose();
        }
        let names = ["descr", "lap", "dcomm", "orient"];
        let rank = |n: &str| sol.term(n).map_or(0, |t| t.rank);
        let secs = t0.elapsed().as_secs_f64();
        if !sol.converged {
            warn(TOOL, args.common.quiet, &format!("solver did not converge ({})", sol.message));
        }
        let report = serde_json::json!({
            "k1": k1, "k2": k2, "n_descr": d1.view().ncols(), "rank": rank("dcomm"), "rank_orient": rank("orient"),
            "weights": {"descr": args.w_descr, "lap": args.w_lap, "dcomm": args.w_dcomm, "orient": w_orient},
            "mu": names.map(|n| sol.term(n).map_or(0.0, |t| t.mu)),
            "terms": names.iter().map(|&n| (n.to_string(), serde_json::json!(sol.term(n).map_or(0.0, |t| t.value)))).collect::<serde_json::Map<String, serde_json::Value>>(),
            "energy": sol.energy, "method": sol.method, "iterations": sol.n_iter, "evaluations": sol.n_eval,
            "converged": sol.converged, "message": sol.message, "seconds": secs,
            "timings": sol.timings.iter().map(|(k, v)| serde_json::json!([k, v])).collect::<Vec<_>>(),
        });
        // C12 and the report are one transaction: neither is written unless both are.
        Outputs::with(|o| {
            o.add_matrix(args.output.as_deref(), sol.c.as_ref())?;
            match &args.report {
                Some(p) => o.add_json(Some(p), &report),
                None => Ok(()),
            }
        })
    })
}

/// `--weights W.npz [--subspace P]`: the weights (d) and Y_P (k1 x P).
fn read_learned(path: &str, d: usize, k1: usize, p: Option<usize>) -> Result<(Vec<f64>, Option<faer::Mat<f64>>)> {
    let name = display_name(path).to_string();
    let ctx = |e: FmError| e.context(&name);
    let mut z = fmcore::io::npy::NpzIn::from_bytes(fmtools::read_bytes(path)?).map_err(ctx)?;
    let w = z.req_f64("weights").map_err(ctx)?.into_vec1("weights").map_err(ctx)?;
    if w.len() != d {
        return Err(FmError::input(format!("{name}: {} weights but the descriptors have {d} columns", w.len())));
    }
    if w.iter().any(|v| !v.is_finite() || *v < 0.0) {
        return Err(FmError::input(format!("{name}: the weights must be finite and non-negative")));
    }
    let y = match p {
        None => None,
        Some(p) => {
            let y = z.mat("subspace").map_err(ctx)?.ok_or_else(|| FmError::input(format!("{name}: no `subspace` array")))?;
            if y.nrows() != k1 || y.ncols() != k1 {
                return Err(FmError::input(format!("{name}: the subspace is {}x{}, but k1 = {k1}", y.nrows(), y.ncols())));
            }
            if p == 0 || p > k1 {
                return Err(FmError::usage(format!("--subspace {p}: must be in 1..={k1}")));
            }
            Some(faer::Mat::from_fn(k1, p, |i, j| y[(i, j)]))
        }
    };
    Ok((w, y))
}

/// `--coupled`: C12 and C21 together (fmcore::fmap::solve::coupled).
#[allow(clippy::too_many_arguments)]
fn coupled(args: &Args, sh1: &ShapeData<'_>, sh2: &ShapeData<'_>, k: usize, opts: &SolveOptions, p: usize, w_orient: f64, t0: std::time::Instant) -> Result<()> {
    let copts = CoupledOptions { mu_coup: args.mu_coup, tol: args.coupled_tol, ..CoupledOptions::default() };
    let sol = coupled::solve_coupled(sh1, sh2, k, opts, &copts)?;
    let secs = t0.elapsed().as_secs_f64();
    if !sol.converged {
        warn(TOOL, args.common.quiet, &format!("coupled solve stopped at ||C12 C21 - I|| = {:.3e} (> {:.1e})", sol.residual, args.coupled_tol));
    }
    let names = ["descr", "lap", "dcomm", "orient"];
    let terms = |t: &[fs::TermReport]| {
        names.iter().map(|&n| (n.to_string(), serde_json::json!(t.iter().find(|r| r.name == n).map_or(0.0, |r| r.value)))).collect::<serde_json::Map<String, serde_json::Value>>()
    };
    let report = serde_json::json!({
        "k1": k, "k2": k, "n_descr": p, "coupled": true,
        "weights": {"descr": args.w_descr, "lap": args.w_lap, "dcomm": args.w_dcomm, "orient": w_orient},
        "mu": names.map(|n| sol.terms12.iter().find(|t| t.name == n).map_or(0.0, |t| t.mu)),
        "terms": terms(&sol.terms12), "terms21": terms(&sol.terms21),
        "energy": sol.energy, "energy_one_sided": sol.init12.energy + sol.init21.energy,
        "residual": sol.residual, "residual_one_sided": coupled::residual(sol.init12.c.as_ref(), sol.init21.c.as_ref()).norm_l2(),
        "outer": sol.outer.iter().map(|s| serde_json::json!({"mu_c": s.mu_c, "residual": s.residual, "energy": s.energy, "iterations": s.iterations})).collect::<Vec<_>>(),
        "method": "coupled", "iterations": sol.n_iter, "evaluations": sol.n_eval, "converged": sol.converged, "seconds": secs,
    });
    Outputs::with(|o| {
        o.add_matrix(args.output.as_deref(), sol.c12.as_ref())?;
        if let Some(p) = &args.c21_out {
            o.add_matrix(Some(p), sol.c21.as_ref())?;
        }
        match &args.report {
            Some(p) => o.add_json(Some(p), &report),
            None => Ok(()),
        }
    })
}
