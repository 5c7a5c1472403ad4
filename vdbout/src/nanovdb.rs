//! The NanoVDB writer: one `.nvdb` file holding the `density` and `sun_transmittance` float
//! grids of one frame, uncompressed, in the **32.4** layout (NanoVDB 32.4.2 of OpenVDB 10.0, what
//! Debian's `nanovdb_print` / `nanovdb_validate` read). NanoVDB 32.6 changed the file format;
//! this writer is pinned to 32.4 and says so in every file's version fields.
//!
//! Facts this module relies on, from AcademySoftwareFoundation/openvdb at v10.0.1
//! (`nanovdb/nanovdb/NanoVDB.h` unless named otherwise); all numbers little-endian, every node
//! 32-byte aligned (`NANOVDB_DATA_ALIGNMENT`):
//!
//! * File (`util/IO.h`): one segment — `Header` (16 B: `u64` magic `NANOVDB_MAGIC_NUMBER`
//!   "NanoVDB0", `u32` version, `u16` grid count, `u16` codec, 0 = `Codec::NONE`), then per grid a
//!   `MetaData` record (176 B: grid size, file size, name hash `stringHash` (h = h·67 + c +
//!   (h >> 56)), active voxel count, grid type, class, world bbox, index bbox, voxel size, name
//!   size incl. NUL, node counts leaf/lower/upper/1, tile counts, codec, padding, version)
//!   followed by the NUL-terminated name; then the grid buffers, each written as is
//!   (`Internal::write` with `Codec::NONE`).
//! * Version (`Version`): `major << 21 | minor << 10 | patch` = 32.4.2.
//! * Grid buffer: `[GridData 672 B][TreeData 64 B][RootData 64 B][root tiles 32 B each]
//!   [upper nodes][lower nodes][leaves]` — breadth-first (`GridFlags::IsBreadthFirst`).
//!   `GridData`: magic, checksum, version, flags (`HasBBox | HasMinMax | HasAverage |
//!   HasStdDeviation | IsBreadthFirst`), grid index 0 and count 1 (one grid per buffer), grid
//!   size, `name[256]`, `Map` (264 B: float 3×3 matrix, its inverse, translation, taper; then the
//!   same in double; matrices row-major with `world = M·ijk + t`, `matMult`), world bbox (the
//!   8 mapped corners of the index bbox with max + 1, `GridStats::process`), voxel size,
//!   `GridClass::FogVolume` (2), `GridType::Float` (1), blind data offset/count 0.
//! * `TreeData`: byte offsets from the tree to the first leaf, lower, upper node and the root;
//!   node counts (leaf, lower, upper); active tile counts (0); active voxel count.
//! * `RootData<float>`: index bbox (inclusive `Coord` min/max), table size, background, min,
//!   max, average, standard deviation; its `Tile`s (`USE_SINGLE_ROOT_KEY`: `u64` key
//!   `x >> 12 << 42 | y >> 12 << 21 | z >> 12` of the `u32` coordinates, `i64` child offset from
//!   the `RootData`, `u32` state, value). The root searches its tiles linearly (`probeTile`),
//!   so their order is free; we use the `Coord` order.
//! * `InternalData<float, 5|4>`: bbox, `u64` flags (bit 1: has active values,
//!   `GridStats`), value mask, child mask (`Mask<L>`: `u64` words), min, max, average, std dev,
//!   then 32-aligned `mTable` of 8-byte entries: `i64` child offset from the node, or the tile
//!   value (background). Sizes 270400 B (upper) and 33856 B (lower).
//! * `LeafData<float>`: `mBBoxMin` (active bbox min; the origin is `mBBoxMin & ~7`), `u8[3]`
//!   bbox extent, `u8` flags (bit 1: has bbox), value mask, min, max, average, std dev, then
//!   32-aligned `float[512]` values (inactive voxels hold the background). 2144 B.
//! * Checksum (`util/GridChecksum.h`, `ChecksumMode::Full`): low word = CRC-32 of the grid
//!   buffer from byte 16 to the end of the root tiles; high word = CRC-32 of the array of
//!   per-node CRC-32s (uppers, lowers, leaves in buffer order), each stored as an 8-byte
//!   `std::uint_fast32_t` (x86-64 Linux). An empty tree keeps the high word `0xffffffff`
//!   (`Partial`).

use rayon::prelude::*;

use crate::sparse::{build_leaves, child_offset, node_origin, runs, Grid, Leaf, LEAF_VOXELS};
use crate::{Error, Frame, GridTransform};

