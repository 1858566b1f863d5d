//! Mesh readers and writers: OFF (also COFF/NOFF/CNOFF/STOFF), OBJ, PLY (ASCII and binary,
//! both endiannesses). All readers are hand-written and keep the **vertex order of the file**
//! (ground-truth correspondences are vertex indices), keep unreferenced vertices, and
//! fan-triangulate polygons: (v0, v1, ..., v_{k-1}) -> (v0, v_i, v_{i+1}), i = 1..k-2.
//!
//! Why OBJ is not read with tobj: tobj renumbers the vertices of every model in order of first
//! use by a face and drops vertices no face uses, so its vertex order differs from the file's
//! (and from pyFM's `read_obj` / trimesh's `process=False`). tobj is still used in the tests to
//! cross-check the triangles we read.
//!
//! Every error is an [`FmError::input`] whose message names the problem (with a line number for
//! text formats); the caller prefixes the file name.

use crate::error::{FmError, Result};
use crate::shape::mesh::Mesh;

/// The three formats we read and write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    Off,
    Obj,
    Ply,
}

const UNKNOWN_FORMAT: &str = "unknown mesh format (expected .off, .obj or .ply)";

/// The format an extension stands for (case-insensitive), if any.
pub fn format_from_name(name: &str) -> Option<MeshFormat> {
    let ext = std::path::Path::new(name).extension()?.to_str()?.to_ascii_lowercase();
    match ext.as_str() {
        "off" => Some(MeshFormat::Off),
        "obj" => Some(MeshFormat::Obj),
        "ply" => Some(MeshFormat::Ply),
        _ => None,
    }
}

/// Recognise a mesh from its first bytes: the `ply` magic line, an OFF header keyword, or text
/// with at least one OBJ `v` line.
pub fn sniff_format(bytes: &[u8]) -> Option<MeshFormat> {
    if bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n") {
        return Some(MeshFormat::Ply);
    }
    // First non-blank, non-comment line (looked for in the first 64 KiB only).
    let bytes = bytes.strip_prefix(b"\xef\xbb\xbf").unwrap_or(bytes); // UTF-8 byte-order mark
    let head = &bytes[..bytes.len().min(1 << 16)];
    let head = String::from_utf8_lossy(head);
    let first = head.lines().map(strip_comment).find(|l| !l.trim().is_empty());
    if let Some(l) = first {
        if let Some(tok) = l.split_whitespace().next() {
            if off_keyword(tok).is_some() {
                return Some(MeshFormat::Off);
            }
        }
    }
    let text = std::str::from_utf8(bytes).ok()?;
    let is_obj = text.lines().any(|l| {
        let l = l.trim_start();
        l.starts_with("v ") || l.starts_with("v\t")
    });
    if is_obj {
        Some(MeshFormat::Obj)
    } else {
        None
    }
}

/// Read a mesh from bytes; the format comes from the extension of `name`, or is sniffed from
/// the content when `name` is `-` or has no known extension. Content that starts with the PLY
/// magic line or an OFF header is read as such whatever the extension says. The result is validated
/// (non-empty, indices in range, finite coordinates).
pub fn read_mesh(bytes: &[u8], name: &str) -> Result<Mesh> {
    let fmt = match format_from_name(name) {
        // A PLY magic line or an OFF header wins over a wrong extension.
        Some(f) => match sniff_format(bytes) {
            Some(s @ (MeshFormat::Ply | MeshFormat::Off)) => s,
            _ => f,
        },
        None => match sniff_format(bytes) {
            Some(f) => f,
            None => {
                if bytes.starts_with(b"PK\x03\x04") || bytes.starts_with(b"\x93NUMPY") {
                    return Err(FmError::input(format!("{UNKNOWN_FORMAT}; this looks like a NumPy .npz/.npy file")));
                }
                if bytes.is_empty() {
                    return Err(FmError::input(format!("{UNKNOWN_FORMAT}; the input is empty")));
                }
                return Err(FmError::input(UNKNOWN_FORMAT));
            }
        },
    };
    let mesh = match fmt {
        MeshFormat::Off => read_off(bytes)?,
        MeshFormat::Obj => read_obj(bytes)?,
        MeshFormat::Ply => read_ply(bytes)?,
    };
    mesh.validate()?;
    Ok(mesh)
}

// ---------------------------------------------------------------------------------------------
// Shared helpers

fn strip_comment(line: &str) -> &str {
    match line.find('#') {
        Some(i) => &line[..i],
        None => line,
    }
}

fn as_text<'a>(bytes: &'a [u8], what: &str) -> Result<&'a str> {
    let bytes = bytes.strip_prefix(b"\xef\xbb\xbf").unwrap_or(bytes); // UTF-8 byte-order mark
    std::str::from_utf8(bytes).map_err(|e| {
        let at = e.valid_up_to();
        let line = bytes[..at].iter().filter(|&&b| b == b'\n').count() + 1;
        FmError::input(format!("line {line}: not a text {what} file (invalid UTF-8 at byte {at})"))
    })
}

fn parse_coord(tok: &str, line: usize, vertex: usize) -> Result<f64> {
    let v: f64 = tok
        .parse()
        .map_err(|_| FmError::input(format!("line {line}: vertex {vertex}: '{tok}' is not a number")))?;
    if !v.is_finite() {
        return Err(FmError::input(format!("line {line}: vertex {vertex} has a non-finite coordinate ({tok})")));
    }
    Ok(v)
}

/// Fan-triangulate a polygon given by its vertex indices.
fn push_fan(poly: &[usize], faces: &mut Vec<[usize; 3]>) {
    for i in 1..poly.len() - 1 {
        faces.push([poly[0], poly[i], poly[i + 1]]);
    }
}

