//! The OpenVDB writer: one `.vdb` file (file format version 224, what OpenVDB 10 writes) holding
//! the `density` and `sun_transmittance` float grids of one frame (and `sky_visibility` when
//! the frame has one).
//!
//! Facts this module relies on, from the reference implementation
//! (AcademySoftwareFoundation/openvdb at v10.0.1, `openvdb/openvdb/...`); all numbers are
//! little-endian, strings are `u32` length + bytes (`io::writeString`):
//!
//! * Archive header (`io/Archive.cc`, `Archive::writeHeader`): `i64` magic `0x56444220`
//!   (`OPENVDB_MAGIC`, version.h), `u32` file version 224 (`OPENVDB_FILE_VERSION`,
//!   = `OPENVDB_FILE_VERSION_MULTIPASS_IO`), `u32` library major and minor (we write 10, 0),
//!   `u8` has-grid-offsets = 1, then the UUID as 36 ASCII characters (`os << mUuid`). Since
//!   version 222 there is no file-wide compression byte: compression is per grid.
//! * Then (`Archive::write`) the file-level `MetaMap` (`u32` count, here 0) and the `i32` grid
//!   count.
//! * Per grid (`Archive::writeGrid`, `io/GridDescriptor.cc`): the descriptor header — unique name,
//!   grid type (`Tree_float_5_4_3`, plus `_HalfFloat` when saved as half,
//!   `HALF_FLOAT_TYPENAME_SUFFIX`), instance parent name (empty) — and the `i64` grid, block and
//!   end positions (absolute file offsets; a reader seeks to the end position for the next
//!   descriptor). At the grid position: the `u32` compression flags (`io/Compression.h`:
//!   `COMPRESS_ZIP` 0x1, `COMPRESS_ACTIVE_MASK` 0x2), the grid's `MetaMap`, the transform, the
//!   topology; at the block position the leaf buffers; the end position follows them.
//! * Metadata (`Metadata.cc`, `MetaMap::writeMeta`): `u32` count, then per entry name, type name
//!   and `u32` value size + value, in name order (a `std::map`). Types used: `string`, `bool`
//!   (1 byte), `vec3i` (3 × `i32`), `int64`. Grid keys (`Grid.cc`): `class` = `fog volume`,
//!   `name`, `is_local_space`, `is_saved_as_half_float`, and the statistics
//!   `GridBase::addStatsMetadata` adds — `file_bbox_min`, `file_bbox_max` (active voxel bounding
//!   box, inclusive), `file_voxel_count` — plus `file_compression` (`compressionToString`: e.g.
//!   `zip + active values`). `file_mem_bytes` (an in-memory estimate of OpenVDB's own tree) is
//!   not written; readers treat every statistic as optional.
//! * Transform (`math/Transform.cc`, `Transform::write`): the map type name then the map
//!   (`math/Maps.h`). `ScaleTranslateMap::write` (and `UniformScaleTranslateMap`, which inherits
//!   it): six `Vec3d` — translation, scale, voxel size (|scale|), 1/scale, 1/scale², 1/(2·scale).
//!   `AffineMap::write`: a `Mat4d`, 16 doubles of OpenVDB's row-vector matrix
//!   (`world = (x, y, z, 1) · M`, translation in the last row): the transpose of our
//!   column-vector matrix.
//! * Topology (`tree/Tree.h` `writeTopology`: `i32` buffer count 1; `tree/RootNode.h`): background
//!   value (a `float` even for half grids, truncated to half), `u32` tile count (0), `u32` child
//!   count, then per child in `Coord` order (x, then y, then z) its `i32[3]` origin and topology.
//!   `tree/InternalNode.h` `writeTopology`: child mask, value mask (`util/NodeMasks.h`
//!   `NodeMask::save`: `SIZE/64` `u64` words, bit `i` in word `i >> 6`), the node's tile values
//!   through `io::writeCompressedValues`, then the children in offset order. `tree/LeafNode.h`
//!   `writeTopology`: the value mask only.
//! * Buffers (`LeafNode::writeBuffers`): per leaf, in topology order, the value mask again then
//!   its 512 values through `io::writeCompressedValues` (`io/Compression.h`): with
//!   `COMPRESS_ACTIVE_MASK`, a metadata byte — 0 = `NO_MASK_OR_INACTIVE_VALS`: every inactive
//!   value is the background and only the active values follow, in offset order — then the
//!   values (`writeData`; half grids: `HalfWriter`, 2-byte halves). With `COMPRESS_ZIP` the
//!   value bytes are `zipToStream`'d (`io/Compression.cc`): `i64` byte count then a zlib stream
//!   (`compress2`), or, when deflate does not make them smaller, `i64` −count then the raw
//!   bytes. Internal nodes have no active tiles and all-background inactive values, so their
//!   value arrays are a metadata byte 0 and an empty buffer.

