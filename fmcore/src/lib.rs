//! fmcore: functional maps between triangle meshes (Ovsjanikov et al. 2012; the SIGGRAPH 2017
//! course "Computing and Processing Correspondences with Functional Maps", cited below as
//! "course section x.y").
//!
//! The library reads top-down; no module imports one above it:
//!
//! | folder | concept | course |
//! |---|---|---|
//! | [`collection`] | collections of shapes through their maps: shape differences (area, conformal), PCA embedding; map networks (consistent latent basis, Consistent ZoomOut) | 5.1, 5.2 |
//! | [`pipeline`] | the recommended pipeline of one pair, stage by stage (fm-match) | 2, 7 |
//! | [`render`] | pictures: a software rasteriser (orthographic camera, z-buffer, Lambert shading, splats), colour maps, the correspondence figure | 2.6 |
//! | [`partial`] | partial functional maps: rank and slanted mask, C-step and v-step, partial ZoomOut | 4.1 |
//! | [`fmap`] | functional maps: [`FMap`], [`PointMap`], conversion, transfer, algebra, energy terms, the solve, permuted sparse coding (`fmap::solve::psc`), refinement | 2, 3.3, 7 |
//! | [`matching`] | discrete correspondence: linear assignment, the product manifold filter, Coherent Point Drift | 7.3, 7.4 |
//! | [`eval`] | geodesic error of a point map against ground truth | 2.5 |
//! | [`spectral`] | [`Spectrum`], the Laplace-Beltrami eigensolver, descriptors (HKS, WKS, ...), coupled quasi-harmonic bases (joint diagonalisation) | 2.1-2.3, 3.1 |
//! | [`geodesic`] | geodesic distances (heat method), edge graphs and sampling | |
//! | [`operators`] | operators on a mesh: Laplacian, orientation, multiplication, tangent vector fields and their flows | 2.1, 2.4, 3.6, 6 |
//! | [`shape`] | [`Mesh`], its cached [`Geometry`], topology, checks, test primitives | |
//! | [`io`] | meshes (OFF, OBJ, PLY), `.npy`, `.npz`, the Laplacian and spectrum files | |
//! | [`knn`] | exact nearest neighbours (brute GEMM, kd-tree, cluster-pruned) | |
//! | [`manifold`] | optimisation on matrix manifolds: Euclidean, sphere, Stiefel, orthogonal group, generalised Stiefel, products; Riemannian CG and L-BFGS; proximal operators and MADMM | 3.2 |
//! | [`numerics`] | sparse Cholesky, tall products, the preconditioned CG, scratch buffers, threads | |
//!
//! Where the next chapters go: clutter and puzzles (course 4.2, 4.3) beside [`partial`]; map
//! networks (5.2) live in [`collection::network`]; functional vector fields
//! (chapter 6) in `operators::vector_field`; manifold optimisation (3.2) is [`manifold`]; a new energy term is one file in [`fmap::energy`]; a new
//! descriptor one file in [`spectral::descriptors`].
//!
//! Conventions follow pyFM: a functional map `C12` is (k2 x k1) and maps coefficients of
//! functions on shape 1 to shape 2; a point map `p2p_21` gives, for each vertex of shape 2, a
//! vertex of shape 1. The number of threads is set once, by [`numerics::threads::init`].

pub mod collection;
pub mod error;
pub mod eval;
pub mod fmap;
pub mod geodesic;
pub mod io;
pub mod knn;
pub mod manifold;
pub mod matching;
pub mod numerics;
pub mod operators;
pub mod partial;
pub mod pipeline;
pub mod render;
pub mod shape;
pub mod spectral;

pub use error::{Context, FmError, Result};
pub use shape::mesh::Mesh;
pub use spectral::Spectrum;
pub use fmap::{FMap, PointMap};
pub use shape::Geometry;
