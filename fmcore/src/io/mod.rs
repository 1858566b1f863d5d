//! Reading and writing files. Point clouds ([`cloud`]: `.xyz`/`.txt`, `.npy` (n, 3), PLY
//! without faces; a point cloud is a [`crate::Mesh`] with no faces). Meshes ([`mesh`]: OFF/COFF/NOFF, OBJ, PLY ASCII and binary),
//! NumPy arrays ([`npy`]: `.npy` of any numeric dtype and memory order, and `.npz` archives,
//! read in place when stored uncompressed), and the tool formats ([`formats`]: the Laplacian
//! `.npz` with W as SciPy CSC, and the spectrum `.npz` of [`crate::Spectrum`]). Every output is
//! readable by `np.load`. This is the only place that knows file layouts.

pub mod cloud;
pub mod formats;
pub mod mesh;
pub mod npy;
