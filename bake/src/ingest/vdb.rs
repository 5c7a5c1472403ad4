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
//! * `read_grid::<f32>` does not check the grid's value type (a `vec3s` grid "reads" fine and
//!   yields garbage/nothing), so the descriptor's type name must be `Tree_float_5_4_3`
//!   (optionally with `_HalfFloat`); vdb-rs only implements the 5-4-3 tree.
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
//!   beyond [`super::MAX_FRAME_VOXELS`]), a nonzero background gives a warning (inactive voxels
//!   are read as 0).
//! * Only the `UniformScaleMap`, `UniformScaleTranslateMap` and `ScaleTranslateMap` transforms
//!   are supported by vdb-rs; others are refused before vdb-rs would panic on them.
//!
//! What remains out of our hands: a corrupt *compressed block* (length fields inside leaf data)
//! reaches vdb-rs's allocation and the Blosc C decoder. Truncation is safe (reads fail first).

use std::cell::{Cell, RefCell};
use std::fmt;
use std::io::Cursor;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::sync::Once;

use vdb_rs::{ParseError, VdbLevel, VdbReader};

use super::{alloc_zeroed, check_voxels, IngestError};

/// `OPENVDB_MAGIC` (0x56444220, "VDB " read as little-endian), stored as an int64.
const OPENVDB_MAGIC: u64 = 0x5644_4220;
/// File versions we accept: 222 (node-mask compression, OpenVDB 3.0) to 224 (OpenVDB 6 .. 11).
const MIN_VERSION: u32 = 222;
const MAX_VERSION: u32 = 224;
/// The only tree layout vdb-rs implements, for scalar floats.
const FLOAT_TREE: &str = "Tree_float_5_4_3";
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

/// The index-to-world transform of a grid.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Transform {
    pub map: String,
    pub voxel_size: [f64; 3],
    pub translation: [f64; 3],
}

impl Transform {
    /// Equal up to a relative 1e-9 (transforms of one simulation are bitwise equal in practice).
    pub fn same_as(&self, other: &Transform) -> bool {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
        (0..3).all(|i| {
            close(self.voxel_size[i], other.voxel_size[i])
                && close(self.translation[i], other.translation[i])
        })
    }
}

impl fmt::Display for Transform {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} (voxel size {:?}, translation {:?})",
            self.map, self.voxel_size, self.translation
        )
    }
}

/// Result of reading one grid.
#[derive(Debug)]
pub(super) struct VdbFrame {
    /// None when the grid has no active voxels or tiles.
    pub own: Option<OwnBox>,
    pub transform: Transform,
    /// The grid's background value (inactive voxels are read as 0; see the module docs).
    pub background: f32,
    pub warnings: Vec<String>,
}

/// Per-grid facts from our own parse of the descriptor and the grid's metadata.
#[derive(Debug, Clone)]
pub(super) struct GridDesc {
    pub name: String,
    pub type_name: String,
    pub instance_parent: String,
    /// Offset just past the grid's metadata (where the transform starts).
    pub after_meta: usize,
    pub half: bool,
    pub file_bbox: Option<([i32; 3], [i32; 3])>,
    pub file_voxel_count: Option<i64>,
}

/// The grid's transform and root-node header, which vdb-rs reads but partly discards.
#[derive(Debug, Clone)]
pub(super) struct RootInfo {
    pub transform: Transform,
    pub background: f32,
    /// Active root tiles: (minimum corner, value).
    pub active_tiles: Vec<([i32; 3], f32)>,
    pub children: u32,
}

