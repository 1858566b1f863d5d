//! fm-partial: partial functional maps (Rodolà et al. 2017; course section 4.1), a part (shape 2)
//! matched into a full model (shape 1). The maths is in fmcore::partial.

use clap::Parser;
use fmcore::error::{FmError, Result};
use fmcore::partial::{self, PartialOptions};
use fmtools::{check_binary_stdout, check_report_stdout, display_name, read_matrix_in_place, read_mesh, read_spectrum_first, CommonArgs, Outputs, Progress};

const TOOL: &str = "fm-partial";

#[derive(Parser, Debug)]
#[command(
    name = "fm-partial",
    version,
    about = "Partial functional map of a part (shape 2) into a full model (shape 1)",
    long_about = "Partial functional maps (Rodolà, Cosmo, Bronstein, Torsello, Cremers 2017; course section 4.1). \
FULL is the complete model (shape 1), PART a part of it (shape 2). The rank r = #{j : lambda_j(PART) < lambda_k(FULL)} \
(both shapes at one scale) gives the slope r/k of the map's slanted diagonal. Alternates\n  \
C-step: min_C ||C A - B(v)||_2,1 + mu1 ||C o W||^2 + mu2 ||C^T C - diag(1_r, 0)||^2\n  \
v-step: min_v ||C A - B(v)||_2,1 + mu3 (area(PART) - area(eta(v)))^2 + mu4 MS(eta(v))\n\
(C maps PART coefficients to FULL, A, B the projected descriptors, B masked by the soft indicator eta(v) on FULL), \
optionally (--refine-from) refines by a partial ZoomOut restricted to eta(v) > 1/2. The weights are the paper's (but mu2 = 30), applied as if FULL had area 1.75e4.",
    after_help = "Examples:\n  \
fm-eigs full.off -k 100 -o full.npz && fm-eigs part.off -k 100 -o part.npz\n  \
fm-descriptors full.npz -o d1.npy && fm-descriptors part.npz -o d2.npy\n  \
fm-partial full.npz part.npz --descr1 d1.npy --descr2 d2.npy -k 90 -o C12.npy --p2p-out p2p_21.npy --v-out v.npy --report r.json\n  \
fm-eval full.off p2p_21.npy --gt gt_21.txt\n\n\
Outputs: C12 (k x k, FULL -> PART, the transpose of the paper's C; rows of PART functions beyond r are zero), \
p2p_21 (n_part,) int64 (a FULL vertex per PART vertex), v (n_full,) in [0, 1], the report (r, slope, energies per outer iteration, \
area(v) vs area(PART)). All or none are written. FULL needs its mesh (stored by fm-eigs, or --mesh1).\n\n\
--clutter (course 4.2): PART is a scene (it may be larger than FULL); each connected component is matched and kept \
when its relative residual <= --max-fit and its point map's metric distortion <= --max-distortion. p2p_21 is -1 on the \
rejected components (fm-eval and fm-transfer skip such vertices), --part2-out is the indicator on the scene, \
--v-out the model's; the report lists every component.\n  \
fm-partial model.npz scene.npz --descr1 d1.npy --descr2 d2.npy -k 90 --clutter -o C12.npy --p2p-out p21.npy --part2-out u.npy --report r.json"
)]
struct Args {
    /// Spectrum of the full shape (fm-eigs .npz).
    full: String,
    /// Spectrum of the part (fm-eigs .npz).
    part: String,
    /// Descriptors on the full shape, (n1, p) .npy or text.
    #[arg(long, value_name = "D1")]
    descr1: String,
    /// Descriptors on the part, (n2, p).
    #[arg(long, value_name = "D2")]
    descr2: String,
    /// Basis size on both shapes.
    #[arg(short = 'k', long, default_value_t = 90, value_name = "K")]
    k: usize,
    /// Mesh of the full shape when its spectrum stores none.
    #[arg(long, value_name = "MESH")]
    mesh1: Option<String>,
    /// Outer iterations (C-step + v-step).
    #[arg(long, default_value_t = 4, value_name = "N")]
    outer: usize,
    /// Full-shape basis size where the partial ZoomOut starts (0: no refinement).
    #[arg(long, default_value_t = 0, value_name = "K0")]
    refine_from: usize,
    #[arg(long, default_value_t = 1.0, value_name = "W")]
    mu1: f64,
    /// Orthogonality weight (the paper's 1e3 is too strong with WKS descriptors).
    #[arg(long, default_value_t = 30.0, value_name = "W")]
    mu2: f64,
    #[arg(long, default_value_t = 1.0, value_name = "W")]
    mu3: f64,
    #[arg(long, default_value_t = 1e2, value_name = "W")]
    mu4: f64,
    /// L-BFGS iterations of each C-step.
    #[arg(long, default_value_t = 1000, value_name = "N")]
    c_iters: usize,
    /// L-BFGS iterations of each v-step.
    #[arg(long, default_value_t = 200, value_name = "N")]
    v_iters: usize,
    /// Initial C12 (k x k, FULL -> PART) instead of the mask's.
    #[arg(long, value_name = "C12.npy")]
    init_map: Option<String>,
    /// Output C12 (k x k) .npy; default stdout.
    #[arg(short, long, value_name = "C12.npy")]
    output: Option<String>,
    /// Output p2p_21 (n_part,) .npy.
    #[arg(long, value_name = "P21.npy")]
    p2p_out: Option<String>,
    /// Output eta(v) (n_full,) .npy.
    #[arg(long, value_name = "V.npy")]
    v_out: Option<String>,
    /// JSON report.
    #[arg(long, value_name = "JSON")]
    report: Option<String>,
    /// PART is a scene with clutter (course 4.2): every connected component of it is matched
    /// into FULL and kept when its relative residual is at most --max-fit and its point map's
    /// metric distortion at most --max-distortion; p2p_21 is -1 on the rejected components.
    #[arg(long)]
    clutter: bool,
    /// Largest relative residual ||C A - B(v)||_2,1 / ||A||_2,1 of an accepted component (--clutter).
    #[arg(long, default_value_t = 0.5, value_name = "F", requires = "clutter")]
    max_fit: f64,
    /// Largest metric distortion of an accepted component's point map (--clutter).
    #[arg(long, default_value_t = 0.6, value_name = "F", requires = "clutter")]
    max_distortion: f64,
    /// Output the indicator on PART (the scene), (n_part,) in [0, 1] (--clutter).
    #[arg(long, value_name = "U.npy", requires = "clutter")]
    part2_out: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, body)
}

