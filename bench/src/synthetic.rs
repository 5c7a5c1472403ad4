//! The bench's own deterministic synthetic cloud sequence: Gaussian blobs orbiting with a period
//! of [`PERIOD`] frames (so the sequence has good loops, like the shipped steady sample), one blob
//! drifting with an incommensurate period (so no two frames are identical), modulated by a
//! moving separable sinusoidal "turbulence" and thresholded to leave empty space.
//!
//! Everything is separable per blob, so a 128³ frame costs ~10 multiply-adds per voxel.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use rayon::prelude::*;

/// Orbit period of the main blobs, in frames.
pub const PERIOD: f32 = 16.0;
/// Period of the drifting blob (incommensurate with PERIOD).
const DRIFT_PERIOD: f32 = 53.0;
const BLOBS: usize = 8;
const WAVES: usize = 3;

#[derive(Debug, Clone, Copy)]
struct Blob {
    centre: [f32; 3],
    radius: [f32; 3],
    phase: f32,
    sigma: f32,
    amp: f32,
    period: f32,
}

#[derive(Debug, Clone, Copy)]
struct Wave {
    k: [f32; 3],
    phase: [f32; 3],
    speed: f32,
}

/// A deterministic sequence generator for one grid size.
#[derive(Debug, Clone)]
pub struct Synthetic {
    dims: [usize; 3],
    blobs: Vec<Blob>,
    waves: Vec<Wave>,
}

struct SplitMix(u64);
impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }
}

impl Synthetic {
    pub fn new(dims: [usize; 3], seed: u64) -> Synthetic {
        let mut r = SplitMix(seed);
        let d = dims.map(|v| v as f32);
        let mut blobs: Vec<Blob> = (0..BLOBS)
            .map(|_| Blob {
                centre: [
                    r.range(0.3, 0.7) * d[0],
                    r.range(0.3, 0.7) * d[1],
                    r.range(0.3, 0.6) * d[2],
                ],
                radius: [
                    r.range(0.05, 0.15) * d[0],
                    r.range(0.05, 0.15) * d[1],
                    r.range(0.02, 0.06) * d[2],
                ],
                phase: r.range(0.0, std::f32::consts::TAU),
                sigma: r.range(0.06, 0.11) * d[0].min(d[1]).min(d[2]),
                amp: r.range(0.4, 0.8),
                period: PERIOD,
            })
            .collect();
        blobs[BLOBS - 1].period = DRIFT_PERIOD;
        blobs[BLOBS - 1].amp *= 0.5;
        let waves = (0..WAVES)
            .map(|l| {
                let scale = (2 + 2 * l) as f32 * std::f32::consts::TAU;
                Wave {
                    k: [
                        scale * r.range(0.8, 1.2) / d[0],
                        scale * r.range(0.8, 1.2) / d[1],
                        scale * r.range(0.8, 1.2) / d[2],
                    ],
                    phase: [
                        r.range(0.0, std::f32::consts::TAU),
                        r.range(0.0, std::f32::consts::TAU),
                        r.range(0.0, std::f32::consts::TAU),
                    ],
                    speed: std::f32::consts::TAU / PERIOD * (l + 1) as f32,
                }
            })
            .collect();
        Synthetic { dims, blobs, waves }
    }

    pub fn voxels(&self) -> usize {
        self.dims.iter().product()
    }

    /// Frame `t` into `out` (nx·ny·nz values, x fastest).
    pub fn frame_into(&self, t: usize, out: &mut [f32]) {
        let [nx, ny, nz] = self.dims;
        assert_eq!(out.len(), nx * ny * nz);
        let t = t as f32;
        // Separable factors: per blob and axis a 1-D Gaussian, per wave and axis a sinusoid.
        let mut gauss: Vec<[Vec<f32>; 3]> = Vec::with_capacity(self.blobs.len());
        for b in &self.blobs {
            let ang = std::f32::consts::TAU * t / b.period + b.phase;
            let c = [
                b.centre[0] + b.radius[0] * ang.cos(),
                b.centre[1] + b.radius[1] * ang.sin(),
                b.centre[2] + b.radius[2] * (2.0 * ang).sin(),
            ];
            let inv = 1.0 / (2.0 * b.sigma * b.sigma);
            gauss.push([0, 1, 2].map(|a| {
                (0..self.dims[a])
                    .map(|i| {
                        let x = i as f32 - c[a];
                        (-x * x * inv).exp()
                    })
                    .collect()
            }));
        }
        let mut sines: Vec<[Vec<f32>; 3]> = Vec::with_capacity(self.waves.len());
        for w in &self.waves {
            let shift = w.speed * t;
            sines.push([0, 1, 2].map(|a| {
                (0..self.dims[a])
                    .map(|i| (w.k[a] * i as f32 + w.phase[a] + if a == 0 { shift } else { 0.0 }).sin())
                    .collect()
            }));
        }
        out.par_chunks_mut(nx * ny)
            .enumerate()
            .for_each(|(z, slab)| {
                let mut noise = vec![0f32; nx];
                for (y, row) in slab.chunks_exact_mut(nx).enumerate() {
                    row.fill(0.0);
                    for (b, g) in self.blobs.iter().zip(&gauss) {
                        let coef = b.amp * g[1][y] * g[2][z];
                        if coef < 1e-5 {
                            continue;
                        }
                        for (o, &gx) in row.iter_mut().zip(&g[0]) {
                            *o += coef * gx;
                        }
                    }
                    noise.fill(1.0);
                    for s in &sines {
                        let coef = 0.25 * s[1][y] * s[2][z];
                        for (n, &sx) in noise.iter_mut().zip(&s[0]) {
                            *n += coef * sx;
                        }
                    }
                    for (o, &n) in row.iter_mut().zip(&noise) {
                        *o = (*o * n - 0.02).max(0.0);
                    }
                }
            });
    }

    pub fn frame(&self, t: usize) -> Vec<f32> {
        let mut v = vec![0f32; self.voxels()];
        self.frame_into(t, &mut v);
        v
    }

    /// Frames `0..n` in memory.
    pub fn frames(&self, n: usize) -> Vec<Vec<f32>> {
        (0..n).map(|t| self.frame(t)).collect()
    }
}

/// Write `frames` as headerless little-endian f32 `.raw` files `dir/frame_NNNN.raw`.
pub fn write_raw(dir: &Path, frames: &[Vec<f32>]) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut bytes = Vec::new();
    (0..frames.len())
        .map(|t| write_raw_one(dir, t, &frames[t], &mut bytes))
        .collect()
}

/// Generate frames `0..n` of `syn` and write them to `dir` one at a time (nothing kept).
pub fn write_sequence(dir: &Path, syn: &Synthetic, n: usize) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let (mut frame, mut bytes) = (vec![0f32; syn.voxels()], Vec::new());
    (0..n)
        .map(|t| {
            syn.frame_into(t, &mut frame);
            write_raw_one(dir, t, &frame, &mut bytes)
        })
        .collect()
}

fn write_raw_one(dir: &Path, t: usize, frame: &[f32], bytes: &mut Vec<u8>) -> anyhow::Result<PathBuf> {
    let path = dir.join(format!("frame_{t:04}.raw"));
    bytes.clear();
    bytes.extend(frame.iter().flat_map(|v| v.to_le_bytes()));
    let mut file =
        std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
    file.write_all(bytes)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}
