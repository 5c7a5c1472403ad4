//! Small deterministic packages for tests, fuzzing and examples (not used by the tools).

use std::path::Path;

use crate::layout::Codec;
use crate::meta::*;
use crate::writer::{encode_chunk, PackageWriter};

/// What [`write_test_package`] builds.
#[derive(Debug, Clone)]
pub struct TestSpec {
    pub dims: [u32; 3],
    pub frames: u32,
    pub bits: [u8; 2],
    pub chunk_slices: u32,
    pub codec: Codec,
    pub seed: u64,
}

impl Default for TestSpec {
    fn default() -> Self {
        TestSpec {
            dims: [5, 4, 3],
            frames: 4,
            bits: [8, 8],
            chunk_slices: 2,
            codec: Codec::Zstd,
            seed: 1,
        }
    }
}

/// A tiny xorshift generator so test data needs no RNG crate.
pub fn xorshift(state: &mut u64) -> u64 {
    let mut x = *state;
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    *state = x;
    x
}

/// Metadata for `spec`, with a ring transition table (row i: no leap where allowed, else leap to
/// frame 1 — valid for interval 1).
pub fn test_metadata(spec: &TestSpec) -> Metadata {
    Metadata {
        frames: spec.frames,
        dims: spec.dims,
        axis_order: "zyx".into(),
        index_origin: [-3, 0, 7],
        voxel_size: [0.125, 0.125, 0.125],
        sun_direction: [0.0, 0.6, 0.8],
        extinction: 1.5,
        interval: 1,
        transition: TransitionParams {
            sigma_factor: 0.1,
            sigma: 2.5,
            prune_threshold: 0.01,
            alpha: 0.99,
            window_weights: vec![1.0],
        },
        channels: vec![
            ChannelInfo {
                kind: ChannelKind::Density,
                bits: spec.bits[0],
                scale: 0.01,
            },
            ChannelInfo {
                kind: ChannelKind::Attenuation,
                bits: spec.bits[1],
                scale: 1.0 / ((1u32 << spec.bits[1]) - 1) as f32,
            },
        ],
        chunk_slices: spec.chunk_slices,
        sources: (0..spec.frames)
            .map(|i| SourceInfo {
                name: format!("frame_{i:04}.npy"),
                hash: format!("{:016x}", (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)),
            })
            .collect(),
        tool_version: "cloudloop-format tests".into(),
        index_to_world: index_to_world([-3, 0, 7], [0.125; 3], [1.5, -2.0, 0.25]),
        background: 0.0,
        bake_options: [
            ("bits", "8"),
            ("codec", "zstd"),
            ("interval", "1"),
            ("level", "3"),
        ]
        .map(|(key, value)| BakeOption {
            key: key.into(),
            value: value.into(),
        })
        .to_vec(),
    }
}

/// The planes [`write_test_package`] stores: `planes[frame][channel]` raw quantized bytes.
pub fn test_planes(spec: &TestSpec) -> Vec<[Vec<u8>; 2]> {
    let voxels = spec.dims.iter().map(|&d| d as usize).product::<usize>();
    let mut s = spec.seed | 1;
    (0..spec.frames)
        .map(|_| {
            [0, 1].map(|c| {
                let bpv = if spec.bits[c] > 8 { 2 } else { 1 };
                // Smooth-ish data (compressible) with some noise.
                (0..voxels * bpv)
                    .map(|v| ((v / 3) as u64 + (xorshift(&mut s) % 4)) as u8)
                    .collect()
            })
        })
        .collect()
}

/// A playable transition table for n ≥ 3 frames and interval 1 (fewer frames have no legal
/// choice that keeps playback going, see [`crate::playback`]).
pub fn test_transitions(n: u32) -> TransitionTable {
    let rows = (0..n)
        .map(|i| {
            if i + 1 < n {
                TransitionRow {
                    targets: vec![i],
                    probs: vec![1.0],
                }
            } else {
                TransitionRow {
                    targets: vec![1.min(n - 1)],
                    probs: vec![1.0],
                }
            }
        })
        .collect();
    TransitionTable {
        rows,
        in_component: (0..n).map(|i| n == 1 || i >= 1).collect(),
        reachable_frames: n.saturating_sub(1).max(1),
    }
}

