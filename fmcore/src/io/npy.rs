//! `.npy` / `.npz` reading and writing on byte buffers (so stdin/stdout work: a zip needs Seek).
//!
//! Reading goes through npyz and accepts any byte order, C or Fortran order, and widens
//! f4/int dtypes to f64 (npyz itself does not convert). Writing is done here directly: an NPY
//! v1.0 header and raw little-endian data, Fortran order for faer's column-major matrices.

use crate::error::{FmError, Result};
use faer::{Mat, MatRef};
use std::io::{Cursor, Read, Write};

/// An n-dimensional array in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub struct Array<T> {
    pub shape: Vec<usize>,
    pub data: Vec<T>,
}

impl<T: Copy> Array<T> {
    pub fn new(shape: Vec<usize>, data: Vec<T>) -> Self {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        Array { shape, data }
    }
    pub fn ndim(&self) -> usize {
        self.shape.len()
    }
    /// Rows and columns of a 2-D array; a 1-D array of length n is (n, 1).
    pub fn dims2(&self, what: &str) -> Result<(usize, usize)> {
        match self.shape.as_slice() {
            [n] => Ok((*n, 1)),
            [r, c] => Ok((*r, *c)),
            s => Err(FmError::input(format!("{what}: expected a 1-D or 2-D array, got shape {s:?}"))),
        }
    }
    /// Require a 1-D array (or a 2-D array with one column).
    pub fn into_vec1(self, what: &str) -> Result<Vec<T>> {
        match self.shape.as_slice() {
            [_] => Ok(self.data),
            [_, 1] => Ok(self.data),
            s => Err(FmError::input(format!("{what}: expected a 1-D array, got shape {s:?}"))),
        }
    }
}

impl Array<f64> {
    /// The array as a column-major faer matrix (1-D arrays become one column).
    pub fn to_mat(&self, what: &str) -> Result<Mat<f64>> {
        let (r, c) = self.dims2(what)?;
        // Blocked copy from row-major data into the column-major matrix.
        let mut m = Mat::<f64>::zeros(r, c);
        const B: usize = 32;
        for jb in (0..c).step_by(B) {
            for ib in (0..r).step_by(B) {
                for j in jb..(jb + B).min(c) {
                    let col = m.col_as_slice_mut(j);
                    for i in ib..(ib + B).min(r) {
                        col[i] = self.data[i * c + j];
                    }
                }
            }
        }
        Ok(m)
    }
}

pub fn is_npy(bytes: &[u8]) -> bool {
    bytes.starts_with(b"\x93NUMPY")
}
pub fn is_npz(bytes: &[u8]) -> bool {
    bytes.starts_with(b"PK\x03\x04") || bytes.starts_with(b"PK\x05\x06")
}

