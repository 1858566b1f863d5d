//! fm-geodesic: geodesic distances on a mesh by the heat method (Crane et al. 2013).
use clap::Parser;
use fmcore::error::FmError;
use fmcore::geodesic::HeatGeodesic;
use fmtools::{check_binary_stdout, display_name, read_mesh, read_vertex_indices, warn, CommonArgs, Outputs};

const TOOL: &str = "fm-geodesic";

#[derive(Parser, Debug)]
#[command(
    name = TOOL,
    about = "Geodesic distances from source vertices (heat method on the cotangent Laplacian)",
    after_help = "Output: an (n, s) .npy matrix, column j = distances from sources[j] to every vertex \
(0 at the source, +inf on other connected components); with --all, the (n, n) matrix D[i, j] = d(j -> i).\n\
Accuracy: about 1% mean relative error on smooth meshes (heat time t = h^2, h the mean edge length).\n\n\
Examples:\n  fm-geodesic shape.off --sources idx.npy -o D.npy\n  fm-geodesic shape.off --all --f32 -o D.npy"
)]
struct Args {
    /// Mesh (OFF, OBJ, PLY; - for stdin)
    mesh: String,
    /// Source vertex indices (.npy int or text, 0-based)
    #[arg(long, conflicts_with = "all", required_unless_present = "all")]
    sources: Option<String>,
    /// All vertices as sources: the full (n, n) matrix (n^2 * 8 bytes, or 4 with --f32)
    #[arg(long)]
    all: bool,
    /// Write float32 instead of float64
    #[arg(long)]
    f32: bool,
    /// Sources solved together (columns per multi-right-hand-side solve)
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Output .npy (default stdout)
    #[arg(short, long)]
    output: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, |args| {
        check_binary_stdout(args.output.as_deref())?;
        if args.batch == 0 {
            return Err(FmError::usage("--batch must be at least 1"));
        }
        let mesh = read_mesh(&args.mesh)?;
        let name = display_name(&args.mesh);
        let n = mesh.n_vertices();
        let sources: Vec<usize> = if args.all {
            let bytes = n as f64 * n as f64 * if args.f32 { 4.0 } else { 8.0 };
            if bytes > 2e9 {
                warn(TOOL, args.common.quiet, &format!("--all on {n} vertices writes {:.1} GB", bytes / 1e9));
            }
            (0..n).collect()
        } else {
            let p = args.sources.as_deref().unwrap();
            read_vertex_indices(p, n, "no source indices", |k, i| {
                format!("source {k} is vertex {i}, out of range ({name} has {n} vertices)")
            })?
        };
        let mut hg = HeatGeodesic::new(&mesh).map_err(|e| e.context(name))?;
        hg.batch = args.batch;
        if hg.n_components() > 1 {
            warn(
                TOOL,
                args.common.quiet,
                &format!("{name} has {} connected components: distances between them are +inf", hg.n_components()),
            );
        }
        let s = sources.len();
        let mut out = fmcore::io::npy::npy_header(if args.f32 { "<f4" } else { "<f8" }, true, &[n, s]);
        out.reserve(n * s * if args.f32 { 4 } else { 8 });
        // Column blocks, so --all never holds more than one block of f64 besides the output.
        let block = (args.batch * 8).max(1);
        for chunk in sources.chunks(block) {
            let d = hg.distances(chunk);
            for j in 0..chunk.len() {
                for &v in d.col_as_slice(j) {
                    if args.f32 {
                        out.extend_from_slice(&(v as f32).to_le_bytes());
                    } else {
                        out.extend_from_slice(&v.to_le_bytes());
                    }
                }
            }
        }
        Outputs::with(|o| o.add_bytes(args.output.as_deref(), out))
    })
}