/// `NANOVDB_MAGIC_NUMBER` ("NanoVDB0").
pub const MAGIC: u64 = 0x3042_4456_6f6e_614e;
/// The NanoVDB version written: 32.4.2.
pub const VERSION: (u32, u32, u32) = (32, 4, 2);

const GRID_SIZE: usize = 672;
const TREE_SIZE: usize = 64;
const ROOT_SIZE: usize = 64;
const TILE_SIZE: usize = 32;
const UPPER_SIZE: usize = 270_400;
const LOWER_SIZE: usize = 33_856;
const LEAF_SIZE: usize = 2144;
/// Offset of `mTable` in `InternalData<float, 5>` and `<float, 4>`.
const UPPER_TABLE: usize = 8256;
const LOWER_TABLE: usize = 1088;
/// `GridFlags`.
const HAS_BBOX: u32 = 1 << 1;
const HAS_MIN_MAX: u32 = 1 << 2;
const HAS_AVERAGE: u32 = 1 << 3;
const HAS_STD_DEVIATION: u32 = 1 << 4;
const IS_BREADTH_FIRST: u32 = 1 << 5;
const GRID_CLASS_FOG_VOLUME: u32 = 2;
const GRID_TYPE_FLOAT: u32 = 1;
const CRC_EMPTY: u32 = 0xffff_ffff;

fn version_word() -> u32 {
    VERSION.0 << 21 | VERSION.1 << 10 | VERSION.2
}

/// `io::stringHash`.
pub fn string_hash(s: &str) -> u64 {
    s.bytes().fold(0u64, |h, c| {
        let overflow = h >> 56;
        h.wrapping_mul(67).wrapping_add(c as u64 + overflow)
    })
}

/// Running statistics of active values and their index bbox.
#[derive(Debug, Clone, Copy)]
struct Stats {
    lo: [i32; 3],
    hi: [i32; 3],
    min: f32,
    max: f32,
    sum: f64,
    sum2: f64,
    n: u64,
}

impl Stats {
    fn new() -> Stats {
        Stats {
            lo: [i32::MAX; 3],
            hi: [i32::MIN; 3],
            min: f32::MAX,
            max: f32::MIN,
            sum: 0.0,
            sum2: 0.0,
            n: 0,
        }
    }
    fn add(&mut self, q: [i32; 3], v: f32) {
        self.lo = std::array::from_fn(|a| self.lo[a].min(q[a]));
        self.hi = std::array::from_fn(|a| self.hi[a].max(q[a]));
        self.min = self.min.min(v);
        self.max = self.max.max(v);
        self.sum += v as f64;
        self.sum2 += v as f64 * v as f64;
        self.n += 1;
    }
    fn merge(&mut self, o: &Stats) {
        for a in 0..3 {
            self.lo[a] = self.lo[a].min(o.lo[a]);
            self.hi[a] = self.hi[a].max(o.hi[a]);
        }
        self.min = self.min.min(o.min);
        self.max = self.max.max(o.max);
        self.sum += o.sum;
        self.sum2 += o.sum2;
        self.n += o.n;
    }
    fn avg_std(&self) -> (f32, f32) {
        if self.n == 0 {
            return (0.0, 0.0);
        }
        let mean = self.sum / self.n as f64;
        let var = (self.sum2 / self.n as f64 - mean * mean).max(0.0);
        (mean as f32, var.sqrt() as f32)
    }
    /// min, max, average, std dev (zeros when empty).
    fn put(&self, b: &mut [u8], at: usize) {
        let (avg, std) = self.avg_std();
        let (min, max) = if self.n == 0 {
            (0.0, 0.0)
        } else {
            (self.min, self.max)
        };
        for (k, v) in [min, max, avg, std].into_iter().enumerate() {
            put_f32(b, at + 4 * k, v);
        }
    }
    fn put_bbox(&self, b: &mut [u8], at: usize) {
        for a in 0..3 {
            put_i32(b, at + 4 * a, self.lo[a]);
            put_i32(b, at + 12 + 4 * a, self.hi[a]);
        }
    }
}

fn leaf_stats(l: &Leaf, values: &[f32; LEAF_VOXELS]) -> Stats {
    let mut s = Stats::new();
    for (i, q) in l.active_voxels() {
        s.add(q, values[i]);
    }
    s
}

