//! Numerical building blocks shared by the concepts above: the sparse [`cholesky`] factor, tall
//! skinny products ([`tall`]), the preconditioned conjugate gradient of the map solve ([`pcg`]),
//! L-BFGS for smooth energies ([`lbfgs`]), reusable [`scratch`] buffers, and the one place that
//! sets the number of threads
//! ([`threads`]).

pub mod cholesky;
pub mod lbfgs;
pub mod pcg;
pub mod scratch;
pub mod simd;
pub mod tall;
pub mod threads;
