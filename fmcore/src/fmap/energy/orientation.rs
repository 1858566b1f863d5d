//! Orientation preservation (Ren, Poulenard, Wonka, Ovsjanikov 2018; course section 2.4):
//! commutativity with the orientation operators `O(w) = Phi^T A (g -> <n x grad w, grad g>) Phi`
//! of the recombined descriptor pairs ([`crate::operators::orientation`]); with
//! `reversing`, shape 2's operators change sign (maps between mirror-symmetric shapes). The
//! pairs are not symmetric and the normaliser is pyFM's skew one. Needs both meshes.

use super::commutativity::OperatorCommutativity;
use super::{Inputs, OperatorPairs};
use crate::error::{FmError, Result};
use crate::operators::orientation::reduced_orientation_ops;
use crate::shape::Geometry;

pub struct Orientation;

impl Orientation {
    /// The term from the recombined pairs with a relative singular value above `tol` (the
    /// orientation operators involve gradients, which amplify dropped combinations: fm-solve
    /// keeps a third of the commutativity tolerance).
    #[allow(clippy::new_ret_no_self)]
    pub fn new(inp: &Inputs<'_>, tol: f64, reversing: bool) -> Result<OperatorCommutativity> {
        let (m1, m2) = match (inp.s1.mesh, inp.s2.mesh) {
            (Some(a), Some(b)) => (a, b),
            _ => return Err(FmError::usage("the orientation term needs both meshes")),
        };
        let red = inp.reduced()?;
        let r = red.rank(tol);
        let sign2 = if reversing { -1.0 } else { 1.0 };
        let (x, y) = rayon::join(
            || reduced_orientation_ops(&Geometry::new(m1), inp.phi1, red.w1.as_ref().subcols(0, r), 1.0),
            || reduced_orientation_ops(&Geometry::new(m2), inp.phi2, red.w2.as_ref().subcols(0, r), sign2),
        );
        Ok(OperatorCommutativity::new("orient", OperatorPairs { x, y, symmetric: false }, inp.k1, inp.k2, inp.p_eff, true))
    }
}