/// Encodes `frame` as a complete `.nvdb` file into `out` (appended). Returns the number of
/// leaves and active voxels per grid.
pub fn encode(frame: &Frame<'_>, out: &mut Vec<u8>) -> Result<(usize, u64), Error> {
    let transform = GridTransform::of(frame)?;
    let leaves = build_leaves(frame)?;
    let kinds = Grid::of(frame);
    let grids: Vec<Vec<u8>> = kinds
        .iter()
        .map(|&g| grid_buffer(g, &leaves, &transform))
        .collect();
    // Segment header.
    out.extend_from_slice(&MAGIC.to_le_bytes());
    out.extend_from_slice(&version_word().to_le_bytes());
    out.extend_from_slice(&(grids.len() as u16).to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes()); // Codec::NONE
    for (name, g) in kinds.iter().map(|k| k.name()).zip(&grids) {
        let mut m = [0u8; 176];
        let size = g.len() as u64;
        put_u64(&mut m, 0, size); // grid size
        put_u64(&mut m, 8, size); // file size (uncompressed)
        put_u64(&mut m, 16, string_hash(name));
        m[24..32].copy_from_slice(&g[672 + 56..672 + 64]); // TreeData::mVoxelCount
        put_u32(&mut m, 32, GRID_TYPE_FLOAT);
        put_u32(&mut m, 36, GRID_CLASS_FOG_VOLUME);
        m[40..88].copy_from_slice(&g[560..608]); // world bbox
        m[88..112].copy_from_slice(&g[GRID_SIZE + TREE_SIZE..GRID_SIZE + TREE_SIZE + 24]); // index bbox
        m[112..136].copy_from_slice(&g[608..632]); // voxel size
        put_u32(&mut m, 136, name.len() as u32 + 1);
        m[140..152].copy_from_slice(&g[672 + 32..672 + 44]); // node counts leaf, lower, upper
        put_u32(&mut m, 152, 1); // one root
        m[156..168].copy_from_slice(&g[672 + 44..672 + 56]); // tile counts
                                                             // 168: codec NONE, 170: padding
        put_u32(&mut m, 172, version_word());
        out.extend_from_slice(&m);
        out.extend_from_slice(name.as_bytes());
        out.push(0);
    }
    for g in &grids {
        out.extend_from_slice(g);
    }
    let count = leaves.iter().map(|l| l.active() as u64).sum();
    Ok((leaves.len(), count))
}

