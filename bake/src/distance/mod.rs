//! Frame-to-frame distances, eq. 1 of the paper: `D_ij = Σ_p (V_i(p) - V_j(p))²`.
//!
//! [`distance_matrix`] is the production kernel: it computes the differences directly (no Gram
//! form `|V_i|² + |V_j|² - 2 V_i·V_j`, which cancels catastrophically for near-identical frames),
//! register/L1-blocked over 4×2 frame pairs and 32 f32 voxel lanes, cache-blocked over voxels
//! (tiles of 64 frames, blocks of 1024 voxels), and parallel with rayon over (frame tile pair,
//! voxel segment) tasks.
//!
//! Precision: all terms are non-negative, so relative errors do not grow by cancellation; what
//! matters is how many f32 roundings a term passes through. A difference of two f32 is exact when
//! the values are close (Sterbenz) and otherwise rounded once; squaring rounds once; each lane sums
//! 4 squares pairwise (2 roundings) and adds that to its f32 accumulator at most 4 times (3
//! roundings, the first add is to 0) before the lane is flushed (converted exactly) into f64
//! lanes. Hence every D_ij has relative error ≤ 7·2⁻²⁴ ≈ 4.2e-7 (to first order) against exact
//! arithmetic; the f64 accumulation adds nothing visible. Identical frames give exactly 0. [`distance_matrix_naive`]
//! is the plain f64 reference.
//!
//! Range: the f32 lanes hold sums of up to `TERMS·FLUSH` squared differences, which overflow
//! for values beyond about 2.3e18. When any value's magnitude exceeds [`F32_KERNEL_MAX`] (or is
//! not finite), [`distance_matrix`] computes in f64 instead ([`distance_matrix_wide`]), where
//! no pair of finite f32 frames of up to 2^30 voxels can overflow (at most 2^30 · (2 · 3.4e38)²
//! ≈ 5e86).
//!
//! The result does not depend on the number of rayon threads: the task decomposition depends only
//! on the frame count and length, and partial sums are combined in a fixed order.

use rayon::prelude::*;

mod tile;

use tile::TilePartial;

/// Independent f32 accumulator lanes per pair (the vectorised dimension of the micro-kernel).
const LANES: usize = 32;
/// Squared differences each lane sums per sub-block (pairwise, in registers).
const TERMS: usize = 4;
/// Voxels per sub-block, the granularity of the vector kernel.
const SUB: usize = LANES * TERMS;
/// Sub-blocks accumulated in f32 before the lanes are flushed into f64 (bounds the f32 error).
const FLUSH: usize = 4;
/// f64 lanes per pair that the f32 lanes are folded into at each flush (one AVX-512 register),
/// summed over a task's blocks and reduced in lane order at its end.
const F64_LANES: usize = 8;
/// Micro-tile: MR rows (frames i) × NR columns (frames j) of pairs held in registers.
const MR: usize = 4;
const NR: usize = 2;
/// Frames per side of a macro tile (a tile pair's voxel block must stay in L2). Each block of a
/// frame is read from memory once per tile pair it is in, so D of n frames reads about
/// n/TILE + 1 times the input: 64 lets a 64-frame sequence be read once.
const TILE: usize = 64;
/// Voxels per cache block: TILE frames (diagonal tile pair) or 2·TILE (off-diagonal) × BLOCK
/// voxels × 4 bytes = 256 or 512 KiB, streamed from memory once and re-read from L2 by each
/// micro-tile.
const BLOCK: usize = 1024;
/// f32 values per 64-byte cache line (the prefetch stride).
const LINE: usize = 16;
/// Aim for at least this many parallel tasks (independent of the actual thread count, so the
/// floating-point summation order, and hence the result, is reproducible).
const TARGET_TASKS: usize = 128;
/// Largest value magnitude the f32 kernel takes: `(2·F32_KERNEL_MAX)²·TERMS·FLUSH` = 6.4e37
/// stays below f32::MAX (3.4e38). Larger values go to [`distance_matrix_wide`].
pub const F32_KERNEL_MAX: f32 = 1e18;
/// Do not split a tile pair's voxels into segments shorter than this.
const MIN_SEGMENT: usize = 16 * BLOCK;

