//! Mesh readers and writers: OFF (also COFF/NOFF), OBJ (tobj), PLY (ASCII and binary).
//! (Being written: see issue 2.)

use crate::error::{FmError, Result};
use crate::mesh::Mesh;

/// Read a mesh from bytes; the format comes from the extension of `name`, or is sniffed from
/// the content when `name` is `-` or has no known extension.
pub fn read_mesh(bytes: &[u8], name: &str) -> Result<Mesh> {
    let _ = (bytes, name);
    Err(FmError::input("mesh reading not implemented yet"))
}