/// One complete NanoVDB grid buffer.
fn grid_buffer(grid: Grid, leaves: &[Leaf], t: &GridTransform) -> Vec<u8> {
    let (name, background) = (grid.name(), grid.background());
    // Node lists in breadth-first order: uppers, lowers (ranges of leaves in tree order).
    let uppers = runs(leaves, 12);
    let lowers = runs(leaves, 7);
    let tiles = uppers.len();
    let root_at = GRID_SIZE + TREE_SIZE;
    let upper_at = root_at + ROOT_SIZE + TILE_SIZE * tiles;
    let lower_at = upper_at + UPPER_SIZE * uppers.len();
    let leaf_at = lower_at + LOWER_SIZE * lowers.len();
    let total = leaf_at + LEAF_SIZE * leaves.len();
    let mut b = vec![0u8; total];

    // Leaves (parallel: each writes its own 2144-byte slot).
    let leaf_stats: Vec<Stats> = b[leaf_at..]
        .par_chunks_mut(LEAF_SIZE)
        .zip(leaves.par_iter())
        .map(|(slot, l)| {
            let v = l.values(grid);
            let s = leaf_stats(l, v);
            for a in 0..3 {
                put_i32(slot, 4 * a, s.lo[a]);
                slot[12 + a] = (s.hi[a] - s.lo[a]) as u8;
            }
            slot[15] = 2; // has bbox
            for (k, &w) in l.mask.iter().enumerate() {
                put_u64(slot, 16 + 8 * k, w);
            }
            s.put(slot, 80);
            for (i, &x) in v.iter().enumerate() {
                let x = if l.mask[i >> 6] >> (i & 63) & 1 == 1 {
                    x
                } else {
                    background
                };
                put_f32(slot, 96 + 4 * i, x);
            }
            s
        })
        .collect();

    // Lower nodes.
    let mut lower_stats = Vec::with_capacity(lowers.len());
    for (k, r) in lowers.iter().enumerate() {
        let at = lower_at + LOWER_SIZE * k;
        let mut s = Stats::new();
        let mut child = [0u64; 64];
        for i in r.clone() {
            s.merge(&leaf_stats[i]);
            let n = child_offset(leaves[i].origin, 3, 4);
            child[n >> 6] |= 1 << (n & 63);
            let off = (leaf_at + LEAF_SIZE * i) as i64 - at as i64;
            put_i64(&mut b, at + LOWER_TABLE + 8 * n, off);
        }
        write_internal(&mut b, at, &s, &child, LOWER_TABLE, background);
        lower_stats.push(s);
    }

    // Upper nodes.
    let mut root_stats = Stats::new();
    let mut lower_k = 0;
    for (k, r) in uppers.iter().enumerate() {
        let at = upper_at + UPPER_SIZE * k;
        let mut s = Stats::new();
        let mut child = vec![0u64; 512];
        while lower_k < lowers.len() && lowers[lower_k].start < r.end {
            s.merge(&lower_stats[lower_k]);
            let n = child_offset(leaves[lowers[lower_k].start].origin, 7, 5);
            child[n >> 6] |= 1 << (n & 63);
            let off = (lower_at + LOWER_SIZE * lower_k) as i64 - at as i64;
            put_i64(&mut b, at + UPPER_TABLE + 8 * n, off);
            lower_k += 1;
        }
        write_internal(&mut b, at, &s, &child, UPPER_TABLE, background);
        root_stats.merge(&s);
        // Root tile.
        let o = node_origin(leaves[r.start].origin, 12);
        let tile = root_at + ROOT_SIZE + TILE_SIZE * k;
        let key = ((o[0] as u32 >> 12) as u64) << 42
            | ((o[1] as u32 >> 12) as u64) << 21
            | (o[2] as u32 >> 12) as u64;
        put_u64(&mut b, tile, key);
        put_i64(&mut b, tile + 8, (at - root_at) as i64);
        // state 0, value 0 (a child tile).
    }

    // Root.
    root_stats.put_bbox(&mut b, root_at);
    put_u32(&mut b, root_at + 24, tiles as u32);
    put_f32(&mut b, root_at + 28, background);
    root_stats.put(&mut b, root_at + 32);

    // Tree.
    let tree = GRID_SIZE;
    let first = |count: usize, at: usize| if count > 0 { (at - tree) as u64 } else { 0 };
    put_u64(&mut b, tree, first(leaves.len(), leaf_at));
    put_u64(&mut b, tree + 8, first(lowers.len(), lower_at));
    put_u64(&mut b, tree + 16, first(uppers.len(), upper_at));
    put_u64(&mut b, tree + 24, (root_at - tree) as u64);
    put_u32(&mut b, tree + 32, leaves.len() as u32);
    put_u32(&mut b, tree + 36, lowers.len() as u32);
    put_u32(&mut b, tree + 40, uppers.len() as u32);
    // 44..56: active tile counts, all 0.
    put_u64(&mut b, tree + 56, root_stats.n);

    // Grid.
    put_u64(&mut b, 0, MAGIC);
    put_u32(&mut b, 16, version_word());
    let mut flags = IS_BREADTH_FIRST;
    if root_stats.n > 0 {
        flags |= HAS_BBOX | HAS_MIN_MAX | HAS_AVERAGE | HAS_STD_DEVIATION;
    }
    put_u32(&mut b, 20, flags);
    put_u32(&mut b, 24, 0); // grid index
    put_u32(&mut b, 28, 1); // grid count
    put_u64(&mut b, 32, total as u64);
    b[40..40 + name.len()].copy_from_slice(name.as_bytes());
    write_map(&mut b, 296, t);
    let m = t.matrix();
    let map = |p: [f64; 3]| -> [f64; 3] {
        std::array::from_fn(|r| m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3])
    };
    let (wlo, whi) = if root_stats.n == 0 {
        ([f64::MAX; 3], [-f64::MAX; 3])
    } else {
        let lo = root_stats.lo.map(f64::from);
        let hi = root_stats.hi.map(|v| v as f64 + 1.0);
        let mut wlo = [f64::MAX; 3];
        let mut whi = [-f64::MAX; 3];
        for c in 0..8 {
            let p = [
                if c & 1 == 0 { lo[0] } else { hi[0] },
                if c & 2 == 0 { lo[1] } else { hi[1] },
                if c & 4 == 0 { lo[2] } else { hi[2] },
            ];
            let w = map(p);
            for a in 0..3 {
                wlo[a] = wlo[a].min(w[a]);
                whi[a] = whi[a].max(w[a]);
            }
        }
        (wlo, whi)
    };
    for a in 0..3 {
        put_f64(&mut b, 560 + 8 * a, wlo[a]);
        put_f64(&mut b, 584 + 8 * a, whi[a]);
        let vs = (0..3).map(|r| m[r][a] * m[r][a]).sum::<f64>().sqrt();
        put_f64(&mut b, 608 + 8 * a, vs);
    }
    put_u32(&mut b, 632, GRID_CLASS_FOG_VOLUME);
    put_u32(&mut b, 636, GRID_TYPE_FLOAT);
    // 640..672: no blind data, padding.

    // Checksum (Full): head CRC, then CRC of the per-node CRCs (as 8-byte words).
    let head = crc32fast::hash(&b[16..upper_at]);
    let tail = if leaves.is_empty() {
        CRC_EMPTY
    } else {
        let mut nodes: Vec<(usize, usize)> = Vec::new();
        nodes.extend((0..uppers.len()).map(|k| (upper_at + UPPER_SIZE * k, UPPER_SIZE)));
        nodes.extend((0..lowers.len()).map(|k| (lower_at + LOWER_SIZE * k, LOWER_SIZE)));
        nodes.extend((0..leaves.len()).map(|k| (leaf_at + LEAF_SIZE * k, LEAF_SIZE)));
        let crcs: Vec<u8> = nodes
            .par_iter()
            .map(|&(at, n)| crc32fast::hash(&b[at..at + n]) as u64)
            .collect::<Vec<u64>>()
            .iter()
            .flat_map(|c| c.to_le_bytes())
            .collect();
        crc32fast::hash(&crcs)
    };
    put_u64(&mut b, 8, head as u64 | (tail as u64) << 32);
    b
}

