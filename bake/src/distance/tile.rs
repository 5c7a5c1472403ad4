//! The tile-pair kernel of [`super::distance_matrix`] and [`super::distance_block`]: one task's
//! partial sums over a voxel range, cache-blocked over voxels, with the register-blocked 4×2
//! micro-kernel inlined into it (the layout constants are the parent module's).

use super::*;

/// Partial sums of one tile pair (the frames `rows` × `cols` of `frames`, at most TILE each, the
/// same range or `rows` entirely before `cols`) over the vector-kernel voxel range `range`
/// (multiples of SUB) plus the scalar voxel range `tail`. Returns TILE×TILE sums, pair (i, j) at
/// (i − rows.start)·TILE + j − cols.start; entries with i ≥ j or outside the ranges are zero.
/// With `scan`, also the [`magnitude_bits`] of the `rows` frames over both voxel ranges (else 0).
///
/// A [`cloudloop_isa::Kernel`]: compiled for every ISA (the micro-kernel is inlined into it), the
/// same operations in the same order on each, so D is bit-identical on every path.
pub(super) struct TilePartial<'a> {
    pub(super) frames: &'a [&'a [f32]],
    pub(super) rows: std::ops::Range<usize>,
    pub(super) cols: std::ops::Range<usize>,
    pub(super) range: std::ops::Range<usize>,
    pub(super) tail: std::ops::Range<usize>,
    /// The per-pair f64 lanes, reused from task to task by the same worker (`map_init`): a
    /// fresh 256 KiB buffer per task came from a fresh memory map, and its page faults, zeroing
    /// and unmapping (a TLB shootdown of the other cores) cost D about 1.1-1.2× (measured).
    pub(super) wide: &'a mut Vec<f64>,
    /// Scan the `rows` frames' values for the f32 kernel's range as the blocks go by.
    pub(super) scan: bool,
}

impl cloudloop_isa::Kernel for TilePartial<'_> {
    type Output = (Vec<f64>, u32);
    #[inline(always)]
    fn run(self) -> (Vec<f64>, u32) {
        tile_partial(self)
    }
}

#[inline(always)]
fn tile_partial(task: TilePartial<'_>) -> (Vec<f64>, u32) {
    let TilePartial {
        frames,
        rows,
        cols,
        range,
        tail,
        wide,
        scan,
    } = task;
    debug_assert!(rows.len() <= TILE && cols.len() <= TILE);
    let diagonal = rows == cols;
    let mut bits = 0u32;
    // Per pair, F64_LANES f64 lanes summed over the blocks (pair p's lanes at p·F64_LANES..);
    // reduced to one value per pair below, in lane order.
    wide.clear();
    wide.resize(TILE * TILE * F64_LANES, 0.0);

    // On a diagonal tile pair, the next block's rows are prefetched while this block is
    // computed, a few lines after each micro-tile: they arrive in L2 before the range scan and
    // the first micro-tiles touch them, where the rows used to stream in from memory with the
    // hardware prefetcher restarting at every 4 KiB row. (Off-diagonal pairs have twice the rows:
    // two blocks of them and the f64 lanes would not fit the 1 MiB L2 of the machines measured.)
    // A prefetch changes no value.
    let calls_per_block = (0..rows.len())
        .step_by(MR)
        .map(|iq| {
            (0..cols.len())
                .step_by(NR)
                .filter(|&jp| !skipped(diagonal, iq, jp))
                .count()
        })
        .sum::<usize>()
        .max(1);

    let mut start = range.start;
    while start < range.end {
        let end = (start + BLOCK).min(range.end);
        let next = end..(end + BLOCK).min(range.end);
        let next_lines = if diagonal {
            next.len().div_ceil(LINE)
        } else {
            0
        };
        let per_call = (rows.len() * next_lines).div_ceil(calls_per_block);
        let mut ahead = rows.clone().flat_map(|f| {
            let row = &frames[f][next.clone()];
            (0..next_lines).map(move |l| &row[l * LINE])
        });
        if scan {
            for i in rows.clone() {
                bits = bits.max(magnitude_bits(&frames[i][start..end]));
            }
        }
        for iq in (0..rows.len()).step_by(MR) {
            // Pad a partial micro-tile by repeating the last valid frame; padded results are dropped.
            let ri: [usize; MR] =
                std::array::from_fn(|k| rows.start + (iq + k).min(rows.len() - 1));
            let a: [&[f32]; MR] = std::array::from_fn(|k| &frames[ri[k]][start..end]);
            for jp in (0..cols.len()).step_by(NR) {
                if skipped(diagonal, iq, jp) {
                    continue;
                }
                let cj: [usize; NR] =
                    std::array::from_fn(|k| cols.start + (jp + k).min(cols.len() - 1));
                let b: [&[f32]; NR] = std::array::from_fn(|k| &frames[cj[k]][start..end]);
                let sums = micro_kernel(a, b);
                for v in ahead.by_ref().take(per_call) {
                    cloudloop_isa::prefetch(v);
                }
                // Every slot of the micro-tile, padded ones included (finite, dropped below).
                for (ki, row) in sums.chunks_exact(NR).enumerate() {
                    let at = ((iq + ki) * TILE + jp) * F64_LANES;
                    let dst = &mut wide[at..at + NR * F64_LANES];
                    for (d, &v) in dst.iter_mut().zip(row.as_flattened()) {
                        *d += v;
                    }
                }
            }
        }
        start = end;
    }

    let mut out = vec![0.0f64; TILE * TILE];
    for (ti, i) in rows.clone().enumerate() {
        for (tj, j) in cols.clone().enumerate() {
            if i < j {
                let p = ti * TILE + tj;
                out[p] = wide[p * F64_LANES..(p + 1) * F64_LANES].iter().sum();
            }
        }
    }

    if !tail.is_empty() {
        if scan {
            for i in rows.clone() {
                bits = bits.max(magnitude_bits(&frames[i][tail.clone()]));
            }
        }
        for (ti, i) in rows.clone().enumerate() {
            for (tj, j) in cols.clone().enumerate() {
                if i < j {
                    let mut sum = 0.0f64;
                    for (&x, &y) in frames[i][tail.clone()].iter().zip(&frames[j][tail.clone()]) {
                        let diff = f64::from(x) - f64::from(y);
                        sum += diff * diff;
                    }
                    out[ti * TILE + tj] += sum;
                }
            }
        }
    }
    (out, bits)
}

