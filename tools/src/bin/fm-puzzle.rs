//! fm-puzzle: non-rigid puzzles (Litany et al. 2016; course section 4.3), several parts matched
//! into one model with a segmentation of the model. The maths is in fmcore::partial::puzzle.

use clap::Parser;
use fmcore::error::{FmError, Result};
use fmcore::io::npy::{npy_f64, npy_i64, npy_mat, NpzOut};
use fmcore::partial::{puzzle, PartialOptions};
use fmtools::{check_binary_stdout, display_name, read_matrix_in_place, read_mesh, read_spectrum_first, CommonArgs, Outputs, Progress};

const TOOL: &str = "fm-puzzle";

#[derive(Parser, Debug)]
#[command(
    name = "fm-puzzle",
    version,
    about = "Non-rigid puzzle: parts matched into one model, with the model's segmentation",
    long_about = "Non-rigid puzzles (Litany, Rodolà, Bronstein, Bronstein, Cremers 2016; course section 4.3). \
MODEL is the full shape (shape 1), PART1.. the parts (each a shape 2; all at the model's scale). (1) Votes: every part \
vertex votes, with its area, for the model vertex of nearest descriptor (rows at unit norm); the votes are smoothed in \
the model's first --k-smooth eigenfunctions into a density s_i. (2) Competition: each model vertex goes to the part of \
largest s_i, or to 'missing' (column 0) when all are below --tau; u_i = s_i / (tau + sum_j s_j). A part that wins less \
than --min-won of its own area matches nothing (rejected), and the competition is run again without it. (3) Each \
accepted part is matched by fm-partial's partial functional map with the model's descriptors masked by its region, \
and rejected when its relative residual is above --max-fit or its point map's metric distortion above \
--max-distortion; its point map is restricted to its region. (4) --rounds N (default 1): N rounds of the joint u-step of the \
fm-partial energies (u a row-wise softmax; data, area and Mumford-Shah terms summed over the parts) and masked C-steps. \
Descriptors must be local, the same on a part as on the model: fm-descriptors --kind shot with the same --radius on \
every shape (WKS changes with the part's spectrum).",
    after_help = "Examples:\n  \
fm-eigs model.off -k 150 -o m.npz; for p in p1 p2 p3; do fm-eigs $p.off -k 70 -o $p.npz; done\n  \
fm-descriptors m.npz --kind shot --radius 0.1 -o dm.npy; fm-descriptors p1.npz --kind shot --radius 0.1 -o d1.npy; ...\n  \
fm-puzzle m.npz p1.npz p2.npz p3.npz --descr dm.npy d1.npy d2.npy d3.npy -k 60 -o puzzle.npz --report r.json\n\n\
Output .npz: u (n_model, p+1) f8, rows sum to 1, column 0 = missing, column i = part i; labels (n_model,) i8 the \
argmax of u; fit (p,) f8; accepted (p,) i8 (1/0); for each part i = 1..p: C12_i (k_i x k_i, MODEL -> PART i) and \
p2p_i (n_i,) i8 a model vertex per part vertex (-1 everywhere for a part that matches nothing). All or none of the outputs \
are written."
)]
struct Args {
    /// Spectrum of the model (fm-eigs .npz), then of each part.
    #[arg(required = true, num_args = 2.., value_name = "SPECTRUM")]
    shapes: Vec<String>,
    /// Descriptors, one (n, d) .npy per shape, in the order of the shapes.
    #[arg(long, required = true, num_args = 2.., value_name = "D")]
    descr: Vec<String>,
    /// Basis size of each part's map (at most each part's stored eigenpairs).
    #[arg(short = 'k', long, default_value_t = 60, value_name = "K")]
    k: usize,
    /// Mesh of the model when its spectrum stores none.
    #[arg(long, value_name = "MESH")]
    mesh1: Option<String>,
    /// Outer iterations of each part's first partial map.
    #[arg(long, default_value_t = 2, value_name = "N")]
    outer: usize,
    /// Rounds of (joint u-step of the fm-partial energies, C-steps) after the competition.
    #[arg(long, default_value_t = 1, value_name = "N")]
    rounds: usize,
    /// Eigenfunctions of the model that smooth the votes.
    #[arg(long, default_value_t = 20, value_name = "K")]
    k_smooth: usize,
    /// Vote density below which a model vertex is missing.
    #[arg(long, default_value_t = 0.2, value_name = "T")]
    tau: f64,
    /// Smallest share of its own area a part must win.
    #[arg(long, default_value_t = 0.5, value_name = "F")]
    min_won: f64,
    /// L-BFGS iterations of each joint u-step.
    #[arg(long, default_value_t = 150, value_name = "N")]
    u_iters: usize,
    /// Largest relative residual of an accepted part.
    #[arg(long, default_value_t = 0.5, value_name = "F")]
    max_fit: f64,
    /// Largest metric distortion of an accepted part's point map.
    #[arg(long, default_value_t = 1.0, value_name = "F")]
    max_distortion: f64,
    #[arg(long, default_value_t = 30.0, value_name = "W")]
    mu2: f64,
    #[arg(long, default_value_t = 1e2, value_name = "W")]
    mu4: f64,
    /// Output .npz (see below); default stdout.
    #[arg(short, long, value_name = "OUT.npz")]
    output: Option<String>,
    /// JSON report (per part: area, k, r, fit, accepted, reason).
    #[arg(long, value_name = "JSON")]
    report: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, body)
}

