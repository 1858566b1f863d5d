//! Linear operators on a mesh and their reduced (spectral) forms.
//!
//! * [`laplacian`]: the cotangent stiffness `W_ij = -(cot a_ij + cot b_ij)/2` and the mass M
//!   (barycentric, Voronoi or full), so that `W phi = lambda M phi` is the discrete
//!   Laplace-Beltrami eigenproblem (course section 2.1).
//! * [`orientation`]: the orientation operator `f -> <n x grad f, grad g>` of a function g
//!   (Ren et al. 2018), reduced to the eigenbasis (course section 2.4).
//! * [`multiplication`]: `X_f = Phi^T M Diag(f) Phi`, multiplication by f in the eigenbasis
//!   (descriptor commutativity, course sections 2.4.3 and 3.6).
//!
//! * [`robust_laplacian`]: the robust (tufted intrinsic Delaunay) Laplacian of Sharp and Crane
//!   2020 for non-manifold meshes and bad triangles: the same types as [`laplacian`].
//! * [`point_cloud_laplacian`]: the same paper's Laplacian of a point cloud (local Delaunay
//!   triangulations of kNN patches, their union's tufted Laplacian / 3).
//!
//! Gradients and divergences come from the mesh's cached [`crate::shape::Geometry`].
//! * [`vector_field`]: tangent face fields, the derivation operator D_V (hat basis and reduced),
//!   its flow `exp(t D_V)` as a functional map, the pushforward and the matrix exponential
//!   (course chapter 6 and section 7.6).
//! * [`advection`]: points on the surface carried along a face field (RK4, walking across faces
//!   by unfolding; course section 7.6).

pub mod advection;
pub mod laplacian;
pub mod multiplication;
pub mod orientation;
pub mod point_cloud_laplacian;
pub mod robust_laplacian;
pub mod vector_field;
