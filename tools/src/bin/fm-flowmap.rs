//! fm-flowmap: a point map made continuous by a vector field flow on shape 1 (course section 7.6;
//! Corman, Ovsjanikov, Chambolle 2015, Algorithm 4). The maths is in fmcore::fmap::flow and
//! fmcore::operators::advection.

use clap::Parser;
use fmcore::error::{FmError, Result};
use fmcore::fmap::flow::{self, FitOptions, FlowOptions, Refine};
use fmcore::io::npy::{npy_f64, npy_i64, NpzOut};
use fmcore::PointMap;
use fmtools::{check_outputs, display_name, read_fmap_for, read_index_vec, read_spectra_pair, warn, CommonArgs, Outputs};

const TOOL: &str = "fm-flowmap";

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum RefineArg {
    Precise,
    None,
}

#[derive(Parser, Debug)]
#[command(
    name = "fm-flowmap",
    version,
    about = "Deform an initial point map by the flow of a tangent field on shape 1 that best explains C12 (continuous maps, course 7.6)",
    long_about = "Continuous matching via vector field flow (Corman, Ovsjanikov, Chambolle 2015; course section 7.6). \
Given C12 (k2 x k1, functions on shape 1 -> shape 2) and an initial map T0 (p2p_21), find the field \
V = sum_i a_i V_i on shape 1 in the basis (grad phi_1, n x grad phi_1, grad phi_2, ...) (the first B fields) \
minimising ||C_T0 exp(D_V) - C12||_F^2 by L-BFGS (exp(D_V) is the functional map of the time-1 flow of V, and \
the map phi o T0 has the functional map C_T0 exp(D_V)). Each image point T0(y) is then advected along V for \
t in [0, 1] by RK4 on the surface of shape 1 (walking across faces; on a boundary edge the point slides along \
the boundary), which gives for every vertex of shape 2 a point on shape 1 (face, barycentric coordinates) and its \
nearest vertex (the output p2p_21).\n\n\
Refinement (--refine). The flow is a diffeomorphism of shape 1, so phi o T0 keeps every jump of T0: a vertex \
map from nearest neighbours in the spectral embedding (fm-p2p) jitters from vertex to vertex, and at ZoomOut's \
fixed point (C12 ~ C_T0) the flow has nothing to move. With --refine precise (the default) each advected point \
is replaced by the point of a face around its nearest vertex whose embedding sum_c b_c (Phi1 C12^T)[v_c] is \
nearest to Phi2[y] (barycentric projection), then rounded to the nearest corner; --refine none keeps the \
advected points (Algorithm 4 as printed; with C12 = C_T0 the output is then T0).",
    after_help = "Examples:\n  \
fm-flowmap s1.npz s2.npz C12.npy --init p2p_21.npy -o p2p_flow.npy --bary-out bary.npz --report flow.json\n\n\
S1 and S2 are fm-eigs spectra; S1 must store its mesh (vertices, faces) and at least max(k1, 1 + ceil(B/2)) \
eigenpairs. Outputs: P21.npy (n2,) int64; --bary-out .npz with faces (n2,) int64 and bary (n2, 3) float64; \
--report JSON (energies, iterations, coefficients, times, the mean and 95th percentile of the edge stretch \
|T(u) - T(v)| / |u - v| over the edges of shape 2 for T0, for the start points and for the result; pyFM's \
geodesic `continuity` of a vertex map: fm-eval --continuity). np.load."
)]
struct Args {
    /// Spectrum of shape 1 (fm-eigs .npz with its mesh).
    s1: String,
    /// Spectrum of shape 2.
    s2: String,
    /// Functional map C12 (k2, k1) .npy.
    c12: String,
    /// Initial point map T0 = p2p_21 (n2,) .npy or text.
    #[arg(long, value_name = "P21.npy")]
    init: String,
    /// Number B of basis fields.
    #[arg(long, default_value_t = 30, value_name = "B")]
    basis: usize,
    /// RK4 steps of the advection.
    #[arg(long, default_value_t = 20, value_name = "N")]
    steps: usize,
    /// What is done with each advected point before rounding: `precise` = replace it by the point
    /// of a face around its nearest vertex whose spectral embedding (Phi1 C12^T) is nearest to y's
    /// (barycentric projection), `none` = keep it (Algorithm 4 as printed).
    #[arg(long, value_enum, default_value_t = RefineArg::Precise, value_name = "R")]
    refine: RefineArg,
    /// Most L-BFGS iterations.
    #[arg(long, default_value_t = 200, value_name = "N")]
    iters: usize,
    /// Output p2p_21 (n2,) int64 .npy; default stdout.
    #[arg(short, long, value_name = "P21.npy")]
    output: Option<String>,
    /// The image points: faces (n2,) int64 and bary (n2, 3) .npz.
    #[arg(long, value_name = "B.npz")]
    bary_out: Option<String>,
    /// A JSON report.
    #[arg(long, value_name = "R.json")]
    report: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, body)
}