fn body(a: &Args) -> Result<()> {
    check_binary_stdout(a.output.as_deref())?;
    if a.k < 2 {
        return Err(FmError::usage("k must be at least 2"));
    }
    if a.descr.len() != a.shapes.len() {
        return Err(FmError::usage(format!("{} shapes but {} descriptor files (one per shape, model first)", a.shapes.len(), a.descr.len())));
    }
    if a.report.as_deref() == Some("-") && a.output.as_deref().unwrap_or("-") == "-" {
        return Err(FmError::usage("the report and the output cannot both go to stdout"));
    }
    let model = read_spectrum_first(&a.shapes[0], usize::MAX)?;
    let nm = display_name(&a.shapes[0]);
    let area_m: f64 = model.mass.iter().sum();
    let mesh = match &a.mesh1 {
        Some(p) => read_mesh(p)?,
        None => model.mesh.clone().ok_or_else(|| FmError::input(format!("{nm}: the spectrum stores no mesh (give --mesh1)")))?,
    };
    if mesh.n_vertices() != model.n() {
        return Err(FmError::input(format!("{}: {} vertices but {nm} has {}", a.mesh1.as_deref().unwrap_or(nm), mesh.n_vertices(), model.n())));
    }
    if mesh.faces.is_empty() {
        return Err(FmError::input(format!("{}: the model has no faces", a.mesh1.as_deref().unwrap_or(nm))));
    }
    if a.k > model.k() {
        return Err(FmError::input(format!("{nm}: k = {} but only {} eigenpairs are stored", a.k, model.k())));
    }
    let mut parts = Vec::new();
    for path in &a.shapes[1..] {
        let s = read_spectrum_first(path, a.k)?;
        let name = display_name(path);
        if a.k > s.k() {
            return Err(FmError::input(format!("{name}: k = {} but only {} eigenpairs are stored", a.k, s.k())));
        }
        // The parts' meshes give the metric-distortion test.
        if s.mesh.as_ref().is_none_or(|m| m.faces.is_empty()) {
            return Err(FmError::input(format!("{name}: the part has no faces (fm-puzzle needs each part's mesh in its spectrum)")));
        }
        let ap: f64 = s.mass.iter().sum();
        if ap > area_m {
            return Err(FmError::input(format!("{name}: the part's area {ap:.6} is larger than the model's {area_m:.6} ({nm})")));
        }
        parts.push(s);
    }
    let mut descr = Vec::new();
    for (i, path) in a.descr.iter().enumerate() {
        let d = read_matrix_in_place(path)?;
        let n = if i == 0 { model.n() } else { parts[i - 1].n() };
        if d.view().nrows() != n {
            return Err(FmError::input(format!("{}: {} descriptor rows but {} has {n} vertices", display_name(path), d.view().nrows(), display_name(&a.shapes[i]))));
        }
        if i > 0 && d.view().ncols() != descr_cols(&descr) {
            return Err(FmError::input(format!("{}: {} descriptor columns but {} has {}", display_name(path), d.view().ncols(), display_name(&a.descr[0]), descr_cols(&descr))));
        }
        descr.push(d);
    }
    let opt = PartialOptions { k: a.k, mu2: a.mu2, mu4: a.mu4, outer: a.outer, ..Default::default() };
    let prog = Progress::new(TOOL, a.common.quiet);
    let t0 = std::time::Instant::now();
    let inputs: Vec<_> = parts.iter().zip(&descr[1..]).map(|(s, d)| (s, d.view())).collect();
    let popt = puzzle::PuzzleOptions { max_fit: a.max_fit, max_distortion: a.max_distortion, rounds: a.rounds, u_iters: a.u_iters, k_smooth: a.k_smooth, tau: a.tau, min_won: a.min_won };
    let res = puzzle::puzzle(&model, &mesh, descr[0].view(), &inputs, &opt, &popt, &mut |m| prog.update(m))?;
    prog.done();
    let (n, p) = (model.n(), parts.len());
    let labels: Vec<i64> = (0..n)
        .map(|x| {
            let mut best = 0;
            for j in 1..=p {
                if res.u[(x, j)] > res.u[(x, best)] {
                    best = j;
                }
            }
            best as i64
        })
        .collect();
    let mut z = NpzOut::new();
    z.add("u", npy_mat(res.u.as_ref()));
    z.add("labels", npy_i64(&[n], &labels));
    z.add("fit", npy_f64(&[p], &res.parts.iter().map(|c| c.fit).collect::<Vec<_>>()));
    z.add("accepted", npy_i64(&[p], &res.parts.iter().map(|c| c.accepted as i64).collect::<Vec<_>>()));
    for i in 0..p {
        z.add(&format!("C12_{}", i + 1), npy_mat(res.c12[i].as_ref()));
        z.add(&format!("p2p_{}", i + 1), npy_i64(&[res.p2p[i].len()], &res.p2p[i]));
    }
    let areas: Vec<f64> = (0..=p).map(|j| (0..n).map(|x| res.u[(x, j)] * model.mass[x]).sum()).collect();
    let report = serde_json::json!({
        "k": a.k, "max_fit": a.max_fit, "rounds": a.rounds, "parts": res.parts,
        "area_model": area_m, "area_u": areas, "u_energy": res.energies, "seconds": t0.elapsed().as_secs_f64(),
    });
    let bytes = z.to_bytes()?;
    Outputs::with(|o| {
        o.add_bytes(a.output.as_deref(), bytes)?;
        match &a.report {
            Some(r) => o.add_json(Some(r), &report),
            None => Ok(()),
        }
    })
}

fn descr_cols(d: &[fmtools::MatInput]) -> usize {
    d[0].view().ncols()
}