use flate2::{Compress, Compression, FlushCompress, Status};
use rayon::prelude::*;
use std::hash::{Hash, Hasher};

use crate::sparse::{active_bbox, build_leaves, child_offset, node_origin, runs, Grid, Leaf};
use crate::{Error, Frame, GridTransform, VdbCodec, VdbOptions};

/// `OPENVDB_MAGIC` (version.h).
pub const MAGIC: i64 = 0x5644_4220;
/// The file format version written (`OPENVDB_FILE_VERSION` of OpenVDB 10).
pub const FILE_VERSION: u32 = 224;
/// The library version recorded in the header.
pub const LIBRARY_VERSION: (u32, u32) = (10, 0);
/// Tree type of a float grid with the standard 5-4-3 configuration.
pub const FLOAT_TREE: &str = "Tree_float_5_4_3";
/// `GridDescriptor`'s suffix for grids saved as half floats.
pub const HALF_SUFFIX: &str = "_HalfFloat";

const COMPRESS_ZIP: u32 = 0x1;
const COMPRESS_ACTIVE_MASK: u32 = 0x2;
/// `NO_MASK_OR_INACTIVE_VALS` of `io/Compression.h`.
const NO_MASK_OR_INACTIVE_VALS: u8 = 0;
/// `NO_MASK_AND_ALL_VALS`: every value follows.
const NO_MASK_AND_ALL_VALS: u8 = 6;

/// Encodes `frame` as a complete `.vdb` file into `out` (appended). Returns the number of
/// leaves and active voxels per grid.
pub fn encode(
    frame: &Frame<'_>,
    opts: VdbOptions,
    out: &mut Vec<u8>,
) -> Result<(usize, u64), Error> {
    let transform = GridTransform::of(frame)?;
    let leaves = build_leaves(frame)?;
    let start = out.len();
    put_i64(out, MAGIC);
    put_u32(out, FILE_VERSION);
    put_u32(out, LIBRARY_VERSION.0);
    put_u32(out, LIBRARY_VERSION.1);
    out.push(1); // has grid offsets
    let uuid_at = out.len();
    out.extend_from_slice(&[b'0'; 36]);
    put_u32(out, 0); // file-level metadata: none
    let grids = Grid::of(frame);
    put_i32(out, grids.len() as i32);
    for &g in grids {
        write_grid(out, start, g, &leaves, &transform, opts);
    }
    // A UUID derived from the content: the same frame gives the same file, different frames
    // (almost surely) different tags. Version-4 layout, lowercase hex (boost's `to_string`).
    let mut h = std::collections::hash_map::DefaultHasher::new();
    out[start..].hash(&mut h);
    let a = h.finish();
    a.rotate_left(17).hash(&mut h);
    let b = h.finish();
    let mut id = ((a as u128) << 64) | b as u128;
    id = (id & !(0xf << 76)) | (0x4 << 76); // version 4
    id = (id & !(0x3 << 62)) | (0x2 << 62); // variant 10xx
    let hex = format!("{id:032x}");
    let text = format!(
        "{}-{}-{}-{}-{}",
        &hex[0..8],
        &hex[8..12],
        &hex[12..16],
        &hex[16..20],
        &hex[20..32]
    );
    out[uuid_at..uuid_at + 36].copy_from_slice(text.as_bytes());
    let count = leaves.iter().map(|l| l.active() as u64).sum();
    Ok((leaves.len(), count))
}

