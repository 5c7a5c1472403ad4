//! The sweep of [`super::optical_depth`] split into bands of voxel rows that run independently.
//!
//! The slices must be visited in order, so parallelising inside each slice costs a fork-join per
//! slice and phase (hundreds per frame), and every phase streams the whole slice's ray window
//! through the cache. Instead, each band owns a contiguous range `v0..v1` of voxel rows (in-slice
//! axis v) and sweeps all slices on its own, with private buffers: per slice it gathers the slice
//! rows its rays sample, advances the rays it needs and interpolates its voxel rows right after
//! advancing the four ray rows around each, from a ring of those rows (in L1).
//!
//! A band needs the rays that, at this or a later slice, lie among the four ray rows around one of
//! its voxel rows: rays move along v by a fixed `d_v` per slice, so those are the window rows
//! `[lo, hi]` of its voxel rows shifted by the window's later movement, a range that only shrinks
//! from slice to slice. Rays a band does not need are not advanced; rays it needs were advanced
//! at every earlier slice where they were in the window. Every ray is advanced and every voxel
//! interpolated by the same operations as in a single sweep, so the result does not depend on the
//! split. The price: the rays drifting into a band from its neighbour are advanced by both (a
//! share of about `n_a·|d_v| / (2·n_v)`); the split points balance that work.
//!
//! Empty space is skipped without changing a bit (tested against the sweep without skips): the
//! pass that sums slices k-1 and k for the midpoint marks the rows holding a value other than ±0,
//! a window row none of whose four sample rows is marked is not stepped (`carry_rays`), and a
//! voxel row none of whose four window rows was ever stepped with a non-zero sample gets τ = 0
//! (L = 1) without the interpolation.

use rayon::prelude::*;

use super::sweep::{
    carry_rays, catmull_rom, AdvanceRow, InterpolateRow, Out, SumRows, Sweep, LIVE_NOW, LIVE_SUM,
    PAD, X_BLOCK,
};

/// Window rows `[j0, j1)` that the band of voxel rows `v0..v1` advances at slice `k`.
fn band_rows(geo: &Sweep, k: usize, v0: usize, v1: usize) -> (usize, usize) {
    let lv = &geo.lattice_v;
    let r = lv.r as isize;
    let (lo, hi) = (r * (v0 as isize + 2) - 2, r * (v1 as isize + 1) + 1);
    let now = lv.window_start(k) as isize;
    let last = lv.window_start(geo.n_a - 1) as isize;
    let j0 = (lo + (last - now).min(0)).max(0);
    let j1 = (hi + 1 + (last - now).max(0)).min(lv.window_len() as isize);
    (j0 as usize, j1.max(j0) as usize)
}

/// Work of a band: window rows advanced over the sweep.
fn band_cost(geo: &Sweep, v0: usize, v1: usize) -> usize {
    (0..geo.n_a)
        .map(|k| {
            let (j0, j1) = band_rows(geo, k, v0, v1);
            j1 - j0
        })
        .sum()
}

/// Splits the voxel rows `0..n_v` into at most `parts` bands of about equal [`band_cost`].
pub(super) fn split(geo: &Sweep, parts: usize) -> Vec<(usize, usize)> {
    let n_v = geo.lattice_v.n;
    let parts = parts.clamp(1, n_v.max(1));
    let target = (0..parts)
        .map(|i| band_cost(geo, n_v * i / parts, n_v * (i + 1) / parts))
        .sum::<usize>()
        .div_ceil(parts);
    let mut bands = Vec::with_capacity(parts);
    let mut v0 = 0;
    for i in 0..parts {
        if v0 == n_v {
            break;
        }
        let v1 = if i + 1 == parts {
            n_v
        } else {
            // The smallest end whose band reaches the target.
            let (mut a, mut b) = (v0 + 1, n_v);
            while a < b {
                let m = (a + b) / 2;
                if band_cost(geo, v0, m) >= target {
                    b = m;
                } else {
                    a = m + 1;
                }
            }
            a
        };
        bands.push((v0, v1));
        v0 = v1;
    }
    bands
}