fn empty_check(nv: usize, nf: usize) -> Result<()> {
    if nv == 0 || nf == 0 {
        return Err(FmError::input(format!("empty mesh ({nv} vertices, {nf} faces)")));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// OFF (Geomview): header keyword [ST][C][N]OFF, optionally followed by the counts on the same
// line; then `nv nf [ne]`; nv vertex lines `x y z [extra columns ignored]`; nf face lines
// `k i0 .. i(k-1) [colour ignored]`. `#` starts a comment anywhere.

/// `Some(())` if `tok` is an OFF header keyword we read.
fn off_keyword(tok: &str) -> Option<()> {
    let rest = tok.strip_suffix("OFF")?;
    let rest = rest.strip_prefix("ST").unwrap_or(rest);
    let rest = rest.strip_prefix('C').unwrap_or(rest);
    let rest = rest.strip_prefix('N').unwrap_or(rest);
    let rest = rest.strip_prefix('4').unwrap_or(rest);
    let rest = rest.strip_prefix('n').unwrap_or(rest);
    if rest.is_empty() {
        Some(())
    } else {
        None
    }
}

/// Parse an OFF file.
pub fn read_off(bytes: &[u8]) -> Result<Mesh> {
    let text = as_text(bytes, "OFF")?;
    // Non-empty, comment-stripped lines with their 1-based line numbers.
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, strip_comment(l).trim()))
        .filter(|(_, l)| !l.is_empty());

    let (hl, header) = lines.next().ok_or_else(|| FmError::input("empty file (no OFF header)"))?;
    let mut htoks = header.split_whitespace();
    let kw = htoks.next().unwrap_or("");
    if off_keyword(kw).is_none() {
        let shown: String = kw.chars().take(20).collect();
        return Err(FmError::input(format!("line {hl}: not an OFF file (header is '{shown}', expected OFF, COFF or NOFF)")));
    }
    if kw.contains('4') || kw.contains('n') {
        return Err(FmError::input(format!("line {hl}: {kw} (4-D or n-D OFF) is not supported")));
    }
    let rest: Vec<&str> = htoks.collect();
    if rest.first().is_some_and(|t| t.eq_ignore_ascii_case("BINARY")) {
        return Err(FmError::input(format!("line {hl}: binary OFF is not supported")));
    }
    let (cl, counts): (usize, Vec<&str>) = if rest.is_empty() {
        let (l, c) = lines.next().ok_or_else(|| FmError::input("file ends after the header (no vertex/face counts)"))?;
        (l, c.split_whitespace().collect())
    } else {
        (hl, rest)
    };
    if counts.len() < 2 {
        return Err(FmError::input(format!("line {cl}: expected 'vertices faces [edges]' counts, got '{}'", counts.join(" "))));
    }
    let count = |t: &str, what: &str| -> Result<usize> {
        t.parse::<usize>().map_err(|_| FmError::input(format!("line {cl}: {what} count '{t}' is not a non-negative integer")))
    };
    let nv = count(counts[0], "vertex")?;
    let nf = count(counts[1], "face")?;
    empty_check(nv, nf)?;

    // Guard the allocation against absurd counts in a small file.
    let mut vertices = Vec::with_capacity(nv.min(bytes.len() / 6 + 1));
    for i in 0..nv {
        let (ln, l) = lines
            .next()
            .ok_or_else(|| FmError::input(format!("truncated: expected {nv} vertices, file ends after {i}")))?;
        let mut t = l.split_whitespace();
        let mut p = [0.0; 3];
        for c in p.iter_mut() {
            let tok = t.next().ok_or_else(|| FmError::input(format!("line {ln}: vertex {i} has fewer than 3 coordinates")))?;
            *c = parse_coord(tok, ln, i)?;
        }
        vertices.push(p);
    }

    let mut faces = Vec::with_capacity(nf.min(bytes.len() / 6 + 1));
    let mut poly = Vec::new();
    for fi in 0..nf {
        let (ln, l) =
            lines.next().ok_or_else(|| FmError::input(format!("truncated: expected {nf} faces, file ends after {fi}")))?;
        let mut t = l.split_whitespace();
        let k_tok = t.next().unwrap_or("");
        let k: usize = k_tok
            .parse()
            .map_err(|_| FmError::input(format!("line {ln}: face {fi}: vertex count '{k_tok}' is not a non-negative integer")))?;
        if k < 3 {
            return Err(FmError::input(format!("line {ln}: face {fi} has {k} vertices (at least 3 needed)")));
        }
        poly.clear();
        for j in 0..k {
            let tok = t
                .next()
                .ok_or_else(|| FmError::input(format!("line {ln}: face {fi} declares {k} vertices but lists {j}")))?;
            let v: usize = tok
                .parse()
                .map_err(|_| FmError::input(format!("line {ln}: face {fi}: vertex index '{tok}' is not a non-negative integer")))?;
            if v >= nv {
                return Err(FmError::input(format!(
                    "line {ln}: face {fi} has vertex index {v} out of range (mesh has {nv} vertices)"
                )));
            }
            poly.push(v);
        }
        push_fan(&poly, &mut faces);
    }
    Ok(Mesh { vertices, faces })
}

// ---------------------------------------------------------------------------------------------
// OBJ (Wavefront): `v x y z [w | r g b]` positions, `f a b c ...` faces whose corners are
// `v`, `v/vt`, `v//vn` or `v/vt/vn`, 1-based, negative = relative to the last vertex so far.
// Other standard statements (vt, vn, g, o, s, usemtl, mtllib, l, p, ...) are ignored; an unknown
// statement is an error (so that garbage is not read as an empty mesh). `\` continues a line.

const OBJ_IGNORED: &[&str] = &[
    "vt", "vn", "vp", "g", "o", "s", "usemtl", "mtllib", "l", "p", "cstype", "deg", "bmat", "step", "curv", "curv2",
    "surf", "parm", "trim", "hole", "scrv", "sp", "end", "con", "mg", "bevel", "c_interp", "d_interp", "lod",
    "shadow_obj", "trace_obj", "ctech", "stech", "maplib", "usemap", "call", "csh",
];