/// Bounds-checked little-endian reader over the file bytes.
struct Rd<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> Rd<'a> {
    fn at(b: &'a [u8], pos: u64) -> Result<Self, String> {
        if pos > b.len() as u64 {
            return Err(format!(
                "offset {pos} points beyond the end of the file ({} bytes; truncated?)",
                b.len()
            ));
        }
        Ok(Rd {
            b,
            pos: pos as usize,
        })
    }
    fn left(&self) -> usize {
        self.b.len() - self.pos
    }
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        if self.left() < n {
            return Err(format!(
                "file ends inside {what} (offset {}, {n} bytes needed, {} left; truncated?)",
                self.pos,
                self.left()
            ));
        }
        let s = &self.b[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn arr<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N, what)?);
        Ok(a)
    }
    fn u8(&mut self, what: &str) -> Result<u8, String> {
        Ok(self.arr::<1>(what)?[0])
    }
    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.arr(what)?))
    }
    fn i32(&mut self, what: &str) -> Result<i32, String> {
        Ok(i32::from_le_bytes(self.arr(what)?))
    }
    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.arr(what)?))
    }
    fn f32(&mut self, what: &str) -> Result<f32, String> {
        Ok(f32::from_le_bytes(self.arr(what)?))
    }
    fn vec3d(&mut self, what: &str) -> Result<[f64; 3], String> {
        let mut v = [0.0; 3];
        for c in &mut v {
            *c = f64::from_le_bytes(self.arr(what)?);
        }
        Ok(v)
    }
    fn vec3i(&mut self, what: &str) -> Result<[i32; 3], String> {
        Ok([self.i32(what)?, self.i32(what)?, self.i32(what)?])
    }
    /// u32 length + bytes, each byte as one char (exactly as vdb-rs builds its names).
    fn string(&mut self, what: &str) -> Result<String, String> {
        let len = self.u32(what)? as usize;
        Ok(self.take(len, what)?.iter().map(|&c| c as char).collect())
    }
}

/// Metadata entries we use, from a metadata block (count, then name, type, byte size, value).
#[derive(Default)]
struct Meta {
    half: bool,
    bbox_min: Option<[i32; 3]>,
    bbox_max: Option<[i32; 3]>,
    voxel_count: Option<i64>,
}

fn read_meta(r: &mut Rd<'_>, what: &str) -> Result<Meta, String> {
    let count = r.u32(what)?;
    let mut meta = Meta::default();
    for _ in 0..count {
        let name = r.string(what)?;
        let ty = r.string(what)?;
        let len = r.u32(what)? as usize;
        let value = r.take(len, what)?;
        let mut v = Rd { b: value, pos: 0 };
        match (name.as_str(), ty.as_str(), len) {
            ("is_saved_as_half_float", "bool", 1) => meta.half = v.u8(what)? != 0,
            ("file_bbox_min", "vec3i", 12) => meta.bbox_min = Some(v.vec3i(what)?),
            ("file_bbox_max", "vec3i", 12) => meta.bbox_max = Some(v.vec3i(what)?),
            ("file_voxel_count", "int64", 8) => {
                meta.voxel_count = Some(i64::from_le_bytes(v.arr(what)?))
            }
            _ => {}
        }
        // vdb-rs reads these fixed-size types ignoring the stored size; refuse a mismatch so
        // it cannot get out of step.
        let fixed = match ty.as_str() {
            "bool" => Some(1),
            "int32" | "float" => Some(4),
            "int64" => Some(8),
            "vec3i" => Some(12),
            _ => None,
        };
        if fixed.is_some_and(|n| n != len) {
            return Err(format!(
                "metadata '{name}' of type {ty} has size {len}, expected {}",
                fixed.unwrap_or(0)
            ));
        }
    }
    Ok(meta)
}

