//! fm-descriptors: point descriptors from a spectrum (HKS, WKS, their landmark versions, segment
//! indicators), as pyFM 1.3.1's `FunctionalMapping.preprocess`. The maths is in
//! fmcore::spectral::descriptors.

use clap::Parser;
use faer::Mat;
use fmcore::spectral::descriptors::{self as ds, Kind, Params};
use fmcore::error::FmError;
use fmtools::{check_binary_stdout, display_name, hstack, read_index_vec, read_landmarks, read_spectrum_first, CommonArgs, Outputs};

const TOOL: &str = "fm-descriptors";

#[derive(Parser, Debug)]
#[command(
    name = "fm-descriptors",
    version,
    about = "Heat / wave kernel signatures, landmark kernels and segment indicators from a spectrum (pyFM-compatible)",
    long_about = "Per-vertex descriptors from an fm-eigs spectrum, computed as pyFM 1.3.1 \
(FunctionalMapping.preprocess): HKS (Sun et al. 2009) with N times geometrically spaced in \
[4 ln10/lambda_max, 4 ln10/lambda_1]; WKS (Aubry et al. 2011) with N log-energies in \
[ln lambda_1 + 2 sigma, ln lambda_max - 2 sigma], sigma = 7 (ln lambda_max - ln lambda_1) / N; \
with --landmarks the kernels centred at those vertices are appended (landmark-major columns). \
Every S-th column is kept, then each column is scaled to unit M-norm (sum_i m_i d_i^2 = 1). \
--segments appends one indicator column per non-negative label (ascending), also M-normalised. \
--kind shot: SHOT-style local descriptors from the spectrum's mesh (Tombari et al. 2010, the descriptor of \
the non-rigid puzzles paper): local reference frame from the weighted covariance of the neighbours within \
--radius (x signed towards the neighbourhood, z along the vertex normal), area-weighted histograms of \
n_q . z in 4 azimuth x 2 elevation x 2 radial bins x 4 cosine bins (64 columns, linear interpolation), rows \
of unit norm; the columns are then divided by sqrt(area), not M-normalised, so that a part and its model \
(same --radius, the model's scale) share values (fm-partial and fm-puzzle multiply by sqrt(area) back).",
    after_help = "Examples:\n  \
fm-descriptors s1.npz --kind wks -o d1.npy\n  \
fm-descriptors s1.npz --kind wks -n 100 --subsample-step 2 --landmarks lm1.txt -o d1.npy\n  \
fm-descriptors s1.npz --kind none --segments seg1.txt -o d1.npy\n  \
fm-descriptors model.npz --kind shot --radius 0.1 -o dm.npy; fm-descriptors part.npz --kind shot --radius 0.1 -o dp.npy\n\n\
Output: (n, d) float64 .npy. Defaults follow pyFM: N = 100, K = 128 eigenpairs (or all stored \
if fewer), S = 1."
)]
struct Args {
    /// Spectrum .npz from fm-eigs (evals, evecs, mass), or `-` for stdin.
    spectrum: String,
    /// Descriptor family: hks, wks, or none (only --segments).
    #[arg(long, value_enum, default_value_t = DescrKind::Wks)]
    kind: DescrKind,
    /// Number of times (HKS) or energies (WKS) (pyFM n_descr).
    #[arg(short = 'n', long = "n-descr", default_value_t = 100, value_name = "N")]
    n: usize,
    /// Eigenpairs used (pyFM k_descr); default 128, or all stored if fewer.
    #[arg(long, value_name = "K")]
    k: Option<usize>,
    /// Keep every S-th descriptor column (pyFM subsample_step).
    #[arg(long, default_value_t = 1, value_name = "S")]
    subsample_step: usize,
    /// Landmark vertex indices (0-based; .npy or text): landmark kernels are appended.
    #[arg(long, value_name = "FILE")]
    landmarks: Option<String>,
    /// With --landmarks, output only the landmark kernels (pyFM landmarks_only).
    #[arg(long)]
    landmarks_only: bool,
    /// Per-vertex integer segment labels (.npy or text); negative = no segment.
    #[arg(long, value_name = "FILE")]
    segments: Option<String>,
    /// SHOT radius in the mesh's units (default 0.08 sqrt(area); give the model's for a part).
    #[arg(long, value_name = "R")]
    radius: Option<f64>,
    /// Output (n, d) .npy; default stdout.
    #[arg(short, long, value_name = "D.npy")]
    output: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

/// `--kind`: the descriptor family, or none (only --segments).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum DescrKind {
    Hks,
    Wks,
    Shot,
    None,
}