/// An internal node's header (bbox, flags, masks, stats) and its non-child table entries.
fn write_internal(b: &mut [u8], at: usize, s: &Stats, child: &[u64], table: usize, bg: f32) {
    s.put_bbox(b, at);
    put_u64(b, at + 24, 2); // bit 1: has active values
    let words = child.len();
    // value mask (at + 32) stays 0: no active tiles.
    for (k, &w) in child.iter().enumerate() {
        put_u64(b, at + 32 + 8 * words + 8 * k, w);
    }
    s.put(b, at + 32 + 16 * words);
    for (k, &w) in child.iter().enumerate() {
        for bit in 0..64 {
            if w >> bit & 1 == 0 {
                put_f32(b, at + table + 8 * (64 * k + bit), bg);
            }
        }
    }
}

fn write_map(b: &mut [u8], at: usize, t: &GridTransform) {
    let m = t.matrix();
    let a = [
        [m[0][0], m[0][1], m[0][2]],
        [m[1][0], m[1][1], m[1][2]],
        [m[2][0], m[2][1], m[2][2]],
    ];
    let inv = invert3(&a);
    let vec = [m[0][3], m[1][3], m[2][3]];
    for r in 0..3 {
        for c in 0..3 {
            put_f32(b, at + 4 * (3 * r + c), a[r][c] as f32);
            put_f32(b, at + 36 + 4 * (3 * r + c), inv[r][c] as f32);
            put_f64(b, at + 88 + 8 * (3 * r + c), a[r][c]);
            put_f64(b, at + 160 + 8 * (3 * r + c), inv[r][c]);
        }
        put_f32(b, at + 72 + 4 * r, vec[r] as f32);
        put_f64(b, at + 232 + 8 * r, vec[r]);
    }
    put_f32(b, at + 84, 1.0); // taper
    put_f64(b, at + 256, 1.0);
}

fn invert3(a: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
    let c =
        |r0: usize, c0: usize, r1: usize, c1: usize| a[r0][c0] * a[r1][c1] - a[r0][c1] * a[r1][c0];
    [
        [
            c(1, 1, 2, 2) / det,
            -c(0, 1, 2, 2) / det,
            c(0, 1, 1, 2) / det,
        ],
        [
            -c(1, 0, 2, 2) / det,
            c(0, 0, 2, 2) / det,
            -c(0, 0, 1, 2) / det,
        ],
        [
            c(1, 0, 2, 1) / det,
            -c(0, 0, 2, 1) / det,
            c(0, 0, 1, 1) / det,
        ],
    ]
}

fn put_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}
fn put_i32(b: &mut [u8], at: usize, v: i32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}
fn put_f32(b: &mut [u8], at: usize, v: f32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}
fn put_u64(b: &mut [u8], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
fn put_i64(b: &mut [u8], at: usize, v: i64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
fn put_f64(b: &mut [u8], at: usize, v: f64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn invert3_inverts() {
        let a = [[2.0, 1.0, 0.0], [0.0, 3.0, 1.0], [1.0, 0.0, 4.0]];
        let i = invert3(&a);
        for r in 0..3 {
            for c in 0..3 {
                let v: f64 = (0..3).map(|k| a[r][k] * i[k][c]).sum();
                assert!((v - if r == c { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn string_hash_matches_nanovdb() {
        // h = h * 67 + c, no overflow for short names.
        assert_eq!(string_hash("ab"), 97 * 67 + 98);
        assert_eq!(string_hash(""), 0);
    }
}
