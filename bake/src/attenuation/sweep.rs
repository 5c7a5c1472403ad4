//! Eq. 3, production kernel: the O(N) slice sweep of [`optical_depth`].

use super::exp::exp_neg;
use super::{check_arrays, unit_sun};

/// Eq. 3, production kernel: optical depth `τ(p) = K ∫_0^∞ ρ(p + t s) dt` at every voxel centre,
/// written to `tau` (same layout as `density`). `sun` points toward the sun (normalised here),
/// `extinction` is K per voxel length.
///
/// O(N) slice sweep, not a ray march per voxel. Slices are taken perpendicular to the sun's
/// dominant axis `a` (largest `|s_a|`; ties prefer z, then y, then x) and processed starting from
/// the slice nearest the sun. Moving one slice toward the sun moves a ray by the fixed lateral
/// offset `(s_u, s_v)/|s_a|` (at most one voxel), over a segment of length `ℓ = 1/|s_a|` voxel
/// lengths. The sweep carries a lattice of rays, [`REFINE`] per voxel length along each in-slice
/// axis, covering every voxel centre. Per slice each ray's optical depth grows by Simpson's rule
/// on its segment,
///
/// `τ_ray(k) = τ_ray(k-1) + K·ℓ/6·(ρ(k-1) + 4·ρ(k-½) + ρ(k))`,
///
/// with `ρ` sampled exactly (bilinear in a slice is trilinear in the volume, zero outside the index
/// range; at the midpoint it is the mean of both slices, so it is one bilinear sample of the sum
/// of slices k-1 and k: two samples per ray and slice, not three). Along a segment inside one trilinear
/// cell `ρ` is a cubic, which Simpson integrates exactly. Each voxel's `τ` is then interpolated
/// from the 4×4 rays around it in its slice (Catmull-Rom, clamped to the four nearest rays, so
/// `τ ≥ 0` and no overshoot at shadow edges). A ray carries its `τ` along itself, so interpolation
/// error does not accumulate from slice to slice (re-interpolating `τ` from the previous slice at
/// every step, the textbook sweep, blurs shadows by ~√slices/2 voxels: |ΔL| ≈ 0.3 at a sphere's
/// shadow edge). Before the first slice lies a ghost slice where `ρ` is exactly 0 and nothing
/// beyond; rays crossing the lateral faces see the zero samples outside, like the reference.
///
/// Parallel over bands of voxel rows (one per rayon thread, module `band`), each sweeping all
/// slices on its own with no synchronisation between slices: per slice it gathers the rows it
/// samples into a zero-padded buffer, advances its rays and interpolates each voxel row right
/// after its four ray rows (from a ring buffer in L1). The rays drifting across a band boundary
/// are advanced by both bands; the result does not depend on the split (tested). The buffers
/// are a few slices in size per band (the ray lattice at most ~4 slices for a diagonal sun),
/// nothing is allocated per voxel. Empty space costs little, with the same bits: a window row
/// whose samples are all ±0 is not stepped (its rays keep their state, bit for bit), and a voxel
/// row whose rays have all seen only zeros gets τ = 0 without the interpolation. Cost ≈
/// 2·REFINE² = 32 bilinear samples per voxel: measured (`cloudloop-bench --only attenuation`,
/// AMD EPYC Zen 4, 2 threads, quiet) 128^3 sweep 3.7 ns/voxel, sweep + exp on avx512 4.0
/// ns/voxel, 35-45× a memcpy of the volume; 15× would need its FP add pipes, load ports and store
/// port 65-95% busy at once, about 3× what it achieves (BENCHMARKS.md).
///
/// Accuracy against the fine ray march ([`optical_depth_raymarch`](super::optical_depth_raymarch),
/// max |ΔL| in the tests): for axis-aligned and exactly diagonal suns the rays pass through the
/// voxel centres and the result is exact up to rounding (< 1e-4); for oblique suns ≤ 0.01 on smooth
/// random fields, ≈ 0.015 on a uniform sphere, a slab and white noise. The limit is features
/// thinner than the stencil: a filament one voxel thick with τ ≈ 1 across it gives up to ≈ 0.035 at
/// the edges of its shadow (≈ 0.08 at τ ≈ 3 per voxel), with a mean error below 1e-3. On the real
/// Mantaflow samples (sharp, K 1–1.5) the four suns of `bake/tests/attenuation_samples.rs` give ≤
/// 0.017, but over 60 random sun directions the max |ΔL| per frame ranges 0.007–0.083 (half of 240
/// ≤ 0.02): the worst directions are nearly parallel to a grid plane (one in-slice drift
/// `|s_u|/|s_a|` or `|s_v|/|s_a|` below ≈ 0.1), where the lattice drifts slowly across voxel
/// centres.
pub fn optical_depth(
    density: &[f32],
    dims: [usize; 3],
    sun: [f32; 3],
    extinction: f32,
    tau: &mut [f32],
) {
    optical_depth_refined(density, dims, sun, extinction, [REFINE; 2], tau)
}