/// Eq. 1, production kernel: the n×n matrix `D_ij = Σ_p (V_i(p) - V_j(p))²`, row-major,
/// symmetric, exactly 0 on the diagonal, for `n = frames.len()` frames.
///
/// Precondition (programmer error, asserted): all frames have the same length — the ingest
/// guarantees it. `n = 0` gives an empty vector, `n = 1` gives `[0.0]`.
///
/// Agrees with [`distance_matrix_naive`] to better than 1e-6 relative per entry (see the module
/// documentation for the bound), also for nearly identical frames.
pub fn distance_matrix(frames: &[&[f32]]) -> Vec<f64> {
    let n = frames.len();
    let voxels = check_lengths(frames);
    let mut d = vec![0.0f64; n * n];
    if n < 2 || voxels == 0 {
        return d;
    }

    let tiles = n.div_ceil(TILE);
    let tile_pairs: Vec<(usize, usize)> = (0..tiles)
        .flat_map(|bi| (bi..tiles).map(move |bj| (bi, bj)))
        .collect();
    let (main, bounds) = segment_bounds(tile_pairs.len(), voxels);
    let segments = bounds.len();

    let tasks: Vec<(usize, usize)> = (0..tile_pairs.len())
        .flat_map(|t| (0..segments).map(move |s| (t, s)))
        .collect();
    // The f32 kernel runs first and the range check rides along: the diagonal tile pairs' tasks
    // cover every voxel of every frame once, and scan each block while it is in L2 for the
    // micro-tiles anyway (a separate pass over memory cost D about 1.1× on 2 threads). Should a
    // value exceed the f32 kernel's range, its sums are dropped and D is computed in f64.
    let partials: Vec<(Vec<f64>, u32)> = tasks
        .par_iter()
        .map_init(Vec::new, |wide, &(t, s)| {
            let (bi, bj) = tile_pairs[t];
            let (lo, hi) = bounds[s];
            let tail = if s + 1 == segments {
                main..voxels
            } else {
                0..0
            };
            cloudloop_isa::dispatch(TilePartial {
                frames,
                rows: bi * TILE..((bi + 1) * TILE).min(n),
                cols: bj * TILE..((bj + 1) * TILE).min(n),
                range: lo..hi,
                tail,
                wide,
                scan: bi == bj,
            })
        })
        .collect();
    if !partials.iter().all(|&(_, bits)| fits_f32_bits(bits)) {
        return distance_matrix_wide(frames);
    }

    // Combine in task order (deterministic), upper triangle only, then mirror.
    for (&(t, _), (part, _)) in tasks.iter().zip(&partials) {
        let (bi, bj) = tile_pairs[t];
        for (ti, row) in part.chunks_exact(TILE).enumerate() {
            let i = bi * TILE + ti;
            for (tj, &v) in row.iter().enumerate() {
                let j = bj * TILE + tj;
                if i < j && j < n {
                    d[i * n + j] += v;
                }
            }
        }
    }
    for i in 0..n {
        for j in i + 1..n {
            d[j * n + i] = d[i * n + j];
        }
    }
    d
}

/// Eq. 1 in f64 throughout, parallel over rows: what [`distance_matrix`] falls back to for
/// values beyond [`F32_KERNEL_MAX`] (no overflow for finite inputs; slower). Same layout,
/// preconditions and edge cases.
pub fn distance_matrix_wide(frames: &[&[f32]]) -> Vec<f64> {
    let n = frames.len();
    check_lengths(frames);
    let rows: Vec<Vec<f64>> = (0..n)
        .into_par_iter()
        .map(|i| {
            (i + 1..n)
                .map(|j| pair_wide(frames[i], frames[j]))
                .collect()
        })
        .collect();
    let mut d = vec![0.0f64; n * n];
    for (i, row) in rows.iter().enumerate() {
        for (k, &v) in row.iter().enumerate() {
            let j = i + 1 + k;
            d[i * n + j] = v;
            d[j * n + i] = v;
        }
    }
    d
}