/// Parse an OBJ file (positions and faces only).
pub fn read_obj(bytes: &[u8]) -> Result<Mesh> {
    let text = as_text(bytes, "OBJ")?;
    let mut vertices: Vec<[f64; 3]> = Vec::new();
    let mut faces: Vec<[usize; 3]> = Vec::new();
    // For the range check after all vertices are known (forward references are tolerated).
    let mut face_lines: Vec<(usize, usize)> = Vec::new(); // (first triangle index, line)
    let mut poly: Vec<usize> = Vec::new();
    let mut n_faces_read = 0usize;
    // Logical lines: `\` at the end of a line joins it with the next one.
    let mut logical: Vec<(usize, std::borrow::Cow<'_, str>)> = Vec::new();
    let mut pending: Option<(usize, String)> = None;
    for (i, raw) in text.lines().enumerate() {
        let l = strip_comment(raw).trim_end();
        if let Some(cont) = l.strip_suffix('\\') {
            let p = pending.get_or_insert_with(|| (i + 1, String::new()));
            p.1.push_str(cont);
            p.1.push(' ');
        } else if let Some((start, mut s)) = pending.take() {
            s.push_str(l);
            logical.push((start, s.into()));
        } else {
            logical.push((i + 1, l.into()));
        }
    }
    if let Some((start, s)) = pending.take() {
        logical.push((start, s.into()));
    }
    for (ln, l) in &logical {
        let ln = *ln;
        let mut t = l.split_whitespace();
        let Some(kw) = t.next() else { continue };
        match kw {
            "v" => {
                let vi = vertices.len();
                let mut p = [0.0; 3];
                for c in p.iter_mut() {
                    let tok =
                        t.next().ok_or_else(|| FmError::input(format!("line {ln}: vertex {vi} has fewer than 3 coordinates")))?;
                    *c = parse_coord(tok, ln, vi)?;
                }
                vertices.push(p);
            }
            "f" | "fo" => {
                poly.clear();
                let nv = vertices.len() as i64;
                for corner in t {
                    let vtok = corner.split('/').next().unwrap_or("");
                    let v: i64 = vtok.parse().map_err(|_| {
                        FmError::input(format!("line {ln}: face {n_faces_read}: vertex index '{corner}' is not an integer"))
                    })?;
                    // 1-based; negative counts back from the last vertex defined so far.
                    let idx = if v > 0 {
                        v - 1
                    } else if v < 0 {
                        nv + v
                    } else {
                        return Err(FmError::input(format!("line {ln}: face {n_faces_read}: vertex index 0 (OBJ indices start at 1)")));
                    };
                    if idx < 0 {
                        return Err(FmError::input(format!(
                            "line {ln}: face {n_faces_read}: relative vertex index {v} points before the first vertex"
                        )));
                    }
                    poly.push(idx as usize);
                }
                if poly.len() < 3 {
                    return Err(FmError::input(format!(
                        "line {ln}: face {n_faces_read} has {} vertices (at least 3 needed)",
                        poly.len()
                    )));
                }
                face_lines.push((faces.len(), ln));
                push_fan(&poly, &mut faces);
                n_faces_read += 1;
            }
            _ if OBJ_IGNORED.contains(&kw) => {}
            _ => {
                let shown: String = kw.chars().take(20).collect();
                return Err(FmError::input(format!("line {ln}: unknown OBJ statement '{shown}'")));
            }
        }
    }
    let nv = vertices.len();
    empty_check(nv, faces.len())?;
    for (k, &(start, ln)) in face_lines.iter().enumerate() {
        let end = face_lines.get(k + 1).map_or(faces.len(), |x| x.0);
        for f in &faces[start..end] {
            if let Some(&v) = f.iter().find(|&&v| v >= nv) {
                return Err(FmError::input(format!(
                    "line {ln}: face {k} has vertex index {} out of range (mesh has {nv} vertices)",
                    v + 1
                )));
            }
        }
    }
    Ok(Mesh { vertices, faces })
}

// ---------------------------------------------------------------------------------------------
// PLY (Turk 1994): ASCII, binary_little_endian, binary_big_endian. Element `vertex` needs
// scalar properties x, y, z (any numeric type); element `face` a list property `vertex_indices`
// (or `vertex_index`) of any count/index types. Other properties and elements are skipped.

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    fn is_int(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Debug, Clone)]
enum Prop {
    Scalar { name: String, ty: Scalar },
    List { name: String, count: Scalar, item: Scalar },
}

impl Prop {
    fn name(&self) -> &str {
        match self {
            Prop::Scalar { name, .. } | Prop::List { name, .. } => name,
        }
    }
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PlyFormat {
    Ascii,
    Le,
    Be,
}

/// Where a value could not be read: end of data, or a malformed token (ASCII).
enum ReadErr {
    Eof,
    Bad(String),
}

/// A stream of PLY values, ASCII tokens or binary scalars.
trait PlySource {
    fn value(&mut self, ty: Scalar) -> std::result::Result<f64, ReadErr>;
    fn skip(&mut self, ty: Scalar) -> std::result::Result<(), ReadErr> {
        self.value(ty).map(|_| ())
    }
}

struct Binary<'a> {
    data: &'a [u8],
    pos: usize,
    big: bool,
}

impl Binary<'_> {
    #[inline]
    fn take<const N: usize>(&mut self) -> std::result::Result<[u8; N], ReadErr> {
        let end = self.pos + N;
        if end > self.data.len() {
            return Err(ReadErr::Eof);
        }
        let mut b: [u8; N] = self.data[self.pos..end].try_into().unwrap();
        self.pos = end;
        // Values are decoded as little endian below; reverse big-endian ones first.
        if self.big {
            b.reverse();
        }
        Ok(b)
    }
}