fn body(a: &Args) -> Result<()> {
    check_binary_stdout(a.output.as_deref())?;
    check_report_stdout(a.output.as_deref(), a.report.as_deref())?;
    if a.k < 2 {
        return Err(FmError::usage("k must be at least 2"));
    }
    let (full, part) = (read_spectrum_first(&a.full, a.k)?, read_spectrum_first(&a.part, a.k)?);
    let (nf, np) = (display_name(&a.full), display_name(&a.part));
    for (s, name) in [(&full, nf), (&part, np)] {
        if a.k > s.k() {
            return Err(FmError::input(format!("{name}: k = {} but only {} eigenpairs are stored", a.k, s.k())));
        }
    }
    let (af, ap): (f64, f64) = (full.mass.iter().sum(), part.mass.iter().sum());
    if ap > af && !a.clutter {
        return Err(FmError::input(format!("{np}: the part's area {ap:.6} is larger than the full shape's {af:.6} ({nf})")));
    }
    let mesh = match &a.mesh1 {
        Some(p) => read_mesh(p)?,
        None => full.mesh.clone().ok_or_else(|| FmError::input(format!("{nf}: the spectrum stores no mesh (give --mesh1)")))?,
    };
    if mesh.n_vertices() != full.n() {
        return Err(FmError::input(format!("{}: {} vertices but {nf} has {}", a.mesh1.as_deref().unwrap_or(nf), mesh.n_vertices(), full.n())));
    }
    let (g, f) = (read_matrix_in_place(&a.descr1)?, read_matrix_in_place(&a.descr2)?);
    for (d, s, path, name) in [(&g, &full, &a.descr1, nf), (&f, &part, &a.descr2, np)] {
        if d.view().nrows() != s.n() {
            return Err(FmError::input(format!("{}: {} descriptor rows but {name} has {} vertices", display_name(path), d.view().nrows(), s.n())));
        }
    }
    if g.view().ncols() != f.view().ncols() {
        return Err(FmError::input(format!(
            "{}: {} descriptor columns but {} has {}",
            display_name(&a.descr2),
            f.view().ncols(),
            display_name(&a.descr1),
            g.view().ncols()
        )));
    }
    let init_c = match &a.init_map {
        Some(p) => Some(fmtools::read_matrix(p)?.transpose().to_owned()),
        None => None,
    };
    let opt = PartialOptions {
        k: a.k,
        mu1: a.mu1,
        mu2: a.mu2,
        mu3: a.mu3,
        mu4: a.mu4,
        outer: a.outer,
        refine_from: a.refine_from,
        c_iters: a.c_iters,
        v_iters: a.v_iters,
        init_c,
        ..Default::default()
    };
    let prog = Progress::new(TOOL, a.common.quiet);
    let t0 = std::time::Instant::now();
    if a.clutter {
        let scene_mesh = part.mesh.clone().ok_or_else(|| FmError::input(format!("{np}: the scene has no faces (--clutter needs the scene's mesh in its spectrum)")))?;
        if scene_mesh.faces.is_empty() {
            return Err(FmError::input(format!("{np}: the scene has no faces")));
        }
        let res = partial::clutter::clutter_map(&full, &mesh, g.view(), &part, &scene_mesh, f.view(), &opt, a.max_fit, a.max_distortion, &mut |m| prog.update(m))?;
        prog.done();
        let n_acc = res.candidates.iter().filter(|c| c.accepted).count();
        let report = serde_json::json!({
            "k": a.k, "components": res.candidates, "accepted": n_acc, "max_fit": a.max_fit, "max_distortion": a.max_distortion,
            "area_full": af, "area_scene": ap,
            "area_v": res.v.iter().zip(&full.mass).map(|(v, m)| v * m).sum::<f64>(),
            "area_u": res.u.iter().zip(&part.mass).map(|(u, m)| u * m).sum::<f64>(),
            "unmatched_vertices": res.p2p_21.iter().filter(|&&x| x < 0).count(),
            "seconds": t0.elapsed().as_secs_f64(),
        });
        return Outputs::with(|o| {
            o.add_matrix(a.output.as_deref(), res.c12.as_ref())?;
            if a.p2p_out.is_some() {
                o.add_bytes(a.p2p_out.as_deref(), fmcore::io::npy::npy_i64(&[res.p2p_21.len()], &res.p2p_21))?;
            }
            if a.v_out.is_some() {
                o.add_vec(a.v_out.as_deref(), &res.v)?;
            }
            if a.part2_out.is_some() {
                o.add_vec(a.part2_out.as_deref(), &res.u)?;
            }
            match &a.report {
                Some(p) => o.add_json(Some(p), &report),
                None => Ok(()),
            }
        });
    }
    let res = partial::partial_map(&full, &part, &mesh, g.view(), f.view(), &opt, &mut |m| prog.update(m))?;
    prog.done();
    let report = serde_json::json!({
        "k": a.k, "r": res.r, "slope": res.slope,
        "area_full": res.area_full, "area_part": res.area_part, "area_v": res.area_v,
        "area_ratio": res.area_part / res.area_full,
        "outer": res.outer, "seconds": t0.elapsed().as_secs_f64(),
    });
    let c12 = res.c.transpose().to_owned();
    Outputs::with(|o| {
        o.add_matrix(a.output.as_deref(), c12.as_ref())?;
        if a.p2p_out.is_some() {
            o.add_index_vec(a.p2p_out.as_deref(), &res.p2p_21)?;
        }
        if a.v_out.is_some() {
            o.add_vec(a.v_out.as_deref(), &res.v)?;
        }
        match &a.report {
            Some(p) => o.add_json(Some(p), &report),
            None => Ok(()),
        }
    })
}
