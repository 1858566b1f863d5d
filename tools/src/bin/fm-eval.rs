//! fm-eval: geodesic error of a point map p2p_21 against ground truth, and cumulative-curve plots.

use clap::Parser;
use fmcore::error::{FmError, Result};
use fmcore::eval::{self, GtPair};
use fmcore::geodesic::HeatGeodesic;
use fmtools::plot::{cumulative_curves, Series};
use fmtools::{display_name, read_bytes, read_index_vec, read_mesh, read_spectrum, CommonArgs, Outputs, Progress};
use serde::Serialize;
use std::path::Path;

const TOOL: &str = "fm-eval";

#[derive(Parser, Debug)]
#[command(
    name = "fm-eval",
    version,
    about = "Geodesic error of a point map against ground truth (mean, median, cumulative curve); plots of several reports",
    long_about = "Geodesic error of a point map p2p_21 (for each vertex of shape 2, a vertex of shape 1, as written by \
fm-p2p / fm-zoomout) against ground truth: for each ground-truth pair (x2, x1), the geodesic distance on MESH1 \
(shape 1) between p2p_21[x2] and x1, divided by sqrt(area of MESH1). Geodesics: heat method, from the needed \
sources only, in batches.\n\n\
Ground truth (--gt):\n\
  identity          same connectivity: pair (i, i) for every vertex\n\
  GT.npy|.txt|.map  0-based index map gt_21 (length n2, values < n1): pairs (i, gt_21[i]) (pyFM's gt_p2p)\n\
  A.vts B.vts       1-based .vts files of FAUST_r/TOSCA_r, A for shape 1 (MESH1), B for shape 2: pairs (B[j]-1, A[j]-1)\n\n\
Plot mode: `fm-eval --plot CURVE.png R1.json R2.json ...` draws the curves of saved reports with a legend.",
    after_help = "Examples:\n  \
fm-eval tr_reg_000.off p2p_21.npy --gt corres/tr_reg_000.vts corres/tr_reg_001.vts -o report.json\n  \
fm-eval shape1.off p2p_21.npy --gt identity --per-vertex err.npy --plot curve.png\n  \
fm-eval --plot curves.png ours.json pyfm.json"
)]
struct Args {
    /// Evaluation: MESH1 P21 (mesh of shape 1 — OFF/OBJ/PLY, or an fm-eigs .npz that stores it — and the
    /// point map, .npy or text). Plot mode (no --gt): report .json files.
    #[arg(required = true, value_name = "INPUTS")]
    inputs: Vec<String>,
    /// Ground truth: `identity`, an index file, or the two .vts files (shape 1's first). May be repeated.
    #[arg(long, num_args = 1..=2, action = clap::ArgAction::Append, value_name = "GT")]
    gt: Vec<String>,
    /// Ground-truth encoding (default: from --gt: `identity`, two files or .vts = vts, else index).
    #[arg(long, value_enum)]
    gt_format: Option<GtFormat>,
    /// Report (JSON). Default: stdout.
    #[arg(short, long, value_name = "REPORT.json")]
    output: Option<String>,
    /// Per-pair errors (.npy, float64, in ground-truth order: one per vertex of shape 2 for identity/index).
    #[arg(long, value_name = "E.npy")]
    per_vertex: Option<String>,
    /// Cumulative curve(s) as a PNG.
    #[arg(long, value_name = "CURVE.png")]
    plot: Option<String>,
    /// Name of this map in the report and legend (default: the map's file name).
    #[arg(long)]
    label: Option<String>,
    /// Plot title.
    #[arg(long, default_value = "Geodesic error (cumulative)")]
    title: String,
    /// Number of points of the cumulative curve over [0, 0.25].
    #[arg(long, default_value_t = eval::CURVE_POINTS)]
    points: usize,
    /// Also pyFM's `continuity` of the map (pyFM.eval.continuity): the mean over the edges (u, v) of
    /// shape 2 of d1(p2p[u], p2p[v]) / d2(u, v), both geodesic (heat method); 1 for an isometry,
    /// above it when the map tears or jitters, below when it collapses. MESH2: shape 2's mesh (or
    /// an fm-eigs .npz that stores it).
    #[arg(long, value_name = "MESH2")]
    continuity: Option<String>,
    /// Geodesic sources solved at once (memory n1 x batch doubles).
    #[arg(long, default_value_t = 256)]
    batch: usize,
    #[command(flatten)]
    common: CommonArgs,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum GtFormat {
    Identity,
    Index,
    Vts,
}

#[derive(Serialize)]
struct Report {
    tool: &'static str,
    label: String,
    mesh1: String,
    map: String,
    gt: Vec<String>,
    gt_format: &'static str,
    n1: usize,
    n2: usize,
    n_sources: usize,
    /// Ground-truth pairs skipped because the map leaves their shape-2 vertex unmatched (-1).
    n_unmatched: usize,
    sqrt_area: f64,
    #[serde(flatten)]
    summary: eval::Summary,
    /// With --continuity: pyFM's continuity and the edges it averages.
    #[serde(skip_serializing_if = "Option::is_none")]
    continuity: Option<serde_json::Value>,
    seconds: f64,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, body)
}

