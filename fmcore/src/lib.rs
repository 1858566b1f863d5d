//! fmcore: functional maps between triangle meshes (Ovsjanikov et al. 2012; the SIGGRAPH 2017
//! course "Computing and Processing Correspondences with Functional Maps").
//!
//! Pure functions on plain arrays; the only I/O is the explicit readers and writers
//! ([`mesh_io`], [`array_io`], [`spectrum`]). Conventions follow pyFM: a functional map
//! `C12` is (k2 x k1) and maps coefficients of functions on shape 1 to shape 2; a point map
//! `p2p_21` gives, for each vertex of shape 2, a vertex of shape 1.

pub mod array_io;
pub mod descriptors;
pub mod assignment;
pub mod cholesky;
pub mod eigs;
pub mod error;
pub mod eval;
pub mod fmap_solve;
pub mod formats;
pub mod geodesic;
pub mod knn;
pub mod knn_clustered;
pub mod laplacian;
pub mod lbfgs;
pub mod mesh;
pub mod mesh_check;
pub mod mesh_io;
pub mod orientation;
pub mod p2p;
pub mod pmf;
pub mod refine;
pub mod reuse;
pub mod primitives;
pub mod tall;
pub mod transfer;

pub use error::{Context, FmError, Result};
pub use mesh::Mesh;
