//! The sparse topology both writers share: the dense frame cut into 8³ leaves of the standard
//! 5-4-3 tree (leaf 8³ voxels, lower internal node 16³ leaves = 128³ voxels, upper internal node
//! 32³ lower nodes = 4096³ voxels), keeping only the leaves that hold an active voxel
//! (density > 0).
//!
//! Coordinates are VDB index coordinates `q = p + index_origin` of the package voxel `p`. The
//! in-node offsets follow OpenVDB's `LeafNode::coordToOffset` / `InternalNode::coordToOffset`
//! (openvdb/tree/LeafNode.h, InternalNode.h; NanoVDB.h uses the same): x slowest, z fastest,
//! `offset = (x' << 2·LOG2) | (y' << LOG2) | z'` of the child-relative coordinates. The dense
//! frame is x fastest (`idx = x + nx·(y + ny·z)`, FORMAT.md), so building a leaf transposes.

use rayon::prelude::*;

use crate::{Error, Frame};

/// Voxels per leaf (8³).
pub(crate) const LEAF_VOXELS: usize = 512;

/// The grids of a frame file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Grid {
    Density,
    Transmittance,
    Sky,
}

impl Grid {
    /// The grids `frame` writes, in file order.
    pub fn of(frame: &Frame<'_>) -> &'static [Grid] {
        if frame.sky_visibility.is_some() {
            &[Grid::Density, Grid::Transmittance, Grid::Sky]
        } else {
            &[Grid::Density, Grid::Transmittance]
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Grid::Density => crate::DENSITY_GRID,
            Grid::Transmittance => crate::TRANSMITTANCE_GRID,
            Grid::Sky => crate::SKY_GRID,
        }
    }
    /// 0 for density, 1 (unshadowed) for transmittance and sky visibility.
    pub fn background(self) -> f32 {
        match self {
            Grid::Density => 0.0,
            _ => 1.0,
        }
    }
}

/// One 8³ leaf: its origin (a multiple of 8), the active mask (bit `i` of word `i >> 6` is
/// voxel offset `i`) and every grid's values by voxel offset. Inactive voxels hold the grid's
/// background (0 for density, 1 for transmittance and sky visibility).
#[derive(Debug, Clone)]
pub(crate) struct Leaf {
    pub origin: [i32; 3],
    pub mask: [u64; 8],
    pub density: [f32; LEAF_VOXELS],
    pub transmittance: [f32; LEAF_VOXELS],
    /// All 1 when the frame has no sky visibility.
    pub sky: [f32; LEAF_VOXELS],
}

impl Leaf {
    pub fn values(&self, grid: Grid) -> &[f32; LEAF_VOXELS] {
        match grid {
            Grid::Density => &self.density,
            Grid::Transmittance => &self.transmittance,
            Grid::Sky => &self.sky,
        }
    }

    pub fn active(&self) -> u32 {
        self.mask.iter().map(|w| w.count_ones()).sum()
    }

    /// The active voxels in mask order: `(offset in the leaf, index-space coordinate)`, offset
    /// `i = x·64 + y·8 + z` of the leaf (OpenVDB's leaf layout, z fastest).
    pub fn active_voxels(&self) -> impl Iterator<Item = (usize, [i32; 3])> + '_ {
        self.mask.iter().enumerate().flat_map(move |(w, &word)| {
            let mut bits = word;
            std::iter::from_fn(move || {
                if bits == 0 {
                    return None;
                }
                let i = w * 64 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let q = [
                    self.origin[0] + (i >> 6) as i32,
                    self.origin[1] + ((i >> 3) & 7) as i32,
                    self.origin[2] + (i & 7) as i32,
                ];
                Some((i, q))
            })
        })
    }
}

/// Origin of the node of `log2_total` voxels per axis (3: leaf, 7: lower, 12: upper) holding `q`.
pub(crate) fn node_origin(q: [i32; 3], log2_total: u32) -> [i32; 3] {
    let m = !((1i32 << log2_total) - 1);
    [q[0] & m, q[1] & m, q[2] & m]
}