fn body(a: &Args) -> Result<()> {
    if a.gt.is_empty() {
        if a.gt_format.is_some() || a.output.is_some() || a.per_vertex.is_some() || a.continuity.is_some() {
            return Err(FmError::usage("evaluation needs --gt (identity, an index file or two .vts files)"));
        }
        let png = a.plot.as_deref().ok_or_else(|| {
            FmError::usage("nothing to do: evaluate with `MESH1 P21 --gt GT`, or plot reports with `--plot CURVE.png R1.json ...`")
        })?;
        return plot_reports(&a.inputs, png, &a.title);
    }
    if a.inputs.len() != 2 {
        return Err(FmError::usage(format!(
            "expected MESH1 P21, got {} positional argument(s) ({}); with two .vts files put --gt after them or repeat --gt",
            a.inputs.len(),
            a.inputs.join(" ")
        )));
    }
    if a.points < 2 {
        return Err(FmError::usage("--points must be at least 2"));
    }
    let t0 = std::time::Instant::now();
    let (mesh_path, map_path) = (&a.inputs[0], &a.inputs[1]);
    let mesh = read_mesh1(mesh_path)?;
    mesh.validate().map_err(|e| e.context(display_name(mesh_path)))?;
    let n1 = mesh.n_vertices();
    let p2p_raw = read_index_vec(map_path)?;
    // -1 = unmatched (fm-partial --clutter): those pairs are skipped, and counted.
    let (p2p, unmatched) = fmcore::PointMap::from_i64_partial(&p2p_raw, n1, None).map_err(|e| e.context(format!("{} vs {}", display_name(map_path), display_name(mesh_path))))?;
    let p2p = p2p.into_vec();
    let n2 = p2p.len();

    let format = match a.gt_format {
        Some(f) => f,
        None if a.gt.len() == 1 && a.gt[0] == "identity" => GtFormat::Identity,
        None if a.gt.len() == 2 || a.gt[0].ends_with(".vts") => GtFormat::Vts,
        None => GtFormat::Index,
    };
    let pairs_all = read_pairs(format, &a.gt, n1, n2, mesh_path, map_path)?;
    let n_pairs_gt = pairs_all.len();
    let pairs: Vec<GtPair> = pairs_all.into_iter().filter(|p| !unmatched[p.x2]).collect();
    let n_unmatched = n_pairs_gt - pairs.len();
    if pairs.is_empty() {
        return Err(FmError::input(format!("{}: every ground-truth pair has an unmatched (-1) vertex of shape 2; nothing to evaluate", display_name(map_path))));
    }

    let area = mesh.total_area();
    let sqrt_area = area.sqrt();
    let n_sources = eval::n_sources(&p2p, &pairs);
    let progress = Progress::new(TOOL, a.common.quiet);
    let errors = if n_sources == 0 {
        vec![0.0; pairs.len()]
    } else {
        let geo = HeatGeodesic::new(&mesh).map_err(|e| e.context(display_name(mesh_path)))?;
        let mut done = 0usize;
        let (errors, n_inf) = eval::pair_errors(&p2p, &pairs, sqrt_area, a.batch, |src| {
            progress.update(&format!("geodesics {done}/{n_sources}"));
            done += src.len();
            geo.check_sources(src)?;
            Ok(geo.distances(src))
        })?;
        if n_inf > 0 {
            fmtools::warn(
                TOOL,
                a.common.quiet,
                &format!("{n_inf} pair(s) mapped to another connected component of mesh 1: counted at the largest distance from their source"),
            );
        }
        errors
    };
    let continuity = match &a.continuity {
        None => None,
        Some(path) => {
            let mesh2 = read_mesh1(path)?;
            mesh2.validate().map_err(|e| e.context(display_name(path)))?;
            if mesh2.n_vertices() != n2 {
                return Err(FmError::input(format!("{}: {} vertices but the map has {n2} entries", display_name(path), mesh2.n_vertices())));
            }
            if unmatched.iter().any(|&u| u) {
                return Err(FmError::input(format!("{}: --continuity needs a complete map (it has unmatched -1 entries)", display_name(map_path))));
            }
            let edges = eval::mesh_edges(&mesh2.faces);
            let geo1 = HeatGeodesic::new(&mesh).map_err(|e| e.context(display_name(mesh_path)))?;
            let geo2 = HeatGeodesic::new(&mesh2).map_err(|e| e.context(display_name(path)))?;
            progress.update("continuity");
            let (mean, used, inf) = eval::continuity(&p2p, &edges, a.batch, |s| Ok(geo1.distances(s)), |s| Ok(geo2.distances(s)))?;
            if inf > 0 {
                fmtools::warn(TOOL, a.common.quiet, &format!("continuity: {inf} edge(s) mapped across components of mesh 1 left out"));
            }
            Some(serde_json::json!({"mean": mean, "n_edges": used, "n_infinite": inf, "mesh2": path}))
        }
    };
    progress.done();
    let summary = eval::summarize(&errors, a.points)?;
    let label = a.label.clone().unwrap_or_else(|| file_label(map_path));
    let report = Report {
        tool: TOOL,
        label: label.clone(),
        mesh1: mesh_path.clone(),
        map: map_path.clone(),
        gt: a.gt.clone(),
        gt_format: match format {
            GtFormat::Identity => "identity",
            GtFormat::Index => "index",
            GtFormat::Vts => "vts",
        },
        n1,
        n2,
        n_sources,
        n_unmatched,
        sqrt_area,
        summary,
        continuity,
        seconds: t0.elapsed().as_secs_f64(),
    };
    // The report, the per-pair errors and the plot are one transaction.
    let mut out = Outputs::new();
    if let Some(p) = &a.per_vertex {
        out.add_vec(Some(p), &errors)?;
    }
    if let Some(p) = &a.plot {
        let s = series_of(&report.label, report.summary.mean, &report.summary.thresholds, &report.summary.curve);
        let png = cumulative_curves(&[s], &a.title, "GEODESIC ERROR / SQRT(AREA)", eval::CURVE_MAX)?;
        out.add_bytes(Some(p), png)?;
    }
    out.add_json(a.output.as_deref(), &report)?;
    out.commit()?;
    if a.output.is_some() && !a.common.quiet {
        eprintln!(
            "{TOOL}: {label}: mean {:.5}  median {:.5}  ({} pairs, {:.2}s)",
            report.summary.mean,
            report.summary.median,
            report.summary.n_pairs,
            report.seconds
        );
    }
    Ok(())
}