impl DescrKind {
    fn kind(self) -> Option<Kind> {
        match self {
            DescrKind::Hks => Some(Kind::Hks),
            DescrKind::Wks => Some(Kind::Wks),
            DescrKind::None | DescrKind::Shot => None,
        }
    }
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, |args| {
        check_binary_stdout(args.output.as_deref())?;
        // Only the eigenpairs used are read (--k, else at most 128).
        let spec = read_spectrum_first(&args.spectrum, args.k.unwrap_or(128))?;
        let sname = display_name(&args.spectrum);
        let n = spec.n();
        let k = match args.k {
            Some(k) => {
                if k > spec.k() {
                    return Err(FmError::input(format!(
                        "{sname}: --k {k} eigenpairs asked for but only {} are stored",
                        spec.k()
                    )));
                }
                k
            }
            // pyFM's k_descr = 128, or all the stored pairs when fewer.
            None => spec.k().min(128),
        };
        let landmarks = args.landmarks.as_deref().map(|p| read_landmarks(p, n, sname)).transpose()?;
        if args.landmarks_only && landmarks.is_none() {
            return Err(FmError::usage("--landmarks-only needs --landmarks"));
        }
        let mut d = Mat::<f64>::zeros(n, 0);
        if args.radius.is_some() && args.kind != DescrKind::Shot {
            return Err(FmError::usage("--radius is for --kind shot"));
        }
        if args.kind == DescrKind::Shot {
            if landmarks.is_some() {
                return Err(FmError::usage("--landmarks needs --kind hks or wks"));
            }
            let mesh = spec.mesh.as_ref().filter(|m| !m.faces.is_empty()).ok_or_else(|| FmError::input(format!("{sname}: --kind shot needs the mesh (vertices and faces) in the spectrum")))?;
            let area = mesh.total_area();
            let radius = args.radius.unwrap_or(0.08 * area.sqrt());
            let mut s = fmcore::shape::shot::shot(mesh, &fmcore::shape::shot::ShotParams::with_radius(radius)).map_err(|e| e.context(sname))?;
            let sc = 1.0 / area.sqrt().max(1e-300);
            for j in 0..s.ncols() {
                for i in 0..s.nrows() {
                    s[(i, j)] *= sc;
                }
            }
            d = s;
        } else if let Some(kind) = args.kind.kind() {
            let params = Params {
                n_descr: args.n,
                k,
                subsample_step: args.subsample_step,
                landmarks,
                landmarks_only: args.landmarks_only,
            };
            d = ds::compute(kind, &spec.evals, spec.evecs.as_ref(), &spec.mass, &params).map_err(|e| e.context(sname))?;
        } else if landmarks.is_some() {
            return Err(FmError::usage("--landmarks needs --kind hks or wks"));
        }
        if let Some(p) = &args.segments {
            let lname = display_name(p);
            let labels = read_index_vec(p)?;
            if labels.len() != n {
                return Err(FmError::input(format!("{lname}: {} labels but {sname} has {n} vertices", labels.len())));
            }
            let (mut s, _) = ds::segment_indicators(&labels).map_err(|e| e.context(lname))?;
            ds::normalize_columns(&mut s, &spec.mass).map_err(|e| e.context(lname))?;
            d = hstack(d.as_ref(), s.as_ref());
        }
        if d.ncols() == 0 {
            return Err(FmError::usage("nothing to compute: --kind none needs --segments"));
        }
        Outputs::with(|o| o.add_matrix(args.output.as_deref(), d.as_ref()))
    })
}