/// Parses the archive header and all grid descriptors (with each grid's compression word and
/// metadata), validating every offset and length against the file size.
pub(super) fn parse_descriptors(b: &[u8]) -> Result<Vec<GridDesc>, String> {
    let mut r = Rd::at(b, 0)?;
    let magic = r
        .u64("the header")
        .map_err(|_| "not an OpenVDB file (shorter than its magic number)".to_owned())?;
    if magic != OPENVDB_MAGIC {
        return Err("not an OpenVDB file (magic number mismatch)".to_owned());
    }
    let version = r.u32("the header")?;
    if !(MIN_VERSION..=MAX_VERSION).contains(&version) {
        return Err(format!(
            "file format version {version} is not supported (supported: {MIN_VERSION} to {MAX_VERSION})"
        ));
    }
    let _library_major = r.u32("the header")?;
    let _library_minor = r.u32("the header")?;
    if r.u8("the header")? != 1 {
        return Err("file has no grid offsets (streamed archive); not supported".to_owned());
    }
    r.take(36, "the file UUID")?;
    read_meta(&mut r, "the file metadata")?;
    let count = r.u32("the grid count")?;
    let mut grids: Vec<GridDesc> = Vec::new();
    for i in 0..count {
        let what = format!("grid descriptor {i}");
        let name = r.string(&what)?;
        let type_name = r.string(&what)?;
        let instance_parent = r.string(&what)?;
        let grid_pos = r.u64(&what)?;
        let block_pos = r.u64(&what)?;
        let end_pos = r.u64(&what)?;
        let len = b.len() as u64;
        if !(grid_pos <= block_pos && block_pos <= end_pos && end_pos <= len) {
            return Err(format!(
                "grid '{name}': offsets {grid_pos}/{block_pos}/{end_pos} inconsistent or beyond \
                 the end of the file ({len} bytes; truncated?)"
            ));
        }
        let mut g = Rd::at(b, grid_pos)?;
        let what = format!("grid '{name}' header");
        let compression = g.u32(&what)?;
        if compression & !0x7 != 0 {
            return Err(format!(
                "grid '{name}': invalid compression flags {compression:#x}"
            ));
        }
        let meta = read_meta(&mut g, &what)?;
        if grids.iter().any(|d| d.name == name) {
            return Err(format!("two grids named '{name}'"));
        }
        let file_bbox = match (meta.bbox_min, meta.bbox_max) {
            (Some(lo), Some(hi)) => Some((lo, hi)),
            _ => None,
        };
        grids.push(GridDesc {
            name,
            type_name,
            instance_parent,
            after_meta: g.pos,
            half: meta.half,
            file_bbox,
            file_voxel_count: meta.voxel_count,
        });
        r = Rd::at(b, end_pos)?;
    }
    Ok(grids)
}

/// Parses a grid's transform and root-node header (background, root tiles, child count).
pub(super) fn parse_root(b: &[u8], desc: &GridDesc) -> Result<RootInfo, String> {
    let mut r = Rd::at(b, desc.after_meta as u64)?;
    let what = format!("grid '{}' transform", desc.name);
    let map = r.string(&what)?;
    let (voxel_size, translation) = match map.as_str() {
        "UniformScaleMap" => {
            let _scale = r.vec3d(&what)?;
            let voxel = r.vec3d(&what)?;
            for _ in 0..3 {
                r.vec3d(&what)?;
            }
            (voxel, [0.0; 3])
        }
        "UniformScaleTranslateMap" | "ScaleTranslateMap" => {
            let translation = r.vec3d(&what)?;
            let _scale = r.vec3d(&what)?;
            let voxel = r.vec3d(&what)?;
            for _ in 0..3 {
                r.vec3d(&what)?;
            }
            (voxel, translation)
        }
        other => {
            return Err(format!(
                "grid '{}': transform '{other}' is not supported by vdb-rs (supported: \
                 UniformScaleMap, UniformScaleTranslateMap, ScaleTranslateMap)",
                desc.name
            ))
        }
    };
    if !voxel_size.iter().all(|v| v.is_finite() && *v > 0.0)
        || !translation.iter().all(|v| v.is_finite())
    {
        return Err(format!(
            "grid '{}': invalid transform (voxel size {voxel_size:?}, translation {translation:?})",
            desc.name
        ));
    }
    let what = format!("grid '{}' root node", desc.name);
    let buffers = r.u32(&what)?;
    if buffers != 1 {
        return Err(format!(
            "grid '{}': {buffers} buffers per node; only 1 is supported",
            desc.name
        ));
    }
    let background = r.f32(&what)?;
    let tiles = r.u32(&what)?;
    let children = r.u32(&what)?;
    // A tile is 3 x i32 + f32 + u8 = 17 bytes.
    if (tiles as usize).saturating_mul(17) > r.left() {
        return Err(format!(
            "grid '{}': {tiles} root tiles do not fit in the file (truncated?)",
            desc.name
        ));
    }
    let mut active_tiles = Vec::new();
    for _ in 0..tiles {
        let origin = r.vec3i(&what)?;
        let value = r.f32(&what)?;
        if r.u8(&what)? != 0 {
            active_tiles.push((origin, value));
        }
    }
    Ok(RootInfo {
        transform: Transform {
            map,
            voxel_size,
            translation,
        },
        background,
        active_tiles,
        children,
    })
}