/// One entry of [`distance_matrix_wide`]: `Σ_p (a(p) - b(p))²` in f64, in voxel order.
fn pair_wide(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&a, &b)| {
            let diff = f64::from(a) - f64::from(b);
            diff * diff
        })
        .sum::<f64>()
}

/// Eq. 1, reference: the plain double loop over pairs in f64 (used by tests and benchmarks).
/// Same layout, preconditions and edge cases as [`distance_matrix`].
pub fn distance_matrix_naive(frames: &[&[f32]]) -> Vec<f64> {
    let n = frames.len();
    check_lengths(frames);
    let mut d = vec![0.0f64; n * n];
    for i in 0..n {
        for j in i + 1..n {
            let mut sum = 0.0f64;
            for (&a, &b) in frames[i].iter().zip(frames[j]) {
                let diff = f64::from(a) - f64::from(b);
                sum += diff * diff;
            }
            d[i * n + j] = sum;
            d[j * n + i] = sum;
        }
    }
    d
}

/// Floating-point operations of eq. 1 for `n` frames of `voxels` voxels, as benchmarks count
/// them: 3 per distinct unordered pair and voxel (subtract, multiply, add), `3·n(n-1)/2·voxels`.
/// Diagonal entries and the mirrored half are not counted (neither kernel computes them).
pub fn distance_flops(n: usize, voxels: usize) -> f64 {
    let n = n as f64;
    3.0 * n * (n - 1.0).max(0.0) / 2.0 * voxels as f64
}

fn check_lengths(frames: &[&[f32]]) -> usize {
    let voxels = frames.first().map_or(0, |f| f.len());
    for (k, f) in frames.iter().enumerate() {
        assert_eq!(
            f.len(),
            voxels,
            "distance_matrix: frame {k} has {} voxels but frame 0 has {voxels}; all frames must have equal length",
            f.len()
        );
    }
    voxels
}

/// Whether a frame's values all suit the f32 kernel (magnitude at most [`F32_KERNEL_MAX`]); a
/// sequence with any frame that does not is computed in f64 ([`distance_matrix_wide`]). A
/// global scan quantity: a staged bake collects it frame by frame for [`DistancePlan::new`].
///
/// Runs on the run-time ISA at memory speed: a scalar short-circuiting `all` took D about 1.4×
/// as long as D's arithmetic itself on one thread (measured, 64 frames of 128³).
pub fn fits_f32_kernel(frame: &[f32]) -> bool {
    cloudloop_isa::dispatch(FitsF32(frame))
}

/// [`fits_f32_kernel`] as a [`cloudloop_isa::Kernel`]: [`magnitude_bits`] per chunk, stopping at
/// the first chunk that fails.
struct FitsF32<'a>(&'a [f32]);

impl cloudloop_isa::Kernel for FitsF32<'_> {
    type Output = bool;
    #[inline(always)]
    fn run(self) -> bool {
        self.0
            .chunks(1 << 14)
            .all(|chunk| fits_f32_bits(magnitude_bits(chunk)))
    }
}

/// The largest magnitude of `values` as IEEE bits (0 for none): an integer max that vectorises.
/// NaN's bits exceed infinity's, which exceed every finite value's, so NaN and ±∞ compare as
/// larger than any limit.
#[inline(always)]
fn magnitude_bits(values: &[f32]) -> u32 {
    const MAGNITUDE: u32 = 0x7fff_ffff;
    values
        .iter()
        .fold(0u32, |m, v| m.max(v.to_bits() & MAGNITUDE))
}

/// Whether a [`magnitude_bits`] result is within the f32 kernel's range ([`F32_KERNEL_MAX`]).
fn fits_f32_bits(bits: u32) -> bool {
    bits <= F32_KERNEL_MAX.to_bits()
}

