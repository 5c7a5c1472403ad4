//! Eq. 3, production kernel: the O(N) slice sweep of [`optical_depth`].

use rayon::prelude::*;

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
/// range; at the midpoint it is the mean of both slices). Along a segment inside one trilinear
/// cell `ρ` is a cubic, which Simpson integrates exactly. Each voxel's `τ` is then interpolated
/// from the 4×4 rays around it in its slice (Catmull-Rom, clamped to the four nearest rays, so
/// `τ ≥ 0` and no overshoot at shadow edges). A ray carries its `τ` along itself, so interpolation
/// error does not accumulate from slice to slice (re-interpolating `τ` from the previous slice at
/// every step, the textbook sweep, blurs shadows by ~√slices/2 voxels: |ΔL| ≈ 0.3 at a sphere's
/// shadow edge). Before the first slice lies a ghost slice where `ρ` is exactly 0 and nothing
/// beyond; rays crossing the lateral faces see the zero samples outside, like the reference.
///
/// Per slice: gather it into a zero-padded buffer, advance the rays, interpolate — each parallel
/// over rows; the buffers are a few slices in size (the ray lattice at most ~4 slices for a
/// diagonal sun), nothing is allocated per voxel. Cost ≈ 3·REFINE² bilinear samples per voxel.
///
/// Accuracy against the fine ray march ([`optical_depth_raymarch`], max |ΔL| in the tests): for
/// axis-aligned and exactly diagonal suns the rays pass through the voxel centres and the result
/// is exact up to rounding (< 1e-4); for oblique suns ≤ 0.01 on smooth random fields, ≈ 0.015 on
/// a uniform sphere, a slab and white noise. The limit is features thinner than the stencil: a
/// filament one voxel thick with τ ≈ 1 across it gives up to ≈ 0.035 at the edges of its shadow
/// (≈ 0.08 at τ ≈ 3 per voxel), with a mean error below 1e-3.
pub fn optical_depth(
    density: &[f32],
    dims: [usize; 3],
    sun: [f32; 3],
    extinction: f32,
    tau: &mut [f32],
) {
    let n = check_arrays("optical_depth", density, dims, tau);
    assert!(
        extinction.is_finite(),
        "optical_depth: extinction {extinction} is not finite"
    );
    let s = unit_sun("optical_depth", sun);
    if n == 0 {
        return;
    }
    let geo = Sweep::new(dims, s, extinction);
    let (lu, lv) = (&geo.lattice_u, &geo.lattice_v);
    let (n_u, n_v) = (lu.n, lv.n);
    let [nx, ny, _] = dims;
    // Slices whose rows are strided in memory (dominant axis x) are gathered and scattered in
    // blocks of consecutive slices, so every cache line of density and tau is touched once.
    let block = if geo.stride_u == 1 {
        1
    } else {
        X_BLOCK.min(geo.n_a)
    };
    // Zero-padded copies of `block` slices, layout [padded row][slice in block][padded column].
    let pw = n_u + 2 * PAD;
    let mut src = vec![0.0f32; (n_v + 2 * PAD) * block * pw];
    let mut out_block = vec![0.0f32; if block > 1 { n_v * block * n_u } else { 0 }];
    // Ray state G = τ_ray(k) + K·ℓ/6·ρ(k) + K·ℓ/3·ρ_k(k+½) (the slice-k terms of the next Simpson
    // step), one lattice row per ray row, phase-major within a row (see Lattice).
    let g_row = lu.row_len();
    let mut g = vec![0.0f32; lv.width * g_row];
    // The window rays' τ at the current slice, rows [phase][Q].
    let (nq, wh) = (n_u + 3, lv.window_len());
    let mut window = vec![0.0f32; wh * REFINE * nq];
    let rows_per_task = (2048 / pw).max(1);
    let (mid, end) = (geo.simpson_mid, geo.simpson_end);
    let slice_of = |k: usize| if geo.sun_positive { geo.n_a - 1 - k } else { k };

    for k in 0..geo.n_a {
        let b = k % block;
        let c = slice_of(k);
        if b == 0 {
            let count = block.min(geo.n_a - k);
            let first = [slice_of(k), slice_of(k + count - 1)]
                .into_iter()
                .min()
                .unwrap_or(0);
            src[PAD * block * pw..(PAD + n_v) * block * pw]
                .par_chunks_mut(block * pw)
                .enumerate()
                .with_min_len(rows_per_task)
                .for_each(|(v, rows)| {
                    if block == 1 {
                        let from = c * geo.stride_a + v * geo.stride_v;
                        rows[PAD..PAD + n_u].copy_from_slice(&density[from..from + n_u]);
                    } else {
                        // Dominant x: u = y, v = z; slices first..first+count are contiguous in x.
                        for u in 0..n_u {
                            let line = &density[nx * (u + ny * v) + first..][..count];
                            for (i, &d) in line.iter().enumerate() {
                                let bi = slice_of(k).abs_diff(first + i);
                                rows[bi * pw + PAD + u] = d;
                            }
                        }
                    }
                });
        }

        // Advance the window's rays through this slice.
        let (tu, tv) = (lu.taps(k), lv.taps(k));
        let (su, sv) = (lu.window_start(k), lv.window_start(k));
        let src = &src[..];
        let slice_row = |r: usize| &src[(r * block + b) * pw..][..pw];
        g[sv * g_row..(sv + wh) * g_row]
            .par_chunks_mut(g_row)
            .zip(window.par_chunks_mut(REFINE * nq))
            .enumerate()
            .with_min_len(rows_per_task)
            .for_each_init(
                || vec![0.0f32; 3 * pw],
                |blend, (j, (g, t))| {
                    // Window row j = Q·R + p: per sample kind, its two slice rows.
                    let (q, p) = (j / REFINE, j % REFINE);
                    let rows = std::array::from_fn(|kind| {
                        let (r, fr) = tv[kind][p];
                        (slice_row(q + r), slice_row(q + r + 1), fr)
                    });
                    cloudloop_isa::dispatch(AdvanceRow {
                        g,
                        t,
                        blend,
                        rows,
                        pw,
                        nq,
                        wq: lu.phase_len(),
                        su,
                        cols: &tu,
                        mid,
                        end,
                    });
                },
            );

        // Voxel centres from the 4×4 surrounding rays.
        let window = &window[..];
        let (cu, cv) = (catmull_rom(1.0 - lu.frac(k)), catmull_rom(1.0 - lv.frac(k)));
        let interp = |scratch: &mut Vec<f32>, v: usize, out: &mut [f32]| {
            let m = REFINE * (v + 2);
            let rows: [&[f32]; 4] =
                std::array::from_fn(|i| &window[(m + i - 2) * REFINE * nq..][..REFINE * nq]);
            cloudloop_isa::dispatch(InterpolateRow {
                rows,
                cu,
                cv,
                scratch,
                nq,
                out,
            });
        };
        let init = || vec![0.0f32; 3 * REFINE * nq];
        match geo.a {
            // Slice = one z-plane; row v = y is contiguous in tau.
            2 => tau[c * nx * ny..(c + 1) * nx * ny]
                .par_chunks_mut(nx)
                .enumerate()
                .with_min_len(rows_per_task)
                .for_each_init(init, |s, (v, out)| interp(s, v, out)),
            // Slice = the rows y = c of all z-planes; row v = z is contiguous.
            1 => tau
                .par_chunks_mut(nx * ny)
                .enumerate()
                .with_min_len(rows_per_task)
                .for_each_init(init, |s, (v, plane)| {
                    interp(s, v, &mut plane[c * nx..][..nx])
                }),
            // Slice = the columns x = c of all z-planes: into the block, scattered below.
            _ => out_block
                .par_chunks_mut(block * n_u)
                .enumerate()
                .with_min_len(rows_per_task)
                .for_each_init(init, |s, (v, rows)| {
                    interp(s, v, &mut rows[b * n_u..][..n_u])
                }),
        }
        if block > 1 && (b + 1 == block || k + 1 == geo.n_a) {
            let count = b + 1;
            let k0 = k - b;
            let first = [slice_of(k0), slice_of(k)].into_iter().min().unwrap_or(0);
            let out_block = &out_block[..];
            tau.par_chunks_mut(nx * ny)
                .enumerate()
                .for_each(|(v, plane)| {
                    for u in 0..n_u {
                        let line = &mut plane[nx * u + first..][..count];
                        for (i, t) in line.iter_mut().enumerate() {
                            let bi = slice_of(k0).abs_diff(first + i);
                            *t = out_block[(v * block + bi) * n_u + u];
                        }
                    }
                });
        }
    }
}