/// Offset of the child (of `log2_child` voxels per axis) holding `q` inside its parent of
/// `log2_dim` children per axis: `InternalNode::coordToOffset`.
pub(crate) fn child_offset(q: [i32; 3], log2_child: u32, log2_dim: u32) -> usize {
    let mask = (1i32 << (log2_child + log2_dim)) - 1;
    let c = |v: i32| ((v & mask) >> log2_child) as usize;
    (c(q[0]) << (2 * log2_dim)) | (c(q[1]) << log2_dim) | c(q[2])
}

/// The key that orders leaves as every reader walks them: root children by origin (x, then y,
/// then z: `Coord::operator<`, the order of OpenVDB's `RootNode` map and NanoVDB's sorted
/// tiles), then lower nodes by their offset in the upper node, then leaves by their offset in
/// the lower node.
pub(crate) fn tree_order(o: [i32; 3]) -> ([i32; 3], usize, usize) {
    (
        node_origin(o, 12),
        child_offset(o, 7, 5),
        child_offset(o, 3, 4),
    )
}

/// Consecutive runs of `leaves` (in tree order) that share the node of `log2_total` voxels
/// (7: lower nodes, 12: upper nodes).
pub(crate) fn runs(leaves: &[Leaf], log2_total: u32) -> Vec<std::ops::Range<usize>> {
    let mut out: Vec<std::ops::Range<usize>> = Vec::new();
    for (i, l) in leaves.iter().enumerate() {
        let key = node_origin(l.origin, log2_total);
        match out.last_mut() {
            Some(r) if node_origin(leaves[r.start].origin, log2_total) == key => r.end = i + 1,
            _ => out.push(i..i + 1),
        }
    }
    out
}

/// The active bounding box and count of a leaf list: `(min, max, count)`; `None` when empty.
pub(crate) fn active_bbox(leaves: &[Leaf]) -> Option<([i32; 3], [i32; 3], u64)> {
    let mut lo = [i32::MAX; 3];
    let mut hi = [i32::MIN; 3];
    let mut n = 0u64;
    for (_, q) in leaves.iter().flat_map(Leaf::active_voxels) {
        for a in 0..3 {
            lo[a] = lo[a].min(q[a]);
            hi[a] = hi[a].max(q[a]);
        }
        n += 1;
    }
    (n > 0).then_some((lo, hi, n))
}

/// Cuts `frame` into its non-empty leaves, in [`tree_order`]. Work is split over leaf columns
/// (rayon); each leaf reads 8 runs of 8 contiguous x voxels per (y, z) pair it covers.
pub(crate) fn build_leaves(frame: &Frame<'_>) -> Result<Vec<Leaf>, Error> {
    frame.check()?;
    let [nx, ny, nz] = frame.dims;
    let o = frame.index_origin;
    // The leaf grid covering q in [o, o + dims): origins from floor8(o) to floor8(o + dims - 1).
    let first = node_origin(o, 3);
    let last = node_origin(
        [
            o[0] + nx as i32 - 1,
            o[1] + ny as i32 - 1,
            o[2] + nz as i32 - 1,
        ],
        3,
    );
    let count = |a: usize| ((last[a] - first[a]) / 8 + 1) as usize;
    let (cx, cy, cz) = (count(0), count(1), count(2));
    let mut leaves: Vec<Leaf> = (0..cx * cy)
        .into_par_iter()
        .flat_map_iter(|col| {
            let (bx, by) = (col % cx, col / cx);
            (0..cz).filter_map(move |bz| {
                let origin = [
                    first[0] + 8 * bx as i32,
                    first[1] + 8 * by as i32,
                    first[2] + 8 * bz as i32,
                ];
                leaf_at(frame, origin)
            })
        })
        .collect();
    leaves.par_sort_unstable_by_key(|l| tree_order(l.origin));
    Ok(leaves)
}