/// Density and attenuation planes per frame, as [`test_planes`] makes them.
pub type TestPlanes = Vec<[Vec<u8>; 2]>;

/// Write a package for `spec` at `path`; returns the planes it stored.
pub fn write_test_package(path: &Path, spec: &TestSpec) -> crate::Result<Vec<[Vec<u8>; 2]>> {
    let planes = test_planes(spec);
    let all: Vec<Vec<&[u8]>> = planes.iter().map(|p| vec![&p[0][..], &p[1][..]]).collect();
    write_planes(path, spec, &test_metadata(spec), &all)?;
    Ok(planes)
}

/// [`test_metadata`] with a third, 8-bit [`ChannelKind::Skylight`] channel (scale 1/255).
pub fn test_metadata_skylight(spec: &TestSpec) -> Metadata {
    let mut m = test_metadata(spec);
    m.channels.push(ChannelInfo {
        kind: ChannelKind::Skylight,
        bits: 8,
        scale: 1.0 / 255.0,
    });
    m
}

/// A package like [`write_test_package`]'s with a skylight channel ([`test_metadata_skylight`]);
/// returns the density/attenuation planes and the skylight planes (a deterministic ramp).
pub fn write_test_package_skylight(
    path: &Path,
    spec: &TestSpec,
) -> crate::Result<(TestPlanes, Vec<Vec<u8>>)> {
    let planes = test_planes(spec);
    let voxels = spec.dims.iter().map(|&d| d as usize).product::<usize>();
    let sky: Vec<Vec<u8>> = (0..spec.frames as usize)
        .map(|f| {
            (0..voxels)
                .map(|v| (255 - (v * 7 + f * 31) % 256) as u8)
                .collect()
        })
        .collect();
    let all: Vec<Vec<&[u8]>> = planes
        .iter()
        .zip(&sky)
        .map(|(p, s)| vec![&p[0][..], &p[1][..], &s[..]])
        .collect();
    write_planes(path, spec, &test_metadata_skylight(spec), &all)?;
    Ok((planes, sky))
}

fn write_planes(
    path: &Path,
    spec: &TestSpec,
    meta: &Metadata,
    planes: &[Vec<&[u8]>],
) -> crate::Result<()> {
    let mut w = PackageWriter::create(path, meta)?;
    let slice_voxels = (spec.dims[0] * spec.dims[1]) as usize;
    for p in planes {
        let enc: Vec<Vec<_>> = p
            .iter()
            .zip(&meta.channels)
            .map(|(plane, info)| {
                let bpv = info.bytes_per_voxel();
                plane
                    .chunks(slice_voxels * bpv * spec.chunk_slices as usize)
                    .map(|raw| encode_chunk(raw, spec.codec, 3).expect("encode"))
                    .collect()
            })
            .collect();
        let refs: Vec<&[_]> = enc.iter().map(|e| &e[..]).collect();
        w.append_frame(&refs)?;
    }
    let n = spec.frames as usize;
    let d: Vec<f64> = (0..n * n)
        .map(|k| ((k / n) as f64 - (k % n) as f64).powi(2))
        .collect();
    let summaries: Vec<FrameSummary> = (0..n)
        .map(|i| FrameSummary {
            min: 0.0,
            max: i as f32,
            mean: i as f32 / 2.0,
        })
        .collect();
    w.finish(&d, &test_transitions(spec.frames), Some(&summaries))?;
    Ok(())
}

/// The pid of a process that has exited and been reaped (`true` run to completion): a pid no
/// live process holds right now, for stale-temp-file tests.
pub fn dead_pid() -> u32 {
    let mut child = std::process::Command::new("true")
        .spawn()
        .expect("spawn true");
    let pid = child.id();
    child.wait().expect("wait");
    pid
}