fn body(a: &Args) -> Result<()> {
    if a.basis == 0 || a.steps == 0 {
        return Err(FmError::usage("--basis and --steps must be at least 1"));
    }
    let mut outs = vec![a.output.as_deref()];
    outs.extend([a.bary_out.as_deref(), a.report.as_deref()].into_iter().flatten().map(Some));
    check_outputs(&outs)?;
    if [&a.s1, &a.s2, &a.c12, &a.init].iter().filter(|p| p.as_str() == "-").count() > 1 {
        return Err(FmError::usage("only one input can be read from stdin ('-')"));
    }
    let (s1, s2) = read_spectra_pair(&a.s1, &a.s2, &a.c12)?;
    let name1 = display_name(&a.s1);
    let mesh1 = s1
        .mesh
        .as_ref()
        .ok_or_else(|| FmError::input(format!("{name1}: the spectrum stores no mesh (vertices, faces): compute it with fm-eigs from a mesh")))?;
    let c12 = read_fmap_for(&a.c12, &s1, &s2)?;
    let k1 = c12.ncols();
    let need = (1 + a.basis.div_ceil(2)).max(k1);
    if s1.k() < need {
        return Err(FmError::input(format!("{name1}: {} eigenpairs stored but --basis {} and k1 = {k1} need {need}", s1.k(), a.basis)));
    }
    let raw = read_index_vec(&a.init)?;
    let t0 = PointMap::from_i64(&raw, s1.n(), Some(s2.n()))
        .map_err(|e| e.context(display_name(&a.init)))?
        .into_vec();
    let refine = match a.refine {
        RefineArg::Precise => Refine::Precise,
        RefineArg::None => Refine::None,
    };
    let opts = FlowOptions { basis: a.basis, steps: a.steps, refine, fit: FitOptions { max_iters: a.iters, ..FitOptions::default() } };
    let out = flow::flow_map(mesh1, s1.evecs.as_ref(), s2.evecs.as_ref(), &s2.mass, c12.as_ref(), &t0, &opts).map_err(|e| e.context(name1))?;
    if !out.fit.converged {
        warn(TOOL, a.common.quiet, &format!("L-BFGS stopped after {} iterations without converging", out.fit.iters));
    }
    let mut z = NpzOut::new();
    let faces: Vec<i64> = out.points.iter().map(|p| p.face as i64).collect();
    let bary: Vec<f64> = out.points.iter().flat_map(|p| p.bary).collect();
    z.add("faces", npy_i64(&[faces.len()], &faces));
    z.add("bary", npy_f64(&[faces.len(), 3], &bary));
    let report = match (&a.report, &s2.mesh) {
        (Some(_), mesh2) => {
            let stretch = |imgs: &[[f64; 3]]| -> Option<serde_json::Value> {
                let m2 = mesh2.as_ref()?;
                flow::edge_stretch(m2, imgs).ok().map(|(mean, p95)| serde_json::json!({"mean": mean, "p95": p95}))
            };
            let init_pos: Vec<[f64; 3]> = t0.iter().map(|&v| mesh1.vertices[v]).collect();
            let adv_pos: Vec<[f64; 3]> = out
                .advected
                .iter()
                .map(|p| {
                    let f = mesh1.faces[p.face];
                    [0, 1, 2].map(|d| (0..3).map(|c| p.bary[c] * mesh1.vertices[f[c]][d]).sum())
                })
                .collect();
            let moved: Vec<f64> = init_pos.iter().zip(&out.positions).map(|(p, q)| fmcore::shape::mesh::norm(fmcore::shape::mesh::sub(*p, *q))).collect();
            Some(serde_json::json!({
                "k1": k1, "k2": c12.nrows(), "basis": a.basis, "steps": a.steps,
                "energy_init": out.fit.energy_init, "energy": out.fit.energy, "energy_realised": out.energy_realised,
                "iterations": out.fit.iters, "evaluations": out.fit.evals, "converged": out.fit.converged,
                "coeffs": out.fit.a,
                "mean_displacement": moved.iter().sum::<f64>() / moved.len().max(1) as f64,
                "changed_vertices": out.p2p_21.iter().zip(&t0).filter(|(a, b)| a != b).count(),
                "refine": format!("{:?}", a.refine).to_lowercase(),
                "edge_stretch_init": stretch(&init_pos), "edge_stretch_advected": stretch(&adv_pos), "edge_stretch": stretch(&out.positions),
                "seconds_fit": out.fit_seconds, "seconds_advect": out.advect_seconds,
            }))
        }
        _ => None,
    };
    let bytes = z.to_bytes()?;
    Outputs::with(|o| {
        o.add_index_vec(a.output.as_deref(), &out.p2p_21)?;
        if let Some(p) = &a.bary_out {
            o.add_bytes(Some(p), bytes)?;
        }
        if let (Some(p), Some(r)) = (&a.report, &report) {
            o.add_json(Some(p), r)?;
        }
        Ok(())
    })
}
