//! Reading and writing files. Meshes ([`mesh`]: OFF/COFF/NOFF, OBJ, PLY ASCII and binary),
//! NumPy arrays ([`npy`]: `.npy` of any numeric dtype and memory order, and `.npz` archives,
//! read in place when stored uncompressed), and the tool formats ([`formats`]: the Laplacian
//! `.npz` with W as SciPy CSC, and the spectrum `.npz` of [`crate::Spectrum`]). Every output is
//! readable by `np.load`. This is the only place that knows file layouts.

pub mod formats;
pub mod mesh;
pub mod npy;