fn c_order_from_fortran<T: Copy>(shape: &[usize], data: Vec<T>) -> Vec<T> {
    if shape.len() < 2 || data.is_empty() {
        return data;
    }
    if shape.len() == 2 {
        // Fortran (r, c) is C-order (c, r): a blocked transpose.
        let (r, c) = (shape[0], shape[1]);
        let mut out = data.clone();
        const B: usize = 32;
        for jb in (0..c).step_by(B) {
            for ib in (0..r).step_by(B) {
                for j in jb..(jb + B).min(c) {
                    for i in ib..(ib + B).min(r) {
                        out[i * c + j] = data[j * r + i];
                    }
                }
            }
        }
        return out;
    }
    // General n-d: Fortran index = i0 + s0*(i1 + s1*(i2 ...)).
    let n = data.len();
    let nd = shape.len();
    let mut out = Vec::with_capacity(n);
    let mut idx = vec![0usize; nd];
    for _ in 0..n {
        let mut f = 0usize;
        for d in (0..nd).rev() {
            f = f * shape[d] + idx[d];
        }
        out.push(data[f]);
        for d in (0..nd).rev() {
            idx[d] += 1;
            if idx[d] < shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    out
}

/// A plain little-endian 8-byte `.npy` of dtype `descr` (e.g. "<f8"): its shape, whether it is
/// Fortran-ordered, and exactly its data bytes (an error when they are truncated). None for any
/// other dtype or an unreadable header (the general reader then reports it).
fn le8_body<'a>(bytes: &'a [u8], descr: &str) -> Option<Result<(Vec<usize>, bool, &'a [u8])>> {
    let f = npyz::NpyFile::new(Cursor::new(bytes)).ok()?;
    let ok = matches!(f.dtype(), npyz::DType::Plain(ref ts) if ts.to_string() == descr);
    if !ok {
        return None;
    }
    let shape = npy_shape(&f);
    let fortran = f.order() == npyz::Order::Fortran;
    let start = f.into_inner().position() as usize;
    let n = match shape_entries(&shape) {
        Ok(n) => n,
        Err(e) => return Some(Err(e)),
    };
    let body = &bytes[start..];
    if body.len() < n * 8 {
        return Some(Err(FmError::input(format!(
            "truncated .npy data: {} of {} bytes present",
            body.len(),
            n * 8
        ))));
    }
    Some(Ok((shape, fortran, &body[..n * 8])))
}

/// Fast path for the common little-endian f8/i8 arrays: header parsed by npyz, data copied
/// straight from the byte slice. None when the dtype is anything else.
fn fast_le8<T: bytemuck::Pod>(bytes: &[u8], descr: &str) -> Option<Result<Array<T>>> {
    Some(le8_body(bytes, descr)?.map(|(shape, fortran, body)| {
        let mut data = vec![T::zeroed(); body.len() / 8];
        copy_from_le8(&mut data, body);
        let data = if fortran { c_order_from_fortran(&shape, data) } else { data };
        Array::new(shape, data)
    }))
}

fn open_npy<R: Read>(r: R) -> Result<npyz::NpyFile<R>> {
    npyz::NpyFile::new(r).map_err(|e| FmError::input(format!("not a valid .npy array ({e})")))
}

fn npy_shape<R: Read>(f: &npyz::NpyFile<R>) -> Vec<usize> {
    f.shape().iter().map(|&s| s as usize).collect()
}

/// The number of entries of `shape`, refused when it (or its byte size at 8 bytes an entry)
/// overflows: a header like `(3, 2**63)` would otherwise wrap to a small count that passes the
/// size checks and then ask for an impossible matrix.
///
/// An empty array (a zero in its shape) holds no data that would bound its other dimensions, so
/// those are limited to [`MAX_EMPTY_DIM`]: `(0, 10**12)` would otherwise make a reader walk 10^12
/// empty columns (found by the fuzzer: a hang, not a crash).
fn shape_entries(shape: &[usize]) -> Result<usize> {
    let n = shape
        .iter()
        .try_fold(1usize, |n, &d| n.checked_mul(d))
        .filter(|n| n.checked_mul(8).is_some_and(|b| b <= isize::MAX as usize))
        .ok_or_else(|| FmError::input(format!("the .npy header announces an impossible shape {shape:?}")))?;
    if n == 0 && shape.iter().any(|&d| d > MAX_EMPTY_DIM) {
        return Err(FmError::input(format!("the .npy header announces an empty array of shape {shape:?}")));
    }
    Ok(n)
}

/// The largest dimension of an empty array that the readers accept (see [`shape_entries`]).
pub const MAX_EMPTY_DIM: usize = 1 << 20;

fn type_str<R: Read>(f: &npyz::NpyFile<R>) -> Result<(char, u64, String)> {
    match f.dtype() {
        npyz::DType::Plain(ts) => {
            let descr = ts.to_string();
            let c = match ts.type_char() {
                npyz::TypeChar::Float => 'f',
                npyz::TypeChar::Int => 'i',
                npyz::TypeChar::Uint => 'u',
                npyz::TypeChar::Bool => 'b',
                _ => '?',
            };
            Ok((c, ts.size_field(), descr))
        }
        other => Err(FmError::input(format!("unsupported structured dtype {}", other.descr()))),
    }
}

fn read_typed<R: Read, T: npyz::Deserialize>(f: npyz::NpyFile<R>) -> Result<Vec<T>> {
    f.into_vec::<T>().map_err(|e| FmError::input(format!("truncated or unreadable .npy data ({e})")))
}

fn npyfile_f64<R: Read>(f: npyz::NpyFile<R>) -> Result<Array<f64>> {
    let shape = npy_shape(&f);
    shape_entries(&shape)?;
    let fortran = f.order() == npyz::Order::Fortran;
    let (c, size, descr) = type_str(&f)?;
    let data: Vec<f64> = match (c, size) {
        ('f', 8) => read_typed::<_, f64>(f)?,
        ('f', 4) => read_typed::<_, f32>(f)?.into_iter().map(f64::from).collect(),
        ('i', 8) => read_typed::<_, i64>(f)?.into_iter().map(|v| v as f64).collect(),
        ('i', 4) => read_typed::<_, i32>(f)?.into_iter().map(f64::from).collect(),
        ('i', 2) => read_typed::<_, i16>(f)?.into_iter().map(f64::from).collect(),
        ('i', 1) => read_typed::<_, i8>(f)?.into_iter().map(f64::from).collect(),
        ('u', 8) => read_typed::<_, u64>(f)?.into_iter().map(|v| v as f64).collect(),
        ('u', 4) => read_typed::<_, u32>(f)?.into_iter().map(f64::from).collect(),
        ('u', 2) => read_typed::<_, u16>(f)?.into_iter().map(f64::from).collect(),
        ('u', 1) => read_typed::<_, u8>(f)?.into_iter().map(f64::from).collect(),
        ('b', _) => read_typed::<_, bool>(f)?.into_iter().map(|b| b as u8 as f64).collect(),
        _ => return Err(FmError::input(format!("unsupported dtype {descr} (expected a float or integer array)"))),
    };
    let data = if fortran { c_order_from_fortran(&shape, data) } else { data };
    Ok(Array::new(shape, data))
}

fn npyfile_i64<R: Read>(f: npyz::NpyFile<R>) -> Result<Array<i64>> {
    let shape = npy_shape(&f);
    shape_entries(&shape)?;
    let fortran = f.order() == npyz::Order::Fortran;
    let (c, size, descr) = type_str(&f)?;
    let data: Vec<i64> = match (c, size) {
        ('i', 8) => read_typed::<_, i64>(f)?,
        ('i', 4) => read_typed::<_, i32>(f)?.into_iter().map(i64::from).collect(),
        ('i', 2) => read_typed::<_, i16>(f)?.into_iter().map(i64::from).collect(),
        ('i', 1) => read_typed::<_, i8>(f)?.into_iter().map(i64::from).collect(),
        ('u', 8) => read_typed::<_, u64>(f)?.into_iter().map(|v| v as i64).collect(),
        ('u', 4) => read_typed::<_, u32>(f)?.into_iter().map(i64::from).collect(),
        ('u', 2) => read_typed::<_, u16>(f)?.into_iter().map(i64::from).collect(),
        ('u', 1) => read_typed::<_, u8>(f)?.into_iter().map(i64::from).collect(),
        ('f', _) => {
            // Accept float arrays holding whole numbers (e.g. saved from MATLAB); reject others.
            let a = npyfile_f64_inner(f)?;
            return a
                .data
                .iter()
                .map(|&v| {
                    if v.is_finite() && v.fract() == 0.0 {
                        Ok(v as i64)
                    } else {
                        Err(FmError::input(format!("expected integers, found the value {v} in a {descr} array")))
                    }
                })
                .collect::<Result<Vec<i64>>>()
                .map(|d| Array::new(a.shape.clone(), d));
        }
        _ => return Err(FmError::input(format!("unsupported dtype {descr} (expected an integer array)"))),
    };
    let data = if fortran { c_order_from_fortran(&shape, data) } else { data };
    Ok(Array::new(shape, data))
}

fn npyfile_f64_inner<R: Read>(f: npyz::NpyFile<R>) -> Result<Array<f64>> {
    npyfile_f64(f)
}

/// Read a `.npy` buffer as f64 (widening any integer or f4 dtype).
pub fn read_npy_f64(bytes: &[u8]) -> Result<Array<f64>> {
    if let Some(r) = fast_le8::<f64>(bytes, "<f8") {
        return r;
    }
    npyfile_f64(open_npy(Cursor::new(bytes))?)
}

/// `dst` from the little-endian 8-byte values in `src` (8 bytes per element): one copy on
/// little-endian targets.
fn copy_from_le8<T: bytemuck::Pod>(dst: &mut [T], src: &[u8]) {
    debug_assert_eq!(std::mem::size_of::<T>(), 8);
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(dst);
    bytes.copy_from_slice(src);
    if cfg!(target_endian = "big") {
        bytes.chunks_exact_mut(8).for_each(|c| c.reverse());
    }
}

/// Append the values of `src` (8-byte elements) to `out` as little-endian bytes.
fn extend_le8<T: bytemuck::Pod>(out: &mut Vec<u8>, src: &[T]) {
    debug_assert_eq!(std::mem::size_of::<T>(), 8);
    let start = out.len();
    out.extend_from_slice(bytemuck::cast_slice(src));
    if cfg!(target_endian = "big") {
        out[start..].chunks_exact_mut(8).for_each(|c| c.reverse());
    }
}

/// Read a 2-D (or 1-D: one column) `.npy` buffer as a column-major matrix, widening like
/// [`read_npy_f64`]. Little-endian f8 arrays (what our writers and NumPy produce) go straight from
/// the bytes into the columns in one pass, over blocks of columns in parallel: Fortran order is a
/// plain copy, C order a blocked transposition (8 columns = one 64-byte row segment at a time).
/// Other dtypes take the general path (convert, then transpose).
pub fn read_npy_mat(bytes: &[u8], what: &str) -> Result<Mat<f64>> {
    read_npy_mat_cols(bytes, what, usize::MAX).map(|(m, _)| m)
}

/// [`read_npy_mat`] of the first `max_cols` columns only (all when there are fewer): the other
/// columns are neither converted nor copied. Also returns the number of columns stored.
pub fn read_npy_mat_cols(bytes: &[u8], what: &str, max_cols: usize) -> Result<(Mat<f64>, usize)> {
    use rayon::prelude::*;
    const BLOCK: usize = 8;
    let f8 = |b: &[u8]| f64::from_le_bytes(b.try_into().unwrap());
    match le8_body(bytes, "<f8") {
        Some(Ok((shape, fortran, body))) if shape.len() == 2 => {
            let (r, c) = (shape[0], shape[1]);
            let mut m = Mat::<f64>::zeros(r, c.min(max_cols));
            m.as_mut().par_col_chunks_mut(BLOCK).enumerate().for_each(|(blk, cols)| {
                let j0 = blk * BLOCK;
                let mut cols: Vec<&mut [f64]> =
                    cols.col_iter_mut().map(|c| c.try_as_col_major_mut().expect("contiguous column").as_slice_mut()).collect();
                if fortran {
                    for (jj, col) in cols.iter_mut().enumerate() {
                        let j = j0 + jj;
                        copy_from_le8(col, &body[j * r * 8..(j + 1) * r * 8]);
                    }
                } else {
                    let w = cols.len();
                    for i in 0..r {
                        let row = &body[(i * c + j0) * 8..(i * c + j0 + w) * 8];
                        for (col, b) in cols.iter_mut().zip(row.chunks_exact(8)) {
                            col[i] = f8(b);
                        }
                    }
                }
            });
            Ok((m, c))
        }
        Some(Err(e)) => Err(e),
        _ => {
            let m = read_npy_f64(bytes)?.to_mat(what)?;
            let c = m.ncols();
            Ok((if c > max_cols { m.as_ref().subcols(0, max_cols).to_owned() } else { m }, c))
        }
    }
}

/// Where a 2-D little-endian f64 `.npy` buffer keeps its entries, for a view in place
/// ([`NpyMatLayout::view`]) instead of a converted copy.
#[derive(Debug, Clone, Copy)]
pub struct NpyMatLayout {
    offset: usize,
    rows: usize,
    cols: usize,
    fortran: bool,
}

impl NpyMatLayout {
    pub fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// The matrix in `bytes` (the buffer the layout was read from): row-major for C order,
    /// column-major for Fortran order.
    pub fn view<'a>(&self, bytes: &'a [u8]) -> MatRef<'a, f64> {
        let data: &[f64] = bytemuck::cast_slice(&bytes[self.offset..self.offset + self.rows * self.cols * 8]);
        if self.fortran {
            MatRef::from_column_major_slice(data, self.rows, self.cols)
        } else {
            MatRef::from_row_major_slice(data, self.rows, self.cols)
        }
    }
}

