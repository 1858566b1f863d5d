//! Discrete correspondence: exact linear assignment on sparse costs ([`assignment`]) and the
//! Product Manifold Filter ([`pmf`]; Vestner et al. 2017, course section 7.3) that turns a
//! noisy point map into a bijection. The regularized map recovery of section 7.4 (CPD) goes here.

pub mod assignment;
pub mod pmf;
