//! Point clouds and "a mesh or a point cloud" ([`read_shape`]). A point cloud is a [`Mesh`]
//! with no faces: its `vertices` are the points, in file order.
//!
//! Point cloud files:
//! - `.xyz`, `.txt`, `.pts`, `.csv`: one point per line, `x y z` separated by blanks or commas,
//!   extra columns (normals, colours) ignored; `#` starts a comment; blank lines are skipped;
//! - `.npy`: an (n, 3) array of any numeric dtype, either memory order;
//! - `.ply` with a vertex element and no face element (or zero faces).

use crate::error::{FmError, Result};
use crate::io::mesh::{format_from_name, read_mesh, read_ply_any, sniff_format, MeshFormat};
use crate::shape::mesh::Mesh;

/// Text point cloud: `x y z [more columns]` per line.
pub fn read_xyz(bytes: &[u8]) -> Result<Vec<[f64; 3]>> {
    let bytes = bytes.strip_prefix(b"\xef\xbb\xbf").unwrap_or(bytes);
    let text = std::str::from_utf8(bytes).map_err(|e| {
        FmError::input(format!("not a text point cloud (invalid UTF-8 at byte {})", e.valid_up_to()))
    })?;
    let mut pts = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let line = match line.find('#') {
            Some(i) => &line[..i],
            None => line,
        };
        let toks: Vec<&str> = line.split(|c: char| c.is_whitespace() || c == ',').filter(|t| !t.is_empty()).collect();
        if toks.is_empty() {
            continue;
        }
        if toks.len() < 3 {
            return Err(FmError::input(format!("line {}: point {}: {} number(s), expected x y z", ln + 1, pts.len(), toks.len())));
        }
        let mut p = [0.0; 3];
        for d in 0..3 {
            let tok = toks[d];
            let v: f64 = tok
                .parse()
                .map_err(|_| FmError::input(format!("line {}: point {}: '{tok}' is not a number", ln + 1, pts.len())))?;
            if !v.is_finite() {
                return Err(FmError::input(format!("line {}: point {} has a non-finite coordinate ({tok})", ln + 1, pts.len())));
            }
            p[d] = v;
        }
        pts.push(p);
    }
    if pts.is_empty() {
        return Err(FmError::input("empty point cloud (0 points)"));
    }
    Ok(pts)
}

/// An (n, 3) `.npy` array of points.
pub fn read_points_npy(bytes: &[u8]) -> Result<Vec<[f64; 3]>> {
    let m = crate::io::npy::read_npy_mat(bytes, "points")?;
    if m.ncols() != 3 {
        return Err(FmError::input(format!("a point cloud .npy must be (n, 3), this one is ({}, {})", m.nrows(), m.ncols())));
    }
    if m.nrows() == 0 {
        return Err(FmError::input("empty point cloud (0 points)"));
    }
    let pts: Vec<[f64; 3]> = (0..m.nrows()).map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]]).collect();
    if let Some(i) = pts.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
        return Err(FmError::input(format!("point {i} has a non-finite coordinate {:?}", pts[i])));
    }
    Ok(pts)
}

fn is_cloud_text_ext(name: &str) -> bool {
    let ext = std::path::Path::new(name).extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase());
    matches!(ext.as_deref(), Some("xyz" | "txt" | "pts" | "csv"))
}

fn is_npy_ext(name: &str) -> bool {
    let ext = std::path::Path::new(name).extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase());
    ext.as_deref() == Some("npy")
}