/// [`optical_depth`] with `refine = [R_u, R_v]` rays per voxel length along the slice's two axes
/// (each 1..=[`REFINE`]; u is x for a dominant z or y, y for a dominant x; v is the other one).
/// Cost ∝ R_u·R_v. Exact for any R where the rays pass through the voxel centres (axis-aligned
/// and diagonal suns); elsewhere fewer rays lose accuracy on sharp fields (max |ΔL| on the
/// samples' four test suns: R = 1: 0.23, 2: 0.091, 3: 0.027, 4: 0.017), so [`optical_depth`]
/// uses [`REFINE`] on both axes.
pub fn optical_depth_refined(
    density: &[f32],
    dims: [usize; 3],
    sun: [f32; 3],
    extinction: f32,
    refine: [usize; 2],
    tau: &mut [f32],
) {
    run(density, dims, sun, extinction, refine, Out::Depth, tau)
}

/// What the sweep writes per voxel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Out {
    /// The optical depth τ.
    Depth,
    /// `exp(-τ)` ([`super::exp::exp_neg`]), applied to each voxel row as it is written, so
    /// [`super::attenuation`] needs no second pass over the volume.
    Transmittance,
}

/// [`optical_depth_refined`], writing `what` per voxel.
pub(super) fn run(
    density: &[f32],
    dims: [usize; 3],
    sun: [f32; 3],
    extinction: f32,
    refine: [usize; 2],
    what: Out,
    out: &mut [f32],
) {
    let n = check_arrays("optical_depth", density, dims, out);
    assert!(
        extinction.is_finite(),
        "optical_depth: extinction {extinction} is not finite"
    );
    let s = unit_sun("optical_depth", sun);
    if n == 0 {
        return;
    }
    let geo = Sweep::new(dims, s, extinction, refine);
    super::band::sweep(density, dims, &geo, what, out);
}

/// Ray lattice refinement of [`optical_depth`]: rays per voxel length along each in-slice axis.
///
/// 4, not 2: on the real Mantaflow samples (sharp, textured density) 2 rays per voxel gave
/// max |ΔL| = 0.091 and 3 gave 0.027 against the brute-force march (test
/// `bake/tests/attenuation_samples.rs`, worst of its four suns); 4 gives 0.017, inside the 0.02
/// requirement, at about 4× the cost of 2. Fewer rays on one axis only do not help either:
/// `[R_u, R_v]` = [4, 2] 0.035, [2, 4] 0.092, [4, 3] / [3, 4] over 60 random suns on the samples
/// up to 0.10 (≤ 0.02 in 40 % of the cases), against 0.083 (50 %) for [4, 4] (see
/// [`optical_depth`]).
pub const REFINE: usize = 4;
/// Zero border of the padded slice buffer (taps reach up to 3 voxels beyond the grid).
pub(super) const PAD: usize = 3;
/// Slices gathered and scattered together when the dominant axis is x (strided slices).
pub(super) const X_BLOCK: usize = 16;

/// Tap table of one sample kind for the R phases (the first R of [`REFINE`]): (padded cell
/// offset, fraction).
pub(super) type Taps = [(usize, f32); REFINE];

