//! Eq. 3, brute-force reference: a ray march toward the sun from every voxel centre.

use cloudloop_format::grid;
use rayon::prelude::*;

use super::{check_arrays, unit_sun};

/// Eq. 3, brute-force reference: for every voxel centre, march toward the sun until the ray leaves
/// the support of `ρ` (the grid's bounding box extended by one voxel, since trilinear support
/// reaches one voxel beyond the last centre), sampling `ρ` exactly ([`grid::sample_trilinear`]) with the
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
    let (lo, hi) = grid::support(dims);
    let Some((_, t_exit)) = grid::ray_box_f64(p, s, lo.map(f64::from), hi.map(f64::from)) else {
        return 0.0;
    };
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
        sum += f64::from(grid::sample_trilinear(density, dims, q));
    }
    sum * dt
}
