//! Headerless little-endian `.raw` frames, x fastest, layout from [`RawSpec`].

use std::path::Path;

use half::f16;

use super::values::check_voxels;
use super::{IngestError, RawSpec, RawType};

/// Decodes a raw frame; the file size must be exactly `nx * ny * nz * size_of(type)`.
/// u8 voxels are mapped to `v / 255`.
/// A dimension of 0 is refused first (it would otherwise "need 0 bytes").
pub(super) fn decode(path: &Path, bytes: &[u8], spec: RawSpec) -> Result<Vec<f32>, IngestError> {
    if spec.dims.contains(&0) {
        return Err(IngestError::EmptyVolume {
            path: path.to_path_buf(),
            dims: spec.dims,
        });
    }
    let n = check_voxels(path, "the raw volume", spec.dims.map(|d| d as u64))?;
    let expected = n as u64 * spec.ty.size() as u64;
    if bytes.len() as u64 != expected {
        return Err(IngestError::RawSize {
            path: path.to_path_buf(),
            dims: spec.dims,
            ty: spec.ty,
            expected,
            actual: bytes.len() as u64,
        });
    }
    Ok(match spec.ty {
        RawType::F32 => bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
        RawType::F16 => bytes
            .chunks_exact(2)
            .map(|c| f16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect(),
        RawType::U8 => bytes.iter().map(|&v| f32::from(v) / 255.0).collect(),
    })
}