/// The ray lattice along one in-slice axis (u or v) of a sweep, in fine units (1/R voxel).
///
/// Ray `r` (an integer label) is at fine coordinate `r - k·d` on slice k, `d = R·s_axis/|s_a|`;
/// write `-k·d = i_k + f_k` (`i_k` integer, `f_k ∈ [0, 1)`). The window of slice k holds the
/// `R(n + 3)` rays `r = m - 2R - i_k`, `m = Q·R + p` (Q in 0..n+3, phase p in 0..R): every ray that
/// can see a non-zero sample of the slice at k or k ± ½, i.e. whose coarse coordinate there lies in
/// (-1, n). Voxel centre x lies between window rays `R(x + 2) - 1` and `R(x + 2)` with weights
/// `f_k` and `1 - f_k`. Rays are stored by label; the window of slice k starts at `i_max - i_k`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Lattice {
    pub(super) n: usize,
    /// Rays per voxel length R (1..=[`REFINE`]).
    pub(super) r: usize,
    pub(super) d: f64,
    pub(super) i_max: isize,
    /// Rays stored (all windows of the sweep).
    pub(super) width: usize,
}

impl Lattice {
    fn new(n: usize, off: f64, slices: usize, r: usize) -> Lattice {
        assert!((1..=REFINE).contains(&r), "refinement {r}");
        let d = off * r as f64;
        let i = |k: usize| (-(k as f64) * d).floor() as isize;
        let last = slices.saturating_sub(1);
        let (i_min, i_max) = (i(0).min(i(last)), i(0).max(i(last)));
        Lattice {
            n,
            r,
            d,
            i_max,
            width: r * (n + 3) + (i_max - i_min) as usize,
        }
    }

    /// Stored rays per phase, and per lattice row (phase-major: `(ρ mod R)·wq + ρ div R`).
    pub(super) fn phase_len(&self) -> usize {
        self.width.div_ceil(self.r)
    }

    pub(super) fn row_len(&self) -> usize {
        self.r * self.phase_len()
    }

    pub(super) fn window_len(&self) -> usize {
        self.r * (self.n + 3)
    }

    /// `(i_k, f_k)` of the ray position `-x·d = i + f` at (fractional) slice x.
    fn split(&self, x: f64) -> (isize, f64) {
        let y = -x * self.d;
        let i = y.floor();
        (i as isize, y - i)
    }

    pub(super) fn window_start(&self, k: usize) -> usize {
        (self.i_max - self.split(k as f64).0) as usize
    }

    pub(super) fn frac(&self, k: usize) -> f32 {
        self.split(k as f64).1 as f32
    }

    /// Tap tables at slice k for the samples at k - ½ and k. Window ray `m = Q·R + p` at
    /// fine coordinate `m - 2R + e` (`e = f_k - δ·d`) has coarse coordinate `Q - 2 + y`,
    /// `y = (p + e)/R ∈ [-½, 3/2)`; with `y = c + fr` its taps are the padded cells `Q + 1 + c`
    /// and `Q + 2 + c` (PAD = 3).
    pub(super) fn taps(&self, k: usize) -> [Taps; 2] {
        let (i_k, _) = self.split(k as f64);
        [-0.5, 0.0].map(|delta| {
            let (i, f) = self.split(k as f64 + delta);
            let e = (i - i_k) as f64 + f;
            std::array::from_fn(|p| {
                let y = (p as f64 + e) / self.r as f64;
                let c = y.floor();
                ((c + 1.0) as usize, (y - c) as f32)
            })
        })
    }
}

/// Geometry of one sweep: dominant axis, in-slice lattices, Simpson weights.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sweep {
    /// Dominant axis (0 = x, 1 = y, 2 = z); the in-slice axes are u (faster in memory) and v.
    pub(super) a: usize,
    pub(super) n_a: usize,
    /// Density strides along a, u, v.
    pub(super) stride_a: usize,
    pub(super) stride_u: usize,
    pub(super) stride_v: usize,
    /// The sun lies toward +a: the sweep starts at slice n_a - 1.
    pub(super) sun_positive: bool,
    pub(super) lattice_u: Lattice,
    pub(super) lattice_v: Lattice,
    /// Simpson weights K·ℓ/3 (on the sum of both slices at the midpoint, i.e. 4·K·ℓ/6 on their
    /// mean) and K·ℓ/6 (each end).
    pub(super) simpson_mid: f32,
    pub(super) simpson_end: f32,
    /// Skip the steps and interpolations that only see ±0 (`sweep_band`): always, but for the
    /// test that compares the bits with and without.
    pub(super) skip_empty: bool,
}