/// Ray lattice refinement of [`optical_depth`]: rays per voxel length along each in-slice axis.
///
/// 4, not 2: on the real Mantaflow samples (sharp, textured density) 2 rays per voxel gave
/// max |ΔL| = 0.040 and 3 gave 0.027 against the brute-force march (test
/// `bake/tests/attenuation_samples.rs`); 4 gives 0.017, inside the 0.02 requirement, at about
/// 4× the cost of 2.
pub const REFINE: usize = 4;
/// Zero border of the padded slice buffer (taps reach up to 3 voxels beyond the grid).
const PAD: usize = 3;
/// Slices gathered and scattered together when the dominant axis is x (strided slices).
const X_BLOCK: usize = 16;

/// Tap table of one sample kind for the R phases: (padded cell offset, fraction).
type Taps = [(usize, f32); REFINE];

/// The ray lattice along one in-slice axis (u or v) of a sweep, in fine units (1/R voxel).
///
/// Ray `r` (an integer label) is at fine coordinate `r - k·d` on slice k, `d = R·s_axis/|s_a|`;
/// write `-k·d = i_k + f_k` (`i_k` integer, `f_k ∈ [0, 1)`). The window of slice k holds the
/// `R(n + 3)` rays `r = m - 2R - i_k`, `m = Q·R + p` (Q in 0..n+3, phase p in 0..R): every ray that
/// can see a non-zero sample of the slice at k or k ± ½, i.e. whose coarse coordinate there lies in
/// (-1, n). Voxel centre x lies between window rays `R(x + 2) - 1` and `R(x + 2)` with weights
/// `f_k` and `1 - f_k`. Rays are stored by label; the window of slice k starts at `i_max - i_k`.
#[derive(Debug, Clone, Copy)]
struct Lattice {
    n: usize,
    d: f64,
    i_max: isize,
    /// Rays stored (all windows of the sweep).
    width: usize,
}

