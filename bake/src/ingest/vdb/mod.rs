//! OpenVDB frames via `vdb-rs` 0.6, made safe for untrusted files.
//!
//! What vdb-rs 0.6 does and does not do (read from its source), and what we do about it:
//!
//! * Its magic-number check is inverted (it compares against the byte-swapped magic), so any
//!   bytes pass; it `assert!`s, `todo!`s, `panic!`s (unknown transform maps) and indexes out of
//!   bounds on unexpected input, and sizes allocations from length fields in the file. So we
//!   first parse the archive header, the grid descriptors, the grid's metadata, transform and
//!   root-node header ourselves, with every length checked against the file size, and only
//!   then call vdb-rs — every call inside [`guarded`], which turns panics into errors and keeps
//!   the default panic hook quiet for them.
//! * `read_grid::<T>` does not check the grid's value type (a `vec3s` grid "reads" fine and
//!   yields garbage/nothing), so the descriptor's type name must be `Tree_float_5_4_3`
//!   (optionally with `_HalfFloat`) or `Tree_double_5_4_3`; vdb-rs only implements the 5-4-3
//!   tree.
//! * Half-precision grids: vdb-rs decodes leaf and internal-node values from f16 when the grid
//!   metadata has `is_saved_as_half_float = true`; we require that flag to agree with the
//!   `_HalfFloat` type-name suffix.
//! * Its iterator yields `(position, value, level)` per active *voxel* (`VdbLevel::Voxel`) and
//!   per active *tile*: `VdbLevel::Node3` is a tile stored in a Node4 covering one leaf's extent
//!   (8³ voxels), `VdbLevel::Node4` a tile stored in a Node5 covering 128³ voxels. The position
//!   is the tile's minimum corner (`origin + (local << child_total)`), in index space, as f32.
//!   We fill the whole extent `[p, p + e)`.
//! * It reads and **discards root-level tiles** (4096³ each) and the background value. Our own
//!   root-header parse keeps them: active root tiles become part of the data (and are then far
//!   beyond [`super::MAX_FRAME_VOXELS`]). A background other than 0 is refused: it is the
//!   density of all space outside the active voxels, which no bounded box can hold (a
//!   non-finite one is reported as a corrupt grid).
//! * It reads the root header's background and tile values as 4 bytes whatever the value type
//!   (below the root it honours the type). For `Tree_double_5_4_3` grids we parse the root
//!   header with 8-byte values ourselves and hand vdb-rs a copy of the file whose root header is
//!   re-encoded as vdb-rs reads it ([`float_root_view`]); values are converted to f32, and a
//!   double beyond the f32 range is an error naming the voxel. Double grids saved as half
//!   floats are refused (vdb-rs decodes half floats only into f32 grids).
//! * Only the `UniformScaleMap`, `UniformScaleTranslateMap` and `ScaleTranslateMap` transforms
//!   are supported by vdb-rs; others are refused before vdb-rs would panic on them.
//!
//! * It sizes allocations from the byte counts of compressed blocks and from Blosc headers; a
//!   corrupt count makes the allocation fail, which aborts the process (no guard catches it).
//!   `blocks` walks the topology and leaf data first and checks every such count against the
//!   file and the node it belongs to.
//!
//! What remains out of our hands: corrupt *compressed bytes* inside a block of the right size
//! reach the Blosc C decoder and zlib (which report errors; the sizes are checked).
//!
//! The header parse lives in `header` and the block-length walk in `blocks` (no vdb-rs in
//! either); this file is the only caller of vdb-rs, and every call goes through
//! [`super::guard::guarded`].

mod blocks;
mod header;

use std::io::Cursor;
use std::path::Path;

use vdb_rs::{ParseError, VdbLevel, VdbReader};

use super::guard::guarded;
use super::values::{alloc_zeroed, check_voxels};
use super::IngestError;
pub(super) use header::ValueWidth;
pub(super) use header::{parse_descriptors, parse_root, Transform};
use header::{to_f32, GridDesc, RootInfo};

/// The only tree layout vdb-rs implements, for scalar floats and doubles.
const FLOAT_TREE: &str = "Tree_float_5_4_3";
const DOUBLE_TREE: &str = "Tree_double_5_4_3";
const HALF_SUFFIX: &str = "_HalfFloat";
/// Extent (voxels per axis) of a root-level tile: 32 * 16 * 8.
const ROOT_TILE_EXTENT: i64 = 4096;
/// vdb-rs reports positions as f32: integers are exact up to 2^24.
const F32_EXACT: f32 = 16_777_216.0;

