//! Our own parse of the parts of an OpenVDB file that vdb-rs checks too little or discards: the
//! archive header, the grid descriptors, each grid's metadata, its transform and its root-node
//! header. Every offset and length is checked against the file size before it is used; nothing
//! here calls vdb-rs, and nothing here can panic on hostile bytes.

use std::fmt;

/// `OPENVDB_MAGIC` (0x56444220, "VDB " read as little-endian), stored as an int64.
const OPENVDB_MAGIC: u64 = 0x5644_4220;
/// File versions we accept: 222 (node-mask compression, OpenVDB 3.0) to 224 (OpenVDB 6 .. 11).
const MIN_VERSION: u32 = 222;
const MAX_VERSION: u32 = 224;

/// The index-to-world transform of a grid.
#[derive(Debug, Clone, PartialEq)]
pub(in crate::ingest) struct Transform {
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
/// Per-grid facts from our own parse of the descriptor and the grid's metadata.
#[derive(Debug, Clone)]
pub(in crate::ingest) struct GridDesc {
    pub name: String,
    pub type_name: String,
    pub instance_parent: String,
    /// Offset of the descriptor's three u64 offsets (grid, blocks, end) in the file header.
    pub offsets_at: usize,
    /// Offset just past the grid's metadata (where the transform starts).
    pub after_meta: usize,
    /// Offset of the grid's leaf data blocks (behind the topology).
    pub block_pos: u64,
    /// The grid's compression flags (zip 0x1, active mask 0x2, blosc 0x4).
    pub compression: u32,
    pub half: bool,
    pub file_bbox: Option<([i32; 3], [i32; 3])>,
    pub file_voxel_count: Option<i64>,
}

/// The grid's transform and root-node header, which vdb-rs reads but partly discards.
#[derive(Debug, Clone)]
pub(in crate::ingest) struct RootInfo {
    pub transform: Transform,
    pub background: f32,
    /// Active root tiles: (minimum corner, value).
    pub active_tiles: Vec<([i32; 3], f32)>,
    pub children: u32,
    /// Byte range of the root header from its buffer count to the end of its tiles (the
    /// children follow).
    pub header_span: (usize, usize),
}

/// Width of a scalar grid's values in the file: 4 (`float`) or 8 (`double`, converted to f32).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(in crate::ingest) enum ValueWidth {
    F32,
    F64,
}

/// Bounds-checked little-endian reader over the file bytes.
pub(super) struct Rd<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> Rd<'a> {
    pub(super) fn at(b: &'a [u8], pos: u64) -> Result<Self, String> {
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
    pub(super) fn pos(&self) -> usize {
        self.pos
    }
    pub(super) fn left(&self) -> usize {
        self.b.len() - self.pos
    }
    pub(super) fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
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
    pub(super) fn u8(&mut self, what: &str) -> Result<u8, String> {
        Ok(self.arr::<1>(what)?[0])
    }
    pub(super) fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.arr(what)?))
    }
    fn i32(&mut self, what: &str) -> Result<i32, String> {
        Ok(i32::from_le_bytes(self.arr(what)?))
    }
    pub(super) fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.arr(what)?))
    }
    fn f32(&mut self, what: &str) -> Result<f32, String> {
        Ok(f32::from_le_bytes(self.arr(what)?))
    }
    /// A scalar value of the given width, as f64 (exact for both).
    fn value(&mut self, width: ValueWidth, what: &str) -> Result<f64, String> {
        Ok(match width {
            ValueWidth::F32 => f64::from(self.f32(what)?),
            ValueWidth::F64 => f64::from_le_bytes(self.arr(what)?),
        })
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
pub(in crate::ingest) fn parse_descriptors(b: &[u8]) -> Result<Vec<GridDesc>, String> {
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
        let offsets_at = r.pos;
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
            offsets_at,
            after_meta: g.pos,
            block_pos,
            compression,
            half: meta.half,
            file_bbox,
            file_voxel_count: meta.voxel_count,
        });
        r = Rd::at(b, end_pos)?;
    }
    Ok(grids)
}

/// Converts a value read as f64 to the f32 we compute in, refusing one beyond the f32 range
/// (a finite double that would become infinite).
pub(in crate::ingest) fn to_f32(v: f64) -> Result<f32, f64> {
    let f = v as f32;
    if v.is_finite() && !f.is_finite() {
        Err(v)
    } else {
        Ok(f)
    }
}

/// Parses a grid's transform and root-node header (background, root tiles, child count), with
/// values `width` bytes wide.
pub(in crate::ingest) fn parse_root(
    b: &[u8],
    desc: &GridDesc,
    width: ValueWidth,
) -> Result<RootInfo, String> {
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
    let header_start = r.pos;
    let buffers = r.u32(&what)?;
    if buffers != 1 {
        return Err(format!(
            "grid '{}': {buffers} buffers per node; only 1 is supported",
            desc.name
        ));
    }
    let range = |v: f64, what: &str| {
        to_f32(v).map_err(|v| {
            format!(
                "grid '{}': {what} {v:e} is beyond the f32 range (largest {:e})",
                desc.name,
                f32::MAX
            )
        })
    };
    let background = range(r.value(width, &what)?, "background value")?;
    let tiles = r.u32(&what)?;
    let children = r.u32(&what)?;
    // A tile is 3 x i32 + value + u8 = 17 or 21 bytes.
    let tile_bytes = match width {
        ValueWidth::F32 => 17,
        ValueWidth::F64 => 21,
    };
    if (tiles as usize).saturating_mul(tile_bytes) > r.left() {
        return Err(format!(
            "grid '{}': {tiles} root tiles do not fit in the file (truncated?)",
            desc.name
        ));
    }
    let mut active_tiles = Vec::new();
    for _ in 0..tiles {
        let origin = r.vec3i(&what)?;
        let value = r.value(width, &what)?;
        if r.u8(&what)? != 0 {
            active_tiles.push((origin, range(value, "root tile value")?));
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
        header_span: (header_start, r.pos),
    })
}
