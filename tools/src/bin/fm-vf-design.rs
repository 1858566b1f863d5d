//! fm-vf-design: tangent vector fields designed in the reduced basis (course section 6.3):
//! Killing fields (D_V commuting with the Laplacian) and fields symmetric or antisymmetric under
//! a symmetry map. The maths is in fmcore::operators::vector_field (design_basis, design_fields).

use clap::Parser;
use fmcore::error::{FmError, Result};
use fmcore::io::npy::{npy_f64, npy_mat, NpzOut};
use fmcore::operators::vector_field as vf;
use fmcore::Geometry;
use fmtools::{check_outputs, display_name, read_matrix, read_spectrum, CommonArgs, Outputs};

const TOOL: &str = "fm-vf-design";

#[derive(Parser, Debug)]
#[command(
    name = "fm-vf-design",
    version,
    about = "Design tangent vector fields: Killing fields, fields symmetric or antisymmetric under a self-map",
    long_about = "Fields V = sum_i a_i B_i in the basis B = (grad phi_1, n x grad phi_1, grad phi_2, \
n x grad phi_2, ...) (the first B fields; phi_0, the constant, has no gradient), of lowest energy under \
sum_t A_t |V_t|^2 = 1 (course section 6.3; Azencot et al. 2013). With D = D_V(a) the k x k operator of V \
(see fm-vf) and L = diag(evals): --killing N minimises ||D L - L D||_F^2 (flows that are isometries); \
--sym CSYM.npy minimises ||D C_S - C_S D||_F^2 (fields the symmetry maps to themselves), with --anti \
||D C_S + C_S D||_F^2. C_S is the k x k functional map of a self-map (fm-p2p --to-fmap of e.g. FAUST_r's \
.sym.vts). Solved as the generalised eigenproblem G a = E F a (G the Gram matrix of the residuals, F the \
L2 Gram matrix of the basis fields).\n\n\
Note: the basis holds no harmonic fields, so a Killing field with a harmonic part (the rotation of a \
torus of revolution is mostly harmonic) is not found; on a sphere the three rotations are.",
    after_help = "Examples:\n  \
fm-vf-design sphere.npz -k 16 --killing 3 -o killing.npz\n  \
fm-vf-design shape.npz -k 30 --sym Csym.npy -n 4 -o sym.npz\n\n\
Output .npz: energies (N,) ascending, coeffs (N, B), fields (N, m, 3) face vectors; np.load."
)]
struct Args {
    /// Spectrum (fm-eigs .npz with vertices/faces).
    spec: String,
    /// Size k of the reduced basis the operators live in.
    #[arg(short = 'k', long, default_value_t = 30, value_name = "K")]
    k: usize,
    /// Number of basis fields B (uses eigenfunctions 1..ceil(B/2)).
    #[arg(long, default_value_t = 58, value_name = "B")]
    basis: usize,
    /// The N Killing fields of lowest energy.
    #[arg(long, value_name = "N", conflicts_with = "sym")]
    killing: Option<usize>,
    /// Symmetric fields for the self-map's functional map C_S (k x k).
    #[arg(long, value_name = "CSYM.npy")]
    sym: Option<String>,
    /// With --sym: antisymmetric fields instead.
    #[arg(long, requires = "sym")]
    anti: bool,
    /// With --sym: number of fields.
    #[arg(short = 'n', long, default_value_t = 3, value_name = "N", requires = "sym")]
    count: usize,
    /// Output .npz; default stdout.
    #[arg(short, long, value_name = "FIELDS.npz")]
    output: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, body)
}

fn body(a: &Args) -> Result<()> {
    if a.killing.is_none() && a.sym.is_none() {
        return Err(FmError::usage("give --killing N or --sym CSYM.npy"));
    }
    let count = a.killing.unwrap_or(a.count);
    if count == 0 || a.k == 0 || a.basis == 0 {
        return Err(FmError::usage("-k, --basis and the number of fields must be at least 1"));
    }
    check_outputs(&[a.output.as_deref()])?;
    let name = display_name(&a.spec);
    let spec = read_spectrum(&a.spec)?;
    let mesh = spec
        .mesh
        .as_ref()
        .ok_or_else(|| FmError::input(format!("{name}: the spectrum stores no mesh (vertices, faces): compute it with fm-eigs from a mesh")))?;
    let need = (1 + a.basis.div_ceil(2)).max(a.k);
    if spec.k() < need {
        return Err(FmError::input(format!(
            "{name}: {} eigenpairs stored but -k {} and --basis {} need {need}",
            spec.k(),
            a.k,
            a.basis
        )));
    }
    let csym = a.sym.as_deref().map(read_matrix).transpose()?;
    if let (Some(c), Some(p)) = (&csym, &a.sym) {
        if c.nrows() != a.k || c.ncols() != a.k {
            return Err(FmError::input(format!("{}: map is {} x {} but -k is {}", display_name(p), c.nrows(), c.ncols(), a.k)));
        }
    }
    let goal = match &csym {
        None => vf::DesignGoal::Killing,
        Some(c) if a.anti => vf::DesignGoal::Antisymmetric(c.as_ref()),
        Some(c) => vf::DesignGoal::Symmetric(c.as_ref()),
    };
    let geo = Geometry::new(mesh);
    let basis = vf::design_basis(&geo, spec.evecs.as_ref(), a.basis).map_err(|e| e.context(name))?;
    let d = vf::design_fields(&geo, spec.evecs.as_ref().subcols(0, a.k), &spec.evals, &basis, goal, count).map_err(|e| e.context(name))?;
    let m = mesh.n_faces();
    let mut flat = Vec::with_capacity(count * m * 3);
    for f in &d.fields {
        for v in f {
            flat.extend_from_slice(v);
        }
    }
    let mut z = NpzOut::new();
    z.add("energies", npy_f64(&[count], &d.energies));
    z.add("coeffs", npy_mat(d.coeffs.as_ref()));
    z.add("fields", npy_f64(&[count, m, 3], &flat));
    let bytes = z.to_bytes()?;
    Outputs::with(|o| o.add_bytes(a.output.as_deref(), bytes))
}