/// A frame densified over its own inclusive active bounding box.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct OwnBox {
    /// Index coordinate of element 0.
    pub min: [i64; 3],
    pub dims: [usize; 3],
    /// x fastest, inactive voxels 0.
    pub data: Vec<f32>,
}

/// Result of reading one grid.
#[derive(Debug)]
pub(super) struct VdbFrame {
    /// None when the grid has no active voxels or tiles.
    pub own: Option<OwnBox>,
    pub transform: Transform,
    pub warnings: Vec<String>,
}

fn describe(e: &ParseError) -> String {
    match e {
        ParseError::IoError(io) => {
            format!("vdb-rs: read failed: {io} (truncated or corrupt file?)")
        }
        other => format!("vdb-rs: {other}"),
    }
}

/// Side length of the cube an iterator item covers.
fn level_extent(level: VdbLevel) -> i64 {
    match level {
        VdbLevel::Voxel => 1,
        VdbLevel::Node3 => 8,
        VdbLevel::Node4 => 128,
    }
}

/// vdb-rs position (f32) → exact integer index coordinate.
fn index_coord(p: [f32; 3]) -> Result<[i64; 3], String> {
    let mut c = [0i64; 3];
    for a in 0..3 {
        let v = p[a];
        if !(v.is_finite() && v.abs() <= F32_EXACT && v.fract() == 0.0) {
            return Err(format!(
                "index coordinate {v} cannot be represented exactly (vdb-rs reports positions as f32)"
            ));
        }
        c[a] = v as i64;
    }
    Ok(c)
}

/// Inclusive bounding box accumulator in index space.
struct BBox {
    lo: [i64; 3],
    hi: [i64; 3],
}

impl BBox {
    fn new() -> Self {
        BBox {
            lo: [i64::MAX; 3],
            hi: [i64::MIN; 3],
        }
    }
    fn add_cube(&mut self, c: [i64; 3], e: i64) {
        for ((lo, hi), &v) in self.lo.iter_mut().zip(&mut self.hi).zip(&c) {
            *lo = (*lo).min(v);
            *hi = (*hi).max(v + e - 1);
        }
    }
    fn is_empty(&self) -> bool {
        self.lo[0] > self.hi[0]
    }
}

/// Sets the cube `[c, c + e)^3` of an own box to `v` (row slices, x fastest).
fn fill_cube(o: &mut OwnBox, c: [i64; 3], e: i64, v: f32) {
    let [nx, ny, _] = o.dims;
    let x0 = (c[0] - o.min[0]) as usize;
    let y0 = (c[1] - o.min[1]) as usize;
    let z0 = (c[2] - o.min[2]) as usize;
    let e = e as usize;
    for z in z0..z0 + e {
        for y in y0..y0 + e {
            let start = x0 + nx * (y + ny * z);
            o.data[start..start + e].fill(v);
        }
    }
}

/// The scalar value types we read: a descriptor type name without its `_HalfFloat` suffix.
fn value_width(base_type: &str) -> Option<ValueWidth> {
    match base_type {
        FLOAT_TREE => Some(ValueWidth::F32),
        DOUBLE_TREE => Some(ValueWidth::F64),
        _ => None,
    }
}

/// A copy of the file that vdb-rs reads correctly for a double grid: vdb-rs reads the root
/// header's background and tile values as 4 bytes whatever the value type (below the root it
/// honours the type), so the root header of `root` is re-encoded with a 4-byte zero
/// background and no tiles (we parsed those ourselves), and every grid offset behind it in the
/// descriptors moves by the bytes removed.
fn float_root_view(bytes: &[u8], grids: &[GridDesc], root: &RootInfo) -> Vec<u8> {
    let (start, end) = root.header_span;
    let mut header = Vec::with_capacity(16);
    header.extend(1u32.to_le_bytes());
    header.extend(0u32.to_le_bytes());
    header.extend(0u32.to_le_bytes());
    header.extend(root.children.to_le_bytes());
    let removed = (end - start - header.len()) as u64;
    let mut view = Vec::with_capacity(bytes.len() - removed as usize);
    view.extend_from_slice(&bytes[..start]);
    view.extend(header);
    view.extend_from_slice(&bytes[end..]);
    for d in grids {
        for k in 0..3 {
            let at = d.offsets_at + 8 * k;
            let mut w = [0u8; 8];
            w.copy_from_slice(&view[at..at + 8]);
            let off = u64::from_le_bytes(w);
            if off > start as u64 {
                view[at..at + 8].copy_from_slice(&(off - removed).to_le_bytes());
            }
        }
    }
    view
}