/// MESH1: a mesh file, or an fm-eigs spectrum .npz that stores its mesh.
fn read_mesh1(path: &str) -> Result<fmcore::Mesh> {
    if path.ends_with(".npz") {
        let s = read_spectrum(path)?;
        return s.mesh.ok_or_else(|| FmError::input(format!("{path}: this spectrum stores no mesh (give the mesh file)")));
    }
    read_mesh(path)
}

fn read_pairs(format: GtFormat, gt: &[String], n1: usize, n2: usize, mesh: &str, map: &str) -> Result<Vec<GtPair>> {
    let mismatch = |e: FmError| e.context(format!("{} vs {} and {}", gt.join(" + "), display_name(mesh), display_name(map)));
    match format {
        GtFormat::Identity => {
            if !(gt.len() == 1 && gt[0] == "identity") {
                return Err(FmError::usage("--gt-format identity takes `--gt identity`"));
            }
            eval::pairs_identity(n1, n2).map_err(mismatch)
        }
        GtFormat::Index => {
            if gt.len() != 1 {
                return Err(FmError::usage("an index ground truth is one file (0-based, one entry per vertex of shape 2)"));
            }
            let g = read_index_vec(&gt[0])?;
            eval::pairs_from_index(&g, n1, n2).map_err(mismatch)
        }
        GtFormat::Vts => {
            if gt.len() != 2 {
                return Err(FmError::usage("vts ground truth needs two files: --gt SHAPE1.vts SHAPE2.vts"));
            }
            let v1 = eval::parse_vts(&read_bytes(&gt[0])?).map_err(|e| e.context(display_name(&gt[0])))?;
            let v2 = eval::parse_vts(&read_bytes(&gt[1])?).map_err(|e| e.context(display_name(&gt[1])))?;
            eval::pairs_from_vts(&v1, &v2, n1, n2).map_err(mismatch)
        }
    }
}

fn file_label(path: &str) -> String {
    if path == "-" {
        return "stdin".into();
    }
    let p = Path::new(path);
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| path.to_string())
}

fn series_of(label: &str, mean: f64, x: &[f64], y: &[f64]) -> Series {
    Series { label: format!("{label} (mean {mean:.4})"), x: x.to_vec(), y: y.to_vec() }
}

/// Plot mode: one curve per report.
fn plot_reports(reports: &[String], png_path: &str, title: &str) -> Result<()> {
    let mut series = Vec::new();
    for r in reports {
        let bytes = read_bytes(r)?;
        let v: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| FmError::input(format!("{}: not a JSON report ({e})", display_name(r))))?;
        let nums = |k: &str| -> Result<Vec<f64>> {
            v.get(k)
                .and_then(|x| x.as_array())
                .and_then(|a| a.iter().map(|x| x.as_f64()).collect::<Option<Vec<f64>>>())
                .ok_or_else(|| FmError::input(format!("{}: not an fm-eval report (no numeric array '{k}')", display_name(r))))
        };
        let (x, y) = (nums("thresholds")?, nums("curve")?);
        if x.len() != y.len() || x.is_empty() {
            return Err(FmError::input(format!("{}: 'thresholds' and 'curve' differ in length", display_name(r))));
        }
        let mean = v.get("mean").and_then(|m| m.as_f64()).unwrap_or(f64::NAN);
        let label = v.get("label").and_then(|l| l.as_str()).map(String::from).unwrap_or_else(|| file_label(r));
        series.push(series_of(&label, mean, &x, &y));
    }
    let png = cumulative_curves(&series, title, "GEODESIC ERROR / SQRT(AREA)", eval::CURVE_MAX)?;
    Outputs::with(|o| o.add_bytes(Some(png_path), png))
}
