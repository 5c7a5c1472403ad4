//! NumPy `.npy` frames via npyz.
//!
//! Axis convention (see the module docs of `ingest`): shape `(nz, ny, nx)` and `arr[z][y][x]`
//! as `np.load` returns it. C order stores x fastest, our layout, so elements are taken in file
//! order; Fortran order stores z fastest and is transposed into our layout after decoding.

use std::path::Path;

use half::f16;
use npyz::{DType, NpyFile, NpyHeader, Order, TypeChar};

use super::guard::guarded;
use super::values::check_voxels;
use super::IngestError;

/// Element types we accept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Elem {
    F16,
    F32,
    F64,
    U8,
}

/// Checks the magic and that the declared header length fits the file, before npyz allocates it.
fn check_preheader(bytes: &[u8]) -> Result<(), String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not a .npy file (magic \\x93NUMPY missing)".to_owned());
    }
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(format!("unsupported .npy format version {v}")),
    };
    if bytes.len() - start < len {
        return Err(format!(
            "header of {len} bytes does not fit in the file ({} bytes; truncated?)",
            bytes.len()
        ));
    }
    check_shape_product(&bytes[start..start + len])
}

/// npyz multiplies the shape's entries unchecked (a panic in debug builds, a wrapped count in
/// release): refuse a shape whose element count does not fit in 64 bits first. Only a shape
/// that parses as a tuple of integers is checked; anything else is left to npyz.
fn check_shape_product(header: &[u8]) -> Result<(), String> {
    let text = String::from_utf8_lossy(header);
    let Some(at) = text.find("'shape'") else {
        return Ok(());
    };
    let rest = &text[at..];
    let (Some(open), Some(close)) = (rest.find('('), rest.find(')')) else {
        return Ok(());
    };
    if close < open {
        return Ok(());
    }
    let inner = &rest[open + 1..close];
    let dims: Option<Vec<u64>> = inner
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| t.trim_end_matches('L').parse::<u64>().ok())
        .collect();
    match dims {
        Some(d) if d.iter().try_fold(1u64, |a, &x| a.checked_mul(x)).is_none() => Err(format!(
            "shape ({inner}) has more elements than fit in 64 bits"
        )),
        _ => Ok(()),
    }
}

/// Decodes a 3-D `.npy` array of f2/f4/f8/u1 (u1 mapped to `v / 255`) into `(dims, data)`.
pub(super) fn decode(path: &Path, bytes: &[u8]) -> Result<([usize; 3], Vec<f32>), IngestError> {
    let npy_err = |message: String| IngestError::Npy {
        path: path.to_path_buf(),
        message,
    };
    check_preheader(bytes).map_err(npy_err)?;
    let mut rest: &[u8] = bytes;
    let header = guarded("npyz", || NpyHeader::from_reader(&mut rest))
        .map_err(npy_err)?
        .map_err(|e| npy_err(format!("invalid header: {e}")))?;

    let shape = header.shape().to_vec();
    let [a, b, c] = shape[..] else {
        return Err(npy_err(format!(
            "expected a 3-D array, got shape {shape:?}"
        )));
    };
    let fortran = header.order() == Order::Fortran;
    let dims64 = [c, b, a];
    let n = check_voxels(path, "the array", dims64)?;
    let dims = dims64.map(|d| d as usize);

    let dtype = header.dtype();
    let elem = match &dtype {
        DType::Plain(ts) => match (ts.type_char(), ts.size_field()) {
            (TypeChar::Float, 2) => Some(Elem::F16),
            (TypeChar::Float, 4) => Some(Elem::F32),
            (TypeChar::Float, 8) => Some(Elem::F64),
            (TypeChar::Uint, 1) => Some(Elem::U8),
            _ => None,
        },
        _ => None,
    };
    let Some(elem) = elem else {
        return Err(npy_err(format!(
            "unsupported dtype {} (expected float16, float32, float64 or uint8)",
            dtype.descr()
        )));
    };
    let item = match elem {
        Elem::F16 => 2,
        Elem::F32 => 4,
        Elem::F64 => 8,
        Elem::U8 => 1,
    };
    let need = n as u64 * item;
    if rest.len() as u64 != need {
        return Err(npy_err(format!(
            "data has {} bytes, but shape {shape:?} of {} needs {need}",
            rest.len(),
            dtype.descr()
        )));
    }
    let file = NpyFile::with_header(header, rest);
    let read_err = |e: std::io::Error| npy_err(format!("reading data: {e}"));
    let data = match elem {
        Elem::F32 => file.into_vec::<f32>().map_err(read_err)?,
        Elem::F16 => convert(file, n, |v: f16| v.to_f32()).map_err(read_err)?,
        Elem::F64 => convert(file, n, |v: f64| v as f32).map_err(read_err)?,
        Elem::U8 => convert(file, n, |v: u8| f32::from(v) / 255.0).map_err(read_err)?,
    };
    if fortran {
        return Ok((dims, from_fortran(&data, dims, path)?));
    }
    Ok((dims, data))
}

/// Fortran order (z fastest: element `z + nz * (y + ny * x)`) → our x-fastest layout.
fn from_fortran(data: &[f32], dims: [usize; 3], path: &Path) -> Result<Vec<f32>, IngestError> {
    let [nx, ny, nz] = dims;
    let mut out = super::values::alloc_zeroed(data.len(), path)?;
    for (x, plane) in data.chunks_exact(ny * nz).enumerate() {
        for (y, column) in plane.chunks_exact(nz).enumerate() {
            for (z, &v) in column.iter().enumerate() {
                out[x + nx * (y + ny * z)] = v;
            }
        }
    }
    Ok(out)
}

/// Reads `n` elements of `T` and converts each to f32 without an intermediate buffer.
fn convert<T: npyz::Deserialize>(
    file: NpyFile<&[u8]>,
    n: usize,
    f: impl Fn(T) -> f32,
) -> std::io::Result<Vec<f32>> {
    let reader = file
        .data::<T>()
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))?;
    let mut out = Vec::with_capacity(n);
    for v in reader {
        out.push(f(v?));
    }
    Ok(out)
}