impl Sweep {
    pub(super) fn new(
        dims: [usize; 3],
        s: [f64; 3],
        extinction: f32,
        [ru, rv]: [usize; 2],
    ) -> Sweep {
        // Largest |s_a|, ties to the higher axis (contiguous slices).
        let mut a = 2;
        for axis in [1, 0] {
            if s[axis].abs() > s[a].abs() {
                a = axis;
            }
        }
        let (u, v) = match a {
            2 => (0, 1),
            1 => (0, 2),
            _ => (1, 2),
        };
        let strides = [1, dims[0], dims[0] * dims[1]];
        let inv = 1.0 / s[a].abs();
        let kl = f64::from(extinction) * inv;
        Sweep {
            a,
            n_a: dims[a],
            stride_a: strides[a],
            stride_u: strides[u],
            stride_v: strides[v],
            sun_positive: s[a] > 0.0,
            lattice_u: Lattice::new(dims[u], s[u] * inv, dims[a], ru),
            lattice_v: Lattice::new(dims[v], s[v] * inv, dims[a], rv),
            simpson_mid: (kl / 3.0) as f32,
            simpson_end: (kl / 6.0) as f32,
            skip_empty: true,
        }
    }
}

/// One window row's step ([`cloudloop_isa::Kernel`], compiled per ISA with the same operations):
/// blend each sample kind's two slice rows vertically into `blend` (the midpoint's rows are
/// [`SumRows`] of slices k-1 and k: `mid_rows = (lo, hi, fr)`; the slice-k sample's
/// `now_rows = (lo, hi, fr)`), then [`advance_rays`].
pub(super) struct AdvanceRow<'a> {
    pub(super) g: &'a mut [f32],
    pub(super) t: &'a mut [f32],
    pub(super) blend: &'a mut [f32],
    pub(super) mid_rows: (&'a [f32], &'a [f32], f32),
    pub(super) now_rows: (&'a [f32], &'a [f32], f32),
    pub(super) pw: usize,
    pub(super) nq: usize,
    pub(super) wq: usize,
    pub(super) ru: usize,
    pub(super) su: usize,
    pub(super) cols: &'a [Taps; 2],
    pub(super) mid: f32,
    pub(super) end: f32,
}

impl cloudloop_isa::Kernel for AdvanceRow<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        let AdvanceRow {
            g,
            t,
            blend,
            mid_rows: (ml, mh, fm),
            now_rows: (lo, hi, fr),
            pw,
            nq,
            wq,
            ru,
            su,
            cols,
            mid,
            end,
        } = self;
        let (out_mid, out_now) = blend.split_at_mut(pw);
        let (gm, gr) = (1.0 - fm, 1.0 - fr);
        for ((o, &l), &h) in out_mid.iter_mut().zip(ml).zip(mh) {
            *o = gm * l + fm * h;
        }
        for ((o, &l), &h) in out_now[..pw].iter_mut().zip(lo).zip(hi) {
            *o = gr * l + fr * h;
        }
        advance_rays(g, t, blend, pw, nq, wq, ru, su, cols, mid, end);
    }
}

/// The padded rows of slices k-1 and k summed, element by element, into `sum`: the midpoint
/// sample's rows, computed once per slice row instead of once per window row that reads them
/// (four per row at R = 4). `src` is the band's ring (`[row][slot][column]`, `slots` slots of
/// `pw` columns), `sum` one slice `[row][column]`. Also marks in `live[row]` the rows that hold
/// a value other than ±0: [`LIVE_SUM`] in the sum, [`LIVE_NOW`] in slice k's row.
pub(super) struct SumRows<'a> {
    pub(super) src: &'a [f32],
    pub(super) rows: std::ops::Range<usize>,
    pub(super) slots: usize,
    pub(super) prev: usize,
    pub(super) now: usize,
    pub(super) pw: usize,
    pub(super) sum: &'a mut [f32],
    pub(super) live: &'a mut [u8],
}

/// [`SumRows`]'s mark of a row whose midpoint sum is not all ±0.
pub(super) const LIVE_SUM: u8 = 1;
/// [`SumRows`]'s mark of a row whose slice-k values are not all ±0.
pub(super) const LIVE_NOW: u8 = 2;

