//! Bench inputs from `cloudloop_synth` (the deterministic smoke solver with an orbiting
//! emitter): in memory, or streamed to headerless little-endian f32 `.raw` files
//! `dir/frame_NNNN.raw` for the bake binary.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use cloudloop_synth::{self as synth, SynthOptions};

/// The solver options used for every bench sequence: defaults, `size`³, `frames` frames.
pub fn options(size: usize, frames: usize) -> SynthOptions {
    SynthOptions {
        size,
        frames,
        ..SynthOptions::default()
    }
}

/// One line saying what the solver simulates.
pub fn describe(o: &SynthOptions) -> String {
    format!(
        "cloudloop_synth smoke, emitter orbit period {} frames, {} steps/frame, \
         {} Jacobi iterations, warm-up {} frames, seed {}",
        o.period,
        o.steps_per_frame,
        o.pressure_iterations,
        o.effective_warmup(),
        o.seed
    )
}

/// Frames `0..frames` of the `size`³ sequence in memory.
pub fn frames(size: usize, frames: usize) -> anyhow::Result<Vec<Vec<f32>>> {
    synth::generate_frames(&options(size, frames))
        .with_context(|| format!("generating {frames} frames of {size}^3"))
}

/// Write `frames` to `dir` as `.raw` files.
pub fn write_raw(dir: &Path, frames: &[Vec<f32>]) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut bytes = Vec::new();
    (0..frames.len())
        .map(|t| write_raw_one(dir, t, &frames[t], &mut bytes))
        .collect()
}

/// Simulate `frames` frames of `size`³ straight into `.raw` files in `dir` (only the solver
/// state is held), keeping a copy of frame `keep` if it is in range.
pub fn write_sequence(
    dir: &Path,
    size: usize,
    frames: usize,
    keep: usize,
) -> anyhow::Result<(Vec<PathBuf>, Option<Vec<f32>>)> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut paths = Vec::with_capacity(frames);
    let mut kept = None;
    let mut bytes = Vec::new();
    synth::generate(&options(size, frames), |t, f: &[f32]| {
        if t == keep {
            kept = Some(f.to_vec());
        }
        paths.push(write_raw_one(dir, t, f, &mut bytes)?);
        Ok::<(), anyhow::Error>(())
    })
    .with_context(|| {
        format!(
            "generating {frames} frames of {size}^3 into {}",
            dir.display()
        )
    })?;
    Ok((paths, kept))
}

/// Write `n` frames cycling through `base` (frame t is `base[t % k]` scaled by
/// `1 + 1e-3·⌊t / k⌋`, so no two frames are equal) as `.raw` files in `dir`: long sequences for
/// the bounded bake without simulating every frame (its cost does not depend on the content).
pub fn write_cycled(dir: &Path, base: &[Vec<f32>], n: usize) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut bytes = Vec::new();
    let mut frame = Vec::new();
    (0..n)
        .map(|t| {
            let k = base.len();
            let gain = 1.0 + 1e-3 * (t / k) as f32;
            frame.clear();
            frame.extend(base[t % k].iter().map(|v| v * gain));
            write_raw_one(dir, t, &frame, &mut bytes)
        })
        .collect()
}

fn write_raw_one(
    dir: &Path,
    t: usize,
    frame: &[f32],
    bytes: &mut Vec<u8>,
) -> anyhow::Result<PathBuf> {
    let path = dir.join(format!("frame_{t:04}.raw"));
    bytes.clear();
    bytes.extend(frame.iter().flat_map(|v| v.to_le_bytes()));
    let mut file =
        std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
    file.write_all(bytes)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}