#[allow(clippy::too_many_arguments)]
fn write_grid(
    out: &mut Vec<u8>,
    start: usize,
    grid: Grid,
    leaves: &[Leaf],
    transform: &GridTransform,
    opts: VdbOptions,
) {
    let (name, background) = (grid.name(), grid.background());
    let flags = COMPRESS_ACTIVE_MASK
        | match opts.codec {
            VdbCodec::Zip => COMPRESS_ZIP,
            VdbCodec::None => 0,
        };
    // Descriptor header and (patched) stream positions.
    put_str(out, name);
    let ty = if opts.half {
        format!("{FLOAT_TREE}{HALF_SUFFIX}")
    } else {
        FLOAT_TREE.to_owned()
    };
    put_str(out, &ty);
    put_str(out, "");
    let pos_at = out.len();
    out.extend_from_slice(&[0; 24]);
    let grid_pos = out.len() - start;
    put_u32(out, flags);
    write_metadata(out, name, leaves, opts, flags);
    write_transform(out, transform);

    // Topology.
    put_i32(out, 1); // buffer count
    let bg = if opts.half {
        half::f16::from_f32(background).to_f32()
    } else {
        background
    };
    put_f32(out, bg);
    put_u32(out, 0); // root tiles
    let uppers = runs(leaves, 12);
    put_u32(out, uppers.len() as u32);
    for upper in &uppers {
        let o = node_origin(leaves[upper.start].origin, 12);
        for v in o {
            put_i32(out, v);
        }
        let lowers = runs(&leaves[upper.clone()], 7);
        let mut child = vec![0u64; 32768 / 64];
        for r in &lowers {
            let i = child_offset(leaves[upper.start + r.start].origin, 7, 5);
            child[i >> 6] |= 1 << (i & 63);
        }
        write_internal_header(out, &child, background, opts, flags);
        for r in &lowers {
            let ls = &leaves[upper.start + r.start..upper.start + r.end];
            let mut child = [0u64; 4096 / 64];
            for l in ls {
                let i = child_offset(l.origin, 3, 4);
                child[i >> 6] |= 1 << (i & 63);
            }
            write_internal_header(out, &child, background, opts, flags);
            for l in ls {
                put_words(out, &l.mask);
            }
        }
    }

    // Buffers, encoded per leaf in parallel; one deflate state per worker, reset per buffer
    // (a fresh state per 2 KB leaf would cost more than compressing it).
    let block_pos = out.len() - start;
    let encoded: Vec<Vec<u8>> = leaves
        .par_iter()
        .map_init(zlib, |z, l| {
            let v = l.values(grid);
            leaf_buffer(z, l, v, opts, flags)
        })
        .collect();
    for b in &encoded {
        out.extend_from_slice(b);
    }
    let end_pos = out.len() - start;
    for (k, p) in [grid_pos, block_pos, end_pos].into_iter().enumerate() {
        out[pos_at + 8 * k..pos_at + 8 * k + 8].copy_from_slice(&(p as i64).to_le_bytes());
    }
}

/// An internal node's masks and its tile values (no active tiles; every inactive tile is the
/// background, the child slots hold 0 as `InternalNode::writeTopology` stores them).
///
/// Normally this is metadata byte 0 and an empty buffer, which `writeData` writes as nothing
/// (raw), or as an `i64` 0 (zip: `zipToStream` of 0 bytes). Half-float grids differ:
/// `HalfWriter::write` writes nothing at all for 0 values, even with zip, while vdb-rs 0.6
/// (our ingest) always reads the `i64` of a zipped buffer. For half + zip the node therefore
/// stores all its values (`NO_MASK_AND_ALL_VALS`), a zipped buffer both readers agree on.
fn write_internal_header(
    out: &mut Vec<u8>,
    child_mask: &[u64],
    background: f32,
    opts: VdbOptions,
    flags: u32,
) {
    put_words(out, child_mask);
    for _ in 0..child_mask.len() {
        put_u64(out, 0); // value mask: no active tiles
    }
    let zip = flags & COMPRESS_ZIP != 0;
    if opts.half && zip {
        out.push(NO_MASK_AND_ALL_VALS);
        let bg = half::f16::from_f32(background).to_le_bytes();
        let mut raw = Vec::with_capacity(child_mask.len() * 128);
        for &w in child_mask {
            for b in 0..64 {
                raw.extend_from_slice(if w >> b & 1 == 1 { &[0, 0] } else { &bg });
            }
        }
        put_zipped(&mut zlib(), out, &raw);
    } else {
        out.push(NO_MASK_OR_INACTIVE_VALS);
        if zip {
            put_i64(out, 0);
        }
    }
}

/// A zlib-format (`compress2`) deflate state, level 1 (OpenVDB reads any level).
fn zlib() -> Compress {
    Compress::new(Compression::fast(), true)
}

/// `zipToStream`: `i64` size + zlib stream when that is smaller, else `i64` −size + raw bytes.
fn put_zipped(z: &mut Compress, out: &mut Vec<u8>, raw: &[u8]) {
    z.reset();
    let size_at = out.len();
    put_i64(out, 0);
    let data_at = out.len();
    // Room for the raw size: a stream that does not fit is not smaller and is stored raw.
    out.reserve(raw.len());
    let done = matches!(
        z.compress_vec(raw, out, FlushCompress::Finish),
        Ok(Status::StreamEnd)
    );
    let zipped = out.len() - data_at;
    if done && zipped < raw.len() {
        out[size_at..data_at].copy_from_slice(&(zipped as i64).to_le_bytes());
    } else {
        out.truncate(size_at);
        put_i64(out, -(raw.len() as i64));
        out.extend_from_slice(raw);
    }
}

