//! The spectral side of a shape (course sections 2.1-2.3): the [`Spectrum`] (the first k
//! eigenpairs of `W phi = lambda M phi`, M-orthonormal, with the lumped mass), the sparse
//! eigensolver [`eigs`] (shift-invert block Krylov-Schur on a sparse Cholesky), and the
//! spectral [`descriptors`] (HKS, WKS, their landmark versions, segment indicators), and the
//! [`coupled`] quasi-harmonic bases of two shapes (joint diagonalisation, course 3.1).

pub mod coupled;
pub mod descriptors;
pub mod eigs;
pub mod hierarchy;
pub mod spectrum;
pub mod subspace;

pub use spectrum::Spectrum;
