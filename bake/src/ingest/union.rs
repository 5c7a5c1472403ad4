//! VDB frames → one sequence: each frame read over its own active box, then the cross-frame
//! checks (one transform), the union of the active boxes, and placement into it.

use std::path::{Path, PathBuf};

use cloudloop_format::SourceInfo;
use rayon::prelude::*;

use super::memory::{check_union_memory, FrameBox};
use super::values::{alloc_zeroed, check_voxels, validate_values};
use super::{read_file, vdb, IngestError, IngestOptions, Loaded, Sequence};

/// A VDB frame: dense over its own active box (None = empty grid) and its transform.
pub(super) struct VdbBody {
    pub own: Option<vdb::OwnBox>,
    pub transform: vdb::Transform,
}

/// Reads one VDB frame's grid over its own active box and validates it.
pub(super) fn load_vdb_frame(
    path: &Path,
    opts: &IngestOptions,
) -> Result<Loaded<VdbBody>, IngestError> {
    let (bytes, source) = read_file(path)?;
    let frame = vdb::read_scalar_grid(path, &bytes, &opts.grid)?;
    drop(bytes);
    let mut warnings = frame.warnings;
    let mut own = frame.own;
    match &mut own {
        Some(o) => validate_values(path, &mut o.data, o.dims, o.min, opts.clamp, &mut warnings)?,
        None => warnings.push(format!(
            "{}: grid '{}' is empty (no active voxels); using an all-zero frame",
            path.display(),
            opts.grid
        )),
    }
    Ok(Loaded {
        source,
        warnings,
        body: VdbBody {
            own,
            transform: frame.transform,
        },
    })
}

/// The union of the frames' active boxes, checked: not empty, at most [`super::MAX_FRAME_VOXELS`]
/// voxels, inside the i32 index range.
#[derive(Debug, Clone, Copy)]
pub(super) struct UnionLayout {
    pub lo: [i64; 3],
    pub min: [i32; 3],
    pub max: [i32; 3],
    pub dims: [usize; 3],
}

/// The inclusive index box of an own box.
pub(super) fn own_box(min: [i64; 3], dims: [usize; 3]) -> FrameBox {
    Some((min, [0, 1, 2].map(|a| min[a] + dims[a] as i64 - 1)))
}

/// The checked union of `boxes` (one per frame of `paths`, `None` = empty frame).
pub(super) fn union_layout(
    paths: &[PathBuf],
    grid: &str,
    boxes: &[FrameBox],
) -> Result<UnionLayout, IngestError> {
    let first = &paths[0];
    let last = &paths[paths.len() - 1];
    let mut lo = [i64::MAX; 3];
    let mut hi = [i64::MIN; 3];
    for (blo, bhi) in boxes.iter().flatten() {
        for a in 0..3 {
            lo[a] = lo[a].min(blo[a]);
            hi[a] = hi[a].max(bhi[a]);
        }
    }
    if lo[0] > hi[0] {
        return Err(IngestError::AllEmpty {
            first: first.clone(),
            last: last.clone(),
            grid: grid.to_owned(),
        });
    }
    let ext = [0, 1, 2].map(|a| (hi[a] - lo[a] + 1) as u64);
    check_voxels(first, "the union of all frames' active boxes", ext)?;
    let to_i32 = |v: i64, path: &Path| {
        i32::try_from(v).map_err(|_| IngestError::Vdb {
            path: path.to_path_buf(),
            message: format!("index coordinate {v} of the union box is outside the i32 range"),
        })
    };
    Ok(UnionLayout {
        lo,
        min: [
            to_i32(lo[0], first)?,
            to_i32(lo[1], first)?,
            to_i32(lo[2], first)?,
        ],
        max: [
            to_i32(hi[0], last)?,
            to_i32(hi[1], last)?,
            to_i32(hi[2], last)?,
        ],
        dims: ext.map(|v| v as usize),
    })
}

/// Every frame of a sequence has the first frame's transform.
pub(super) fn check_transform(
    first: &Path,
    first_transform: &vdb::Transform,
    path: &Path,
    transform: &vdb::Transform,
) -> Result<(), IngestError> {
    if first_transform.same_as(transform) {
        return Ok(());
    }
    Err(IngestError::TransformMismatch {
        first: first.to_path_buf(),
        first_transform: first_transform.to_string(),
        path: path.to_path_buf(),
        other: transform.to_string(),
    })
}

/// Cross-frame checks for VDB frames (one transform), the
/// union box, and placement into it.
pub(super) fn assemble_vdb(
    paths: &[PathBuf],
    opts: &IngestOptions,
    bodies: Vec<VdbBody>,
    sources: Vec<SourceInfo>,
    warnings: Vec<String>,
) -> Result<Sequence, IngestError> {
    let first = &paths[0];
    let transform = bodies[0].transform.clone();
    // Every frame's background is 0: read_scalar_grid refuses any other.
    let background = 0.0;
    let mut owns = Vec::with_capacity(bodies.len());
    for (body, path) in bodies.into_iter().zip(paths) {
        check_transform(first, &transform, path, &body.transform)?;
        owns.push(body.own);
    }
    let boxes: Vec<FrameBox> = owns
        .iter()
        .map(|o| o.as_ref().and_then(|o| own_box(o.min, o.dims)))
        .collect();
    let u = union_layout(paths, &opts.grid, &boxes)?;
    let hi = u.max.map(i64::from);
    check_union_memory(paths, &boxes, (u.lo, hi), opts.memory_limit)?;
    let (lo, dims) = (u.lo, u.dims);

    let placed: Vec<Result<Vec<f32>, IngestError>> = owns
        .into_par_iter()
        .zip(paths.par_iter())
        .map(|(own, path)| place_in_union(own, lo, dims, path))
        .collect();
    let mut frames = Vec::with_capacity(placed.len());
    for p in placed {
        frames.push(p?);
    }
    Ok(Sequence {
        dims,
        index_origin: u.min,
        voxel_size: transform.voxel_size,
        translation: transform.translation,
        background,
        frames,
        sources,
        warnings,
        union_box: Some((u.min, u.max)),
    })
}

/// Copies an own-box frame into a zeroed union-box frame (row by row), consuming the own box.
fn place_in_union(
    own: Option<vdb::OwnBox>,
    union_min: [i64; 3],
    dims: [usize; 3],
    path: &Path,
) -> Result<Vec<f32>, IngestError> {
    let mut out = alloc_zeroed(dims[0] * dims[1] * dims[2], path)?;
    if let Some(o) = own {
        let off = [
            (o.min[0] - union_min[0]) as usize,
            (o.min[1] - union_min[1]) as usize,
            (o.min[2] - union_min[2]) as usize,
        ];
        let [ox, oy, oz] = o.dims;
        for z in 0..oz {
            for y in 0..oy {
                let src = ox * (y + oy * z);
                let dst = off[0] + dims[0] * ((off[1] + y) + dims[1] * (off[2] + z));
                out[dst..dst + ox].copy_from_slice(&o.data[src..src + ox]);
            }
        }
    }
    Ok(out)
}