impl PlySource for Binary<'_> {
    #[inline]
    fn value(&mut self, ty: Scalar) -> std::result::Result<f64, ReadErr> {
        Ok(match ty {
            Scalar::I8 => i8::from_le_bytes(self.take::<1>()?) as f64,
            Scalar::U8 => u8::from_le_bytes(self.take::<1>()?) as f64,
            Scalar::I16 => i16::from_le_bytes(self.take::<2>()?) as f64,
            Scalar::U16 => u16::from_le_bytes(self.take::<2>()?) as f64,
            Scalar::I32 => i32::from_le_bytes(self.take::<4>()?) as f64,
            Scalar::U32 => u32::from_le_bytes(self.take::<4>()?) as f64,
            Scalar::F32 => f32::from_le_bytes(self.take::<4>()?) as f64,
            Scalar::F64 => f64::from_le_bytes(self.take::<8>()?),
        })
    }
    fn skip(&mut self, ty: Scalar) -> std::result::Result<(), ReadErr> {
        let end = self.pos + ty.size();
        if end > self.data.len() {
            return Err(ReadErr::Eof);
        }
        self.pos = end;
        Ok(())
    }
}

struct Ascii<'a> {
    lines: std::iter::Enumerate<std::str::Lines<'a>>,
    cur: std::str::SplitAsciiWhitespace<'a>,
    line: usize,
}

impl<'a> PlySource for Ascii<'a> {
    fn value(&mut self, ty: Scalar) -> std::result::Result<f64, ReadErr> {
        loop {
            if let Some(tok) = self.cur.next() {
                let v: f64 = tok.parse().map_err(|_| ReadErr::Bad(format!("line {}: '{tok}' is not a number", self.line)))?;
                if ty.is_int() && v.fract() != 0.0 {
                    return Err(ReadErr::Bad(format!("line {}: '{tok}' is not an integer", self.line)));
                }
                return Ok(v);
            }
            let (i, l) = self.lines.next().ok_or(ReadErr::Eof)?;
            self.line = i + 1;
            self.cur = l.split_ascii_whitespace();
        }
    }
}

fn plural(name: &str) -> String {
    match name {
        "vertex" => "vertices".into(),
        "face" => "faces".into(),
        _ => format!("'{name}' elements"),
    }
}

/// Parse a PLY file (a triangle mesh: at least one face).
pub fn read_ply(bytes: &[u8]) -> Result<Mesh> {
    let mesh = read_ply_any(bytes)?;
    empty_check(mesh.n_vertices(), mesh.n_faces())?;
    Ok(mesh)
}

/// Parse a PLY file that may have no face element or no faces (a point cloud).
pub fn read_ply_any(bytes: &[u8]) -> Result<Mesh> {
    if !(bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n")) {
        return Err(FmError::input("not a PLY file (does not start with the line 'ply')"));
    }
    // Header: ASCII lines up to and including `end_header`.
    let mut pos = 0;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut line_no = 0;
    let mut ended = false;
    while pos < bytes.len() {
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map_or(bytes.len(), |e| pos + e);
        let raw = &bytes[pos..end];
        pos = (end + 1).min(bytes.len());
        line_no += 1;
        let l = String::from_utf8_lossy(raw);
        let l = l.trim();
        let t: Vec<&str> = l.split_whitespace().collect();
        let bad = |m: &str| FmError::input(format!("line {line_no}: {m} in PLY header ('{}')", l.chars().take(60).collect::<String>()));
        match t.first().copied() {
            None | Some("comment") | Some("obj_info") => {}
            Some("ply") if line_no == 1 => {}
            Some("format") => {
                format = Some(match t.get(1).copied() {
                    Some("ascii") => PlyFormat::Ascii,
                    Some("binary_little_endian") => PlyFormat::Le,
                    Some("binary_big_endian") => PlyFormat::Be,
                    _ => return Err(bad("unknown format")),
                });
            }
            Some("element") => {
                if t.len() != 3 {
                    return Err(bad("malformed element line"));
                }
                let count = t[2].parse::<usize>().map_err(|_| bad("element count is not a non-negative integer"))?;
                elements.push(Element { name: t[1].to_string(), count, props: Vec::new() });
            }
            Some("property") => {
                let el = elements.last_mut().ok_or_else(|| bad("property before any element"))?;
                let p = if t.get(1) == Some(&"list") {
                    if t.len() != 5 {
                        return Err(bad("malformed list property"));
                    }
                    let count = Scalar::parse(t[2]).ok_or_else(|| bad("unknown type"))?;
                    let item = Scalar::parse(t[3]).ok_or_else(|| bad("unknown type"))?;
                    if !count.is_int() {
                        return Err(bad("list count type must be an integer type"));
                    }
                    Prop::List { name: t[4].to_string(), count, item }
                } else {
                    if t.len() != 3 {
                        return Err(bad("malformed property"));
                    }
                    let ty = Scalar::parse(t[1]).ok_or_else(|| bad("unknown type"))?;
                    Prop::Scalar { name: t[2].to_string(), ty }
                };
                el.props.push(p);
            }
            Some("end_header") => {
                ended = true;
                break;
            }
            Some(_) => return Err(bad("unknown keyword")),
        }
    }
    if !ended {
        return Err(FmError::input("truncated PLY header (no end_header line)"));
    }
    let format = format.ok_or_else(|| FmError::input("PLY header has no format line"))?;
    let data = &bytes[pos..];
    match format {
        PlyFormat::Ascii => {
            let text = as_text(data, "ASCII PLY")?;
            let mut src = Ascii { lines: text.lines().enumerate(), cur: "".split_ascii_whitespace(), line: 0 };
            read_ply_body(&elements, &mut src, Some(line_no), data.len())
        }
        PlyFormat::Le | PlyFormat::Be => {
            let mut src = Binary { data, pos: 0, big: format == PlyFormat::Be };
            read_ply_body(&elements, &mut src, None, data.len())
        }
    }
}