/// Pass 1 and 2 over a grid read by vdb-rs: the own box of its active voxels and tiles (and the
/// root tiles of our own parse), values converted to f32 (a double beyond the f32 range is an
/// error naming the voxel), and the active-voxel count.
fn densify<T: Copy + Into<f64>>(
    g: &vdb_rs::Grid<T>,
    root: &RootInfo,
    path: &Path,
    grid: &str,
) -> Result<(Option<OwnBox>, u64), IngestError> {
    let vdb_err = |message: String| IngestError::Vdb {
        path: path.to_path_buf(),
        message,
    };
    if g.tree.root_nodes.len() != root.children as usize {
        return Err(vdb_err(format!(
            "vdb-rs read {} root children of grid '{grid}', the root header says {}",
            g.tree.root_nodes.len(),
            root.children
        )));
    }
    // Pass 1: bounding box and active-voxel count (tiles count their whole extent).
    let mut bbox = BBox::new();
    let mut active: u64 = 0;
    for (p, _, level) in g.iter() {
        let c = index_coord(p.to_array()).map_err(vdb_err)?;
        let e = level_extent(level);
        bbox.add_cube(c, e);
        active += (e * e * e) as u64;
    }
    for (c, _) in &root.active_tiles {
        bbox.add_cube(c.map(i64::from), ROOT_TILE_EXTENT);
        active = active.saturating_add((ROOT_TILE_EXTENT as u64).pow(3));
    }
    if bbox.is_empty() {
        return Ok((None, 0));
    }
    let ext = [
        (bbox.hi[0] - bbox.lo[0] + 1) as u64,
        (bbox.hi[1] - bbox.lo[1] + 1) as u64,
        (bbox.hi[2] - bbox.lo[2] + 1) as u64,
    ];
    if bbox
        .lo
        .iter()
        .chain(&bbox.hi)
        .any(|&v| i32::try_from(v).is_err())
    {
        return Err(vdb_err(format!(
            "grid '{grid}': active box {:?}..{:?} leaves the i32 index range",
            bbox.lo, bbox.hi
        )));
    }
    let n = check_voxels(path, "the grid's active bounding box", ext)?;
    let mut own = OwnBox {
        min: bbox.lo,
        dims: [ext[0] as usize, ext[1] as usize, ext[2] as usize],
        data: alloc_zeroed(n, path)?,
    };
    // Pass 2: fill.
    for (c, v) in &root.active_tiles {
        fill_cube(&mut own, c.map(i64::from), ROOT_TILE_EXTENT, *v);
    }
    for (p, v, level) in g.iter() {
        let c = index_coord(p.to_array()).map_err(vdb_err)?;
        let v = to_f32(v.into()).map_err(|v| {
            vdb_err(format!(
                "grid '{grid}': value {v:e} at index {c:?} is beyond the f32 range (largest {:e})",
                f32::MAX
            ))
        })?;
        match level {
            VdbLevel::Voxel => {
                let [nx, ny, _] = own.dims;
                let x = (c[0] - own.min[0]) as usize;
                let y = (c[1] - own.min[1]) as usize;
                let z = (c[2] - own.min[2]) as usize;
                own.data[x + nx * (y + ny * z)] = v;
            }
            tile => fill_cube(&mut own, c, level_extent(tile), v),
        }
    }
    Ok((Some(own), active))
}