thread_local! {
    /// Set while [`guarded`] runs on this thread: the panic hook then records instead of prints.
    static QUIET: Cell<bool> = const { Cell::new(false) };
    /// The last panic message recorded by the quiet hook on this thread.
    static LAST_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

static HOOK: Once = Once::new();

/// Installs (once per process) a panic hook that defers to the previous hook unless the
/// panicking thread is inside [`guarded`], where it records the message and location instead.
fn install_quiet_hook() {
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let quiet = QUIET.try_with(Cell::get).unwrap_or(false);
            if !quiet {
                previous(info);
                return;
            }
            let payload = info.payload();
            let msg = payload
                .downcast_ref::<&str>()
                .copied()
                .or_else(|| payload.downcast_ref::<String>().map(String::as_str))
                .unwrap_or("(non-string panic payload)");
            let text = match info.location() {
                Some(l) => format!("{msg} (at {}:{})", l.file(), l.line()),
                None => msg.to_owned(),
            };
            let _ = LAST_PANIC.try_with(|p| *p.borrow_mut() = Some(text));
        }));
    });
}

/// Runs `f` (a call into `library`), turning a panic into `Err(message)` without printing it.
pub(super) fn guarded<T>(library: &str, f: impl FnOnce() -> T) -> Result<T, String> {
    install_quiet_hook();
    let was_quiet = QUIET.with(|q| q.replace(true));
    let result = catch_unwind(AssertUnwindSafe(f));
    QUIET.with(|q| q.set(was_quiet));
    result.map_err(|payload| {
        let recorded = LAST_PANIC.with(|p| p.borrow_mut().take());
        let text = recorded
            .or_else(|| payload.downcast_ref::<&str>().map(|s| (*s).to_owned()))
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "(non-string panic payload)".to_owned());
        format!("{library} panicked: {text}")
    })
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

/// Reads the float grid `grid` of an in-memory VDB file into a dense box over its own active
/// voxels and tiles (no value validation here; see `super::validate_values`).
pub(super) fn read_float_grid(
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
    if base_type != FLOAT_TREE {
        if base_type.starts_with("Tree_float_") {
            return Err(vdb_err(format!(
                "grid '{grid}' is a float grid with tree layout '{}', but vdb-rs only reads {FLOAT_TREE}",
                desc.type_name
            )));
        }
        return Err(IngestError::NotFloatGrid {
            path: path.to_path_buf(),
            grid: grid.to_owned(),
            type_name: desc.type_name.clone(),
        });
    }
    if half_by_type != desc.half {
        return Err(vdb_err(format!(
            "grid '{grid}': type '{}' disagrees with its is_saved_as_half_float metadata ({})",
            desc.type_name, desc.half
        )));
    }
    if !desc.instance_parent.is_empty() {
        return Err(vdb_err(format!(
            "grid '{grid}' is an instance sharing the tree of grid '{}'; instanced grids are not supported",
            desc.instance_parent
        )));
    }
    let root = parse_root(bytes, desc).map_err(vdb_err)?;

    let read = guarded(
        "vdb-rs",
        || -> Result<(Option<OwnBox>, u64), IngestError> {
            let mut reader =
                VdbReader::new(Cursor::new(bytes)).map_err(|e| vdb_err(describe(&e)))?;
            let g = reader
                .read_grid::<f32>(grid)
                .map_err(|e| vdb_err(describe(&e)))?;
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
        },
    );
    let (own, active) = read.map_err(vdb_err)??;

    let mut warnings = Vec::new();
    if root.background != 0.0 {
        warnings.push(format!(
            "{}: grid '{grid}' has background value {}; inactive voxels are read as 0",
            path.display(),
            root.background
        ));
    }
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
        background: root.background,
        warnings,
    })
}