/// The voxel segments of [`distance_matrix`] for `tile_pairs` tile pairs of `voxels`-voxel
/// frames: `(main, bounds)`, where `main` voxels go to the vector kernel and the last segment
/// also owns the scalar tail `main..voxels`. Depends only on the frame count and length.
fn segment_bounds(tile_pairs: usize, voxels: usize) -> (usize, Vec<(usize, usize)>) {
    let main = voxels - voxels % SUB;
    let segments = if main == 0 {
        1
    } else {
        TARGET_TASKS
            .div_ceil(tile_pairs.max(1))
            .min(main.div_ceil(MIN_SEGMENT))
            .max(1)
    };
    // Segment boundaries, multiples of SUB.
    let seg_len = main.div_ceil(segments).div_ceil(SUB) * SUB;
    let bounds = (0..segments)
        .map(|s| ((s * seg_len).min(main), ((s + 1) * seg_len).min(main)))
        .collect();
    (main, bounds)
}

/// How [`distance_matrix`] evaluates eq. 1 for a whole sequence of `n` frames of `voxels`
/// voxels: the kernel (f32 lanes, or f64 when some value exceeds [`F32_KERNEL_MAX`]) and the
/// voxel segments. Each D_ij is the sum of its segment partials in segment order and depends on
/// nothing else, so [`distance_block`] with the plan of the whole sequence gives any block of
/// pairs with exactly the bytes the whole matrix has: how a bake that cannot hold every frame
/// (or a farm task) computes D.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DistancePlan {
    wide: bool,
    voxels: usize,
    main: usize,
    bounds: Vec<(usize, usize)>,
}

impl DistancePlan {
    /// The plan for `n` frames of `voxels` voxels; `fits_f32` is [`fits_f32_kernel`] of every
    /// frame, and-ed.
    pub fn new(n: usize, voxels: usize, fits_f32: bool) -> DistancePlan {
        let tiles = n.div_ceil(TILE);
        let (main, bounds) = segment_bounds(tiles * (tiles + 1) / 2, voxels);
        DistancePlan {
            wide: !fits_f32,
            voxels,
            main,
            bounds,
        }
    }
}