fn read_ply_body(elements: &[Element], src: &mut dyn PlySource, header_lines: Option<usize>, data_len: usize) -> Result<Mesh> {
    // Capacity hints never exceed what the data could hold (a header may claim absurd counts).
    let cap = |count: usize| count.min(data_len / 2 + 1);
    let fix_line = |m: String| -> String {
        // ASCII line numbers are counted from the end of the header: make them file lines.
        match header_lines {
            Some(h) => match m.strip_prefix("line ").and_then(|r| r.split_once(':')) {
                Some((n, rest)) if n.parse::<usize>().is_ok() => format!("line {}:{rest}", n.parse::<usize>().unwrap() + h),
                _ => m,
            },
            None => m,
        }
    };
    let mut vertices: Vec<[f64; 3]> = Vec::new();
    let mut faces: Vec<[usize; 3]> = Vec::new();
    let mut n_vertices_declared = None;
    let mut poly: Vec<usize> = Vec::new();
    for el in elements {
        let err = |e: ReadErr, i: usize| -> FmError {
            match e {
                ReadErr::Eof => FmError::input(format!("truncated: expected {} {}, data ends after {i}", el.count, plural(&el.name))),
                ReadErr::Bad(m) => FmError::input(fix_line(m)),
            }
        };
        match el.name.as_str() {
            "vertex" => {
                let find = |n: &str| -> Result<usize> {
                    match el.props.iter().position(|p| p.name() == n) {
                        Some(k) if matches!(el.props[k], Prop::Scalar { .. }) => Ok(k),
                        Some(_) => Err(FmError::input(format!("PLY vertex property '{n}' is a list"))),
                        None => Err(FmError::input(format!("PLY vertex element has no '{n}' property"))),
                    }
                };
                let (ix, iy, iz) = (find("x")?, find("y")?, find("z")?);
                n_vertices_declared = Some(el.count);
                vertices.reserve(cap(el.count));
                for i in 0..el.count {
                    let mut p = [0.0; 3];
                    for (k, prop) in el.props.iter().enumerate() {
                        match prop {
                            Prop::Scalar { ty, .. } => {
                                if k == ix || k == iy || k == iz {
                                    let v = src.value(*ty).map_err(|e| err(e, i))?;
                                    let c = if k == ix { 0 } else if k == iy { 1 } else { 2 };
                                    if !v.is_finite() {
                                        return Err(FmError::input(format!("vertex {i} has a non-finite coordinate ({v})")));
                                    }
                                    p[c] = v;
                                } else {
                                    src.skip(*ty).map_err(|e| err(e, i))?;
                                }
                            }
                            Prop::List { count, item, .. } => skip_list(src, *count, *item).map_err(|e| err(e, i))?,
                        }
                    }
                    vertices.push(p);
                }
            }
            "face" => {
                let k = el
                    .props
                    .iter()
                    .position(|p| matches!(p, Prop::List { name, .. } if name == "vertex_indices" || name == "vertex_index"))
                    .ok_or_else(|| FmError::input("PLY face element has no 'vertex_indices' list property"))?;
                faces.reserve(cap(el.count));
                for i in 0..el.count {
                    for (j, prop) in el.props.iter().enumerate() {
                        match prop {
                            Prop::Scalar { ty, .. } => src.skip(*ty).map_err(|e| err(e, i))?,
                            Prop::List { count, item, .. } if j == k => {
                                let n = src.value(*count).map_err(|e| err(e, i))?;
                                if n < 3.0 {
                                    return Err(FmError::input(format!("face {i} has {n} vertices (at least 3 needed)")));
                                }
                                poly.clear();
                                for _ in 0..n as usize {
                                    let v = src.value(*item).map_err(|e| err(e, i))?;
                                    if v < 0.0 || v.fract() != 0.0 {
                                        return Err(FmError::input(format!("face {i} has an invalid vertex index {v}")));
                                    }
                                    poly.push(v as usize);
                                }
                                push_fan(&poly, &mut faces);
                            }
                            Prop::List { count, item, .. } => skip_list(src, *count, *item).map_err(|e| err(e, i))?,
                        }
                    }
                }
            }
            _ => {
                for i in 0..el.count {
                    for prop in &el.props {
                        match prop {
                            Prop::Scalar { ty, .. } => src.skip(*ty).map_err(|e| err(e, i))?,
                            Prop::List { count, item, .. } => skip_list(src, *count, *item).map_err(|e| err(e, i))?,
                        }
                    }
                }
            }
        }
    }
    let nv = n_vertices_declared.ok_or_else(|| FmError::input("PLY file has no vertex element"))?;
    if nv == 0 {
        empty_check(nv, faces.len())?;
    }
    if let Some((fi, v)) = faces.iter().enumerate().find_map(|(i, f)| f.iter().find(|&&v| v >= nv).map(|&v| (i, v))) {
        return Err(FmError::input(format!("triangle {fi} has vertex index {v} out of range (mesh has {nv} vertices)")));
    }
    Ok(Mesh { vertices, faces })
}