/// Where a band writes its voxel rows.
pub(super) enum BandOut<'a> {
    /// Dominant z: per slice (z-plane, in sweep order of `c`), the band's rows of that plane.
    Rows(Vec<&'a mut [f32]>),
    /// Dominant y or x: v = z, the band's z-planes `v0..v1`, contiguous.
    Planes(&'a mut [f32]),
}

/// Sweeps every slice for the voxel rows `v0..v1` (see the module doc).
pub(super) fn sweep_band(
    density: &[f32],
    dims: [usize; 3],
    geo: &Sweep,
    what: Out,
    (v0, v1): (usize, usize),
    mut out: BandOut<'_>,
) {
    let (lu, lv) = (&geo.lattice_u, &geo.lattice_v);
    let (ru, rv) = (lu.r, lv.r);
    let (n_u, n_v) = (lu.n, lv.n);
    let [nx, ny, _] = dims;
    // Slices whose rows are strided in memory (dominant axis x) are gathered and scattered in
    // blocks of consecutive slices, so every cache line of density and tau is touched once.
    let block = if geo.stride_u == 1 {
        1
    } else {
        X_BLOCK.min(geo.n_a)
    };
    let rows = v1 - v0;
    // Zero-padded copies of the `block` slices being swept and the slice before them (the
    // midpoint samples need slices k-1 and k): a ring of `block + 1` slots, slice k in slot
    // k mod (block + 1), layout [padded row][slot][padded column]. Before the first slice the
    // ring holds zeros (the ghost slice). The rows read from slice k-1 were gathered with it:
    // a band's window rows only shrink from slice to slice (`band_rows`), so the slice rows it
    // samples at k are among those it sampled at k-1 (for x-blocks, the union over the block).
    let pw = n_u + 2 * PAD;
    let slots = block + 1;
    let mut src = vec![0.0f32; (n_v + 2 * PAD) * slots * pw];
    // The midpoint's rows: slices k-1 and k summed ([`SumRows`]), layout [padded row][column].
    // The rows outside the grid stay zero, like those of `src`.
    let mut sums = vec![0.0f32; (n_v + 2 * PAD) * pw];
    // Per padded row, which of its `sums` and slice-k values are not all ±0 ([`SumRows`]); the
    // rows outside the grid stay 0.
    let mut live = vec![0u8; n_v + 2 * PAD];
    // Per lattice row: has a step with a sample other than ±0 reached it yet? Until then its
    // rays' τ are all +0.
    let mut lit = vec![false; lv.width];
    let mut out_block = vec![0.0f32; if block > 1 { rows * block * n_u } else { 0 }];
    // Ray state G = τ_ray(k) + K·ℓ/6·ρ(k) (the slice-k term of the next Simpson step), one
    // lattice row per ray row, phase-major within a row (see Lattice).
    let g_row = lu.row_len();
    let mut g = vec![0.0f32; lv.width * g_row];
    // The τ of the last four window rows advanced, each [phase][Q].
    let nq = n_u + 3;
    let mut ring = vec![0.0f32; 4 * ru * nq];
    let mut blend = vec![0.0f32; 2 * pw];
    let mut scratch = vec![0.0f32; 3 * ru * nq];
    let (mid, end) = (geo.simpson_mid, geo.simpson_end);
    let wq = lu.phase_len();
    let slice_of = |k: usize| if geo.sun_positive { geo.n_a - 1 - k } else { k };
    // Padded slice rows that window rows [j0, j1) sample (rows q + 0..=3 of Q = q).
    let src_rows = |(j0, j1): (usize, usize)| {
        let lo = (j0 / rv).max(PAD);
        let hi = if j1 > j0 { (j1 - 1) / rv + 4 } else { 0 };
        (lo, hi.min(PAD + n_v).max(lo))
    };

    for k in 0..geo.n_a {
        let b = k % block;
        let c = slice_of(k);
        if b == 0 {
            let count = block.min(geo.n_a - k);
            let (mut lo, mut hi) = (usize::MAX, 0);
            for kk in k..k + count {
                let (l, h) = src_rows(band_rows(geo, kk, v0, v1));
                if l < h {
                    (lo, hi) = (lo.min(l), hi.max(h));
                }
            }
            let first = slice_of(k).min(slice_of(k + count - 1));
            // Offset of the slot of the slice swept at step k + bi.
            let slot = |bi: usize| (k + bi) % slots * pw;
            for pr in lo..hi.max(lo) {
                let v = pr - PAD;
                let row = &mut src[pr * slots * pw..][..slots * pw];
                if block == 1 {
                    let from = c * geo.stride_a + v * geo.stride_v;
                    row[slot(0) + PAD..][..n_u].copy_from_slice(&density[from..from + n_u]);
                } else {
                    // Dominant x: u = y, v = z; slices first..first+count are contiguous in x.
                    for u in 0..n_u {
                        let line = &density[nx * (u + ny * v) + first..][..count];
                        for (i, &d) in line.iter().enumerate() {
                            let bi = slice_of(k).abs_diff(first + i);
                            row[slot(bi) + PAD + u] = d;
                        }
                    }
                }
            }
        }

        // Every padded row a window row of this slice samples at the midpoint is either in
        // `src_rows` (summed here) or outside the grid (zero in both buffers).
        let (lo, hi) = src_rows(band_rows(geo, k, v0, v1));
        cloudloop_isa::dispatch(SumRows {
            src: &src,
            rows: lo..hi.max(lo),
            slots,
            prev: (k + slots - 1) % slots,
            now: k % slots,
            pw,
            sum: &mut sums,
            live: &mut live,
        });
        let (tu, tv) = (lu.taps(k), lv.taps(k));
        let su = lu.window_start(k);
        let g_start = lv.window_start(k);
        let (cu, cv) = (catmull_rom(1.0 - lu.frac(k)), catmull_rom(1.0 - lv.frac(k)));
        let (j0, j1) = band_rows(geo, k, v0, v1);
        for j in j0..j1 {
            // Window row j = Q·R + p: per sample kind, its two slice rows (at the midpoint, of
            // slices k-1 and k).
            let (q, p) = (j / rv, j % rv);
            // Padded row r of the slice swept at step `step` (k - 1 as k + slots - 1: same slot).
            let slice_row = |r: usize, step: usize| &src[(r * slots + step % slots) * pw..][..pw];
            let ((rm, fm), (rn, fr)) = (tv[0][p], tv[1][p]);
            let t = &mut ring[(j % 4) * ru * nq..][..ru * nq];
            let g = &mut g[(g_start + j) * g_row..][..g_row];
            // Empty space (most of a real cloud's box): no sample of this row is other than ±0,
            // and the step leaves every ray as it is.
            let samples = (live[q + rm] | live[q + rm + 1]) & LIVE_SUM
                | (live[q + rn] | live[q + rn + 1]) & LIVE_NOW;
            lit[g_start + j] |= samples != 0;
            if samples == 0 && geo.skip_empty {
                carry_rays(g, t, nq, wq, ru, su);
            } else {
                let sum_row = |r: usize| &sums[r * pw..][..pw];
                cloudloop_isa::dispatch(AdvanceRow {
                    g,
                    t,
                    blend: &mut blend,
                    mid_rows: (sum_row(q + rm), sum_row(q + rm + 1), fm),
                    now_rows: (slice_row(q + rn, k), slice_row(q + rn + 1, k), fr),
                    pw,
                    nq,
                    wq,
                    ru,
                    su,
                    cols: &tu,
                    mid,
                    end,
                });
            }
            // Window rows R(v + 2) - 2 ..= R(v + 2) + 1 done: voxel row v.
            if (j + rv - 1) % rv != 0 || j < 2 * rv + 1 {
                continue;
            }
            let v = (j - 1) / rv - 2;
            if v < v0 || v >= v1 {
                continue;
            }
            let ring = &ring[..];
            let rows: [&[f32]; 4] =
                std::array::from_fn(|i| &ring[((j + 1 + i) % 4) * ru * nq..][..ru * nq]);
            let dst = match &mut out {
                _ if block > 1 => &mut out_block[((v - v0) * block + b) * n_u..][..n_u],
                BandOut::Rows(planes) => &mut planes[k][(v - v0) * nx..][..nx],
                // Dominant y, or x with nx = 1 (the only case with contiguous rows in u = y).
                BandOut::Planes(planes) => {
                    &mut planes[(v - v0) * nx * ny + c * geo.stride_a..][..n_u]
                }
            };
            // The ring's four rows are window rows j - 3 ..= j.
            if geo.skip_empty && !lit[g_start + j - 3..=g_start + j].contains(&true) {
                // Every τ around the row is +0, and so is their interpolation (the clamp to the
                // middle rays' range turns a -0 from a negative weight into +0): τ = 0, L = 1.
                dst.fill(if what == Out::Transmittance { 1.0 } else { 0.0 });
                continue;
            }
            cloudloop_isa::dispatch(InterpolateRow {
                rows,
                cu,
                cv,
                scratch: &mut scratch,
                nq,
                ru,
                what,
                out: dst,
            });
        }
        if block > 1 && (b + 1 == block || k + 1 == geo.n_a) {
            let BandOut::Planes(planes) = &mut out else {
                unreachable!("x-blocks write z-planes")
            };
            let count = b + 1;
            let k0 = k - b;
            let first = slice_of(k0).min(slice_of(k));
            for (vi, plane) in planes.chunks_mut(nx * ny).enumerate() {
                for u in 0..n_u {
                    let line = &mut plane[nx * u + first..][..count];
                    for (i, t) in line.iter_mut().enumerate() {
                        let bi = slice_of(k0).abs_diff(first + i);
                        *t = out_block[(vi * block + bi) * n_u + u];
                    }
                }
            }
        }
    }
}

/// Runs [`sweep_band`] over the bands of [`split`] in parallel, each writing its own part of
/// `tau`.
pub(super) fn sweep(density: &[f32], dims: [usize; 3], geo: &Sweep, what: Out, tau: &mut [f32]) {
    let bands = split(geo, rayon::current_num_threads());
    let [nx, ny, _] = dims;
    let mut outs: Vec<BandOut<'_>> = Vec::with_capacity(bands.len());
    if geo.a == 2 {
        // Per band, its rows of each z-plane, in sweep order.
        let mut parts: Vec<Vec<&mut [f32]>> =
            bands.iter().map(|_| Vec::with_capacity(geo.n_a)).collect();
        let mut planes: Vec<&mut [f32]> = tau.chunks_mut(nx * ny).collect();
        if geo.sun_positive {
            planes.reverse();
        }
        for plane in planes {
            let mut rest = plane;
            for (part, &(v0, v1)) in parts.iter_mut().zip(&bands) {
                let (head, tail) = rest.split_at_mut((v1 - v0) * nx);
                part.push(head);
                rest = tail;
            }
        }
        outs.extend(parts.into_iter().map(BandOut::Rows));
    } else {
        let mut rest = tau;
        for &(v0, v1) in &bands {
            let (head, tail) = rest.split_at_mut((v1 - v0) * nx * ny);
            outs.push(BandOut::Planes(head));
            rest = tail;
        }
    }
    outs.into_par_iter()
        .zip(bands)
        .for_each(|(out, band)| sweep_band(density, dims, geo, what, band, out));
}

#[cfg(test)]
mod tests {
    use super::super::sweep::{Out, Sweep};
    use super::super::{optical_depth_refined, unit_sun};

    /// A seeded stream of uniform values in [0, 1) (a 64-bit LCG's high bits).
    fn uniform(mut seed: u64) -> impl FnMut() -> f32 {
        move || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (seed >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    #[test]
    fn skipping_empty_space_does_not_change_the_bits() {
        // Blobs in empty space (with a -0 and isolated voxels), every dominant axis and sign,
        // coarser lattices, both outputs: the sweep with its skips against the sweep without.
        let mut unit = uniform(17);
        let mut skipped_somewhere = false;
        for dims in [[37usize, 29, 23], [16, 40, 9], [40, 12, 30], [1, 3, 7]] {
            let [nx, ny, nz] = dims;
            let mut d = vec![0f32; nx * ny * nz];
            for _ in 0..4 {
                let c = [0, 1, 2].map(|a| unit() * dims[a] as f32);
                let r = 1.0 + 4.0 * unit();
                for (i, v) in d.iter_mut().enumerate() {
                    let p = [i % nx, i / nx % ny, i / (nx * ny)];
                    let q: f32 = (0..3).map(|a| ((p[a] as f32 - c[a]) / r).powi(2)).sum();
                    if q < 1.0 {
                        *v += 1.0 - q;
                    }
                }
            }
            let last = d.len() - 1;
            (d[0], d[last / 2], d[last]) = (0.7, -0.0, 2.0);
            for sun in [
                [0.3f32, -0.5, 0.81],
                [-0.81, 0.5, 0.3],
                [0.2, 0.9, -0.3],
                [0.5, -0.95, 0.1],
                [0.0, 0.0, 1.0],
            ] {
                for refine in [[4, 4], [2, 3]] {
                    for what in [Out::Depth, Out::Transmittance] {
                        let run = |skip_empty| {
                            let mut geo = Sweep::new(dims, unit_sun("test", sun), 2.0, refine);
                            geo.skip_empty = skip_empty;
                            let mut out = vec![f32::NAN; d.len()];
                            super::sweep(&d, dims, &geo, what, &mut out);
                            out.iter().map(|t| t.to_bits()).collect::<Vec<_>>()
                        };
                        let with = run(true);
                        assert!(
                            with == run(false),
                            "{dims:?} {sun:?} {refine:?} {what:?}: the skips change the bits"
                        );
                        let none = if what == Out::Depth { 0.0f32 } else { 1.0 };
                        skipped_somewhere |= with.contains(&none.to_bits());
                    }
                }
            }
        }
        // τ exactly 0 (L exactly 1) where no ray crossed density: the skipped interpolations.
        assert!(skipped_somewhere, "no empty space reached");
    }

    #[test]
    fn the_split_does_not_change_the_bits() {
        // Bands of different sizes and counts (pools of 1, 2, 3 and 5 threads) on odd grids,
        // every dominant axis and sign, the x-blocked gather, coarser lattices.
        let mut unit = uniform(9);
        for dims in [
            [37usize, 29, 23],
            [16, 40, 9],
            [9, 5, 33],
            [1, 3, 7],
            [40, 12, 30],
        ] {
            let d: Vec<f32> = (0..dims.iter().product()).map(|_| unit()).collect();
            for sun in [
                [0.3f32, -0.5, 0.81],
                [-0.81, 0.5, 0.3],
                [0.2, 0.9, -0.3],
                [1.0, 1.0, 1.0],
                [0.5, -0.95, 0.1],
            ] {
                for refine in [[4, 4], [2, 3], [1, 1]] {
                    let run = |threads| {
                        let mut tau = vec![0f32; d.len()];
                        rayon::ThreadPoolBuilder::new()
                            .num_threads(threads)
                            .build()
                            .unwrap()
                            .install(|| {
                                optical_depth_refined(&d, dims, sun, 2.0, refine, &mut tau)
                            });
                        tau.iter().map(|t| t.to_bits()).collect::<Vec<_>>()
                    };
                    let want = run(1);
                    assert!(want.iter().any(|&b| f32::from_bits(b) > 0.5), "trivial");
                    for threads in [2, 3, 5] {
                        assert!(
                            run(threads) == want,
                            "{dims:?} {sun:?} {refine:?}: {threads} threads differ"
                        );
                    }
                }
            }
        }
    }
}
