//! Sky visibility on real Mantaflow frames: the production kernel (one eq. 3 sweep per
//! direction) against the brute-force ray march over the same directions (issue 14: max |ΔS|
//! ≤ 0.02 on the shipped samples).

use cloudloop_bake::ingest::{load_sequence, IngestOptions};
use cloudloop_bake::pipeline::DEFAULT_SKYLIGHT;
use cloudloop_bake::skylight::{
    sky_directions, sky_visibility, sky_visibility_raymarch, SkyScratch,
};
use std::path::Path;

fn check(sample: &str, file: &str, n: usize, extinction: f32) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../samples")
        .join(sample)
        .join(file);
    let seq = load_sequence(&[path], &IngestOptions::default()).unwrap();
    let (d, dims) = (&seq.frames[0], seq.dims);
    let dirs = sky_directions(n);
    let mut scratch = SkyScratch::new();
    let mut s = vec![0f32; d.len()];
    sky_visibility(d, dims, &dirs, extinction, &mut s, &mut scratch);
    let mut r = vec![0f32; d.len()];
    sky_visibility_raymarch(d, dims, &dirs, extinction, 0.05, &mut r, &mut scratch);
    let (mut max, mut sum, mut lo) = (0f32, 0f64, 1f32);
    for (a, b) in s.iter().zip(&r) {
        lo = lo.min(*b);
        let e = (a - b).abs();
        max = max.max(e);
        sum += e as f64;
    }
    assert!(lo < 0.5, "{sample}: test is too easy: darkest S {lo}");
    assert!(max <= 0.02, "{sample}/{file} N = {n}: max |ΔS| = {max}");
    eprintln!(
        "{sample}/{file} N = {n}: max |ΔS| {max:.4}, mean {:.2e}, darkest S {lo:.3}",
        sum / s.len() as f64
    );
}

#[test]
fn skylight_matches_ray_march_on_the_steady_sample() {
    let n = (DEFAULT_SKYLIGHT as usize).max(8);
    check("mantaflow-steady", "fluid_data_0090.vdb", n, 1.5);
    check("mantaflow-steady", "fluid_data_0060.vdb", 4, 1.5);
}

#[test]
fn skylight_matches_ray_march_on_the_plume_sample() {
    let n = (DEFAULT_SKYLIGHT as usize).max(8);
    check("mantaflow-plume", "fluid_data_0050.vdb", n, 1.0);
    check("mantaflow-plume", "fluid_data_0030.vdb", 16, 1.0);
}

#[test]
fn skylight_matches_ray_march_on_the_cumulus_sample() {
    let n = (DEFAULT_SKYLIGHT as usize).max(8);
    check("mantaflow-cumulus", "fluid_data_0090.vdb", n, 0.9);
    check("mantaflow-cumulus", "fluid_data_0060.vdb", 16, 0.9);
}
