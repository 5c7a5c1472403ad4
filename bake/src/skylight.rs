//! Sky visibility (issue 14, the paper's future work "skylight"): for every voxel of a frame, the
//! fraction of a uniform sky's light that reaches it,
//!
//! `S(p) = Σ_k c_k · exp(-τ(p, ω_k))`, `τ(p, ω) = K ∫_0^∞ ρ(p + t ω) dt` (eq. 3's optical depth),
//!
//! over a fixed set of N directions ω_k of the upper hemisphere ([`sky_directions`]) with
//! solid-angle weights c_k (uniform over the hemisphere, Σ c_k = 1; no cosine term: in-scattering
//! integrates phase × transmittance over solid angle). For an isotropic phase function and a sky
//! of uniform radiance L_sky the in-scattered sky light at p is `σ_s · L_sky · S(p) / 2`
//! (the hemisphere is half of the 4π the phase function is normalised over). S ∈ [0, 1]: 1 in
//! empty space, small deep inside the cloud.
//!
//! [`sky_visibility`] is the production kernel: one eq. 3 sheared sweep
//! ([`crate::attenuation::attenuation`]) per direction, so it costs N× the sun attenuation.
//! [`sky_visibility_raymarch`] is the brute-force reference over the same directions
//! ([`crate::attenuation::optical_depth_raymarch`] per direction).
//!
//! Preconditions as for [`crate::attenuation`] (asserted): the slices hold `nx·ny·nz` values,
//! `extinction` is finite, every direction is finite and non-zero.

use rayon::prelude::*;

use crate::attenuation::{attenuation, optical_depth_raymarch};

/// One direction of the sky set: `dir` (unit, z > 0, index space z up) and its weight `c_k`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkyDirection {
    pub dir: [f32; 3],
    pub weight: f32,
}

/// The N directions of the upper hemisphere the sky visibility sums over: a Fibonacci
/// (golden-angle) spiral of equal solid-angle cells, `z_k = (k + ½)/N` (uniform in z is uniform
/// in solid angle on the sphere, Archimedes), azimuth `φ_k = k·π(3 − √5)`, weight `c_k = 1/N`.
/// Deterministic; no direction is horizontal (the lowest has z = 1/(2N)). Empty for N = 0.
pub fn sky_directions(n: usize) -> Vec<SkyDirection> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|k| {
            let z = (k as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = golden * k as f64;
            SkyDirection {
                dir: [(r * phi.cos()) as f32, (r * phi.sin()) as f32, z as f32],
                weight: (1.0 / n as f64) as f32,
            }
        })
        .collect()
}

/// Sky visibility of one frame, `S(p) = Σ_k c_k · exp(-τ(p, ω_k))` (issue 14, eq. 3 summed over
/// the sky directions), at every voxel centre, into `out`. `dirs` is the direction set
/// ([`sky_directions`]), `extinction` K per voxel length as in eq. 3. `scratch` (same length as
/// `density`, grown on first use) holds one direction's transmittance at a time. Each
/// direction is one O(N) sheared sweep ([`attenuation`], the eq. 3 production kernel), so the
/// cost is `dirs.len()` × the sun attenuation and the accuracy per direction is the sweep's.
/// With no directions `out` is all 1 (an unoccluded sky).
pub fn sky_visibility(
    density: &[f32],
    dims: [usize; 3],
    dirs: &[SkyDirection],
    extinction: f32,
    out: &mut [f32],
    scratch: &mut SkyScratch,
) {
    let l = scratch.grow(density.len());
    check_lengths("sky_visibility", density, out, l);
    if dirs.is_empty() {
        out.fill(1.0);
        return;
    }
    out.fill(0.0);
    for d in dirs {
        attenuation(density, dims, d.dir, extinction, l);
        accumulate(out, l, d.weight);
    }
}

/// Reusable buffers of [`sky_visibility`] (one frame's worth, allocated on first use and kept,
/// so a bake allocates them once, not per frame or direction).
#[derive(Debug, Default)]
pub struct SkyScratch {
    l: Vec<f32>,
}

impl SkyScratch {
    pub fn new() -> SkyScratch {
        SkyScratch::default()
    }
    fn grow(&mut self, n: usize) -> &mut [f32] {
        if self.l.len() != n {
            self.l.resize(n, 0.0);
        }
        &mut self.l
    }
}

