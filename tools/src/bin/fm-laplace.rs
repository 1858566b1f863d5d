//! fm-laplace: cotangent (or robust) Laplacian (stiffness W) and mass M of a triangle mesh as an
//! `.npz`, or the mesh consistency report (`--check`) as JSON.

use clap::Parser;
use fmcore::error::Result;
use fmcore::io::formats::laplacian_to_npz;
use fmcore::operators::laplacian::MassKind;
use fmcore::shape::check::check_mesh;
use fmtools::{check_binary_stdout, clean_laplacian_with, display_name, robust_choice, read_mesh, CommonArgs, Outputs};

const TOOL: &str = "fm-laplace";

#[derive(Parser, Debug)]
#[command(
    name = "fm-laplace",
    version,
    about = "Cotangent Laplacian and mass matrix of a triangle mesh (.npz), or a mesh consistency report (--check)",
    long_about = "Reads a triangle mesh (OFF, OBJ or PLY; `-` = stdin, format sniffed) and writes an .npz with the \
cotangent stiffness W (scipy CSC arrays W_data, W_indices, W_indptr, W_shape; int64 indices; positive \
semi-definite, W 1 = 0, pyFM's cotangent_weights), the mass M ((n,) for a lumped mass, or M_data/M_indices/\
M_indptr/M_shape for --mass full), and the mesh (vertices (n,3) float64, faces (m,3) int64).\n\n\
Before assembly, faces with a repeated vertex index and duplicate faces are removed (a warning says how many); \
vertices are never removed or renumbered. Zero-area faces add nothing to W and M, isolated vertices get zero \
mass (fm-eigs leaves them out of the eigenproblem); both are reported as warnings.\n\n\
In Python: z = np.load('L.npz'); W = scipy.sparse.csc_matrix((z['W_data'], z['W_indices'], z['W_indptr']), \
shape=z['W_shape']); M = scipy.sparse.diags(z['M'])\n\n\
--laplacian robust: the tufted intrinsic Delaunay Laplacian of Sharp and Crane 2020 (\"A Laplacian for \
Nonmanifold Triangle Meshes\"; the robust_laplacian package's mesh_laplacian): edge lengths mollified by \
--mollify x mean edge length, every face doubled and glued around its edges (non-manifold edges and \
boundaries allowed), intrinsic Delaunay edge flips, then half the cotan Laplacian and half the lumped mass \
of that cover. Same sign as the cotan W (positive semi-definite), non-negative edge weights; equals the \
cotan W on a mesh that is already intrinsically Delaunay. Lumped barycentric mass only.",
    after_help = "Examples:\n  \
fm-laplace tr_reg_000.off -o L.npz\n  \
fm-laplace shape.ply --mass voronoi -o L.npz\n  \
fm-laplace scan.ply --laplacian robust -o L.npz\n  \
fm-laplace tr_reg_000.off | fm-eigs - -k 50 -o spectrum.npz\n  \
cat shape.obj | fm-laplace - > L.npz\n  \
fm-laplace --check shape.off            (JSON report on stdout)"
)]
struct Args {
    /// Input mesh: .off, .obj or .ply (case-insensitive), or `-` for stdin.
    #[arg(value_name = "MESH")]
    mesh: String,
    /// Output .npz (or the --check JSON). Default: stdout (refused on a terminal for the .npz).
    #[arg(short, long, value_name = "OUT")]
    output: Option<String>,
    /// Mass matrix: barycentric (lumped area/3, pyFM's dia_area_mat), voronoi (lumped mixed
    /// Voronoi, Meyer et al. 2003) or full (consistent FEM, pyFM's fem_area_mat).
    #[arg(long, default_value = "barycentric", value_name = "KIND")]
    mass: String,
    /// Laplacian: cotan (the cotangent Laplacian, default) or robust (the tufted intrinsic
    /// Delaunay Laplacian of Sharp and Crane 2020, for non-manifold meshes and bad triangles).
    #[arg(long, default_value = "cotan", value_name = "KIND")]
    laplacian: String,
    /// Relative mollification of --laplacian robust: every edge is lengthened by at most what
    /// makes each triangle satisfy the triangle inequality by EPS x mean edge length.
    /// Default 1e-5 (robust_laplacian's); 0 = none.
    #[arg(long, value_name = "EPS")]
    mollify: Option<f64>,
    /// Print the mesh consistency report (JSON) instead of the Laplacian.
    #[arg(long)]
    check: bool,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, body)
}

fn body(args: &Args) -> Result<()> {
    let kind: MassKind = args.mass.parse()?;
    let robust = robust_choice(&args.laplacian, args.mollify, kind)?;
    let out = args.output.as_deref();
    let name = display_name(&args.mesh);
    if args.check {
        let mesh = read_mesh(&args.mesh)?;
        return Outputs::with(|o| o.add_json(out, &check_mesh(&mesh)));
    }
    check_binary_stdout(out)?;
    let mesh = read_mesh(&args.mesh)?;
    let (lap, mesh) = clean_laplacian_with(TOOL, args.common.quiet, name, &mesh, kind, robust)?;
    let bytes = laplacian_to_npz(&lap, &mesh)?;
    Outputs::with(|o| o.add_bytes(out, bytes))
}
