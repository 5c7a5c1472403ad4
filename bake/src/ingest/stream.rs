//! The streaming ingest of a bounded bake: frames are read a few at a time, validated with the
//! same per-file code and cross-frame checks as [`super::load_sequence`], and handed to a sink
//! in frame order over their own box, so nothing holds more than a few frames. The sequence's
//! layout (the union box for VDB) is known at the end.

use std::path::PathBuf;

use rayon::prelude::*;

use super::memory::FrameBox;
use super::union::{check_transform, load_vdb_frame, own_box, union_layout};
use super::{load_dense_frame, IngestError, IngestOptions, InputKind, Loaded, Sequence};

/// One frame as read: dense over its own box (`min`, `dims`; the whole grid for npy/raw,
/// `dims = [0; 3]` for an empty VDB grid), x fastest.
#[derive(Debug)]
pub struct OwnFrame {
    /// Frame index in the sequence.
    pub index: usize,
    /// Index coordinate of element 0 (`[0; 3]` for npy/raw).
    pub min: [i64; 3],
    pub dims: [usize; 3],
    pub data: Vec<f32>,
}

/// Reads `paths` (one kind, already checked by [`super::load_sequence`]'s rules: known kinds,
/// not mixed, at least `opts.min_frames`), `group` files at a time in parallel, and gives each
/// frame to `sink` in order. Returns the sequence's layout, sources and warnings with
/// `frames` empty (the sink had them). The first error in frame order is returned; the
/// sink's errors stop the scan.
pub fn scan_sequence<E: From<IngestError>>(
    paths: &[PathBuf],
    opts: &IngestOptions,
    group: usize,
    mut sink: impl FnMut(OwnFrame) -> Result<(), E>,
) -> Result<Sequence, E> {
    let kind = super::check_kinds(paths, opts)?;
    let first = &paths[0];
    let group = group.max(1);
    let mut seq = Sequence {
        dims: [0; 3],
        index_origin: [0; 3],
        voxel_size: [1.0; 3],
        translation: [0.0; 3],
        background: 0.0,
        frames: Vec::new(),
        sources: Vec::with_capacity(paths.len()),
        warnings: Vec::new(),
        union_box: None,
    };
    match kind {
        InputKind::Vdb => {
            let mut transform = None;
            let mut boxes: Vec<FrameBox> = Vec::with_capacity(paths.len());
            for (g, chunk) in paths.chunks(group).enumerate() {
                let loaded: Vec<_> = chunk.par_iter().map(|p| load_vdb_frame(p, opts)).collect();
                for (k, (r, path)) in loaded.into_iter().zip(chunk).enumerate() {
                    let Loaded {
                        source,
                        warnings,
                        body,
                    } = r?;
                    let t0 = transform.get_or_insert_with(|| body.transform.clone());
                    check_transform(first, t0, path, &body.transform)?;
                    seq.sources.push(source);
                    seq.warnings.extend(warnings);
                    let (min, dims, data) = match body.own {
                        Some(o) => (o.min, o.dims, o.data),
                        None => ([0; 3], [0; 3], Vec::new()),
                    };
                    boxes.push(if dims == [0; 3] {
                        None
                    } else {
                        own_box(min, dims)
                    });
                    let index = g * group + k;
                    sink(OwnFrame {
                        index,
                        min,
                        dims,
                        data,
                    })?;
                }
            }
            let u = union_layout(paths, &opts.grid, &boxes)?;
            let t = transform.expect("at least one frame");
            seq.dims = u.dims;
            seq.index_origin = u.min;
            seq.voxel_size = t.voxel_size;
            seq.translation = t.translation;
            seq.union_box = Some((u.min, u.max));
        }
        InputKind::Npy | InputKind::Raw => {
            let raw = super::raw_spec(kind, paths, opts)?;
            for (g, chunk) in paths.chunks(group).enumerate() {
                let loaded: Vec<_> = chunk
                    .par_iter()
                    .map(|p| load_dense_frame(p, raw, opts.clamp))
                    .collect();
                for (k, (r, path)) in loaded.into_iter().zip(chunk).enumerate() {
                    let Loaded {
                        source,
                        warnings,
                        body: (dims, data),
                    } = r?;
                    let index = g * group + k;
                    if index == 0 {
                        seq.dims = dims;
                    } else if dims != seq.dims {
                        return Err(IngestError::DimsMismatch {
                            first: first.clone(),
                            first_dims: seq.dims,
                            path: path.clone(),
                            dims,
                        }
                        .into());
                    }
                    seq.sources.push(source);
                    seq.warnings.extend(warnings);
                    sink(OwnFrame {
                        index,
                        min: [0; 3],
                        dims,
                        data,
                    })?;
                }
            }
        }
    }
    Ok(seq)
}

/// The index offset of an own box inside the union box starting at `union_lo` (`[0; 3]` for
/// npy/raw, whose own box is the grid).
pub fn offset_in_union(min: [i64; 3], union_lo: [i32; 3], dims: [usize; 3]) -> [usize; 3] {
    if dims == [0; 3] {
        return [0; 3];
    }
    [0, 1, 2].map(|a| (min[a] - i64::from(union_lo[a])) as usize)
}
