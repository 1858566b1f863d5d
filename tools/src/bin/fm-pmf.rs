//! fm-pmf: Product Manifold Filter (Vestner et al. 2017; course section 7.5). The maths is in
//! fmcore::matching::pmf, geodesics in fmcore::geodesic, the assignment solver in fmcore::matching::assignment.
use clap::Parser;
use fmcore::error::{FmError, Result};
use fmcore::matching::pmf::{pmf, PmfParams};
use fmcore::PointMap;
use fmtools::{check_binary_stdout, check_report_stdout, display_name, read_index_vec, read_mesh, CommonArgs, Outputs};

const TOOL: &str = "fm-pmf";

#[derive(Parser, Debug)]
#[command(
    name = TOOL,
    version,
    about = "Denoise a point-to-point map into a bijection with the Product Manifold Filter",
    long_about = "Product Manifold Filter (Vestner et al. 2017): repeatedly maximise trace(K1 Pi^T K2 Pi_new) over \
permutations Pi_new (a sparse linear assignment problem), with Gaussian geodesic kernels \
K = exp(-d^2 / (2 sigma^2)) truncated at --truncate sigmas, sigma shrinking by --sigma-decay per iteration. \
sigma is relative to sqrt(area) of each shape. Geodesic distances by the heat method.\n\n\
Modes: when n1 = n2 <= --full-max (and no --samples), PMF runs on all vertices and the output is a \
permutation. Otherwise it runs on --samples farthest-point samples of each shape (default 2000) and is \
extended to all vertices of shape 2 by one kernel density step: the output is then a map, not a bijection. \
The --report JSON says which (mode, bijective) and gives per-iteration scores and timings.",
    after_help = "Examples:\n  fm-pmf s1.off s2.off p2p_21.npy -o p2p_21_pmf.npy --report pmf.json\n  \
fm-pmf s1.off s2.off p2p_21.npy --sigma 0.1 --sigma-decay 0.8 --iters 10 -o out.npy\n\n\
P21 is (n2,) int64 .npy (or text): vertex i of mesh 2 -> vertex P21[i] of mesh 1, 0-based. \
Meshes must be connected (one component)."
)]
struct Args {
    /// Mesh 1 (OFF, OBJ, PLY): the target of the map
    mesh1: String,
    /// Mesh 2: the source of the map (P21 has one entry per vertex of mesh 2)
    mesh2: String,
    /// Initial map P21 (n2,) .npy int or text
    p21: String,
    /// Initial kernel width, relative to sqrt(area)
    #[arg(long, default_value_t = 0.1)]
    sigma: f64,
    /// sigma multiplier per iteration
    #[arg(long, default_value_t = 0.8)]
    sigma_decay: f64,
    /// Iterations (LAP solves)
    #[arg(long, default_value_t = 10)]
    iters: usize,
    /// Run on this many farthest-point samples of each shape (default: all vertices when n1 = n2 <= --full-max, else 2000)
    #[arg(long)]
    samples: Option<usize>,
    /// Largest vertex count run on all vertices automatically
    #[arg(long, default_value_t = 12000)]
    full_max: usize,
    /// Kernel cut-off in sigmas
    #[arg(long, default_value_t = 3.0)]
    truncate: f64,
    /// At most this many nearest neighbours per vertex in the kernels
    #[arg(long, default_value_t = 256)]
    neighbours: usize,
    /// Candidate matches kept per vertex of mesh 2 in each assignment problem
    #[arg(long, default_value_t = 32)]
    candidates: usize,
    /// Output map (n2,) int64 .npy (default stdout)
    #[arg(short, long)]
    output: Option<String>,
    /// Write a JSON report (mode, per-iteration scores, timings) here
    #[arg(long, value_name = "R.json")]
    report: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, body)
}

fn body(a: &Args) -> Result<()> {
    let out = a.output.as_deref();
    check_binary_stdout(out)?;
    check_report_stdout(out, a.report.as_deref())?;
    if [&a.mesh1, &a.mesh2, &a.p21].iter().filter(|p| p.as_str() == "-").count() > 1 {
        return Err(FmError::usage("only one input can be read from stdin ('-')"));
    }
    let params = PmfParams {
        sigma: a.sigma,
        sigma_decay: a.sigma_decay,
        iters: a.iters,
        truncate: a.truncate,
        max_neighbours: a.neighbours,
        candidates: a.candidates,
        samples: a.samples,
        full_max: a.full_max,
        ..Default::default()
    };
    params.check()?;
    let m1 = read_mesh(&a.mesh1)?;
    let m2 = read_mesh(&a.mesh2)?;
    let (n1, n2) = (m1.n_vertices(), m2.n_vertices());
    let raw = read_index_vec(&a.p21)?;
    let p = PointMap::from_i64(&raw, n1, Some(n2)).map(PointMap::into_vec).map_err(|e| {
        e.context(format!("{} (mesh 1 {}: {n1} vertices, mesh 2 {}: {n2})", display_name(&a.p21), display_name(&a.mesh1), display_name(&a.mesh2)))
    })?;
    for (m, path) in [(&m1, &a.mesh1), (&m2, &a.mesh2)] {
        let (_, k) = fmcore::shape::topology::components(m);
        if k > 1 {
            return Err(FmError::input(format!(
                "{}: the mesh has {k} connected components; fm-pmf needs connected meshes (geodesic distances \
                 between components are infinite; isolated vertices count as components)",
                display_name(path)
            )));
        }
    }
    let (res, report) = pmf(&m1, &m2, &p, &params)?;
    if !report.bijective && !a.common.quiet && n1 == n2 {
        fmtools::warn(TOOL, false, &format!("ran on {} samples: the output is a map, not a bijection", report.points));
    }
    // The map and the report are one transaction: neither is written unless both are.
    Outputs::with(|o| {
        o.add_index_vec(out, &res)?;
        match a.report.as_deref() {
            Some(r) => o.add_json(Some(r), &report),
            None => Ok(()),
        }
    })
}