/// The [`NpyMatLayout`] of a `.npy` buffer with every entry checked finite (the error names the
/// first bad one by its C-order flat index, as [`check_finite_mat`]). None when the array is not
/// a 2-D little-endian f64 one whose data are 8-byte aligned in `bytes` (numpy pads its headers
/// to 64 bytes, so a mapped file's are): read it with [`read_npy_mat`] then.
pub fn npy_mat_layout(bytes: &[u8], what: &str) -> Option<Result<NpyMatLayout>> {
    if cfg!(target_endian = "big") {
        return None;
    }
    let (shape, fortran, body) = match le8_body(bytes, "<f8")? {
        Ok(x) => x,
        Err(e) => return Some(Err(e)),
    };
    if shape.len() != 2 || (body.as_ptr() as usize) % std::mem::align_of::<f64>() != 0 {
        return None;
    }
    let layout = NpyMatLayout { offset: body.as_ptr() as usize - bytes.as_ptr() as usize, rows: shape[0], cols: shape[1], fortran };
    let finite = if fortran { check_finite_mat(layout.view(bytes), what) } else { crate::error::check_finite(bytemuck::cast_slice(body), what) };
    Some(finite.map(|_| layout))
}

/// The number of dimensions of a `.npy` buffer (None when its header does not parse).
pub fn npy_ndim(bytes: &[u8]) -> Option<usize> {
    npyz::NpyFile::new(Cursor::new(bytes)).ok().map(|f| f.shape().len())
}