impl Lattice {
    fn new(n: usize, off: f64, slices: usize) -> Lattice {
        let d = off * REFINE as f64;
        let i = |k: usize| (-(k as f64) * d).floor() as isize;
        let last = slices.saturating_sub(1);
        let (i_min, i_max) = (i(0).min(i(last)), i(0).max(i(last)));
        Lattice {
            n,
            d,
            i_max,
            width: REFINE * (n + 3) + (i_max - i_min) as usize,
        }
    }

    /// Stored rays per phase, and per lattice row (phase-major: `(ρ mod R)·wq + ρ div R`).
    fn phase_len(&self) -> usize {
        self.width.div_ceil(REFINE)
    }

    fn row_len(&self) -> usize {
        REFINE * self.phase_len()
    }

    fn window_len(&self) -> usize {
        REFINE * (self.n + 3)
    }

    /// `(i_k, f_k)` of the ray position `-x·d = i + f` at (fractional) slice x.
    fn split(&self, x: f64) -> (isize, f64) {
        let y = -x * self.d;
        let i = y.floor();
        (i as isize, y - i)
    }

    fn window_start(&self, k: usize) -> usize {
        (self.i_max - self.split(k as f64).0) as usize
    }

    fn frac(&self, k: usize) -> f32 {
        self.split(k as f64).1 as f32
    }

    /// Tap tables at slice k for the samples at k - ½, k, k + ½. Window ray `m = Q·R + p` at
    /// fine coordinate `m - 2R + e` (`e = f_k - δ·d`) has coarse coordinate `Q - 2 + y`,
    /// `y = (p + e)/R ∈ [-½, 3/2)`; with `y = c + fr` its taps are the padded cells `Q + 1 + c`
    /// and `Q + 2 + c` (PAD = 3).
    fn taps(&self, k: usize) -> [Taps; 3] {
        let (i_k, _) = self.split(k as f64);
        [-0.5, 0.0, 0.5].map(|delta| {
            let (i, f) = self.split(k as f64 + delta);
            let e = (i - i_k) as f64 + f;
            std::array::from_fn(|p| {
                let y = (p as f64 + e) / REFINE as f64;
                let c = y.floor();
                ((c + 1.0) as usize, (y - c) as f32)
            })
        })
    }
}

/// Geometry of one sweep: dominant axis, in-slice lattices, Simpson weights.
#[derive(Debug, Clone, Copy)]
struct Sweep {
    /// Dominant axis (0 = x, 1 = y, 2 = z); the in-slice axes are u (faster in memory) and v.
    a: usize,
    n_a: usize,
    /// Density strides along a, u, v.
    stride_a: usize,
    stride_u: usize,
    stride_v: usize,
    /// The sun lies toward +a: the sweep starts at slice n_a - 1.
    sun_positive: bool,
    lattice_u: Lattice,
    lattice_v: Lattice,
    /// Simpson weights K·ℓ/3 (each half of the midpoint) and K·ℓ/6 (each end).
    simpson_mid: f32,
    simpson_end: f32,
}

impl Sweep {
    fn new(dims: [usize; 3], s: [f64; 3], extinction: f32) -> Sweep {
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
            lattice_u: Lattice::new(dims[u], s[u] * inv, dims[a]),
            lattice_v: Lattice::new(dims[v], s[v] * inv, dims[a]),
            simpson_mid: (kl / 3.0) as f32,
            simpson_end: (kl / 6.0) as f32,
        }
    }
}