/// A mesh (OFF, OBJ, PLY with faces, as [`read_mesh`]) or a point cloud (`.xyz`/`.txt`/`.pts`/
/// `.csv`, `.npy` (n, 3), PLY without faces): a point cloud is a [`Mesh`] with no faces. The
/// format comes from the extension; for `-` or an unknown extension it is sniffed (NumPy magic,
/// then the mesh formats, then text whose first data line holds numbers).
pub fn read_shape(bytes: &[u8], name: &str) -> Result<Mesh> {
    let cloud = |pts: Vec<[f64; 3]>| Ok(Mesh::new(pts, Vec::new()));
    if crate::io::npy::is_npy(bytes) {
        return cloud(read_points_npy(bytes)?);
    }
    if is_npy_ext(name) {
        return Err(FmError::input("not a .npy file (no NumPy magic)"));
    }
    let sniffed = sniff_format(bytes);
    if sniffed == Some(MeshFormat::Ply) || (sniffed.is_none() && format_from_name(name) == Some(MeshFormat::Ply)) {
        let m = read_ply_any(bytes)?;
        if m.faces.is_empty() {
            if let Some(i) = m.vertices.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
                return Err(FmError::input(format!("point {i} has a non-finite coordinate {:?}", m.vertices[i])));
            }
            return cloud(m.vertices);
        }
        m.validate()?;
        return Ok(m);
    }
    if is_cloud_text_ext(name) && sniffed != Some(MeshFormat::Off) {
        return cloud(read_xyz(bytes)?);
    }
    if format_from_name(name).is_some() || sniffed.is_some() {
        return read_mesh(bytes, name);
    }
    // Unknown: text starting with a number is a point cloud.
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(4096)]);
    let first = head.lines().map(|l| l.split('#').next().unwrap_or("")).find(|l| !l.trim().is_empty());
    if let Some(l) = first {
        if l.split(|c: char| c.is_whitespace() || c == ',').find(|t| !t.is_empty()).is_some_and(|t| t.parse::<f64>().is_ok()) {
            return cloud(read_xyz(bytes)?);
        }
    }
    read_mesh(bytes, name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xyz_text_with_comments_commas_and_extra_columns() {
        let t = b"# a cloud\n0 0 0\n1.5, 2, 3 0 0 1\n\n-1 -2 -3e0 # note\n";
        let m = read_shape(t, "a.xyz").unwrap();
        assert!(m.faces.is_empty());
        assert_eq!(m.vertices, vec![[0., 0., 0.], [1.5, 2., 3.], [-1., -2., -3.]]);
        assert_eq!(read_shape(t, "-").unwrap(), m);
        let e = read_xyz(b"0 0 0\n1 2\n").unwrap_err().to_string();
        assert!(e.contains("line 2: point 1: 2 number(s)"), "{e}");
        let e = read_xyz(b"0 0 nan\n").unwrap_err().to_string();
        assert!(e.contains("line 1: point 0 has a non-finite"), "{e}");
        let e = read_xyz(b"0 0 x\n").unwrap_err().to_string();
        assert!(e.contains("'x' is not a number"), "{e}");
        assert!(read_xyz(b"# nothing\n").unwrap_err().to_string().contains("empty point cloud"));
    }

    #[test]
    fn npy_and_faceless_ply() {
        let npy = crate::io::npy::npy_f64(&[2, 3], &[0., 1., 2., 3., 4., 5.]);
        let m = read_shape(&npy, "p.npy").unwrap();
        assert_eq!(m.vertices, vec![[0., 1., 2.], [3., 4., 5.]]);
        let bad = crate::io::npy::npy_f64(&[3, 2], &[0.; 6]);
        assert!(read_shape(&bad, "p.npy").unwrap_err().to_string().contains("must be (n, 3)"));
        let ply = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 2 3\n";
        let m = read_shape(ply, "c.ply").unwrap();
        assert!(m.faces.is_empty());
        assert_eq!(m.vertices.len(), 2);
        // A PLY without faces is still refused where a mesh is required.
        assert!(crate::io::mesh::read_mesh(ply, "c.ply").is_err());
        // A mesh stays a mesh.
        let off = b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        assert_eq!(read_shape(off, "t.off").unwrap().faces.len(), 1);
        assert_eq!(read_shape(off, "-").unwrap().faces.len(), 1);
    }
}