fn skip_list(src: &mut dyn PlySource, count: Scalar, item: Scalar) -> std::result::Result<(), ReadErr> {
    let n = src.value(count)?;
    if n < 0.0 {
        return Err(ReadErr::Bad(format!("negative list length {n}")));
    }
    for _ in 0..n as usize {
        src.skip(item)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Writers. Coordinates are written with Rust's shortest round-trip formatting (text) or as
// doubles (binary PLY), so reading a written mesh gives back exactly the same numbers.

/// ASCII OFF.
pub fn write_off(mesh: &Mesh) -> Vec<u8> {
    use std::fmt::Write;
    let mut s = String::with_capacity(mesh.n_vertices() * 60 + mesh.n_faces() * 24 + 32);
    let _ = writeln!(s, "OFF\n{} {} 0", mesh.n_vertices(), mesh.n_faces());
    for p in &mesh.vertices {
        let _ = writeln!(s, "{:?} {:?} {:?}", p[0], p[1], p[2]);
    }
    for f in &mesh.faces {
        let _ = writeln!(s, "3 {} {} {}", f[0], f[1], f[2]);
    }
    s.into_bytes()
}

/// ASCII OBJ (1-based `f a b c`).
pub fn write_obj(mesh: &Mesh) -> Vec<u8> {
    use std::fmt::Write;
    let mut s = String::with_capacity(mesh.n_vertices() * 60 + mesh.n_faces() * 24 + 32);
    let _ = writeln!(s, "# {} vertices, {} faces (fmtools)", mesh.n_vertices(), mesh.n_faces());
    for p in &mesh.vertices {
        let _ = writeln!(s, "v {:?} {:?} {:?}", p[0], p[1], p[2]);
    }
    for f in &mesh.faces {
        let _ = writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    s.into_bytes()
}

/// Binary little-endian PLY: `double x y z` (+ `uchar red green blue` when `colors` is given,
/// one per vertex) and `list uchar int vertex_indices`.
///
/// Panics if `colors` does not have one entry per vertex (a programming error).
pub fn write_ply(mesh: &Mesh, colors: Option<&[[u8; 3]]>) -> Vec<u8> {
    if let Some(c) = colors {
        assert_eq!(c.len(), mesh.n_vertices(), "write_ply: one colour per vertex");
    }
    let mut h = format!("ply\nformat binary_little_endian 1.0\ncomment written by fmtools\nelement vertex {}\n", mesh.n_vertices());
    h.push_str("property double x\nproperty double y\nproperty double z\n");
    if colors.is_some() {
        h.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    h.push_str(&format!("element face {}\nproperty list uchar int vertex_indices\nend_header\n", mesh.n_faces()));
    let per_v = 24 + if colors.is_some() { 3 } else { 0 };
    let mut out = Vec::with_capacity(h.len() + mesh.n_vertices() * per_v + mesh.n_faces() * 13);
    out.extend_from_slice(h.as_bytes());
    for (i, p) in mesh.vertices.iter().enumerate() {
        for c in p {
            out.extend_from_slice(&c.to_le_bytes());
        }
        if let Some(c) = colors {
            out.extend_from_slice(&c[i]);
        }
    }
    for f in &mesh.faces {
        out.push(3);
        for &v in f {
            out.extend_from_slice(&(v as i32).to_le_bytes());
        }
    }
    out
}

/// Write in the format of the extension of `name` (OFF for unknown extensions and `-`).
pub fn write_mesh(mesh: &Mesh, name: &str) -> Vec<u8> {
    match format_from_name(name) {
        Some(MeshFormat::Obj) => write_obj(mesh),
        Some(MeshFormat::Ply) => write_ply(mesh, None),
        _ => write_off(mesh),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube_quads_off() -> &'static str {
        "# a cube with quad faces and colour columns\nOFF\n8 6 12\n\
         0 0 0 255 0 0\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n1 0 1\n1 1 1\n0 1 1\n\n\
         4 0 3 2 1 200 10 10\n4 4 5 6 7\n4 0 1 5 4\n4 1 2 6 5\n4 2 3 7 6\n4 3 0 4 7 # last\n"
    }

    fn tetra() -> Mesh {
        Mesh::new(
            vec![[0.1, -0.25, 1e-17], [1.0 / 3.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 123456.789]],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
    }

    fn err(bytes: &[u8], name: &str) -> String {
        read_mesh(bytes, name).unwrap_err().msg
    }

    /// Big-endian PLY with mixed types, an extra vertex property, an extra list, an extra element.
    fn ply_be(mesh: &Mesh) -> Vec<u8> {
        let mut h = String::from("ply\r\nformat binary_big_endian 1.0\r\ncomment test\r\n");
        h += &format!("element vertex {}\r\nproperty float nx\r\nproperty double x\r\nproperty double y\r\n", mesh.n_vertices());
        h += "property list uchar short junk\r\nproperty double z\r\n";
        h += &format!("element face {}\r\nproperty uchar flags\r\nproperty list ushort uint vertex_indices\r\n", mesh.n_faces());
        h += "element edge 1\r\nproperty int a\r\nproperty int b\r\nend_header\r\n";
        let mut out = h.into_bytes();
        for p in &mesh.vertices {
            out.extend_from_slice(&1.5f32.to_be_bytes());
            out.extend_from_slice(&p[0].to_be_bytes());
            out.extend_from_slice(&p[1].to_be_bytes());
            out.push(2);
            out.extend_from_slice(&7i16.to_be_bytes());
            out.extend_from_slice(&(-7i16).to_be_bytes());
            out.extend_from_slice(&p[2].to_be_bytes());
        }
        for f in &mesh.faces {
            out.push(9);
            out.extend_from_slice(&3u16.to_be_bytes());
            for &v in f {
                out.extend_from_slice(&(v as u32).to_be_bytes());
            }
        }
        out.extend_from_slice(&0i32.to_be_bytes());
        out.extend_from_slice(&1i32.to_be_bytes());
        out
    }

    #[test]
    fn off_quads_comments_colours() {
        let m = read_mesh(cube_quads_off().as_bytes(), "cube.OFF").unwrap();
        assert_eq!(m.n_vertices(), 8);
        assert_eq!(m.n_faces(), 12);
        assert_eq!(m.faces[0], [0, 3, 2]);
        assert_eq!(m.faces[1], [0, 2, 1]);
        assert!((m.total_area() - 6.0).abs() < 1e-14);
        // Counts on the header line, COFF/NOFF keywords, sniffed from stdin.
        for h in ["OFF 8 6 0\n", "COFF\n8 6 0\n", "NOFF\n8 6\n", "CNOFF\n8 6 0\n"] {
            let s = cube_quads_off().replacen("OFF\n8 6 12\n", h, 1);
            let m2 = read_mesh(s.as_bytes(), "-").unwrap();
            assert_eq!(m2, m, "{h}");
        }
        // CRLF line ends and a UTF-8 byte-order mark.
        let crlf = format!("\u{feff}{}", cube_quads_off().replace('\n', "\r\n"));
        assert_eq!(read_mesh(crlf.as_bytes(), "-").unwrap(), m);
        assert_eq!(read_mesh(crlf.as_bytes(), "a.off").unwrap(), m);
    }

    #[test]
    fn round_trips_are_exact() {
        let m = tetra();
        assert_eq!(read_mesh(&write_off(&m), "a.off").unwrap(), m);
        assert_eq!(read_mesh(&write_obj(&m), "a.obj").unwrap(), m);
        assert_eq!(read_mesh(&write_ply(&m, None), "a.ply").unwrap(), m);
        let colors = vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [1, 2, 3]];
        let ply = write_ply(&m, Some(&colors));
        assert_eq!(read_mesh(&ply, "-").unwrap(), m, "sniffed, colour properties skipped");
        assert_eq!(read_mesh(&ply_be(&m), "be.ply").unwrap(), m);
        for name in ["x.off", "x.obj", "x.ply", "-"] {
            assert_eq!(read_mesh(&write_mesh(&m, name), name).unwrap(), m);
        }
        // Sniffing from content with an unknown extension.
        assert_eq!(read_mesh(&write_obj(&m), "mesh.txt").unwrap(), m);
        assert_eq!(read_mesh(&write_off(&m), "mesh.dat").unwrap(), m);
    }

    #[test]
    fn ascii_ply_polygons() {
        let s = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
                 property uchar red\nelement face 1\nproperty list uchar int vertex_index\nend_header\n\
                 0 0 0 1\n1 0 0 2\n1 1 0 3\n0 1 0 4\n4 0 1 2 3\n";
        let m = read_mesh(s.as_bytes(), "q.ply").unwrap();
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
        let bad = s.replace("1 1 0 3", "1 x 0 3");
        assert_eq!(err(bad.as_bytes(), "q.ply"), "line 13: 'x' is not a number");
        let trunc = &s[..s.len() - 20];
        assert!(err(trunc.as_bytes(), "q.ply").contains("truncated: expected 4 vertices, data ends after 2"));
    }

    #[test]
    fn obj_corners_negative_indices_and_cross_check_with_tobj() {
        let s = "# test\nmtllib x.mtl\no a\nv 0 0 0\nv 1 0 0\nv 1 1 0 0.5 0.5 0.5\nv 0 1 0\nvt 0 0\nvn 0 0 1\n\
                 usemtl m\ns off\nf 1/1/1 2/1/1 3/1/1 4/1/1\ng b\nv 5 5 5\nv 6 5 5\nv 5 6 \\\n 5\nf -3//1 -2//1 -1//1\n";
        let m = read_mesh(s.as_bytes(), "t.obj").unwrap();
        assert_eq!(m.n_vertices(), 7);
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3], [4, 5, 6]]);
        assert_eq!(m.vertices[6], [5.0, 6.0, 5.0]);
        // tobj (renumbering per model) must give the same triangles as coordinate triples.
        let opts = tobj::LoadOptions { triangulate: true, single_index: false, ..Default::default() };
        let (models, _) = tobj::load_obj_buf(&mut std::io::Cursor::new(s.replace("\\\n", "").replace(" 0.5 0.5 0.5", "")), &opts, |_| {
            Err(tobj::LoadError::OpenFileFailed)
        })
        .unwrap();
        let mut theirs = Vec::new();
        for md in &models {
            let p = &md.mesh.positions;
            for t in md.mesh.indices.chunks(3) {
                theirs.push(t.iter().map(|&i| [p[3 * i as usize], p[3 * i as usize + 1], p[3 * i as usize + 2]]).collect::<Vec<_>>());
            }
        }
        let ours: Vec<Vec<[f64; 3]>> = m.faces.iter().map(|f| f.iter().map(|&v| m.vertices[v]).collect()).collect();
        assert_eq!(ours, theirs);
    }

    #[test]
    fn unreferenced_vertices_keep_file_order() {
        let s = "v 9 9 9\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 4 3 2\n";
        let m = read_mesh(s.as_bytes(), "u.obj").unwrap();
        assert_eq!(m.vertices[0], [9.0, 9.0, 9.0]);
        assert_eq!(m.faces, vec![[3, 2, 1]]);
    }

    #[test]
    fn bad_inputs_have_precise_messages() {
        let off = cube_quads_off();
        assert_eq!(err(off.replace("1 1 0\n", "1 abc 0\n").as_bytes(), "a.off"), "line 6: vertex 2: 'abc' is not a number");
        assert_eq!(err(off.replace("1 1 0\n", "1 nan 0\n").as_bytes(), "a.off"), "line 6: vertex 2 has a non-finite coordinate (nan)");
        assert_eq!(err(off.replace("1 1 0\n", "1 inf 0\n").as_bytes(), "a.off"), "line 6: vertex 2 has a non-finite coordinate (inf)");
        let cut = off.find("0 0 1\n").unwrap();
        assert_eq!(err(&off.as_bytes()[..cut], "a.off"), "truncated: expected 8 vertices, file ends after 4");
        assert_eq!(err(off.replace("# last", "").replace("4 3 0 4 7 \n", "").as_bytes(), "a.off"), "truncated: expected 6 faces, file ends after 5");
        assert_eq!(
            err(off.replace("4 4 5 6 7", "4 4 5 6 8").as_bytes(), "a.off"),
            "line 14: face 1 has vertex index 8 out of range (mesh has 8 vertices)"
        );
        assert_eq!(err(off.replace("4 4 5 6 7", "4 4 5 6").as_bytes(), "a.off"), "line 14: face 1 declares 4 vertices but lists 3");
        assert_eq!(err(off.replace("4 4 5 6 7", "4 4 5 -6 7").as_bytes(), "a.off"), "line 14: face 1: vertex index '-6' is not a non-negative integer");
        assert_eq!(err(b"OFF\n0 0 0\n", "a.off"), "empty mesh (0 vertices, 0 faces)");
        assert_eq!(err(b"", "a.off"), "empty file (no OFF header)");
        assert!(err(b"plyx\nformat ascii 1.0\n", "a.off").starts_with("line 1: not an OFF file (header is 'plyx'"));
        // A PLY (or OFF) with the wrong extension is read by its content.
        assert_eq!(read_mesh(&write_ply(&tetra(), None), "a.off").unwrap(), tetra());
        assert_eq!(read_mesh(&write_off(&tetra()), "a.obj").unwrap(), tetra());
        // PLY
        let m = tetra();
        let ply = write_ply(&m, None);
        assert_eq!(err(&ply[..ply.len() - 5], "a.ply"), "truncated: expected 4 faces, data ends after 3");
        let body = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        assert_eq!(err(&ply[..body + 24 + 10], "a.ply"), "truncated: expected 4 vertices, data ends after 1");
        let mut bad = ply.clone();
        let n = bad.len();
        bad[n - 4..].copy_from_slice(&9i32.to_le_bytes());
        assert_eq!(err(&bad, "a.ply"), "triangle 3 has vertex index 9 out of range (mesh has 4 vertices)");
        let mut nan = Mesh::clone(&m);
        nan.vertices[2][1] = f64::NAN;
        assert_eq!(err(&write_ply(&nan, None), "a.ply"), "vertex 2 has a non-finite coordinate (NaN)");
        assert!(err(b"ply\nformat ascii 1.0\nelement vertex 0\n", "a.ply").contains("no end_header"));
        // OBJ
        assert_eq!(err(b"hello world\n", "a.obj"), "line 1: unknown OBJ statement 'hello'");
        assert_eq!(err(b"\x00\xff\xfe garbage", "a.obj"), "line 1: not a text OBJ file (invalid UTF-8 at byte 1)");
        assert_eq!(err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "a.obj"), "line 4: face 0 has vertex index 4 out of range (mesh has 3 vertices)");
        assert_eq!(err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "a.obj"), "empty mesh (3 vertices, 0 faces)");
        assert_eq!(err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", "a.obj"), "line 4: face 0: vertex index 'x' is not an integer");
        // Format detection
        assert_eq!(err(b"hello world\n", "a.xyz"), "unknown mesh format (expected .off, .obj or .ply)");
        assert_eq!(err(b"hello world\n", "-"), "unknown mesh format (expected .off, .obj or .ply)");
        assert!(err(b"PK\x03\x04....", "-").contains("looks like a NumPy"));
    }

    /// Random truncations and byte changes of valid files: errors, never panics; whatever is
    /// accepted is a valid mesh the report and the Laplacian can handle.
    #[test]
    fn mutated_files_never_panic() {
        let m = tetra();
        let ascii_ply = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
                         element face 2\nproperty list uchar int vertex_indices\nend_header\n\
                         0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n4 0 1 2 3\n";
        let files: Vec<(&str, Vec<u8>)> = vec![
            ("a.off", cube_quads_off().as_bytes().to_vec()),
            ("a.obj", write_obj(&m)),
            ("a.ply", write_ply(&m, Some(&[[1, 2, 3]; 4]))),
            ("b.ply", ply_be(&m)),
            ("c.ply", ascii_ply.as_bytes().to_vec()),
        ];
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let alphabet = b"0123456789 -.\n#eE+naifOFFply/\xff\x00";
        for (name, bytes) in &files {
            for it in 0..1500 {
                let mut b = bytes.clone();
                match it % 3 {
                    0 => b.truncate(rnd() as usize % (b.len() + 1)),
                    1 => {
                        for _ in 0..1 + rnd() % 3 {
                            let i = rnd() as usize % b.len();
                            b[i] = alphabet[rnd() as usize % alphabet.len()];
                        }
                    }
                    _ => {
                        let i = rnd() as usize % b.len();
                        b[i] = rnd() as u8;
                    }
                }
                for nm in [*name, "-"] {
                    if let Ok(mesh) = read_mesh(&b, nm) {
                        let r = crate::shape::check::check_mesh(&mesh);
                        assert_eq!(r.vertices, mesh.n_vertices());
                        let (c, _) = crate::shape::check::clean_mesh(&mesh);
                        let _ = crate::operators::laplacian::laplacian(&c, crate::operators::laplacian::MassKind::Voronoi);
                    }
                }
            }
        }
    }

    #[test]
    fn absurd_counts_do_not_allocate() {
        assert!(err(b"OFF\n99999999999 1 0\n0 0 0\n", "a.off").starts_with("truncated: expected 99999999999 vertices"));
        let h = "ply\nformat binary_little_endian 1.0\nelement vertex 99999999999999\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
        assert!(err(h.as_bytes(), "a.ply").starts_with("truncated: expected 99999999999999 vertices, data ends after 0"));
    }

    /// Every OFF file of the shared benchmark data (when present beside the checkout): the counts
    /// of the header, valid indices; CRLF and indented files among them.
    #[test]
    fn reads_all_shared_off_files() {
        let root = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data"));
        if !root.exists() {
            eprintln!("../shared/data not present: skipped");
            return;
        }
        fn walk(d: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
            for e in std::fs::read_dir(d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    walk(&p, out);
                } else if p.extension().is_some_and(|x| x == "off") {
                    out.push(p);
                }
            }
        }
        let mut files = Vec::new();
        walk(root, &mut files);
        assert!(files.len() > 100, "{}", files.len());
        for p in &files {
            let bytes = std::fs::read(p).unwrap();
            let m = read_mesh(&bytes, p.to_str().unwrap()).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let text = String::from_utf8_lossy(&bytes[..200.min(bytes.len())]).into_owned();
            let counts: Vec<usize> = text.lines().nth(1).unwrap().split_whitespace().map(|t| t.parse().unwrap()).collect();
            assert_eq!(m.n_vertices(), counts[0], "{}", p.display());
            assert!(m.n_faces() >= counts[1], "{}", p.display());
        }
    }

    #[test]
    fn reads_bundled_faust_mesh() {
        let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/faust_r/tr_reg_000.off");
        let bytes = std::fs::read(p).unwrap();
        let m = read_mesh(&bytes, p).unwrap();
        assert_eq!((m.n_vertices(), m.n_faces()), (4999, 9994));
        assert_eq!(m.vertices[0], [0.2707430124282837, 0.934916615486145, 0.2151681333780289]);
        // All three writers give back the same mesh.
        assert_eq!(read_mesh(&write_ply(&m, None), "x.ply").unwrap(), m);
        assert_eq!(read_mesh(&write_obj(&m), "x.obj").unwrap(), m);
        assert_eq!(read_mesh(&write_off(&m), "x.off").unwrap(), m);
        assert_eq!(read_mesh(&ply_be(&m), "x.ply").unwrap(), m);
    }
}