/// One leaf's buffer: value mask, metadata byte, its active values (zipped or raw).
fn leaf_buffer(
    z: &mut Compress,
    l: &Leaf,
    values: &[f32; 512],
    opts: VdbOptions,
    flags: u32,
) -> Vec<u8> {
    let mut raw = Vec::with_capacity(2048);
    for (w, &word) in l.mask.iter().enumerate() {
        let mut bits = word;
        while bits != 0 {
            let v = values[w * 64 + bits.trailing_zeros() as usize];
            bits &= bits - 1;
            if opts.half {
                raw.extend_from_slice(&half::f16::from_f32(v).to_le_bytes());
            } else {
                raw.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    let mut out = Vec::with_capacity(64 + 1 + 8 + raw.len());
    put_words(&mut out, &l.mask);
    out.push(NO_MASK_OR_INACTIVE_VALS);
    if flags & COMPRESS_ZIP != 0 {
        put_zipped(z, &mut out, &raw);
    } else {
        out.extend_from_slice(&raw);
    }
    out
}

fn write_metadata(out: &mut Vec<u8>, name: &str, leaves: &[Leaf], opts: VdbOptions, flags: u32) {
    // An empty grid's bounding box is OpenVDB's empty `CoordBBox` (min INT_MAX, max INT_MIN).
    let (lo, hi, count) = active_bbox(leaves).unwrap_or(([i32::MAX; 3], [i32::MIN; 3], 0));
    let compression = match flags & COMPRESS_ZIP {
        0 => "active values",
        _ => "zip + active values",
    };
    let vec3i = |v: [i32; 3]| v.iter().flat_map(|c| c.to_le_bytes()).collect::<Vec<u8>>();
    // In name order, as `std::map` stores them.
    let entries: [(&str, &str, Vec<u8>); 8] = [
        ("class", "string", b"fog volume".to_vec()),
        ("file_bbox_max", "vec3i", vec3i(hi)),
        ("file_bbox_min", "vec3i", vec3i(lo)),
        (
            "file_compression",
            "string",
            compression.as_bytes().to_vec(),
        ),
        (
            "file_voxel_count",
            "int64",
            (count as i64).to_le_bytes().to_vec(),
        ),
        ("is_local_space", "bool", vec![0]),
        ("is_saved_as_half_float", "bool", vec![opts.half as u8]),
        ("name", "string", name.as_bytes().to_vec()),
    ];
    put_u32(out, entries.len() as u32);
    for (key, ty, value) in entries {
        put_str(out, key);
        put_str(out, ty);
        put_u32(out, value.len() as u32);
        out.extend_from_slice(&value);
    }
}

fn write_transform(out: &mut Vec<u8>, t: &GridTransform) {
    match *t {
        GridTransform::ScaleTranslate { scale, translation } => {
            let uniform = scale[0] == scale[1] && scale[1] == scale[2];
            put_str(
                out,
                if uniform {
                    "UniformScaleTranslateMap"
                } else {
                    "ScaleTranslateMap"
                },
            );
            let inv = scale.map(|s| 1.0 / s);
            for v in [
                translation,
                scale,
                scale.map(f64::abs),
                inv,
                inv.map(|i| i * i),
                inv.map(|i| i / 2.0),
            ] {
                for c in v {
                    put_f64(out, c);
                }
            }
        }
        GridTransform::Affine(a) => {
            put_str(out, "AffineMap");
            // Row r of OpenVDB's row-vector matrix is column r of ours.
            for r in 0..4 {
                for row in &a {
                    put_f64(out, row[r]);
                }
            }
        }
    }
}

fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}
fn put_i32(out: &mut Vec<u8>, v: i32) {
    out.extend_from_slice(&v.to_le_bytes());
}
fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_le_bytes());
}
fn put_i64(out: &mut Vec<u8>, v: i64) {
    out.extend_from_slice(&v.to_le_bytes());
}
fn put_f32(out: &mut Vec<u8>, v: f32) {
    out.extend_from_slice(&v.to_le_bytes());
}
fn put_f64(out: &mut Vec<u8>, v: f64) {
    out.extend_from_slice(&v.to_le_bytes());
}
fn put_str(out: &mut Vec<u8>, s: &str) {
    put_u32(out, s.len() as u32);
    out.extend_from_slice(s.as_bytes());
}
fn put_words(out: &mut Vec<u8>, words: &[u64]) {
    for &w in words {
        put_u64(out, w);
    }
}
