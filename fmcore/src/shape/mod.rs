//! Shapes: the triangle [`Mesh`] (connectivity and vertex positions), its cached [`Geometry`]
//! (face areas, normals, corner cotangents, vertex areas, per-face gradients of the hat
//! functions), topology (connected components), the checks of `fm-laplace --check`, and the
//! analytic test meshes of [`primitives`] (sphere, grid, tetrahedron ...) shared by the tests.
//!
//! Geometry is kept apart from connectivity as in geometry-central: a `Mesh` is plain data, a
//! [`Geometry`] computes derived quantities once, on request, and every operator that needs
//! them (Laplacian, orientation, geodesics, evaluation) borrows them from it.

pub mod check;
pub mod geometry;
pub mod mesh;
pub mod primitives;
pub mod shot;
pub mod topology;

pub use geometry::Geometry;
pub use mesh::Mesh;
