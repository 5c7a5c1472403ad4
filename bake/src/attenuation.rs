//! Sun attenuation, eq. 3 of the paper: `L_i(p) = exp(-τ_i(p))` with the optical depth
//! `τ_i(p) = K ∫_0^∞ ρ_i(p + t s) dt`.
//!
//! Conventions (binding for bake and player): `t` is measured in voxel lengths, `s` is the unit
//! vector toward the sun (any direction), and `ρ` is the trilinear interpolation of the voxel
//! samples, voxel `(x, y, z)` (index `x + nx·(y + ny·z)`) having its centre at `(x, y, z)`; samples
//! outside the index range count as 0, so `ρ` vanishes outside the open box `(-1, n)` per axis.
//!
//! [`optical_depth`] is the O(N) production sweep; [`optical_depth_raymarch`] is the brute-force
//! per-voxel ray march (the reference, and the paper's "without precomputation" baseline).
//!
//! Preconditions (programmer errors, asserted; the CLI validates user input before calling):
//! `density` and the output have `nx·ny·nz` elements, `sun` is finite and non-zero (it is
//! normalised here), `extinction` is finite. Density is expected to be non-negative; negative
//! values are integrated as they are.

use rayon::prelude::*;

/// Trilinear interpolation of `density` at `p` (voxel units, voxel `(x, y, z)` centred at
/// `(x, y, z)`), with samples outside the index range counting as 0: the result is 0 outside the
/// open box `(-1, nx) × (-1, ny) × (-1, nz)` and for non-finite `p`.
pub fn sample_trilinear(density: &[f32], dims: [usize; 3], p: [f32; 3]) -> f32 {
    let [nx, ny, nz] = dims;
    assert_eq!(
        density.len(),
        nx * ny * nz,
        "sample_trilinear: density has {} values, dims {dims:?} need {}",
        density.len(),
        nx * ny * nz
    );
    let mut base = [0isize; 3];
    let mut frac = [0.0f32; 3];
    for a in 0..3 {
        let c = p[a];
        // Also rejects NaN.
        if !(c > -1.0 && c < dims[a] as f32) {
            return 0.0;
        }
        let f = c.floor();
        base[a] = f as isize;
        frac[a] = c - f;
    }
    let inside = |i: isize, n: usize| i >= 0 && (i as usize) < n;
    let mut sum = 0.0f32;
    for dz in 0..2 {
        let z = base[2] + dz;
        if !inside(z, nz) {
            continue;
        }
        let wz = if dz == 0 { 1.0 - frac[2] } else { frac[2] };
        for dy in 0..2 {
            let y = base[1] + dy;
            if !inside(y, ny) {
                continue;
            }
            let wy = if dy == 0 { 1.0 - frac[1] } else { frac[1] };
            for dx in 0..2 {
                let x = base[0] + dx;
                if !inside(x, nx) {
                    continue;
                }
                let wx = if dx == 0 { 1.0 - frac[0] } else { frac[0] };
                let idx = x as usize + nx * (y as usize + ny * z as usize);
                sum += wz * wy * wx * density[idx];
            }
        }
    }
    sum
}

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
                    // Window row j = Q·R + p: per sample kind, blend its two slice rows.
                    let (q, p) = (j / REFINE, j % REFINE);
                    for (kind, out) in blend.chunks_exact_mut(pw).enumerate() {
                        let (r, fr) = tv[kind][p];
                        let (lo, hi) = (slice_row(q + r), slice_row(q + r + 1));
                        for ((o, &l), &h) in out.iter_mut().zip(lo).zip(hi) {
                            *o = l + fr * (h - l);
                        }
                    }
                    advance_rays(g, t, blend, pw, nq, lu.phase_len(), su, &tu, mid, end);
                },
            );

        // Voxel centres from the 4×4 surrounding rays.
        let window = &window[..];
        let (cu, cv) = (catmull_rom(1.0 - lu.frac(k)), catmull_rom(1.0 - lv.frac(k)));
        let interp = |scratch: &mut Vec<f32>, v: usize, out: &mut [f32]| {
            let m = REFINE * (v + 2);
            let rows: [&[f32]; 4] =
                std::array::from_fn(|i| &window[(m + i - 2) * REFINE * nq..][..REFINE * nq]);
            interpolate_row(rows, cu, cv, scratch, nq, out);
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

/// Eq. 3: sun attenuation `L = exp(-τ)` at every voxel centre ([`optical_depth`] followed by the
/// exponential, in place and in parallel; a vectorisable `exp`, relative error < 5e-7, exactly 1
/// where τ = 0). Same arguments and preconditions as [`optical_depth`].
pub fn attenuation(
    density: &[f32],
    dims: [usize; 3],
    sun: [f32; 3],
    extinction: f32,
    l: &mut [f32],
) {
    optical_depth(density, dims, sun, extinction, l);
    l.par_chunks_mut(1 << 14)
        .for_each(|chunk| chunk.iter_mut().for_each(|x| *x = exp_neg(*x)));
}

/// Eq. 3, brute-force reference: for every voxel centre, march toward the sun until the ray leaves
/// the support of `ρ` (the grid's bounding box extended by one voxel, since trilinear support
/// reaches one voxel beyond the last centre), sampling `ρ` exactly ([`sample_trilinear`]) with the
/// midpoint rule at steps of at most `step` voxel lengths (the exit distance divided into equal
/// steps). Parallel over rows of voxels. O(N·n/step): the paper's "without precomputation" cost.
pub fn optical_depth_raymarch(
    density: &[f32],
    dims: [usize; 3],
    sun: [f32; 3],
    extinction: f32,
    step: f32,
    tau: &mut [f32],
) {
    let n = check_arrays("optical_depth_raymarch", density, dims, tau);
    assert!(
        extinction.is_finite(),
        "optical_depth_raymarch: extinction {extinction} is not finite"
    );
    assert!(
        step.is_finite() && step > 0.0,
        "optical_depth_raymarch: step {step} must be finite and positive"
    );
    let s = unit_sun("optical_depth_raymarch", sun);
    if n == 0 {
        return;
    }
    let [nx, ny, _] = dims;
    tau.par_chunks_mut(nx).enumerate().for_each(|(row, out)| {
        let (y, z) = (row % ny, row / ny);
        for (x, t) in out.iter_mut().enumerate() {
            let p = [x as f64, y as f64, z as f64];
            *t = (f64::from(extinction) * march(density, dims, p, s, f64::from(step))) as f32;
        }
    });
}

/// ∫_0^∞ ρ(p + t s) dt by the midpoint rule up to the exit from the support box.
fn march(density: &[f32], dims: [usize; 3], p: [f64; 3], s: [f64; 3], step: f64) -> f64 {
    let mut t_exit = f64::INFINITY;
    for a in 0..3 {
        let t = if s[a] > 0.0 {
            (dims[a] as f64 - p[a]) / s[a]
        } else if s[a] < 0.0 {
            (-1.0 - p[a]) / s[a]
        } else {
            continue;
        };
        t_exit = t_exit.min(t);
    }
    let steps = (t_exit / step).ceil().max(1.0) as usize;
    let dt = t_exit / steps as f64;
    let mut sum = 0.0f64;
    for k in 0..steps {
        let t = (k as f64 + 0.5) * dt;
        let q = [
            (p[0] + t * s[0]) as f32,
            (p[1] + t * s[1]) as f32,
            (p[2] + t * s[2]) as f32,
        ];
        sum += f64::from(sample_trilinear(density, dims, q));
    }
    sum * dt
}

fn check_arrays(what: &str, density: &[f32], dims: [usize; 3], out: &[f32]) -> usize {
    let n = dims[0] * dims[1] * dims[2];
    assert_eq!(
        density.len(),
        n,
        "{what}: density has {} values, dims {dims:?} need {n}",
        density.len()
    );
    assert_eq!(
        out.len(),
        n,
        "{what}: output has {} values, dims {dims:?} need {n}",
        out.len()
    );
    n
}

/// The sun direction normalised (in f64); asserts it is finite and non-zero.
fn unit_sun(what: &str, sun: [f32; 3]) -> [f64; 3] {
    let v = sun.map(f64::from);
    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    assert!(
        len.is_finite() && len > 0.0,
        "{what}: sun direction {sun:?} must be finite and non-zero"
    );
    v.map(|c| c / len)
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

/// Advances one window row of rays by one slice. `blend` holds, per sample kind δ (k - ½, k,
/// k + ½), the two slice rows around the samples blended vertically (`pw` values each); `cols[δ][p]`
/// are the horizontal taps per phase. Window ray `Q·R + p` is lattice ray `ρ = Q·R + p + su`, stored
/// in `g` at `(ρ mod R)·wq + ρ div R`; its τ goes to `t[p·nq + Q]`. Per ray:
/// `τ = G + mid·ρ(k-½) + end·ρ(k)`, then `G = τ + end·ρ(k) + mid·ρ(k+½)`.
#[allow(clippy::too_many_arguments)]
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

/// `e^(-x)` for `f32`, vectorisable (no libm call). With `z = -x` clamped to [-87.3, 88]:
/// `n = round(z·log₂e)`, `r = z - n·ln2` (ln 2 split in two parts, Cody-Waite, so `r` is accurate),
/// `e^r` by its degree-7 Taylor polynomial (|r| ≤ 0.35), times `2^n` built from the exponent bits.
/// Relative error < 5e-7; exactly 1 at `x = 0`; about 1e-38 instead of 0 beyond x ≈ 87.
fn exp_neg(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5·2^23: adding it rounds to an integer
    const LN2_HI: f32 = 0.693_145_75; // 0.693145751953125, few mantissa bits: n·LN2_HI exact
    const LN2_LO: f32 = 1.428_606_8e-6;
    let z = (-x).clamp(-87.3, 88.0);
    let shifted = z * std::f32::consts::LOG2_E + MAGIC;
    let n = shifted - MAGIC;
    let r = (z - n * LN2_HI) - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (1.0 / 2.0
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0
                        + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    let int = shifted.to_bits() as i32 - MAGIC.to_bits() as i32;
    p * f32::from_bits(((int + 127) << 23) as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn idx(dims: [usize; 3], x: usize, y: usize, z: usize) -> usize {
        x + dims[0] * (y + dims[1] * z)
    }

    fn field(dims: [usize; 3], mut f: impl FnMut(f32, f32, f32) -> f32) -> Vec<f32> {
        let mut d = vec![0.0; dims.iter().product()];
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    d[idx(dims, x, y, z)] = f(x as f32, y as f32, z as f32);
                }
            }
        }
        d
    }

    struct Comparison {
        max_dl: f32,
        min_l_ref: f32,
        max_l_ref: f32,
        l_sweep: Vec<f32>,
        tau_ref: Vec<f32>,
    }

    /// Sweep vs fine ray march (step 0.05).
    fn compare(density: &[f32], dims: [usize; 3], sun: [f32; 3], k: f32) -> Comparison {
        let n = density.len();
        let mut l_sweep = vec![0.0; n];
        attenuation(density, dims, sun, k, &mut l_sweep);
        let mut tau_ref = vec![0.0; n];
        optical_depth_raymarch(density, dims, sun, k, 0.05, &mut tau_ref);
        let mut c = Comparison {
            max_dl: 0.0,
            min_l_ref: 1.0,
            max_l_ref: 0.0,
            l_sweep,
            tau_ref,
        };
        for (&ls, &tr) in c.l_sweep.iter().zip(&c.tau_ref) {
            let lr = (-tr).exp();
            c.max_dl = c.max_dl.max((ls - lr).abs());
            c.min_l_ref = c.min_l_ref.min(lr);
            c.max_l_ref = c.max_l_ref.max(lr);
        }
        c
    }

    /// The comparison is only meaningful if L spans most of (0, 1].
    fn assert_matches(c: &Comparison, what: &str) {
        assert!(
            c.min_l_ref < 0.12 && c.max_l_ref > 0.95,
            "{what}: trivial test, reference L spans {}..{}",
            c.min_l_ref,
            c.max_l_ref
        );
        assert!(
            c.max_dl <= 0.02,
            "{what}: max |ΔL| = {} vs ray march",
            c.max_dl
        );
    }

    /// SplitMix64 for reproducible random fields.
    struct Rng(u64);
    impl Rng {
        fn unit(&mut self) -> f32 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    /// A smooth random field: a sum of Gaussian blobs.
    fn blobs(dims: [usize; 3], seed: u64, count: usize) -> Vec<f32> {
        let mut rng = Rng(seed);
        let blobs: Vec<[f32; 5]> = (0..count)
            .map(|_| {
                [
                    rng.unit() * dims[0] as f32,
                    rng.unit() * dims[1] as f32,
                    rng.unit() * dims[2] as f32,
                    2.0 + 3.0 * rng.unit(),
                    0.5 + rng.unit(),
                ]
            })
            .collect();
        field(dims, |x, y, z| {
            blobs
                .iter()
                .map(|&[cx, cy, cz, r, a]| {
                    let d2 = (x - cx).powi(2) + (y - cy).powi(2) + (z - cz).powi(2);
                    a * (-d2 / (r * r)).exp()
                })
                .sum()
        })
    }

    fn sphere(dims: [usize; 3], centre: [f32; 3], r: f32) -> Vec<f32> {
        field(dims, |x, y, z| {
            let d2 = (x - centre[0]).powi(2) + (y - centre[1]).powi(2) + (z - centre[2]).powi(2);
            if d2 <= r * r {
                1.0
            } else {
                0.0
            }
        })
    }

    #[test]
    fn trilinear_sampling() {
        let dims = [3, 2, 2];
        let d: Vec<f32> = (0..12).map(|v| v as f32).collect();
        // Voxel centres.
        assert_eq!(sample_trilinear(&d, dims, [0.0, 0.0, 0.0]), 0.0);
        assert_eq!(sample_trilinear(&d, dims, [2.0, 1.0, 1.0]), 11.0);
        assert_eq!(sample_trilinear(&d, dims, [1.0, 0.0, 1.0]), 7.0);
        // Centre of the cell [0,1]^3: mean of its 8 corners.
        let mean = [0.0, 1.0, 3.0, 4.0, 6.0, 7.0, 9.0, 10.0]
            .iter()
            .sum::<f32>()
            / 8.0;
        assert!((sample_trilinear(&d, dims, [0.5, 0.5, 0.5]) - mean).abs() < 1e-6);
        // Linear in x along an edge.
        assert!((sample_trilinear(&d, dims, [1.25, 1.0, 0.0]) - 4.25).abs() < 1e-6);
        // Half a voxel beyond the last centre: half the boundary value (zero ghost sample).
        assert!((sample_trilinear(&d, dims, [2.5, 1.0, 1.0]) - 5.5).abs() < 1e-6);
        assert!((sample_trilinear(&d, dims, [2.0, 1.0, -0.5]) - 2.5).abs() < 1e-6);
        // Outside the support, and non-finite.
        for p in [
            [3.0, 0.5, 0.5],
            [-1.0, 0.5, 0.5],
            [0.5, -1.5, 0.5],
            [0.5, 0.5, 7.0],
            [f32::NAN, 0.5, 0.5],
            [0.5, f32::INFINITY, 0.5],
        ] {
            assert_eq!(sample_trilinear(&d, dims, p), 0.0, "{p:?}");
        }
    }

    #[test]
    fn slab_along_negative_z_is_analytic() {
        // Density 1 for z >= 12, sun straight down -z: τ(z) = K (z - 12 + 1/2) for z >= 12
        // (the last half voxel is the trilinear ramp to the zero ghost sample), 0 below.
        let dims = [8, 6, 24];
        let d = field(dims, |_, _, z| if z >= 12.0 { 1.0 } else { 0.0 });
        let k = 0.25;
        let n = d.len();
        let mut tau = vec![0.0; n];
        optical_depth(&d, dims, [0.0, 0.0, -2.0], k, &mut tau);
        let mut tau_ref = vec![0.0; n];
        optical_depth_raymarch(&d, dims, [0.0, 0.0, -1.0], k, 0.05, &mut tau_ref);
        for z in 0..dims[2] {
            let expect = if z >= 12 {
                k * (z as f32 - 12.0 + 0.5)
            } else {
                0.0
            };
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let i = idx(dims, x, y, z);
                    assert!(
                        (tau[i] - expect).abs() <= 1e-5 * (1.0 + expect),
                        "sweep z={z}: {} vs {expect}",
                        tau[i]
                    );
                    assert!(
                        (tau_ref[i] - expect).abs() <= 1e-4 * (1.0 + expect),
                        "ray march z={z}: {} vs {expect}",
                        tau_ref[i]
                    );
                }
            }
        }
    }

    #[test]
    fn oblique_slab_is_linear_in_depth() {
        // Density 1 for z <= 8, sun up and sideways. Where all rays the sweep interpolates from
        // (within one voxel laterally) stay inside the grid up to the slab top, τ = K (8 - z + 1/2)
        // / s_z exactly; elsewhere rays leave sideways.
        let dims = [24, 20, 22];
        let zt = 8usize;
        let d = field(dims, |_, _, z| if z <= zt as f32 { 1.0 } else { 0.0 });
        let sun = [0.3f32, -0.2, 0.93];
        let s = unit_sun("test", sun);
        let k = 0.33;
        let c = compare(&d, dims, sun, k);
        assert_matches(&c, "oblique slab");

        let mut tau = vec![0.0; d.len()];
        optical_depth(&d, dims, sun, k, &mut tau);
        let mut checked = 0;
        for z in 0..=zt {
            let rise = (zt + 1 - z) as f64; // up to the zero plane above the slab top
            let (dx, dy) = (rise * s[0] / s[2], rise * s[1] / s[2]);
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let (xf, yf) = (x as f64, y as f64);
                    let inside = |lo: f64, hi: f64, n: usize| lo >= 0.0 && hi <= (n - 1) as f64;
                    if !inside(xf - 1.0 + dx.min(0.0), xf + 1.0 + dx.max(0.0), dims[0])
                        || !inside(yf - 1.0 + dy.min(0.0), yf + 1.0 + dy.max(0.0), dims[1])
                    {
                        continue;
                    }
                    let expect = k * ((zt - z) as f32 + 0.5) / s[2] as f32;
                    let i = idx(dims, x, y, z);
                    assert!(
                        (tau[i] - expect).abs() <= 1e-5 * expect,
                        "sweep ({x},{y},{z}): {} vs {expect}",
                        tau[i]
                    );
                    assert!(
                        (c.tau_ref[i] - expect).abs() <= 1e-3 * expect,
                        "ray march ({x},{y},{z}): {} vs {expect}",
                        c.tau_ref[i]
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 300, "only {checked} voxels checked analytically");
    }

    #[test]
    fn uniform_sphere_oblique_sun() {
        let dims = [24, 24, 24];
        let d = sphere(dims, [11.5, 11.5, 11.5], 8.0);
        let sun = [0.3, -0.5, 0.81];
        let c = compare(&d, dims, sun, 0.18);
        assert_matches(&c, "sphere");

        // The comparison is sensitive to the direction: the ray march toward the opposite sun
        // disagrees badly with the sweep.
        let mut tau_wrong = vec![0.0; d.len()];
        optical_depth_raymarch(&d, dims, [-0.3, 0.5, -0.81], 0.18, 0.05, &mut tau_wrong);
        let worst = c
            .l_sweep
            .iter()
            .zip(&tau_wrong)
            .map(|(&l, &t)| (l - (-t).exp()).abs())
            .fold(0.0f32, f32::max);
        assert!(worst > 0.5, "mirrored sun only differs by {worst}");
    }

    #[test]
    fn smooth_random_field_all_directions() {
        let dims = [24, 18, 16];
        let d = blobs(dims, 42, 6);
        let suns: [[f32; 3]; 9] = [
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
            [1.0, 1.0, 1.0],
            [-1.0, 1.0, -1.0],
            [0.3, -0.5, 0.81],
        ];
        for (i, sun) in suns.into_iter().enumerate() {
            let c = compare(&d, dims, sun, 0.3);
            assert_matches(&c, &format!("blobs, sun {sun:?}"));
            if i < 8 {
                // Rays through the voxel centres: only rounding and the reference's own error.
                assert!(c.max_dl < 1e-4, "sun {sun:?}: max |ΔL| {}", c.max_dl);
            }
        }
    }

    #[test]
    fn oblique_suns_dominant_x_and_y() {
        let dims = [24, 20, 18];
        let d = blobs(dims, 7, 6);
        for sun in [[-0.8f32, 0.45, 0.3], [0.2, 0.9, -0.35], [0.6, -0.6, 0.2]] {
            let c = compare(&d, dims, sun, 0.3);
            assert_matches(&c, &format!("blobs, sun {sun:?}"));
        }
    }

    #[test]
    fn voxels_away_from_density_are_fully_lit() {
        let dims = [24, 24, 24];
        let d = sphere(dims, [12.0, 12.0, 12.0], 4.0);
        let n = d.len();
        // For each sun, voxels whose ray (and the sweep's whole stencil cone: taps only ever move
        // toward the sun along each axis) cannot reach the sphere's support [7, 17]^3.
        let cases: [([f32; 3], [[usize; 3]; 3]); 3] = [
            ([0.0, 0.0, 1.0], [[0, 0, 0], [12, 12, 20], [20, 12, 12]]),
            ([0.3, -0.5, 0.81], [[20, 12, 2], [12, 4, 12], [12, 12, 20]]),
            ([-1.0, 1.0, -1.0], [[0, 0, 23], [12, 12, 4], [4, 20, 12]]),
        ];
        for (sun, lit) in cases {
            let mut l = vec![0.0; n];
            attenuation(&d, dims, sun, 0.5, &mut l);
            for [x, y, z] in lit {
                assert_eq!(
                    l[idx(dims, x, y, z)],
                    1.0,
                    "sun {sun:?} voxel ({x},{y},{z})"
                );
            }
            // Behind the sphere (away from the sun) it is dark.
            let s = unit_sun("test", sun);
            let [x, y, z] = [0, 1, 2].map(|a| (12.0 - 7.0 * s[a]).round() as usize);
            assert!(l[idx(dims, x, y, z)] < 0.2, "sun {sun:?} behind");
        }
    }

    #[test]
    fn sun_length_and_zero_extinction() {
        let dims = [10, 9, 8];
        let d = blobs(dims, 3, 3);
        let n = d.len();
        let mut a = vec![0.0; n];
        let mut b = vec![0.0; n];
        optical_depth(&d, dims, [0.3, -0.5, 0.81], 0.4, &mut a);
        optical_depth(&d, dims, [0.6, -1.0, 1.62], 0.4, &mut b);
        assert_eq!(a, b);
        optical_depth(&d, dims, [0.3, -0.5, 0.81], 0.0, &mut a);
        assert!(a.iter().all(|&t| t == 0.0));
        // Empty grid: nothing to do, no panic.
        optical_depth(&[], [0, 4, 4], [0.0, 0.0, 1.0], 1.0, &mut []);
        attenuation(&[], [4, 0, 4], [1.0, 0.0, 0.0], 1.0, &mut []);
        optical_depth_raymarch(&[], [4, 4, 0], [1.0, 0.0, 0.0], 1.0, 0.1, &mut []);
    }

    #[test]
    fn white_noise_field() {
        // Uncorrelated per-voxel density: not smooth at all, yet no feature is isolated.
        let dims = [24, 20, 22];
        let mut rng = Rng(2024);
        let d = field(dims, |_, _, _| rng.unit());
        for sun in [[0.3f32, -0.5, 0.81], [-0.8, 0.45, 0.3]] {
            let c = compare(&d, dims, sun, 0.15);
            assert_matches(&c, &format!("white noise, sun {sun:?}"));
        }
    }

    #[test]
    fn thin_filament_is_the_known_limit() {
        // A filament one voxel thick is narrower than the interpolation stencil; with strong
        // extinction (τ ≈ 1 across one voxel) the edges of its shadow are off by a few percent.
        // Bounded here so a regression shows, and the average stays tiny.
        let dims = [24, 24, 24];
        let d = field(
            dims,
            |_, y, z| if y == 12.0 && z == 10.0 { 1.0 } else { 0.0 },
        );
        for sun in [[0.3f32, -0.5, 0.81], [-0.8, 0.45, 0.3]] {
            let c = compare(&d, dims, sun, 1.0);
            assert!(c.min_l_ref < 0.4, "trivial: {}", c.min_l_ref);
            assert!(c.max_dl <= 0.05, "sun {sun:?}: max |ΔL| {}", c.max_dl);
            let mean = c
                .l_sweep
                .iter()
                .zip(&c.tau_ref)
                .map(|(&l, &t)| f64::from((l - (-t).exp()).abs()))
                .sum::<f64>()
                / d.len() as f64;
            assert!(mean < 1e-3, "sun {sun:?}: mean |ΔL| {mean}");
        }
    }

    #[test]
    fn tiny_and_flat_grids() {
        // Degenerate extents (1 voxel along some axes) against the ray march.
        for (dims, sun) in [
            ([1usize, 3, 7], [0.3f32, -0.5, 0.81]),
            ([5, 1, 1], [-0.9, 0.3, 0.2]),
            ([4, 6, 1], [0.2, 0.9, -0.35]),
            ([2, 2, 2], [1.0, 1.0, 1.0]),
        ] {
            let d = field(dims, |x, y, z| 1.0 + 0.1 * (x + 2.0 * y + 3.0 * z));
            let c = compare(&d, dims, sun, 0.7);
            // Grids one voxel thick are the thinnest features possible (see
            // `thin_filament_is_the_known_limit`); about 0.04 at worst here.
            assert!(c.max_dl <= 0.05, "{dims:?} {sun:?}: max |ΔL| {}", c.max_dl);
            assert!(c.min_l_ref < 0.8, "{dims:?}: trivial");
        }
    }

    #[test]
    fn fast_exponential() {
        assert_eq!(exp_neg(0.0), 1.0);
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = -20.0 + i as f32 * 0.0005; // -20 .. 80
            let exact = (-f64::from(x)).exp();
            worst = worst.max(((f64::from(exp_neg(x)) - exact) / exact).abs());
        }
        assert!(worst < 5e-7, "relative error {worst:e}");
        assert!(exp_neg(200.0) < 1e-37 && exp_neg(200.0) >= 0.0);
        assert!(exp_neg(f32::INFINITY) < 1e-37);
    }

    #[test]
    #[should_panic(expected = "must be finite and non-zero")]
    fn zero_sun_is_a_programmer_error() {
        let mut t = vec![0.0; 8];
        optical_depth(&[0.0; 8], [2, 2, 2], [0.0, 0.0, 0.0], 1.0, &mut t);
    }

    /// Manual timing: `cargo test -p cloudloop-bake --lib attenuation::tests::bench -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn bench_attenuation() {
        let dims = [128, 128, 128];
        let d = blobs(dims, 1, 12);
        let mut l = vec![0.0; d.len()];
        let best = |f: &mut dyn FnMut()| {
            (0..5)
                .map(|_| {
                    let t = std::time::Instant::now();
                    f();
                    t.elapsed().as_secs_f64() * 1e3
                })
                .fold(f64::INFINITY, f64::min)
        };
        for sun in [[0.3f32, -0.5, 0.81], [0.81, -0.5, 0.3], [0.0, 0.0, 1.0]] {
            let ta = best(&mut || attenuation(&d, dims, sun, 0.1, &mut l));
            let tt = best(&mut || optical_depth(&d, dims, sun, 0.1, &mut l));
            let te = best(&mut || l.par_iter_mut().for_each(|x| *x = exp_neg(*x)));
            let t = std::time::Instant::now();
            optical_depth_raymarch(&d, dims, sun, 0.1, 0.5, &mut l);
            let tr = t.elapsed().as_secs_f64() * 1e3;
            println!(
                "128^3 sun {sun:?}: attenuation {ta:.1} ms = optical_depth {tt:.1} ms + exp {te:.1} ms; ray march (step 0.5) {tr:.0} ms; {} threads",
                rayon::current_num_threads()
            );
        }
    }
}
