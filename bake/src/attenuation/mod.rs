//! Sun attenuation, eq. 3 of the paper: `L_i(p) = exp(-τ_i(p))` with the optical depth
//! `τ_i(p) = K ∫_0^∞ ρ_i(p + t s) dt`.
//!
//! Conventions (binding for the bake and the preview renderer): `t` is measured in voxel lengths, `s` is the unit
//! vector toward the sun (any direction), and `ρ` is the trilinear interpolation of the voxel
//! samples, voxel `(x, y, z)` (index `x + nx·(y + ny·z)`) having its centre at `(x, y, z)`; samples
//! outside the index range count as 0, so `ρ` vanishes outside the open box `(-1, n)` per axis.
//! These conventions, the sampling and the ray–box clipping live in [`cloudloop_format::grid`],
//! shared with the preview renderer.
//!
//! [`optical_depth`] (module `sweep`) is the O(N) production sweep; [`optical_depth_raymarch`]
//! (module `reference`) is the brute-force per-voxel ray march (the reference, and the paper's
//! "without precomputation" cost); `exp` holds the vectorisable exponential of [`attenuation`].
//!
//! The preview renderer's `Lighting::Raymarch` is a different light march on purpose (f32, a
//! fixed step from each camera sample, empty-space skipping, stopping once τ > 9.2): a speed
//! baseline inside a renderer, where this reference is an accuracy yardstick (f64, the exit
//! distance split into equal steps, every voxel centre). Both sample the same field
//! ([`cloudloop_format::grid::sample_trilinear`]) up to the same exit
//! ([`cloudloop_format::grid::ray_box`]).
//!
//! Preconditions (programmer errors, asserted; the CLI validates user input before calling):
//! `density` and the output have `nx·ny·nz` elements, `sun` is finite and non-zero (it is
//! normalised here), `extinction` is finite. Density is expected to be non-negative; negative
//! values are integrated as they are.

mod band;
mod exp;
mod reference;
mod sweep;

pub use reference::optical_depth_raymarch;
pub use sweep::{optical_depth, optical_depth_refined, REFINE};

/// Eq. 3: sun attenuation `L = exp(-τ)` at every voxel centre ([`optical_depth`], with the
/// exponential applied to each voxel row as the sweep writes it: a vectorisable `exp`, relative
/// error < 5e-7, exactly 1 where τ = 0). Same arguments and preconditions as [`optical_depth`].
pub fn attenuation(
    density: &[f32],
    dims: [usize; 3],
    sun: [f32; 3],
    extinction: f32,
    l: &mut [f32],
) {
    sweep::run(
        density,
        dims,
        sun,
        extinction,
        [REFINE; 2],
        sweep::Out::Transmittance,
        l,
    );
}

pub(crate) fn check_arrays(what: &str, density: &[f32], dims: [usize; 3], out: &[f32]) -> usize {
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
pub(crate) fn unit_sun(what: &str, sun: [f32; 3]) -> [f64; 3] {
    let v = sun.map(f64::from);
    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    assert!(
        len.is_finite() && len > 0.0,
        "{what}: sun direction {sun:?} must be finite and non-zero"
    );
    v.map(|c| c / len)
}

#[cfg(test)]
mod tests {
    use super::exp::exp_neg;
    use super::*;
    use cloudloop_format::grid::sample_trilinear;
    use rayon::prelude::*;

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
            ([1, 3, 7], [-0.9, 0.3, 0.2]),
            ([5, 1, 1], [-0.9, 0.3, 0.2]),
            ([4, 6, 1], [0.2, 0.9, -0.35]),
            ([2, 2, 2], [1.0, 1.0, 1.0]),
        ] {
            let d = field(dims, |x, y, z| 1.0 + 0.1 * (x + 2.0 * y + 3.0 * z));
            let c = compare(&d, dims, sun, 0.7);
            // Grids one voxel thick are the thinnest features possible (see
            // `thin_filament_is_the_known_limit`); about 0.04 at worst here. (An x-dominant
            // sun on nx = 1 left τ unwritten before the band sweep.)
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

    #[test]
    fn every_isa_gives_the_same_bits() {
        // Odd sizes (vector tails), every dominant axis and sign, the x-blocked gather included.
        let dims = [37, 29, 23];
        let d = blobs(dims, 5, 6);
        for sun in [
            [0.3f32, -0.5, 0.81],
            [-0.81, 0.5, 0.3],
            [0.2, 0.9, -0.3],
            [0.0, 0.0, 1.0],
        ] {
            let bits = |isa| {
                let mut l = vec![0.0; d.len()];
                cloudloop_isa::with_isa(isa, || attenuation(&d, dims, sun, 0.7, &mut l));
                l.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            };
            let want = bits(cloudloop_isa::Isa::Baseline);
            assert!(
                want.iter().any(|&b| f32::from_bits(b) < 0.5),
                "{sun:?}: trivial"
            );
            for isa in cloudloop_isa::Isa::available() {
                assert!(
                    bits(isa) == want,
                    "{isa} {sun:?}: L differs from the baseline's"
                );
            }
        }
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
            for isa in cloudloop_isa::Isa::available() {
                let t = cloudloop_isa::with_isa(isa, || {
                    best(&mut || attenuation(&d, dims, sun, 0.1, &mut l))
                });
                println!("128^3 sun {sun:?}: {isa} attenuation {t:.1} ms");
            }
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