/// The leaf at `origin`, or `None` when none of its voxels is active.
fn leaf_at(frame: &Frame<'_>, origin: [i32; 3]) -> Option<Leaf> {
    let [nx, ny, nz] = frame.dims;
    let o = frame.index_origin;
    // Package-voxel range of this leaf, clipped to the frame.
    let range = |a: usize, n: usize| {
        let lo = (origin[a] - o[a]).max(0) as usize;
        let hi = ((origin[a] + 8 - o[a]).max(0) as usize).min(n);
        lo..hi
    };
    let (xr, yr, zr) = (range(0, nx), range(1, ny), range(2, nz));
    let mut any = false;
    'scan: for z in zr.clone() {
        for y in yr.clone() {
            let row = &frame.density[(y + ny * z) * nx..][xr.clone()];
            if row.iter().any(|&d| d > 0.0) {
                any = true;
                break 'scan;
            }
        }
    }
    if !any {
        return None;
    }
    let mut leaf = Leaf {
        origin,
        mask: [0; 8],
        density: [0.0; LEAF_VOXELS],
        transmittance: [1.0; LEAF_VOXELS],
        sky: [1.0; LEAF_VOXELS],
    };
    for z in zr {
        let lz = (z as i32 + o[2] - origin[2]) as usize;
        for y in yr.clone() {
            let ly = (y as i32 + o[1] - origin[1]) as usize;
            let base = (y + ny * z) * nx;
            for x in xr.clone() {
                let d = frame.density[base + x];
                if d > 0.0 {
                    let lx = (x as i32 + o[0] - origin[0]) as usize;
                    let i = (lx << 6) | (ly << 3) | lz;
                    leaf.mask[i >> 6] |= 1 << (i & 63);
                    leaf.density[i] = d;
                    leaf.transmittance[i] = frame.transmittance[base + x];
                    if let Some(sky) = frame.sky_visibility {
                        leaf.sky[i] = sky[base + x];
                    }
                }
            }
        }
    }
    Some(leaf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_follow_openvdb() {
        // LeafNode<T,3>::coordToOffset: ((x & 7) << 6) + ((y & 7) << 3) + (z & 7).
        assert_eq!(child_offset([1, 2, 3], 0, 3), (1 << 6) | (2 << 3) | 3);
        // Lower node (LOG2DIM 4, children 8³): ((x & 127) >> 3) << 8 | ...
        assert_eq!(child_offset([8, 16, 127], 3, 4), (1 << 8) | (2 << 4) | 15);
        // Upper node (LOG2DIM 5, children 128³).
        assert_eq!(child_offset([-1, 128, 0], 7, 5), (31 << 10) | (1 << 5));
        assert_eq!(node_origin([-1, 7, 8], 3), [-8, 0, 8]);
        assert_eq!(node_origin([-1, 4095, 4096], 12), [-4096, 0, 4096]);
    }

    #[test]
    fn leaves_cover_exactly_the_active_voxels() {
        let dims = [11, 9, 17];
        let n = dims.iter().product::<usize>();
        let mut density = vec![0.0f32; n];
        let trans: Vec<f32> = (0..n).map(|i| i as f32 / n as f32).collect();
        for &(x, y, z) in &[(0, 0, 0), (10, 8, 16), (5, 3, 9), (7, 0, 8)] {
            density[x + 11 * (y + 9 * z)] = 0.5 + x as f32;
        }
        let frame = Frame {
            dims,
            index_origin: [-3, 5, 100],
            index_to_world: crate::identity(),
            density: &density,
            transmittance: &trans,
            sky_visibility: None,
        };
        let leaves = build_leaves(&frame).unwrap();
        let (lo, hi, count) = active_bbox(&leaves).unwrap();
        assert_eq!(count, 4);
        assert_eq!((lo, hi), ([-3, 5, 100], [7, 13, 116]));
        assert!(leaves
            .windows(2)
            .all(|w| tree_order(w[0].origin) < tree_order(w[1].origin)));
        for l in &leaves {
            for i in 0..LEAF_VOXELS {
                let q = [
                    l.origin[0] + (i >> 6) as i32,
                    l.origin[1] + ((i >> 3) & 7) as i32,
                    l.origin[2] + (i & 7) as i32,
                ];
                let p = [q[0] + 3, q[1] - 5, q[2] - 100];
                let on = l.mask[i >> 6] >> (i & 63) & 1 == 1;
                if on {
                    let idx = p[0] as usize + 11 * (p[1] as usize + 9 * p[2] as usize);
                    assert_eq!(l.density[i], density[idx]);
                    assert_eq!(l.transmittance[i], trans[idx]);
                } else {
                    assert_eq!((l.density[i], l.transmittance[i]), (0.0, 1.0));
                }
            }
        }
    }
}
