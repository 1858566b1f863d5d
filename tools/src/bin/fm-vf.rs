//! fm-vf: functional vector fields (course chapter 6). The derivation operator D_V of a tangent
//! field in a spectrum's basis, the functional map of its flow, and functions transported along
//! the flow. The maths is in fmcore::operators::vector_field.

use clap::Parser;
use faer::Mat;
use fmcore::error::{FmError, Result};
use fmcore::operators::vector_field as vf;
use fmcore::Geometry;
use fmtools::{check_outputs, display_name, read_matrix, read_matrix_1d, read_spectrum, read_spectrum_first, CommonArgs, Outputs};

const TOOL: &str = "fm-vf";

#[derive(Parser, Debug)]
#[command(
    name = "fm-vf",
    version,
    about = "The operator D_V of a tangent vector field in a spectrum's basis, its flow as a functional map, transport of functions",
    long_about = "Functional vector fields (Azencot et al. 2013; course chapter 6). A tangent field V acts on \
functions as g = <grad f, V>; in the basis Phi of the spectrum (k eigenfunctions) that is the k x k matrix \
D_V[i, j] = sum_faces (A_t/3) (sum_{v in t} phi_i(v)) <V_t, grad_t phi_j>, so that coeffs(g) = D_V coeffs(f). \
The field is one of: a face field V (m, 3) (projected onto the face planes); the rotation about an axis \
through the origin, V(x) = axis x x (counter-clockwise seen from the axis tip, |axis| radians per unit \
time); the gradient grad f of a vertex function; the rotated gradient n x grad f.\n\n\
--flow T writes the functional map of the flow phi_T at time T, C = exp(T D_V): the pull-back \
f -> f o phi_T, in pyFM's convention (C12 maps coefficients on shape 1 to shape 2) with shape 1 = shape 2 = \
the mesh, i.e. the map of p2p_21(x) = phi_T(x).\n\n\
--transport F --times T1,T2,... writes the functions carried along by the flow, f_t = f_0 o phi_{-t}, \
as Phi exp(-t D_V) Phi^T M f_0: (n, p) for a single function and p times, (n, p d) for d functions \
(column i d + j = function j at time i).",
    after_help = "Examples:\n  \
fm-vf sphere.npz --rotate-axis 0,0,1 -k 16 -o DV.npy --flow 1.5708 --fmap-out C_quarter.npy\n  \
fm-vf shape.npz --rot-grad f.npy -k 50 -o DV.npy\n  \
fm-vf shape.npz --field V.npy -o DV.npy --transport f.npy --times 0.5,1,2 --transport-out ft.npy\n\n\
SPEC is an fm-eigs spectrum .npz that stores its mesh (vertices, faces). V.npy is (m, 3) float, one \
vector per face; F.npy (n,) or (n, 1). Outputs are .npy (np.load); DV.npy defaults to stdout."
)]
struct Args {
    /// Spectrum (fm-eigs .npz with vertices/faces), or `-`.
    spec: String,
    /// Face field (m, 3) .npy or text.
    #[arg(long, value_name = "V.npy", group = "fieldsrc")]
    field: Option<String>,
    /// Rotation about the axis X,Y,Z through the origin: V(x) = axis x x.
    #[arg(long, value_name = "X,Y,Z", group = "fieldsrc", allow_hyphen_values = true)]
    rotate_axis: Option<String>,
    /// Gradient field grad f of a vertex function f (n,).
    #[arg(long, value_name = "F.npy", group = "fieldsrc")]
    grad: Option<String>,
    /// Rotated gradient field n x grad f of a vertex function f (n,).
    #[arg(long, value_name = "F.npy", group = "fieldsrc")]
    rot_grad: Option<String>,
    /// Basis size (default: every stored eigenpair).
    #[arg(short = 'k', long, value_name = "K")]
    k: Option<usize>,
    /// D_V (k, k) .npy; default stdout.
    #[arg(short, long, value_name = "DV.npy")]
    output: Option<String>,
    /// Time T of the flow whose functional map exp(T D_V) is written to --fmap-out.
    #[arg(long, value_name = "T", allow_hyphen_values = true, requires = "fmap_out")]
    flow: Option<f64>,
    /// The flow's functional map (k, k) .npy.
    #[arg(long, value_name = "C.npy", requires = "flow")]
    fmap_out: Option<String>,
    /// Functions (n,) or (n, d) to transport along the flow.
    #[arg(long, value_name = "F.npy", requires_all = ["times", "transport_out"])]
    transport: Option<String>,
    /// Times of the transport, comma-separated.
    #[arg(long, value_name = "T1,T2,...", value_delimiter = ',', allow_hyphen_values = true, requires = "transport")]
    times: Option<Vec<f64>>,
    /// The transported functions (n, p) or (n, p d) .npy.
    #[arg(long, value_name = "FT.npy", requires = "transport")]
    transport_out: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() {
    fmtools::main(TOOL, |a: &Args| &a.common, body)
}

/// `X,Y,Z` as three finite numbers.
fn parse_axis(s: &str) -> Result<[f64; 3]> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let bad = || FmError::usage(format!("--rotate-axis: '{s}' is not three numbers X,Y,Z"));
    if parts.len() != 3 {
        return Err(bad());
    }
    let mut a = [0.0; 3];
    for (x, p) in a.iter_mut().zip(&parts) {
        *x = p.parse::<f64>().map_err(|_| bad())?;
    }
    if a.iter().any(|x| !x.is_finite()) {
        return Err(FmError::usage(format!("--rotate-axis: '{s}' is not finite")));
    }
    if a.iter().all(|&x| x == 0.0) {
        return Err(FmError::usage("--rotate-axis: the axis has zero length"));
    }
    Ok(a)
}

