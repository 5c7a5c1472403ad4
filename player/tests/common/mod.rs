//! Test packages with real choices in their transition tables.
#![allow(dead_code)]

use std::path::Path;

use cloudloop_format::testing::{test_metadata, xorshift, TestSpec};
use cloudloop_format::{
    encode_chunk, ChannelInfo, Codec, FrameSummary, Metadata, PackageWriter, TransitionRow,
    TransitionTable,
};

/// A table for n frames, interval m whose component is the decision nodes `lo..=hi`
/// (`lo >= m`): each component row has "no leap" where `i + m <= hi` and one or two leaps whose
/// next node `j + m` stays in `lo..=hi`. Rows outside the component hold a target (0) that
/// would be invalid as a leap: a schedule that ever used them would go wrong.
pub fn table(n: u32, m: u32, lo: u32, hi: u32, seed: u64) -> TransitionTable {
    assert!(lo >= m && hi < n && lo <= hi);
    let mut s = seed | 1;
    let rows = (0..n)
        .map(|i| {
            if i < lo || i > hi {
                return TransitionRow {
                    targets: vec![0],
                    probs: vec![1.0],
                };
            }
            let cands: Vec<u32> = (m..n)
                .filter(|&j| j != i && j + m >= lo && j + m <= hi)
                .collect();
            let mut t = Vec::new();
            if i + m <= hi {
                t.push(i);
            }
            let leaps = 1 + (xorshift(&mut s) % 2) as usize;
            for _ in 0..leaps {
                t.push(cands[(xorshift(&mut s) % cands.len() as u64) as usize]);
            }
            t.sort_unstable();
            t.dedup();
            let weights: Vec<f64> = t
                .iter()
                .map(|&j| {
                    if j == i {
                        1.5
                    } else {
                        0.5 + (xorshift(&mut s) % 100) as f64 / 100.0
                    }
                })
                .collect();
            let sum: f64 = weights.iter().sum();
            TransitionRow {
                targets: t,
                probs: weights.iter().map(|w| (w / sum) as f32).collect(),
            }
        })
        .collect();
    TransitionTable {
        rows,
        in_component: (0..n).map(|i| i >= lo && i <= hi).collect(),
        reachable_frames: n.min(hi + 1),
    }
}

/// The quantized planes of frame `f`: smooth (compressible) patterns with a little noise,
/// covering the whole value range, different per frame and channel.
pub fn planes(dims: [u32; 3], f: u32, bits: [u8; 2], seed: u64) -> [Vec<u8>; 2] {
    let voxels = dims.iter().map(|&d| d as usize).product::<usize>();
    let mut s = (seed ^ (f as u64 * 0x9e37_79b9)) | 1;
    [0usize, 1].map(|c| {
        let mut out = Vec::with_capacity(voxels * 2);
        for v in 0..voxels {
            let noise = if v % 7 == 0 { xorshift(&mut s) % 3 } else { 0 };
            let base = (v / 8) as u64 * 3 + f as u64 * 17 + c as u64 * 50 + noise;
            if bits[c] > 8 {
                let q = (base * 257 + noise * 50) as u16;
                out.extend_from_slice(&q.to_le_bytes());
            } else {
                out.push(base as u8);
            }
        }
        out
    })
}

/// What [`write`] built.
pub struct Built {
    pub meta: Metadata,
    pub table: TransitionTable,
    /// planes[frame][channel], quantized bytes.
    pub planes: Vec<[Vec<u8>; 2]>,
    /// extra[frame]: the appended channel's quantized bytes (empty without one).
    pub extra: Vec<Vec<u8>>,
}

/// Options of [`write`].
#[derive(Clone, Debug)]
pub struct Opts {
    pub dims: [u32; 3],
    pub frames: u32,
    pub interval: u32,
    pub bits: [u8; 2],
    pub chunk_slices: u32,
    pub codec: Codec,
    pub lo: u32,
    pub hi: u32,
    pub seed: u64,
}

impl Default for Opts {
    fn default() -> Self {
        Opts {
            dims: [16, 12, 6],
            frames: 30,
            interval: 3,
            bits: [8, 8],
            chunk_slices: 2,
            codec: Codec::Zstd,
            lo: 6,
            hi: 29,
            seed: 5,
        }
    }
}

/// Write a package with [`table`] and [`planes`].
pub fn write(path: &Path, o: &Opts) -> Built {
    write_with(path, o, table(o.frames, o.interval, o.lo, o.hi, o.seed))
}

/// Write a package with [`planes`] and the given table.
pub fn write_with(path: &Path, o: &Opts, table: TransitionTable) -> Built {
    write_channels(path, o, table, None)
}

/// [`write_with`], with an `extra` channel appended after density and attenuation (its planes
/// hold the frame number in every voxel).
pub fn write_channels(
    path: &Path,
    o: &Opts,
    table: TransitionTable,
    extra: Option<ChannelInfo>,
) -> Built {
    let spec = TestSpec {
        dims: o.dims,
        frames: o.frames,
        bits: o.bits,
        chunk_slices: o.chunk_slices,
        codec: o.codec,
        seed: o.seed,
    };
    let mut meta = test_metadata(&spec);
    meta.interval = o.interval;
    meta.transition.window_weights = vec![1.0 / o.interval as f64; o.interval as usize];
    meta.channels.extend(extra);
    let slice = (o.dims[0] * o.dims[1]) as usize * o.chunk_slices as usize;
    let mut w = PackageWriter::create(path, &meta).expect("create package");
    let (mut all, mut extras) = (Vec::new(), Vec::new());
    for f in 0..o.frames {
        let p = planes(o.dims, f, o.bits, o.seed);
        let voxels = p[0].len() / meta.channels[0].bytes_per_voxel();
        // A pattern that differs from voxel to voxel and from frame to frame.
        let extra: Vec<u8> = extra
            .map(|c| {
                (0..voxels * c.bytes_per_voxel())
                    .map(|v| ((v * 13 + f as usize * 29) % 256) as u8)
                    .collect()
            })
            .unwrap_or_default();
        let enc: Vec<Vec<_>> = (0..meta.channels.len())
            .map(|c| {
                let bpv = meta.channels[c].bytes_per_voxel();
                p.get(c)
                    .unwrap_or(&extra)
                    .chunks(slice * bpv)
                    .map(|raw| encode_chunk(raw, o.codec, 3).expect("encode"))
                    .collect()
            })
            .collect();
        let refs: Vec<&[_]> = enc.iter().map(|e| e.as_slice()).collect();
        w.append_frame(&refs).expect("append");
        all.push(p);
        extras.push(extra);
    }
    let n = o.frames as usize;
    let d: Vec<f64> = (0..n * n)
        .map(|k| ((k / n) as f64 - (k % n) as f64).abs().sqrt())
        .collect();
    let summaries = vec![FrameSummary::default(); n];
    w.finish(&d, &table, Some(&summaries)).expect("finish");
    Built {
        meta,
        table,
        planes: all,
        extra: extras,
    }
}

/// Read voxel v of a quantized plane.
pub fn q(bytes: &[u8], bits: u8, v: usize) -> u32 {
    if bits > 8 {
        u16::from_le_bytes([bytes[2 * v], bytes[2 * v + 1]]) as u32
    } else {
        bytes[v] as u32
    }
}