impl cloudloop_isa::Kernel for SumRows<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        let SumRows {
            src,
            rows,
            slots,
            prev,
            now,
            pw,
            sum,
            live,
        } = self;
        // The OR of the bit patterns without the sign bit is 0 exactly when every value is ±0.
        const MAGNITUDE: u32 = 0x7fff_ffff;
        for r in rows {
            let row = &src[r * slots * pw..][..slots * pw];
            let (a, b) = (&row[prev * pw..][..pw], &row[now * pw..][..pw]);
            let (mut any_sum, mut any_now) = (0u32, 0u32);
            for ((o, &a), &b) in sum[r * pw..][..pw].iter_mut().zip(a).zip(b) {
                *o = a + b;
                any_sum |= o.to_bits();
                any_now |= b.to_bits();
            }
            let mark = |any: u32, flag: u8| if any & MAGNITUDE != 0 { flag } else { 0 };
            live[r] = mark(any_sum, LIVE_SUM) | mark(any_now, LIVE_NOW);
        }
    }
}

/// [`interpolate_row`] as a [`cloudloop_isa::Kernel`], then `exp(-τ)` over the row for
/// [`Out::Transmittance`].
pub(super) struct InterpolateRow<'a> {
    pub(super) rows: [&'a [f32]; 4],
    pub(super) cu: [f32; 4],
    pub(super) cv: [f32; 4],
    pub(super) scratch: &'a mut [f32],
    pub(super) nq: usize,
    pub(super) ru: usize,
    pub(super) what: Out,
    pub(super) out: &'a mut [f32],
}

impl cloudloop_isa::Kernel for InterpolateRow<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        interpolate_row(
            self.rows,
            self.cu,
            self.cv,
            self.scratch,
            self.nq,
            self.ru,
            self.out,
        );
        if self.what == Out::Transmittance {
            for x in self.out.iter_mut() {
                *x = exp_neg(*x);
            }
        }
    }
}

/// Advances one window row of rays by one slice. `blend` holds, per sample kind δ (k - ½, then
/// k), the slice rows around the samples blended vertically (`pw` values each; at k - ½ the sum of
/// slices k-1 and k); `cols[δ][p]` are the horizontal taps per phase. Window ray `Q·R + p` is
/// lattice ray `ρ = Q·R + p + su`, stored in `g` at `(ρ mod R)·wq + ρ div R`; its τ goes to
/// `t[p·nq + Q]`. Per ray, with the ray state `G = τ(k-1) + end·ρ(k-1)`:
/// `τ = G + mid·(ρ_{k-1} + ρ_k)(k-½) + end·ρ(k)`, then `G = τ + end·ρ(k)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn advance_rays(
    g: &mut [f32],
    t: &mut [f32],
    blend: &[f32],
    pw: usize,
    nq: usize,
    wq: usize,
    ru: usize,
    su: usize,
    cols: &[Taps; 2],
    mid: f32,
    end: f32,
) {
    // Per kind: the taps of ray Q are row[Q + c] and row[Q + c + 1], their weights the kind's
    // Simpson weight times (1 - f, f).
    #[inline(always)]
    fn tap(row: &[f32], (c, f): (usize, f32), w: f32, nq: usize) -> (&[f32], &[f32], f32, f32) {
        (&row[c..][..nq], &row[c + 1..][..nq], w * (1.0 - f), w * f)
    }
    let (mid_row, now_row) = blend[..2 * pw].split_at(pw);
    for (p, t) in t.chunks_exact_mut(nq).enumerate() {
        let g = &mut g[ray_offset(p, su, ru, wq)..][..nq];
        let (m0, m1, wm0, wm1) = tap(mid_row, cols[0][p], mid, nq);
        let (n0, n1, wn0, wn1) = tap(now_row, cols[1][p], end, nq);
        for (((((g, t), &m0), &m1), &n0), &n1) in g
            .iter_mut()
            .zip(t.iter_mut())
            .zip(m0)
            .zip(m1)
            .zip(n0)
            .zip(n1)
        {
            let now = wn0 * n0 + wn1 * n1;
            let tv = *g + (wm0 * m0 + wm1 * m1) + now;
            *t = tv;
            *g = tv + now;
        }
    }
}

/// Where the state of window ray `Q·R + p` (lattice ray `ρ = Q·R + p + su`) of a window row
/// starts in its lattice row: `(ρ mod R)·wq + ρ div R` for Q = 0 (see [`advance_rays`]).
#[inline(always)]
fn ray_offset(p: usize, su: usize, ru: usize, wq: usize) -> usize {
    let lattice = p + su;
    (lattice % ru) * wq + lattice / ru
}