/// The brute-force reference of [`sky_visibility`]: per direction, per voxel, a ray march to the
/// grid's support boundary ([`optical_depth_raymarch`], midpoint rule, steps of at most `step`
/// voxel lengths, f64 sums), then the same weighted sum of `exp(-τ)`. O(N·n/step) per direction.
pub fn sky_visibility_raymarch(
    density: &[f32],
    dims: [usize; 3],
    dirs: &[SkyDirection],
    extinction: f32,
    step: f32,
    out: &mut [f32],
    scratch: &mut SkyScratch,
) {
    let scratch = scratch.grow(density.len());
    check_lengths("sky_visibility_raymarch", density, out, scratch);
    if dirs.is_empty() {
        out.fill(1.0);
        return;
    }
    out.fill(0.0);
    for d in dirs {
        optical_depth_raymarch(density, dims, d.dir, extinction, step, scratch);
        scratch.par_iter_mut().for_each(|t| *t = (-*t).exp());
        accumulate(out, scratch, d.weight);
    }
}

fn check_lengths(what: &str, density: &[f32], out: &[f32], scratch: &[f32]) {
    assert!(
        out.len() == density.len() && scratch.len() == density.len(),
        "{what}: density, out and scratch need the same length ({}, {}, {})",
        density.len(),
        out.len(),
        scratch.len()
    );
}

/// `out += weight · l`, in parallel.
fn accumulate(out: &mut [f32], l: &[f32], weight: f32) {
    out.par_chunks_mut(1 << 14)
        .zip(l.par_chunks(1 << 14))
        .for_each(|(o, l)| o.iter_mut().zip(l).for_each(|(o, &l)| *o += weight * l));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directions_cover_the_hemisphere_with_equal_weights() {
        for n in [1, 4, 8, 16, 32, 256] {
            let dirs = sky_directions(n);
            assert_eq!(dirs.len(), n);
            let total: f64 = dirs.iter().map(|d| f64::from(d.weight)).sum();
            assert!((total - 1.0).abs() < 1e-5, "N = {n}: Σ c = {total}");
            for d in &dirs {
                let len = d.dir.iter().map(|c| c * c).sum::<f32>().sqrt();
                assert!((len - 1.0).abs() < 1e-5 && d.dir[2] > 0.0, "{d:?}");
            }
            if n >= 16 {
                // Uniform over the hemisphere: the mean direction is (0, 0, ½).
                let mean = |a: usize| dirs.iter().map(|d| d.dir[a]).sum::<f32>() / n as f32;
                assert!(mean(0).abs() < 0.05 && mean(1).abs() < 0.05, "N = {n}");
                assert!((mean(2) - 0.5).abs() < 1e-3, "N = {n}: mean z {}", mean(2));
            }
        }
        assert!(sky_directions(0).is_empty());
    }

    #[test]
    fn empty_space_sees_the_whole_sky_and_a_slab_shadows_below_it() {
        // A dense slab near the top: voxels below see little sky, voxels above all of it.
        let dims = [12, 12, 16];
        let mut d = vec![0f32; dims.iter().product()];
        for z in 10..12 {
            d[z * 144..(z + 1) * 144].fill(4.0);
        }
        let dirs = sky_directions(8);
        let (mut s, mut scratch) = (vec![0f32; d.len()], SkyScratch::new());
        sky_visibility(&vec![0.0; d.len()], dims, &dirs, 1.0, &mut s, &mut scratch);
        assert!(s.iter().all(|&v| (v - 1.0).abs() < 1e-5));
        sky_visibility(&d, dims, &dirs, 1.0, &mut s, &mut scratch);
        let at = |x: usize, y: usize, z: usize| s[x + 12 * (y + 12 * z)];
        assert!((at(6, 6, 15) - 1.0).abs() < 1e-5, "above: {}", at(6, 6, 15));
        // Below the middle, the directions steeper than the slab's edge (about 60 % of the
        // hemisphere's solid angle) are blocked (τ ≥ 8).
        assert!(at(6, 6, 4) < 0.7, "below the middle: {}", at(6, 6, 4));
        assert!(
            at(6, 6, 4) < at(0, 0, 4),
            "the middle sees less than a corner"
        );
        let mut r = vec![0f32; d.len()];
        sky_visibility_raymarch(&d, dims, &dirs, 1.0, 0.05, &mut r, &mut scratch);
        let worst = s
            .iter()
            .zip(&r)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        // A step-edged slab is the sweep's hard case (eq. 3's docs); the samples meet 0.02
        // (`bake/tests/skylight_samples.rs`).
        assert!(worst < 0.03, "sweep vs ray march: {worst}");
        sky_visibility(&d, dims, &[], 1.0, &mut s, &mut scratch);
        assert!(s.iter().all(|&v| v == 1.0));
    }
}