/// Reads the scalar (`float` or `double`) grid `grid` of an in-memory VDB file into a dense
/// f32 box over its own active voxels and tiles (no value validation here; see
/// `super::validate_values`). A non-zero background is refused (see the module docs).
pub(super) fn read_scalar_grid(
    path: &Path,
    bytes: &[u8],
    grid: &str,
) -> Result<VdbFrame, IngestError> {
    let vdb_err = |message: String| IngestError::Vdb {
        path: path.to_path_buf(),
        message,
    };
    let grids = parse_descriptors(bytes).map_err(vdb_err)?;
    let Some(desc) = grids.iter().find(|d| d.name == grid) else {
        let mut available: Vec<String> = grids.iter().map(|d| d.name.clone()).collect();
        available.sort();
        return Err(IngestError::MissingGrid {
            path: path.to_path_buf(),
            grid: grid.to_owned(),
            available,
        });
    };
    let half_by_type = desc.type_name.ends_with(HALF_SUFFIX);
    let base_type = desc
        .type_name
        .strip_suffix(HALF_SUFFIX)
        .unwrap_or(&desc.type_name);
    let Some(width) = value_width(base_type) else {
        if base_type.starts_with("Tree_float_") || base_type.starts_with("Tree_double_") {
            return Err(vdb_err(format!(
                "grid '{grid}' is a scalar grid with tree layout '{}', but vdb-rs only reads \
                 the 5-4-3 tree ({FLOAT_TREE}, {DOUBLE_TREE})",
                desc.type_name
            )));
        }
        return Err(IngestError::NotFloatGrid {
            path: path.to_path_buf(),
            grid: grid.to_owned(),
            type_name: desc.type_name.clone(),
        });
    };
    if half_by_type != desc.half {
        return Err(vdb_err(format!(
            "grid '{grid}': type '{}' disagrees with its is_saved_as_half_float metadata ({})",
            desc.type_name, desc.half
        )));
    }
    if width == ValueWidth::F64 && desc.half {
        return Err(vdb_err(format!(
            "grid '{grid}' is a double grid saved as half floats ('{}'); vdb-rs decodes half \
             floats only for float grids: re-save it without half-float compression",
            desc.type_name
        )));
    }
    if !desc.instance_parent.is_empty() {
        return Err(vdb_err(format!(
            "grid '{grid}' is an instance sharing the tree of grid '{}'; instanced grids are not supported",
            desc.instance_parent
        )));
    }
    let root = parse_root(bytes, desc, width).map_err(vdb_err)?;
    if !root.background.is_finite() {
        return Err(vdb_err(format!(
            "grid '{grid}' has a non-finite background value {}",
            root.background
        )));
    }
    if root.background != 0.0 {
        return Err(IngestError::NonZeroBackground {
            path: path.to_path_buf(),
            grid: grid.to_owned(),
            background: root.background,
        });
    }

    blocks::check_blocks(bytes, desc, &root, width).map_err(vdb_err)?;

    let read = match width {
        ValueWidth::F32 => guarded("vdb-rs", || -> Result<_, IngestError> {
            let mut reader =
                VdbReader::new(Cursor::new(bytes)).map_err(|e| vdb_err(describe(&e)))?;
            let g = reader
                .read_grid::<f32>(grid)
                .map_err(|e| vdb_err(describe(&e)))?;
            densify(&g, &root, path, grid)
        }),
        ValueWidth::F64 => {
            let view = float_root_view(bytes, &grids, &root);
            guarded("vdb-rs", || -> Result<_, IngestError> {
                let mut reader =
                    VdbReader::new(Cursor::new(&view[..])).map_err(|e| vdb_err(describe(&e)))?;
                let g = reader
                    .read_grid::<f64>(grid)
                    .map_err(|e| vdb_err(describe(&e)))?;
                densify(&g, &root, path, grid)
            })
        }
    };
    let (own, active) = read.map_err(vdb_err)??;

    let mut warnings = Vec::new();
    if let Some(expected) = desc.file_voxel_count {
        if u64::try_from(expected).ok() != Some(active) {
            warnings.push(format!(
                "{}: grid '{grid}': read {active} active voxels, file metadata says {expected}",
                path.display()
            ));
        }
    }
    if let (Some((lo, hi)), Some(o)) = (desc.file_bbox, &own) {
        let hi_read = [0, 1, 2].map(|a| o.min[a] + o.dims[a] as i64 - 1);
        if lo.map(i64::from) != o.min || hi.map(i64::from) != hi_read {
            warnings.push(format!(
                "{}: grid '{grid}': active box read {:?}..{:?}, file metadata says {lo:?}..{hi:?}; using the data",
                path.display(),
                o.min,
                hi_read
            ));
        }
    }
    Ok(VdbFrame {
        own,
        transform: root.transform,
        warnings,
    })
}