/// A vertex function (n,) or (n, 1).
fn read_function(path: &str, n: usize) -> Result<Vec<f64>> {
    let (m, _) = read_matrix_1d(path)?;
    if m.nrows() != n || m.ncols() != 1 {
        return Err(FmError::input(format!(
            "{}: function is ({}, {}) but the mesh has {n} vertices (expected ({n},) or ({n}, 1))",
            display_name(path),
            m.nrows(),
            m.ncols()
        )));
    }
    Ok(m.col(0).iter().copied().collect())
}

fn body(a: &Args) -> Result<()> {
    let source = [a.field.is_some(), a.rotate_axis.is_some(), a.grad.is_some(), a.rot_grad.is_some()];
    if !source.iter().any(|&x| x) {
        return Err(FmError::usage("give the field: --field V.npy, --rotate-axis X,Y,Z, --grad F.npy or --rot-grad F.npy"));
    }
    let axis = a.rotate_axis.as_deref().map(parse_axis).transpose()?;
    if let Some(t) = a.flow {
        if !t.is_finite() {
            return Err(FmError::usage(format!("--flow: {t} is not finite")));
        }
    }
    if let Some(ts) = &a.times {
        if ts.is_empty() || ts.iter().any(|t| !t.is_finite()) {
            return Err(FmError::usage("--times: give finite numbers T1,T2,..."));
        }
    }
    if a.k == Some(0) {
        return Err(FmError::usage("-k: must be at least 1"));
    }
    let outs: Vec<Option<&str>> = std::iter::once(a.output.as_deref())
        .chain(a.fmap_out.as_deref().map(Some))
        .chain(a.transport_out.as_deref().map(Some))
        .collect();
    check_outputs(&outs)?;

    let name = display_name(&a.spec);
    let spec = match a.k {
        Some(k) => read_spectrum_first(&a.spec, k)?,
        None => read_spectrum(&a.spec)?,
    };
    let k = a.k.unwrap_or(spec.k());
    let phi = spec.basis(k).map_err(|e| e.context(format!("{name} (-k)")))?;
    let mesh = spec
        .mesh
        .as_ref()
        .ok_or_else(|| FmError::input(format!("{name}: the spectrum stores no mesh (vertices, faces): compute it with fm-eigs from a mesh")))?;
    let geo = Geometry::new(mesh);
    let (n, m) = (mesh.n_vertices(), mesh.n_faces());

    let field = if let Some(p) = &a.field {
        let v = read_matrix(p)?;
        if v.nrows() != m || v.ncols() != 3 {
            return Err(FmError::input(format!(
                "{}: face field is ({}, {}) but the mesh has {m} faces (expected ({m}, 3))",
                display_name(p),
                v.nrows(),
                v.ncols()
            )));
        }
        let raw: Vec<[f64; 3]> = (0..m).map(|t| [v[(t, 0)], v[(t, 1)], v[(t, 2)]]).collect();
        vf::tangent_projection(&geo, &raw)
    } else if let Some(ax) = axis {
        vf::rotation_field(&geo, ax).map_err(|e| e.context("--rotate-axis"))?
    } else if let Some(p) = &a.grad {
        vf::gradient_field(&geo, &read_function(p, n)?)?
    } else {
        let p = a.rot_grad.as_deref().unwrap();
        vf::rotated_gradient_field(&geo, &read_function(p, n)?)?
    };

    let d = vf::reduced_operator(&geo, phi, &field).map_err(|e| e.context(name))?;
    let flow = a.flow.map(|t| vf::expm((faer::Scale(t) * &d).as_ref())).transpose().map_err(|e| e.context("--flow"))?;
    let transported = match (&a.transport, &a.times) {
        (Some(p), Some(times)) => {
            let (f, _) = read_matrix_1d(p)?;
            if f.nrows() != n {
                return Err(FmError::input(format!(
                    "{}: functions have {} rows but the mesh has {n} vertices",
                    display_name(p),
                    f.nrows()
                )));
            }
            let dd = f.ncols();
            let mf = Mat::from_fn(n, dd, |i, j| spec.mass[i] * f[(i, j)]);
            let a0 = fmcore::numerics::tall::gemm_tn(phi, mf.as_ref());
            let mut out = Mat::<f64>::zeros(n, times.len() * dd);
            for (ti, &t) in times.iter().enumerate() {
                let at = vf::expm_multiply(d.as_ref(), -t, a0.as_ref()).map_err(|e| e.context("--transport"))?;
                let ft = phi * &at;
                out.as_mut().submatrix_mut(0, ti * dd, n, dd).copy_from(&ft);
            }
            Some(out)
        }
        _ => None,
    };
    Outputs::with(|o| {
        o.add_matrix(a.output.as_deref(), d.as_ref())?;
        if let (Some(p), Some(c)) = (&a.fmap_out, &flow) {
            o.add_matrix(Some(p), c.as_ref())?;
        }
        if let (Some(p), Some(f)) = (&a.transport_out, &transported) {
            o.add_matrix(Some(p), f.as_ref())?;
        }
        Ok(())
    })
}