/// One window row's step ([`cloudloop_isa::Kernel`], compiled per ISA with the same operations):
/// blend each sample kind's two slice rows `(lo, hi, fr)` vertically into `blend`, then
/// [`advance_rays`].
struct AdvanceRow<'a> {
    g: &'a mut [f32],
    t: &'a mut [f32],
    blend: &'a mut [f32],
    rows: [(&'a [f32], &'a [f32], f32); 3],
    pw: usize,
    nq: usize,
    wq: usize,
    su: usize,
    cols: &'a [Taps; 3],
    mid: f32,
    end: f32,
}

impl cloudloop_isa::Kernel for AdvanceRow<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        let AdvanceRow {
            g,
            t,
            blend,
            rows,
            pw,
            nq,
            wq,
            su,
            cols,
            mid,
            end,
        } = self;
        for (out, (lo, hi, fr)) in blend.chunks_exact_mut(pw).zip(rows) {
            for ((o, &l), &h) in out.iter_mut().zip(lo).zip(hi) {
                *o = l + fr * (h - l);
            }
        }
        advance_rays(g, t, blend, pw, nq, wq, su, cols, mid, end);
    }
}

/// [`interpolate_row`] as a [`cloudloop_isa::Kernel`].
struct InterpolateRow<'a> {
    rows: [&'a [f32]; 4],
    cu: [f32; 4],
    cv: [f32; 4],
    scratch: &'a mut [f32],
    nq: usize,
    out: &'a mut [f32],
}

impl cloudloop_isa::Kernel for InterpolateRow<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        interpolate_row(self.rows, self.cu, self.cv, self.scratch, self.nq, self.out);
    }
}

/// Advances one window row of rays by one slice. `blend` holds, per sample kind δ (k - ½, k,
/// k + ½), the two slice rows around the samples blended vertically (`pw` values each); `cols[δ][p]`
/// are the horizontal taps per phase. Window ray `Q·R + p` is lattice ray `ρ = Q·R + p + su`, stored
/// in `g` at `(ρ mod R)·wq + ρ div R`; its τ goes to `t[p·nq + Q]`. Per ray:
/// `τ = G + mid·ρ(k-½) + end·ρ(k)`, then `G = τ + end·ρ(k) + mid·ρ(k+½)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn advance_rays(
    g: &mut [f32],
    t: &mut [f32],
    blend: &[f32],
    pw: usize,
    nq: usize,
    wq: usize,
    su: usize,
    cols: &[Taps; 3],
    mid: f32,
    end: f32,
) {
    for (p, t) in t.chunks_exact_mut(nq).enumerate() {
        let lattice = p + su;
        let g = &mut g[(lattice % REFINE) * wq + lattice / REFINE..][..nq];
        // Per kind: the taps of ray Q are row[Q + c] and row[Q + c + 1].
        let tap = |kind: usize| {
            let (c, f) = cols[kind][p];
            let row = &blend[kind * pw..][..pw];
            (&row[c..][..nq], &row[c + 1..][..nq], f)
        };
        let ((b0, b1, fb), (n0, n1, fnow), (a0, a1, fa)) = (tap(0), tap(1), tap(2));
        for (((((((g, t), &b0), &b1), &n0), &n1), &a0), &a1) in g
            .iter_mut()
            .zip(t.iter_mut())
            .zip(b0)
            .zip(b1)
            .zip(n0)
            .zip(n1)
            .zip(a0)
            .zip(a1)
        {
            let now = end * (n0 + fnow * (n1 - n0));
            let tv = *g + mid * (b0 + fb * (b1 - b0)) + now;
            *t = tv;
            *g = tv + now + mid * (a0 + fa * (a1 - a0));
        }
    }
}

/// Catmull-Rom weights of the points at -1, 0, 1, 2 for a position `t ∈ [0, 1]` between 0 and 1.
fn catmull_rom(t: f32) -> [f32; 4] {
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
        *l = b.min(d);
        *h = b.max(d);
    }
    let n = out.len();
    // Window ray R(x + 2) + j is phase j mod R, Q = x + 2 + ⌊j / R⌋.
    fn at(buf: &[f32], j: isize, nq: usize, n: usize) -> &[f32] {
        let r = REFINE as isize;
        let start = j.rem_euclid(r) as usize * nq + (2 + j.div_euclid(r)) as usize;
        &buf[start..][..n]
    }
    let at = |buf, j| at(buf, j, nq, n);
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
        *o = v.clamp(l1.min(l2), h1.max(h2));
    }
}
