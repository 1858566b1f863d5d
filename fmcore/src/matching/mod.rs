//! Discrete correspondence: exact linear assignment on sparse costs ([`assignment`]) and the
//! Product Manifold Filter ([`pmf`]; Vestner et al. 2017, course section 7.3) that turns a
//! noisy point map into a bijection, and the regularized map recovery of section 7.4 by Coherent
//! Point Drift ([`cpd`]).

pub mod assignment;
pub mod cpd;
pub mod pmf;