/// Whether a `.npy` buffer holds unsigned 8-bit integers (`|u1`, e.g. colours 0..255); false
/// when its header does not parse.
pub fn npy_is_u8(bytes: &[u8]) -> bool {
    npyz::NpyFile::new(Cursor::new(bytes)).ok().is_some_and(|f| matches!(f.dtype(), npyz::DType::Plain(ref ts) if ts.to_string().ends_with("u1")))
}

/// Check that every entry of a matrix read from a C-order array is finite; the error names the
/// first bad one by its flat (C-order) index, as [`crate::error::check_finite`] on the data would.
pub fn check_finite_mat(m: MatRef<'_, f64>, what: &str) -> Result<()> {
    let c = m.ncols();
    // The first bad row of each column, then the smallest flat index i c + j among those.
    let first = (0..c).filter_map(|j| (0..m.nrows()).find(|&i| !m[(i, j)].is_finite()).map(|i| i * c + j)).min();
    match first {
        Some(f) => Err(FmError::input(format!("{what} contains a non-finite value ({}) at flat index {f}", m[(f / c, f % c)]))),
        None => Ok(()),
    }
}

/// Read a `.npy` buffer as i64 (integers of any width; floats only if every value is whole).
pub fn read_npy_i64(bytes: &[u8]) -> Result<Array<i64>> {
    if let Some(r) = fast_le8::<i64>(bytes, "<i8") {
        return r;
    }
    npyfile_i64(open_npy(Cursor::new(bytes))?)
}

// ---------------------------------------------------------------------------------------------
// Writing

/// An NPY v1.0 header for raw little-endian data that follows it (for writers that stream their
/// own data, e.g. f32 distance matrices).
pub fn npy_header(descr: &str, fortran: bool, shape: &[usize]) -> Vec<u8> {
    let shape_txt = match shape.len() {
        0 => "()".to_string(),
        1 => format!("({},)", shape[0]),
        _ => format!("({})", shape.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let dict = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape_txt}, }}",
        if fortran { "True" } else { "False" }
    );
    // magic(6) + version(2) + len(2) + dict + padding + '\n' is a multiple of 64.
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let hlen = dict.len() + pad + 1;
    let mut out = Vec::with_capacity(10 + hlen);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(hlen as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    out
}