/// Eq. 1 for a block of pairs, with the bytes [`distance_matrix`] gives them under `plan` (the
/// plan of the whole sequence): `D[r][c]` for the frames `rows` × `cols`, row-major
/// `rows.len() × cols.len()`. `cols == None` is the diagonal block `rows × rows`: its entries
/// with r < c are filled, the others are 0 (the caller mirrors them). Every frame has
/// `plan`'s voxel count (asserted).
pub fn distance_block(plan: &DistancePlan, rows: &[&[f32]], cols: Option<&[&[f32]]>) -> Vec<f64> {
    let diagonal = cols.is_none();
    let cols = cols.unwrap_or(rows);
    let (nr, nc) = (rows.len(), cols.len());
    for f in rows.iter().chain(cols) {
        assert_eq!(
            f.len(),
            plan.voxels,
            "distance_block: frame length differs from the plan"
        );
    }
    let mut d = vec![0.0f64; nr * nc];
    if nr == 0 || nc == 0 || plan.voxels == 0 {
        return d;
    }
    if plan.wide {
        d.par_chunks_mut(nc).enumerate().for_each(|(r, row)| {
            let from = if diagonal { r + 1 } else { 0 };
            for (c, v) in row.iter_mut().enumerate().skip(from) {
                *v = pair_wide(rows[r], cols[c]);
            }
        });
        return d;
    }
    // Chunks of at most TILE frames; a chunk pair is given to `tile_partial` as the two halves of
    // a stand-in sequence (no padding: a block smaller than TILE computes only its own pairs),
    // or alone for a chunk against itself, on the run-time ISA like `distance_matrix`.
    let (rt, ct) = (nr.div_ceil(TILE), nc.div_ceil(TILE));
    let chunk_pairs: Vec<(usize, usize)> = (0..rt)
        .flat_map(|a| (if diagonal { a } else { 0 }..ct).map(move |b| (a, b)))
        .collect();
    let segments = plan.bounds.len();
    let tasks: Vec<(usize, usize)> = (0..chunk_pairs.len())
        .flat_map(|t| (0..segments).map(move |s| (t, s)))
        .collect();
    let partials: Vec<Vec<f64>> = tasks
        .par_iter()
        .map_init(Vec::new, |wide, &(t, s)| {
            let (a, b) = chunk_pairs[t];
            let r = &rows[a * TILE..((a + 1) * TILE).min(nr)];
            let c = &cols[b * TILE..((b + 1) * TILE).min(nc)];
            let (lo, hi) = plan.bounds[s];
            let tail = if s + 1 == segments {
                plan.main..plan.voxels
            } else {
                0..0
            };
            // A chunk against itself, or the two chunks side by side: per pair, the kernel's
            // sums depend only on the two frames and the voxel range, not on their positions.
            let (frames, rows, cols) = if diagonal && a == b {
                (r.to_vec(), 0..r.len(), 0..r.len())
            } else {
                let both: Vec<&[f32]> = r.iter().chain(c).copied().collect();
                (both, 0..r.len(), r.len()..r.len() + c.len())
            };
            cloudloop_isa::dispatch(TilePartial {
                frames: &frames,
                rows,
                cols,
                range: lo..hi,
                tail,
                wide,
                scan: false,
            })
            .0
        })
        .collect();
    // Combine in segment order per pair, as distance_matrix does.
    for (&(t, _), part) in tasks.iter().zip(&partials) {
        let (a, b) = chunk_pairs[t];
        for (ti, prow) in part.chunks_exact(TILE).enumerate() {
            let i = a * TILE + ti;
            for (tj, &v) in prow.iter().enumerate() {
                let j = b * TILE + tj;
                if i < nr && j < nc && (!diagonal || i < j) {
                    d[i * nc + j] += v;
                }
            }
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_f32_kernel_takes_exactly_the_values_up_to_the_limit_on_every_isa() {
        let above = f32::from_bits(F32_KERNEL_MAX.to_bits() + 1);
        let cases: [(f32, bool); 9] = [
            (0.0, true),
            (-0.0, true),
            (F32_KERNEL_MAX, true),
            (-F32_KERNEL_MAX, true),
            (above, false),
            (-above, false),
            (f32::INFINITY, false),
            (f32::NEG_INFINITY, false),
            (f32::NAN, false),
        ];
        for isa in cloudloop_isa::Isa::available() {
            assert!(cloudloop_isa::with_isa(isa, || fits_f32_kernel(&[])));
            for (value, fits) in cases {
                // In the first chunk, in a later one, and last of an odd-length frame.
                for (len, at) in [(100, 37), (40_000, 35_000), (16_385, 16_384)] {
                    let mut frame = vec![0.5f32; len];
                    frame[at] = value;
                    let got = cloudloop_isa::with_isa(isa, || fits_f32_kernel(&frame));
                    assert_eq!(got, fits, "{isa}: {value} at {at} of {len}");
                }
            }
        }
    }

    #[test]
    fn a_value_out_of_range_anywhere_sends_the_matrix_to_f64() {
        // Two tiles of frames, two voxel segments and a scalar tail: the range check rides on
        // the diagonal tile pairs' tasks, which must see every voxel of every frame.
        let (n, voxels) = (TILE + 6, 2 * MIN_SEGMENT + 37);
        let frames = random_frames(n, voxels, 11);
        let (_, bounds) = segment_bounds(3, voxels);
        assert!(bounds.len() >= 2, "{bounds:?}");
        let above = f32::from_bits(F32_KERNEL_MAX.to_bits() + 1);
        let places = [
            (0, 0),
            (TILE - 1, bounds[1].0 - 1),
            (TILE, bounds[1].0),
            (n - 1, voxels - 1),
            (n - 1, bounds.last().unwrap().1),
        ];
        for (frame, voxel) in places {
            for value in [above, -above, f32::NAN] {
                let mut frames = frames.clone();
                frames[frame][voxel] = value;
                let r = refs(&frames);
                let want = distance_matrix_wide(&r);
                for isa in cloudloop_isa::Isa::available() {
                    let got = cloudloop_isa::with_isa(isa, || distance_matrix(&r));
                    let same = got
                        .iter()
                        .zip(&want)
                        .all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(same, "{isa}: {value} in frame {frame} at voxel {voxel}");
                }
            }
        }
    }

    #[test]
    fn huge_values_do_not_overflow() {
        // 3e38 squared overflows f32 (and 1e19 does after 16 terms): the f64 path takes them.
        let v = 1000;
        for big in [3e38f32, f32::MAX, 1e19, F32_KERNEL_MAX * 1.5] {
            let a = vec![big; v];
            let b = vec![0.0f32; v];
            let mut c = vec![0.0f32; v];
            c[7] = big;
            let d = distance_matrix(&[&a, &b, &c]);
            assert!(d.iter().all(|x| x.is_finite() && *x >= 0.0), "{big}: {d:?}");
            let sq = f64::from(big) * f64::from(big);
            let close = |x: f64, y: f64| ((x - y) / y).abs() < 1e-12;
            assert!(close(d[1], sq * v as f64), "{big}: {d:?}");
            assert!(close(d[2], sq * (v - 1) as f64), "{big}: {d:?}");
            assert_eq!(d[5], sq, "{big}");
            assert_eq!(d, distance_matrix_naive(&[&a, &b, &c]));
        }
        // At the kernel's limit the f32 kernel still agrees with the reference.
        let a = vec![F32_KERNEL_MAX; 4 * SUB + 3];
        let b = vec![0.0f32; 4 * SUB + 3];
        let d = distance_matrix(&[&a, &b]);
        let r = distance_matrix_naive(&[&a, &b]);
        assert!(
            d[1].is_finite() && ((d[1] - r[1]) / r[1]).abs() < 1e-6,
            "{d:?} {r:?}"
        );
    }

    /// SplitMix64: small deterministic generator for test data.
    struct Rng(u64);
    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        fn unit(&mut self) -> f32 {
            (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    fn random_frames(n: usize, voxels: usize, seed: u64) -> Vec<Vec<f32>> {
        let mut rng = Rng(seed);
        (0..n)
            .map(|_| (0..voxels).map(|_| rng.unit() * 2.0 - 0.5).collect())
            .collect()
    }

    fn refs(frames: &[Vec<f32>]) -> Vec<&[f32]> {
        frames.iter().map(Vec::as_slice).collect()
    }

    fn assert_close(fast: &[f64], naive: &[f64], n: usize, what: &str) {
        assert_eq!(fast.len(), n * n, "{what}: length");
        assert_eq!(naive.len(), n * n, "{what}: naive length");
        for i in 0..n {
            for j in 0..n {
                let (f, r) = (fast[i * n + j], naive[i * n + j]);
                assert!(
                    (f - r).abs() <= 1e-6 * r.abs(),
                    "{what}: D[{i}][{j}] = {f} but naive {r} (rel {:e})",
                    (f - r).abs() / r.abs()
                );
            }
        }
    }

    fn assert_structure(d: &[f64], n: usize) {
        for i in 0..n {
            assert_eq!(d[i * n + i], 0.0, "diagonal {i}");
            for j in 0..n {
                assert_eq!(d[i * n + j], d[j * n + i], "symmetry {i} {j}");
                assert!(d[i * n + j] >= 0.0);
            }
        }
    }

    #[test]
    fn matches_naive_on_random_frames() {
        for (k, &(n, voxels)) in [
            (1, 1000),
            (2, 1000),
            (5, 4099),
            (17, 1000),
            (17, 4099),
            (3, 7),
            (9, 64),
            (6, 63),
            (40, 2500),
            (33, 40_000),
            (70, 3000),
        ]
        .iter()
        .enumerate()
        {
            let frames = random_frames(n, voxels, 7 + k as u64);
            let r = refs(&frames);
            let fast = distance_matrix(&r);
            let naive = distance_matrix_naive(&r);
            assert_close(&fast, &naive, n, &format!("n={n} N={voxels}"));
            assert_structure(&fast, n);
            assert_structure(&naive, n);
            if n >= 2 {
                // Sanity of the reference itself: one entry recomputed independently.
                let (i, j) = (n - 1, 0);
                let direct: f64 = frames[i]
                    .iter()
                    .zip(&frames[j])
                    .map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2))
                    .sum();
                assert!((naive[i * n + j] - direct).abs() <= 1e-12 * direct);
                assert!(direct > 0.0);
            }
        }
    }

    #[test]
    fn near_identical_frames_keep_relative_precision() {
        // Large common values, differences in a few voxels of 1e-3: the Gram form would lose
        // everything here (|V|² ≈ 1e6·N vs D ≈ 1e-6).
        let voxels = 4099;
        let base: Vec<f32> = random_frames(1, voxels, 99)
            .remove(0)
            .iter()
            .map(|v| 500.0 + v)
            .collect();
        let n = 7;
        let mut frames = vec![base.clone(); n];
        for (f, frame) in frames.iter_mut().enumerate().skip(1) {
            for k in 0..f {
                let p = (k * 977 + f * 131) % voxels;
                frame[p] += 1e-3 * (k + 1) as f32;
            }
        }
        let r = refs(&frames);
        let fast = distance_matrix(&r);
        let naive = distance_matrix_naive(&r);
        assert_close(&fast, &naive, n, "near-identical");
        assert_structure(&fast, n);
        for (j, &v) in naive.iter().enumerate().take(n).skip(1) {
            assert!(v > 0.0 && v < 1e-3, "D[0][{j}] = {v}");
        }
    }

    #[test]
    fn identical_frames_are_exactly_zero_and_edge_cases() {
        let frames = vec![random_frames(1, 300, 5).remove(0); 5];
        let d = distance_matrix(&refs(&frames));
        assert!(d.iter().all(|&v| v == 0.0));
        assert!(distance_matrix(&[]).is_empty());
        assert_eq!(distance_matrix(&[&[1.0, 2.0]]), vec![0.0]);
        let empty: [&[f32]; 3] = [&[], &[], &[]];
        assert_eq!(distance_matrix(&empty), vec![0.0; 9]);
        // Known value: (1-4)² + (2-6)² = 25.
        assert_eq!(
            distance_matrix(&[&[1.0, 2.0], &[4.0, 6.0]]),
            vec![0.0, 25.0, 25.0, 0.0]
        );
    }

    #[test]
    #[should_panic(expected = "all frames must have equal length")]
    fn unequal_lengths_are_a_programmer_error() {
        distance_matrix(&[&[1.0, 2.0], &[1.0]]);
    }

    #[test]
    fn flop_count() {
        assert_eq!(distance_flops(0, 10), 0.0);
        assert_eq!(distance_flops(1, 10), 0.0);
        assert_eq!(distance_flops(4, 10), 3.0 * 6.0 * 10.0);
    }

    #[test]
    fn every_isa_gives_the_same_bits() {
        // Voxel count with a scalar tail, n spanning two tiles (diagonal and off-diagonal).
        let frames = random_frames(TILE + 5, 3 * SUB * FLUSH + 77, 3);
        let r = refs(&frames);
        let bits = |isa| {
            cloudloop_isa::with_isa(isa, || distance_matrix(&r))
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        };
        let want = bits(cloudloop_isa::Isa::Baseline);
        for isa in cloudloop_isa::Isa::available() {
            assert!(bits(isa) == want, "{isa}: D differs from the baseline's");
        }
    }

    /// Manual timing, not part of the suite: `cargo test -p cloudloop-bake --lib distance::tests::bench -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn bench_distance() {
        let (n, voxels) = (32, 64 * 64 * 64);
        let frames = random_frames(n, voxels, 1);
        let r = refs(&frames);
        let flops = distance_flops(n, voxels);
        distance_matrix(&r[..2]); // start the rayon pool outside the timing
        for isa in cloudloop_isa::Isa::available() {
            let t = std::time::Instant::now();
            cloudloop_isa::with_isa(isa, || distance_matrix(&r));
            let t = t.elapsed().as_secs_f64();
            println!("{isa}: {:.1} ms {:.2} GFLOP/s", t * 1e3, flops / t * 1e-9);
        }
        let t = std::time::Instant::now();
        let fast = distance_matrix(&r);
        let tf = t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let naive = distance_matrix_naive(&r);
        let tn = t.elapsed().as_secs_f64();
        assert_close(&fast, &naive, n, "bench");
        let max_rel = fast
            .iter()
            .zip(&naive)
            .filter(|(_, &r)| r > 0.0)
            .map(|(&f, &r)| (f - r).abs() / r)
            .fold(0.0f64, f64::max);
        println!(
            "distance {n}x{voxels}: blocked {:.1} ms {:.2} GFLOP/s, naive {:.1} ms {:.2} GFLOP/s, {} threads, max rel err {max_rel:.1e}",
            tf * 1e3,
            flops / tf * 1e-9,
            tn * 1e3,
            flops / tn * 1e-9,
            rayon::current_num_threads()
        );
    }

    /// Assembles D from `distance_block` over blocks of `b` frames, as a bounded bake does.
    fn blocked(frames: &[&[f32]], b: usize, plan: &DistancePlan) -> Vec<f64> {
        let n = frames.len();
        let mut d = vec![0.0f64; n * n];
        for r0 in (0..n).step_by(b) {
            let rows = &frames[r0..(r0 + b).min(n)];
            for c0 in (r0..n).step_by(b) {
                let cols = &frames[c0..(c0 + b).min(n)];
                let block = distance_block(plan, rows, (c0 != r0).then_some(cols));
                for (i, row) in block.chunks_exact(cols.len()).enumerate() {
                    for (j, &v) in row.iter().enumerate() {
                        if r0 + i < c0 + j {
                            d[(r0 + i) * n + c0 + j] = v;
                            d[(c0 + j) * n + r0 + i] = v;
                        }
                    }
                }
            }
        }
        d
    }

    #[test]
    fn blocks_have_the_bytes_of_the_whole_matrix() {
        // 70 frames: 2 tiles, a partial one; 40000 voxels: several segments and a scalar tail;
        // 140 frames: 3 tiles.
        for (n, voxels) in [(70, 40_000), (140, 3000), (9, 1000), (33, 128)] {
            let frames = random_frames(n, voxels, 7);
            let r = refs(&frames);
            let whole = distance_matrix(&r);
            let plan = DistancePlan::new(n, voxels, true);
            for b in [1, 5, 20, 32, 33, TILE, TILE + 1, n] {
                let d = blocked(&r, b, &plan);
                assert!(
                    d.iter()
                        .zip(&whole)
                        .all(|(x, y)| x.to_bits() == y.to_bits()),
                    "n {n}, {voxels} voxels, blocks of {b}"
                );
            }
        }
        // The f64 path, chosen by the scan quantity.
        let mut frames = random_frames(6, 500, 3);
        frames[2][7] = 3e30;
        assert!(!fits_f32_kernel(&frames[2]));
        let r = refs(&frames);
        let whole = distance_matrix(&r);
        let plan = DistancePlan::new(6, 500, frames.iter().all(|f| fits_f32_kernel(f)));
        let d = blocked(&r, 4, &plan);
        assert!(d
            .iter()
            .zip(&whole)
            .all(|(x, y)| x.to_bits() == y.to_bits()));
    }
}
