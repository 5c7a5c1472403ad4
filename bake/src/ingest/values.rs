//! Per-frame value rules: finite, non-negative (or clamped) densities, the frame-size limit and
//! fallible allocation of dense frames.

use std::path::Path;

use super::{IngestError, MAX_FRAME_VOXELS};

/// Refuses non-finite values (always) and negative values (unless `clamp`, which sets them to 0
/// and warns once); warns when the frame is all zero. `origin` is the coordinate of element 0,
/// so errors report `origin + (x, y, z)`.
pub(super) fn validate_values(
    path: &Path,
    data: &mut [f32],
    dims: [usize; 3],
    origin: [i64; 3],
    clamp: bool,
    warnings: &mut Vec<String>,
) -> Result<(), IngestError> {
    let voxel = |i: usize| {
        let x = i % dims[0];
        let y = (i / dims[0]) % dims[1];
        let z = i / (dims[0] * dims[1]);
        [
            origin[0] + x as i64,
            origin[1] + y as i64,
            origin[2] + z as i64,
        ]
    };
    let mut negatives = 0usize;
    let mut most_negative = 0.0f32;
    let mut any_nonzero = false;
    for (i, v) in data.iter_mut().enumerate() {
        let value = *v;
        if !value.is_finite() {
            return Err(IngestError::NonFinite {
                path: path.to_path_buf(),
                voxel: voxel(i),
                value,
            });
        }
        if value < 0.0 {
            if !clamp {
                return Err(IngestError::Negative {
                    path: path.to_path_buf(),
                    voxel: voxel(i),
                    value,
                });
            }
            negatives += 1;
            most_negative = most_negative.min(value);
            *v = 0.0;
        } else if value > 0.0 {
            any_nonzero = true;
        }
    }
    if negatives > 0 {
        warnings.push(format!(
            "{}: clamped {negatives} negative voxel(s) to 0 (most negative {most_negative})",
            path.display()
        ));
    }
    if !any_nonzero {
        warnings.push(format!("{}: frame is all zero", path.display()));
    }
    Ok(())
}

/// Errors with `TooLarge` when `dims` exceeds [`MAX_FRAME_VOXELS`].
pub(super) fn check_voxels(
    path: &Path,
    what: &'static str,
    dims: [u64; 3],
) -> Result<usize, IngestError> {
    let n = dims[0]
        .checked_mul(dims[1])
        .and_then(|n| n.checked_mul(dims[2]))
        .filter(|&n| n <= MAX_FRAME_VOXELS);
    match n {
        Some(n) => Ok(n as usize),
        None => Err(IngestError::TooLarge {
            path: path.to_path_buf(),
            what,
            dims,
        }),
    }
}

/// A zeroed f32 buffer; allocation failure is an error instead of an abort.
pub(super) fn alloc_zeroed(n: usize, path: &Path) -> Result<Vec<f32>, IngestError> {
    let mut v = Vec::new();
    v.try_reserve_exact(n)
        .map_err(|_| IngestError::OutOfMemory {
            path: path.to_path_buf(),
            bytes: (n as u64).saturating_mul(4),
        })?;
    v.resize(n, 0.0);
    Ok(v)
}
