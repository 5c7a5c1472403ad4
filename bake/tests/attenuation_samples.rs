//! eq. 3 on real Mantaflow frames: the O(N) sweep against a brute-force ray march.

use cloudloop_bake::attenuation::{attenuation, optical_depth_raymarch};
use cloudloop_bake::ingest::{load_sequence, IngestOptions};
use std::path::Path;

fn check(sample: &str, file: &str, sun: [f32; 3], extinction: f32) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../samples")
        .join(sample)
        .join(file);
    let seq = load_sequence(&[path], &IngestOptions::default()).unwrap();
    let (d, dims) = (&seq.frames[0], seq.dims);
    let mut l = vec![0f32; d.len()];
    attenuation(d, dims, sun, extinction, &mut l);
    let mut tau = vec![0f32; d.len()];
    optical_depth_raymarch(d, dims, sun, extinction, 0.05, &mut tau);
    let (mut max, mut sum, mut lo) = (0f32, 0f64, 1f32);
    for (a, t) in l.iter().zip(&tau) {
        let r = (-t).exp();
        lo = lo.min(r);
        let e = (a - r).abs();
        max = max.max(e);
        sum += e as f64;
    }
    assert!(lo < 0.3, "{sample}: test is too easy: darkest L {lo}");
    assert!(max <= 0.02, "{sample}/{file} sun {sun:?}: max |ΔL| = {max}");
    eprintln!(
        "{sample}/{file} sun {sun:?}: max |ΔL| {max:.4}, mean {:.2e}, darkest L {lo:.3}",
        sum / l.len() as f64
    );
}

#[test]
fn sweep_matches_ray_march_on_the_steady_sample() {
    check(
        "mantaflow-steady",
        "fluid_data_0090.vdb",
        [0.45, -0.3, 0.84],
        1.5,
    );
    check(
        "mantaflow-steady",
        "fluid_data_0060.vdb",
        [-0.8, 0.1, 0.3],
        1.5,
    );
}

#[test]
fn sweep_matches_ray_march_on_the_plume_sample() {
    check(
        "mantaflow-plume",
        "fluid_data_0050.vdb",
        [0.2, 0.9, 0.4],
        1.0,
    );
    check(
        "mantaflow-plume",
        "fluid_data_0030.vdb",
        [0.0, 0.0, 1.0],
        1.0,
    );
}

/// The finer sample (53×53×80 domain, voxel 0.075) at K 0.9, the steady tests' 1.5 scaled to its
/// voxel length (the demo's value; `--extinction auto` picks 0.266), under the bake's default sun
/// and the demo's. Not every sun meets 0.02 here either: at K 1.0 the sun (-0.8, 0.1, 0.3),
/// nearly parallel to a grid plane, gives 0.021 on frame 90 (see `optical_depth`'s docs).
#[test]
fn sweep_matches_ray_march_on_the_cumulus_sample() {
    for file in ["fluid_data_0060.vdb", "fluid_data_0090.vdb"] {
        check("mantaflow-cumulus", file, [0.45, -0.3, 0.84], 0.9);
        check("mantaflow-cumulus", file, [-0.5, 0.45, 0.74], 0.9);
    }
}
