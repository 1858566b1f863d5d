//! Analysing collections of shapes through their maps (course chapter 5).
//!
//! * [`shape_difference`] (course section 5.1, Rustamov et al. 2013, "Map-based exploration of
//!   intrinsic shape differences and variability"): a functional map `C12` (k2 x k1, pyFM's
//!   convention: coefficients on shape 1 -> shape 2) turns the inner products of shape 2 into
//!   operators on the functions of shape 1 (k1 x k1 in shape 1's eigenbasis):
//!
//!   - area-based: `D_A = C12^T C12` (pyFM `area_SD`); `<f, D_A g>_1 = <F f, F g>_2` with the L2
//!     products, so `D_A = s^2 I` when shape 2 is shape 1 scaled by s, and `I` for a local
//!     isometry (area-preserving map, and `C12` orthonormal);
//!   - conformal: `D_C = Lambda1^+ C12^T Lambda2 C12` (pyFM `conformal_SD`), the same with the
//!     Dirichlet (H1 semi-)products, `Lambda` the diagonal of the eigenvalues; `Lambda1^+` is
//!     numpy's pseudo-inverse (entries with |lambda| <= 1e-15 max|lambda| set to 0), so the row
//!     of the constant mode vanishes when lambda_0 is that small. When it is not (a computed
//!     lambda_0 ~ 1e-14 against max lambda ~ 10 among few eigenvalues), that row is 1/lambda_0
//!     times round-off, as in pyFM: read D_C without its row 0. `D_C = I` (but the constant
//!     mode) for a conformal map, scaling included;
//!   - from a point map (pyFM `compute_SD`): "spectral" builds `C12 = Phi2^T M2 Phi1[p2p_21]`
//!     (k2 = 3 k1 by default) and applies the two formulas; "semican" keeps shape 2 in its hat
//!     basis, `F = Phi1[p2p_21, :k1]` (n2 x k1): `D_A = F^T M2 F`, `D_C = Lambda1^+ F^T W2 F`
//!     (`M2` the lumped mass, `W2` the cotangent stiffness of shape 2).
//!
//!   A collection against a base shape (Rustamov's exploration): every shape's operators on the
//!   base's functions, embedded by PCA of the flattened operators, and their Frobenius distances.
//!
//! * [`shape_from_operators`] (course section 5.3, Corman et al. 2017): with the same
//!   connectivity and shape 2's mass and stiffness in the hat basis, its face areas and squared
//!   edge lengths by two sparse linear systems, and an embedding of that metric.
//!
//! * [`network`] (course section 5.2): networks of maps between N shapes, the consistent
//!   latent basis (Wang, Huang, Guibas 2013) and its canonical form, maps through it for every
//!   pair, characteristic shape differences, and Consistent ZoomOut (Huang et al. 2020), as
//!   pyFM 1.3.1's `FMN`.

pub mod icsm;
pub mod learning;
pub mod lowrank;
pub mod network;
pub mod shape_difference;
pub mod shape_from_operators;

pub use shape_difference::{ShapeDifference, SdType};