/// `.npy` bytes of an f64 array given in C order.
pub fn npy_f64(shape: &[usize], data: &[f64]) -> Vec<u8> {
    assert_eq!(shape.iter().product::<usize>(), data.len());
    let mut out = npy_header("<f8", false, shape);
    extend_le8(&mut out, data);
    out
}

/// `.npy` bytes of an i64 array given in C order.
pub fn npy_i64(shape: &[usize], data: &[i64]) -> Vec<u8> {
    assert_eq!(shape.iter().product::<usize>(), data.len());
    let mut out = npy_header("<i8", false, shape);
    extend_le8(&mut out, data);
    out
}

/// `.npy` bytes of a matrix, written in Fortran order (faer is column-major; numpy reads it as is).
pub fn npy_mat(m: MatRef<'_, f64>) -> Vec<u8> {
    let mut out = Vec::with_capacity(128 + m.nrows() * m.ncols() * 8);
    write_npy_mat(&mut out, m).expect("writing to memory does not fail");
    out
}

/// [`npy_mat`] streamed to `w` without building the file in memory: on little-endian machines the
/// header and then the contiguous columns in place, in one vectored write where the writer takes
/// it (a 4 MB descriptor file is then no 1000 fresh pages of buffer and a copy); otherwise column
/// by column through a small buffer.
pub fn write_npy_mat(w: &mut impl Write, m: MatRef<'_, f64>) -> std::io::Result<()> {
    let (r, c) = (m.nrows(), m.ncols());
    let header = npy_header("<f8", true, &[r, c]);
    let cols: Option<Vec<&[f64]>> = if cfg!(target_endian = "little") {
        (0..c).map(|j| m.col(j).try_as_col_major().map(|col| col.as_slice())).collect()
    } else {
        None
    };
    let Some(cols) = cols else {
        w.write_all(&header)?;
        let mut buf = Vec::with_capacity(r * 8);
        for j in 0..c {
            buf.clear();
            m.col(j).iter().for_each(|v| buf.extend_from_slice(&v.to_le_bytes()));
            w.write_all(&buf)?;
        }
        return Ok(());
    };
    let mut slices: Vec<std::io::IoSlice<'_>> = std::iter::once(std::io::IoSlice::new(&header))
        .chain(cols.iter().filter(|col| !col.is_empty()).map(|col| std::io::IoSlice::new(bytemuck::cast_slice(col))))
        .collect();
    let mut rest = &mut slices[..];
    while !rest.is_empty() {
        match w.write_vectored(rest) {
            Ok(0) => return Err(std::io::Error::new(std::io::ErrorKind::WriteZero, "failed to write the whole array")),
            Ok(n) => std::io::IoSlice::advance_slices(&mut rest, n),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// NPZ

/// The archive's bytes, shared between the zip reader and the zero-copy entry slices.
#[derive(Clone)]
struct SharedBytes(std::sync::Arc<dyn AsRef<[u8]> + Send + Sync>);

impl AsRef<[u8]> for SharedBytes {
    fn as_ref(&self) -> &[u8] {
        self.0.as_ref().as_ref()
    }
}

/// A compressed `.npz` entry may inflate to at most `max(MAX_INFLATE_FLOOR, MAX_INFLATE_RATIO x
/// its compressed size)` bytes: numeric arrays compress a few times at most, so an entry larger
/// than 256 MiB that claims more than 64x is refused as a zip bomb before any allocation.
pub const MAX_INFLATE_FLOOR: u64 = 256 << 20;
pub const MAX_INFLATE_RATIO: u64 = 64;

/// A `.npz` archive read from memory.
pub struct NpzIn {
    bytes: SharedBytes,
    archive: npyz::npz::NpzArchive<Cursor<SharedBytes>>,
}

impl NpzIn {
    /// From the bytes of the archive: a `Vec<u8>`, or any owner of them (a mapped file).
    pub fn from_bytes(bytes: impl AsRef<[u8]> + Send + Sync + 'static) -> Result<Self> {
        if !is_npz(bytes.as_ref()) {
            return Err(FmError::input("not a .npz archive"));
        }
        let bytes = SharedBytes(std::sync::Arc::new(bytes));
        let archive = npyz::npz::NpzArchive::new(Cursor::new(bytes.clone()))
            .map_err(|e| FmError::input(format!("not a valid .npz archive ({e})")))?;
        Ok(NpzIn { bytes, archive })
    }
    pub fn names(&self) -> Vec<String> {
        self.archive.array_names().map(|s| s.to_string()).collect()
    }
    pub fn has(&self, name: &str) -> bool {
        self.archive.array_names().any(|n| n == name)
    }
    /// The raw `.npy` bytes of one entry, or None when absent. A stored (uncompressed) entry, which
    /// is what `np.savez` and our writers produce, is borrowed from the archive (CRC-checked) and
    /// not copied; a deflated one (`np.savez_compressed`) is decompressed.
    fn entry_bytes(&mut self, name: &str) -> Result<Option<std::borrow::Cow<'_, [u8]>>> {
        let fname = npyz::npz::file_name_from_array_name(name);
        let mut f = match self.archive.zip_archive().by_name(&fname) {
            Ok(f) => f,
            Err(npyz::zip::result::ZipError::FileNotFound) => return Ok(None),
            Err(e) => return Err(FmError::input(format!("array '{name}': {e}"))),
        };
        if f.compression() == npyz::zip::CompressionMethod::Stored && f.compressed_size() == f.size() {
            let (start, len, crc) = (f.data_start() as usize, f.size() as usize, f.crc32());
            drop(f);
            let all: &[u8] = self.bytes.as_ref();
            let data = start
                .checked_add(len)
                .and_then(|end| all.get(start..end))
                .ok_or_else(|| FmError::input(format!("array '{name}': the archive is truncated")))?;
            if crc32fast::hash(data) != crc {
                return Err(FmError::input(format!("array '{name}': CRC mismatch (corrupt archive)")));
            }
            return Ok(Some(std::borrow::Cow::Borrowed(data)));
        }
        // A compressed entry: its announced size is checked before anything is allocated (a
        // zip bomb, or a header that lies), and no more than that size is ever inflated.
        let (size, csize) = (f.size(), f.compressed_size());
        if size > MAX_INFLATE_FLOOR.max(csize.saturating_mul(MAX_INFLATE_RATIO)) {
            return Err(FmError::input(format!(
                "array '{name}': refused, it would inflate {csize} compressed bytes to {size} \
                 (more than {MAX_INFLATE_RATIO}x beyond {} MiB: a zip bomb or a corrupt size)",
                MAX_INFLATE_FLOOR >> 20
            )));
        }
        let mut buf = Vec::with_capacity(size.min(MAX_INFLATE_FLOOR) as usize);
        (&mut f).take(size + 1).read_to_end(&mut buf).map_err(|e| FmError::input(format!("array '{name}': {e}")))?;
        if buf.len() as u64 != size {
            return Err(FmError::input(format!("array '{name}': inflates to {} bytes, the archive announces {size}", buf.len())));
        }
        Ok(Some(std::borrow::Cow::Owned(buf)))
    }
    pub fn f64(&mut self, name: &str) -> Result<Option<Array<f64>>> {
        match self.entry_bytes(name)? {
            Some(b) => read_npy_f64(&b).map(Some).map_err(|e| e.context(format!("array '{name}'"))),
            None => Ok(None),
        }
    }
    pub fn i64(&mut self, name: &str) -> Result<Option<Array<i64>>> {
        match self.entry_bytes(name)? {
            Some(b) => read_npy_i64(&b).map(Some).map_err(|e| e.context(format!("array '{name}'"))),
            None => Ok(None),
        }
    }
    /// A 2-D entry as a column-major matrix ([`read_npy_mat`]), or None when absent.
    pub fn mat(&mut self, name: &str) -> Result<Option<Mat<f64>>> {
        Ok(self.mat_cols(name, usize::MAX)?.map(|(m, _)| m))
    }
    /// [`NpzIn::mat`] of the first `max_cols` columns, and the number stored ([`read_npy_mat_cols`]).
    pub fn mat_cols(&mut self, name: &str, max_cols: usize) -> Result<Option<(Mat<f64>, usize)>> {
        match self.entry_bytes(name)? {
            Some(b) => read_npy_mat_cols(&b, name, max_cols).map(Some).map_err(|e| e.context(format!("array '{name}'"))),
            None => Ok(None),
        }
    }
    pub fn req_f64(&mut self, name: &str) -> Result<Array<f64>> {
        self.f64(name)?.ok_or_else(|| FmError::input(format!("missing array '{name}'")))
    }
    pub fn req_i64(&mut self, name: &str) -> Result<Array<i64>> {
        self.i64(name)?.ok_or_else(|| FmError::input(format!("missing array '{name}'")))
    }
}

/// A `.npz` archive built in memory (stored, uncompressed: what `np.savez` writes).
#[derive(Default)]
pub struct NpzOut {
    entries: Vec<(String, Vec<u8>)>,
}

impl NpzOut {
    pub fn new() -> Self {
        Self::default()
    }
    /// Add an array given as `.npy` bytes (see [`npy_f64`], [`npy_i64`], [`npy_mat`]).
    pub fn add(&mut self, name: &str, npy: Vec<u8>) -> &mut Self {
        self.entries.push((name.to_string(), npy));
        self
    }
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        use npyz::zip;
        let mut zw = zip::ZipWriter::new(Cursor::new(Vec::new()));
        let opts = zip::write::FileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .large_file(self.entries.iter().any(|(_, b)| b.len() as u64 >= u32::MAX as u64 / 2));
        for (name, bytes) in &self.entries {
            zw.start_file(format!("{name}.npy"), opts).map_err(|e| FmError::output(e.to_string()))?;
            zw.write_all(bytes).map_err(|e| FmError::output(e.to_string()))?;
        }
        let cur = zw.finish().map_err(|e| FmError::output(e.to_string()))?;
        Ok(cur.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_roundtrip_f64_c_and_fortran() {
        let data: Vec<f64> = (0..6).map(|v| v as f64 * 0.5).collect();
        let a = read_npy_f64(&npy_f64(&[2, 3], &data)).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.data, data);
        let m = a.to_mat("a").unwrap();
        let b = read_npy_f64(&npy_mat(m.as_ref())).unwrap();
        assert_eq!(b, a, "Fortran-order file must come back in C order");
        assert_eq!(npy_f64(&[2, 3], &data).len() % 64, 48 % 64, "header padded to 64 bytes");
    }

    #[test]
    fn npy_i64_rejects_fractional_floats() {
        assert!(read_npy_i64(&npy_f64(&[2], &[1.0, 2.5])).is_err());
        assert_eq!(read_npy_i64(&npy_f64(&[2], &[1.0, 2.0])).unwrap().data, vec![1, 2]);
    }

    #[test]
    fn npz_roundtrip() {
        let mut o = NpzOut::new();
        o.add("x", npy_f64(&[3], &[1.0, 2.0, 3.0])).add("i", npy_i64(&[2], &[7, 8]));
        let mut z = NpzIn::from_bytes(o.to_bytes().unwrap()).unwrap();
        assert_eq!(z.req_f64("x").unwrap().data, vec![1.0, 2.0, 3.0]);
        assert_eq!(z.req_i64("i").unwrap().data, vec![7, 8]);
        assert!(z.f64("nope").unwrap().is_none());
        assert!(NpzIn::from_bytes(b"hello".to_vec()).is_err());
    }

    #[test]
    fn leading_columns_only_in_c_and_fortran_order_and_other_dtypes() {
        let (r, c) = (11, 21);
        let data: Vec<f64> = (0..r * c).map(|v| v as f64 * 0.25 - 3.0).collect();
        let full = read_npy_f64(&npy_f64(&[r, c], &data)).unwrap().to_mat("a").unwrap();
        let f32_file = {
            let mut b = npy_header("<f4", false, &[r, c]);
            data.iter().for_each(|&v| b.extend_from_slice(&(v as f32).to_le_bytes()));
            b
        };
        for bytes in [npy_f64(&[r, c], &data), npy_mat(full.as_ref()), f32_file] {
            for keep in [0, 1, 8, 9, 21, 100] {
                let (m, stored) = read_npy_mat_cols(&bytes, "a", keep).unwrap();
                assert_eq!((m.shape(), stored), ((r, keep.min(c)), c));
                assert_eq!(m.as_ref(), full.as_ref().subcols(0, keep.min(c)));
            }
        }
    }

    /// A writer that takes at most `cap` bytes per call (vectored or not), as pipes may.
    struct Trickle(Vec<u8>, usize);

    impl Write for Trickle {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let n = buf.len().min(self.1);
            self.0.extend_from_slice(&buf[..n]);
            Ok(n)
        }
        fn write_vectored(&mut self, bufs: &[std::io::IoSlice<'_>]) -> std::io::Result<usize> {
            let mut n = 0;
            for b in bufs {
                let take = b.len().min(self.1 - n);
                self.0.extend_from_slice(&b[..take]);
                n += take;
                if n == self.1 {
                    break;
                }
            }
            Ok(n)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn streamed_matrix_file_reads_back_through_any_writer() {
        let m = Mat::from_fn(37, 5, |i, j| (i * 5 + j) as f64 * 0.5 - 7.0);
        // Contiguous columns (vectored), strided ones (the column buffer), and no columns.
        for view in [m.as_ref(), m.as_ref().transpose(), m.as_ref().subcols(0, 0)] {
            let whole = npy_mat(view);
            assert_eq!(read_npy_mat(&whole, "m").unwrap(), view.to_owned());
            for cap in [1, 7, 100] {
                let mut w = Trickle(Vec::new(), cap);
                write_npy_mat(&mut w, view).unwrap();
                assert_eq!(w.0, whole, "cap {cap}");
            }
        }
    }

    /// `bytes` copied to an 8-byte aligned address plus `shift` bytes.
    fn placed(bytes: &[u8], shift: usize, store: &mut Vec<f64>) -> std::ops::Range<usize> {
        *store = vec![0.0; (bytes.len() + shift).div_ceil(8)];
        let all: &mut [u8] = bytemuck::cast_slice_mut(store);
        all[shift..shift + bytes.len()].copy_from_slice(bytes);
        shift..shift + bytes.len()
    }

    #[test]
    fn in_place_view_equals_the_converted_matrix() {
        let (r, c) = (11, 21);
        let mut data: Vec<f64> = (0..r * c).map(|v| v as f64 * 0.25 - 3.0).collect();
        let full = read_npy_f64(&npy_f64(&[r, c], &data)).unwrap().to_mat("a").unwrap();
        let mut store = Vec::new();
        for bytes in [npy_f64(&[r, c], &data), npy_mat(full.as_ref())] {
            let at = placed(&bytes, 0, &mut store);
            let buf = &bytemuck::cast_slice::<f64, u8>(&store)[at];
            let l = npy_mat_layout(buf, "a").unwrap().unwrap();
            assert_eq!(l.shape(), (r, c));
            assert_eq!(l.view(buf), full.as_ref());
            // Misaligned data, another dtype or rank: no view (the caller converts).
            let at = placed(&bytes, 1, &mut store);
            assert!(npy_mat_layout(&bytemuck::cast_slice::<f64, u8>(&store)[at], "a").is_none());
        }
        let f4 = npy_header("<f4", false, &[2, 2]).into_iter().chain([0u8; 16]).collect::<Vec<u8>>();
        assert!(npy_mat_layout(&f4, "a").is_none());
        let one_d = npy_f64(&[3], &[1.0, 2.0, 3.0]);
        let at = placed(&one_d, 0, &mut store);
        assert!(npy_mat_layout(&bytemuck::cast_slice::<f64, u8>(&store)[at], "a").is_none());
        // A non-finite entry is named by its C-order flat index, in either order.
        data[2 * c + 1] = f64::NAN;
        data[3 * c] = f64::INFINITY;
        let bad = read_npy_f64(&npy_f64(&[r, c], &data)).unwrap().to_mat("a").unwrap();
        for bytes in [npy_f64(&[r, c], &data), npy_mat(bad.as_ref())] {
            let at = placed(&bytes, 0, &mut store);
            let e = npy_mat_layout(&bytemuck::cast_slice::<f64, u8>(&store)[at], "a").unwrap().unwrap_err().to_string();
            assert!(e.contains(&format!("flat index {}", 2 * c + 1)), "{e}");
        }
    }

    #[test]
    fn matrix_finiteness_names_the_first_bad_entry_in_c_order() {
        let (r, c) = (4, 5);
        let mut data: Vec<f64> = (0..r * c).map(|v| v as f64).collect();
        // (2, 1) comes first in C order although column 0 holds a later NaN, at (3, 0).
        data[2 * c + 1] = f64::INFINITY;
        data[3 * c] = f64::NAN;
        data[3 * c + 4] = f64::NAN;
        let m = read_npy_f64(&npy_f64(&[r, c], &data)).unwrap().to_mat("a").unwrap();
        let want = crate::error::check_finite(&data, "x").unwrap_err().to_string();
        assert_eq!(check_finite_mat(m.as_ref(), "x").unwrap_err().to_string(), want);
        assert!(want.contains("flat index 11"), "{want}");
        assert!(check_finite_mat(Mat::<f64>::zeros(3, 2).as_ref(), "x").is_ok());
        assert_eq!(npy_ndim(&npy_f64(&[3], &[1.0, 2.0, 3.0])), Some(1));
        assert_eq!(npy_ndim(b"junk"), None);
    }

    #[test]
    fn truncated_npy_is_an_error() {
        let b = npy_f64(&[4], &[1.0, 2.0, 3.0, 4.0]);
        assert!(read_npy_f64(&b[..b.len() - 5]).is_err());
        assert!(read_npy_f64(b"garbage").is_err());
    }

    #[test]
    fn matrix_reader_fast_and_general_paths_agree() {
        // 13 x 19: two full 8-column blocks and a partial one.
        let (r, c) = (13, 19);
        let m = Mat::from_fn(r, c, |i, j| (i * 100 + j) as f64 - 0.5);
        let rows: Vec<f64> = (0..r).flat_map(|i| (0..c).map(move |j| (i * 100 + j) as f64 - 0.5)).collect();
        let fortran = npy_mat(m.as_ref());
        let c_order = npy_f64(&[r, c], &rows);
        // The general path (convert to C order, then transpose), as the reference.
        let general = read_npy_f64(&c_order).unwrap().to_mat("m").unwrap();
        for bytes in [&fortran, &c_order] {
            let a = read_npy_mat(bytes, "m").unwrap();
            assert_eq!(a.shape(), (r, c));
            for j in 0..c {
                for i in 0..r {
                    assert_eq!(a[(i, j)], m[(i, j)]);
                    assert_eq!(general[(i, j)], m[(i, j)]);
                }
            }
            assert!(read_npy_mat(&bytes[..bytes.len() - 8], "m").is_err());
        }
    }

    #[test]
    fn npz_entries_stored_deflated_and_corrupt() {
        use npyz::zip::{write::FileOptions, CompressionMethod, ZipWriter};
        let data: Vec<f64> = (0..40).map(|v| v as f64).collect();
        let npy = npy_f64(&[8, 5], &data);
        // Deflated (np.savez_compressed): decompressed, same values.
        let mut w = ZipWriter::new(Cursor::new(Vec::new()));
        w.start_file("x.npy", FileOptions::default().compression_method(CompressionMethod::Deflated)).unwrap();
        w.write_all(&npy).unwrap();
        let deflated = w.finish().unwrap().into_inner();
        let mut z = NpzIn::from_bytes(deflated).unwrap();
        assert_eq!(z.req_f64("x").unwrap().data, data);
        // Stored (np.savez, our writer): borrowed in place; a flipped byte in the data is caught.
        let mut o = NpzOut::new();
        o.add("x", npy.clone());
        let stored = o.to_bytes().unwrap();
        assert_eq!(NpzIn::from_bytes(stored.clone()).unwrap().mat("x").unwrap().unwrap()[(7, 4)], 39.0);
        let at = stored.windows(npy.len()).position(|w| w == &npy[..]).unwrap() + npy.len() - 3;
        let mut bad = stored.clone();
        bad[at] ^= 0x55;
        let err = NpzIn::from_bytes(bad).unwrap().mat("x").unwrap_err().to_string();
        assert!(err.contains("CRC"), "{err}");
    }
}