/// [`advance_rays`] for a window row whose samples are all ±0: each ray's `τ = G + 0 + 0` and
/// `G = τ + 0` are `G` itself, bit for bit, so its τ is its state, copied. (`x + (±0) = x` for
/// every finite x but -0, and G is never -0: it starts at +0, and a sum is -0 only when every
/// addend is.)
pub(super) fn carry_rays(g: &[f32], t: &mut [f32], nq: usize, wq: usize, ru: usize, su: usize) {
    for (p, t) in t.chunks_exact_mut(nq).enumerate() {
        t.copy_from_slice(&g[ray_offset(p, su, ru, wq)..][..nq]);
    }
}

/// Catmull-Rom weights of the points at -1, 0, 1, 2 for a position `t ∈ [0, 1]` between 0 and 1.
pub(super) fn catmull_rom(t: f32) -> [f32; 4] {
    let (t2, t3) = (t * t, t * t * t);
    [
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    ]
}

/// `τ` of the voxels of one row (`out`): bicubic (Catmull-Rom) in the window rays around each
/// voxel centre, clamped to the range of the four nearest rays. `rows` are window rows
/// `R(v + 2) - 2 ..= R(v + 2) + 1`, each `[phase][Q]` with `nq` rays per phase; voxel x uses
/// window rays `R(x + 2) + j`, j in -2..=1. `scratch` holds 3 window rows.
#[inline(always)]
fn interpolate_row(
    rows: [&[f32]; 4],
    cu: [f32; 4],
    cv: [f32; 4],
    scratch: &mut [f32],
    nq: usize,
    ru: usize,
    out: &mut [f32],
) {
    let len = rows[0].len();
    let (col, rest) = scratch.split_at_mut(len);
    let (lo, hi) = rest.split_at_mut(len);
    let [r0, r1, r2, r3] = rows;
    for ((((((c, l), h), &a), &b), &d), &e) in col
        .iter_mut()
        .zip(lo.iter_mut())
        .zip(hi.iter_mut())
        .zip(r0)
        .zip(r1)
        .zip(r2)
        .zip(r3)
    {
        *c = (cv[0] * a + cv[1] * b) + (cv[2] * d + cv[3] * e);
        *l = lesser(b, d);
        *h = greater(b, d);
    }
    let n = out.len();
    // Window ray R(x + 2) + j is phase j mod R, Q = x + 2 + ⌊j / R⌋.
    fn at(buf: &[f32], j: isize, r: usize, nq: usize, n: usize) -> &[f32] {
        let r = r as isize;
        let start = j.rem_euclid(r) as usize * nq + (2 + j.div_euclid(r)) as usize;
        &buf[start..][..n]
    }
    let at = |buf, j| at(buf, j, ru, nq, n);
    let (c0, c1, c2, c3) = (at(col, -2), at(col, -1), at(col, 0), at(col, 1));
    let (l1, l2, h1, h2) = (at(lo, -1), at(lo, 0), at(hi, -1), at(hi, 0));
    for (((((((o, &c0), &c1), &c2), &c3), (&l1, &l2)), &h1), &h2) in out
        .iter_mut()
        .zip(c0)
        .zip(c1)
        .zip(c2)
        .zip(c3)
        .zip(l1.iter().zip(l2))
        .zip(h1)
        .zip(h2)
    {
        let v = (cu[0] * c0 + cu[1] * c1) + (cu[2] * c2 + cu[3] * c3);
        // max-then-min, not `f32::clamp`: clamp asserts lo <= hi per element (always true here:
        // lo <= l1 <= h1 <= hi), and that panic branch kept LLVM from vectorising this loop.
        let (lo, hi) = (lesser(l1, l2), greater(h1, h2));
        *o = lesser(greater(v, lo), hi);
    }
}

/// `a < b ? a : b`: one `minps` on x86 (`f32::min`'s NaN rule costs a compare and a blend per
/// call). τ is never NaN (finite density and K), and either form gives the same bits on every ISA.
#[inline(always)]
fn lesser(a: f32, b: f32) -> f32 {
    if a < b {
        a
    } else {
        b
    }
}

/// `a > b ? a : b`: one `maxps` on x86 (see [`lesser`]).
#[inline(always)]
fn greater(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}