/// Whether the micro-tile of rows `iq..iq + MR` and columns `jp..jp + NR` is skipped: on a
/// diagonal tile pair, the micro-tiles without any pair i < j.
#[inline(always)]
fn skipped(diagonal: bool, iq: usize, jp: usize) -> bool {
    diagonal && jp + NR - 1 <= iq
}

/// Splits a sub-block of SUB voxels into TERMS lane rows of LANES voxels.
#[inline(always)]
fn split(block: &[f32]) -> [&[f32; LANES]; TERMS] {
    std::array::from_fn(|t| {
        block[t * LANES..(t + 1) * LANES]
            .try_into()
            .expect("sub-block of SUB voxels")
    })
}

#[inline(always)]
fn sq(x: f32, y: f32) -> f32 {
    let d = x - y;
    d * d
}

/// Register/L1-blocked kernel: `Σ_p (a_i(p) - b_j(p))²` for the MR×NR = 4×2 pairs over slices
/// whose common length is a multiple of SUB and at most BLOCK, as F64_LANES f64 lanes per pair.
///
/// Each sub-block of SUB voxels is viewed as TERMS rows of LANES voxels; lane `v` of a pair adds the
/// pairwise sum of its TERMS squared differences. The lane loop is a plain element-wise loop over
/// fixed-size arrays, which LLVM vectorises (4, 8 or 16 f32 per instruction), and the six input
/// rows are loaded once for all eight pairs. After FLUSH sub-blocks the f32 lanes are converted to
/// f64 and folded into F64_LANES f64 lanes (lane `l` adds f32 lanes `l, l + 8, l + 16, l + 24`
/// pairwise), so no f32 lane ever sums more than TERMS·FLUSH terms. Everything is element-wise
/// over fixed arrays, inlined into [`TilePartial`], so each ISA vectorises it with its own register
/// width (SSE2: 8 registers of 4 lanes per pair, AVX2: 4 of 8, AVX-512: 2 of 16) over the same
/// lanes, in the same order.
#[inline(always)]
fn micro_kernel(a: [&[f32]; MR], b: [&[f32]; NR]) -> [[f64; F64_LANES]; MR * NR] {
    let len = a[0].len();
    debug_assert!(len.is_multiple_of(SUB) && len <= BLOCK);
    let mut acc64 = [[0.0f64; F64_LANES]; MR * NR];
    let mut acc = [[0.0f32; LANES]; MR * NR];
    let mut pending = 0;
    let mut s = 0;
    while s < len {
        let [x0, x1, x2, x3] = a.map(|row| split(&row[s..s + SUB]));
        let [y0, y1] = b.map(|row| split(&row[s..s + SUB]));
        let [c0, c1, c2, c3, c4, c5, c6, c7] = &mut acc;
        for v in 0..LANES {
            macro_rules! add_terms {
                ($c:ident, $x:ident, $y:ident) => {
                    $c[v] += (sq($x[0][v], $y[0][v]) + sq($x[1][v], $y[1][v]))
                        + (sq($x[2][v], $y[2][v]) + sq($x[3][v], $y[3][v]));
                };
            }
            add_terms!(c0, x0, y0);
            add_terms!(c1, x0, y1);
            add_terms!(c2, x1, y0);
            add_terms!(c3, x1, y1);
            add_terms!(c4, x2, y0);
            add_terms!(c5, x2, y1);
            add_terms!(c6, x3, y0);
            add_terms!(c7, x3, y1);
        }
        s += SUB;
        pending += 1;
        if pending == FLUSH || s >= len {
            for (w, c) in acc64.iter_mut().zip(acc.iter_mut()) {
                flush(w, c);
            }
            pending = 0;
        }
    }
    acc64
}

/// Adds the f32 lanes `c` to the f64 lanes `w` (lane `l` gets `(c[l] + c[l+8]) + (c[l+16] +
/// c[l+24])`, in f64) and zeroes `c`. Element-wise over fixed arrays: the same operations on every
/// ISA.
#[inline(always)]
fn flush(w: &mut [f64; F64_LANES], c: &mut [f32; LANES]) {
    const { assert!(LANES == 4 * F64_LANES) };
    let q: [[f32; F64_LANES]; 4] = std::array::from_fn(|k| {
        c[k * F64_LANES..(k + 1) * F64_LANES]
            .try_into()
            .expect("LANES = 4 F64_LANES")
    });
    for l in 0..F64_LANES {
        w[l] +=
            (f64::from(q[0][l]) + f64::from(q[1][l])) + (f64::from(q[2][l]) + f64::from(q[3][l]));
    }
    *c = [0.0; LANES];
}
