//! The memory budget of a bounded bake: what counts, the refusal of a budget too small for the
//! sequence (with the number), and the block size of the distance stage.
//!
//! Counted (bytes, n frames of N union voxels, f = 4·N, the size of one dense f32 frame):
//! * the n² matrices D, D′ and F of the transition model: [`matrix_bytes`] = 24·n², resident
//!   from the distance stage on;
//! * the spill buffer, [`super::spill::SCRATCH_BYTES`];
//! * the larger of the ingest (`g` files in flight, each its file bytes plus twice its frame)
//!   and the distance stage (two blocks of `b` frames, `2·b·f`) together with the per-frame
//!   stage (one frame plus the encoder, `FrameEncoder::bytes_per_voxel`): the two are counted
//!   as resident at once, because the allocator need not return the blocks' memory to the
//!   system before the per-frame stage allocates its own (measured: counting them one at a
//!   time let the peak exceed the budget by about the per-frame stage).
//!
//! Not counted: the fixed overhead of the process (code, thread stacks, the codec's contexts),
//! a few MiB whatever the sequence (BENCHMARKS.md measures it).

use std::path::{Path, PathBuf};

use crate::ingest::{self, InputKind};
use crate::pipeline::{BakeError, BakeOptions, FrameEncoder};

use super::spill::SCRATCH_BYTES;

/// The share of the machine's memory a bake takes by default (numerator / denominator).
pub const DEFAULT_SHARE: (u64, u64) = (3, 4);

/// Bytes of the n² matrices D, D′ and F (f64 each): 24·n².
pub fn matrix_bytes(n: usize) -> u64 {
    24u64.saturating_mul(n as u64).saturating_mul(n as u64)
}

/// The bounded bake's budget: how many bytes, where the figure comes from (for messages) and
/// where the spill cache goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Budget {
    pub bytes: u64,
    pub what: String,
    pub tmp: Option<PathBuf>,
}

/// How the stages use a budget, for a sequence of known size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StagePlan {
    /// Frames per block of the distance stage (all n: a single block).
    pub block_frames: usize,
    /// Files read in parallel by the ingest.
    pub ingest_group: usize,
}

fn human(b: u64) -> String {
    let mib = b as f64 / (1u64 << 20) as f64;
    if mib >= 1024.0 {
        format!("{:.1} GiB", mib / 1024.0)
    } else {
        format!("{mib:.1} MiB")
    }
}

impl Budget {
    /// The folder of the spill cache: `--tmp DIR`, else the output's folder.
    pub fn spill_dir(&self, out: &Path) -> PathBuf {
        match &self.tmp {
            Some(d) => d.clone(),
            None => match out.parent() {
                Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
                _ => PathBuf::from("."),
            },
        }
    }

    fn refuse(&self, needed: u64, what: String) -> BakeError {
        BakeError::Memory(format!(
            "{} of {} bytes ({}) is below what this bake needs: at least {needed} bytes ({}) \
             for {what}; give --memory {needed} or more",
            self.what,
            self.bytes,
            human(self.bytes),
            human(needed)
        ))
    }

    /// Before any frame is read: the matrices of n frames and one file in flight must fit.
    pub fn check_before_ingest(&self, n: usize, largest_file: u64) -> Result<(), BakeError> {
        let needed = matrix_bytes(n)
            .saturating_add(SCRATCH_BYTES as u64)
            .saturating_add(largest_file);
        if needed > self.bytes {
            return Err(self.refuse(
                needed,
                format!(
                    "{n} frames: the n² matrices D, D′ and F take 24·n² = {} bytes, and the \
                     largest input file {largest_file} bytes",
                    matrix_bytes(n)
                ),
            ));
        }
        Ok(())
    }

    /// The stage plan for `n` frames over `dims` (union) voxels at `bits`, whose largest file
    /// has `largest_file` bytes; refuses a budget below the minimum (one block of one frame
    /// each side), naming the bytes needed.
    pub fn plan(
        &self,
        n: usize,
        dims: [usize; 3],
        opts: &BakeOptions,
        largest_file: u64,
    ) -> Result<StagePlan, BakeError> {
        let voxels = (dims[0] * dims[1] * dims[2]) as u64;
        let frame = voxels * 4;
        let fixed = matrix_bytes(n)
            .saturating_add(SCRATCH_BYTES as u64)
            .saturating_add(scan_bytes(n, dims, opts));
        let ingest_one = largest_file.saturating_add(2 * frame);
        let encode = frame
            + voxels
                * FrameEncoder::bytes_per_voxel(
                    opts.bits.max(opts.attenuation_bits()),
                    opts.skylight > 0,
                );
        let least = ingest_one.max(2 * frame + encode);
        let needed = fixed.saturating_add(least);
        if needed > self.bytes {
            return Err(self.refuse(
                needed,
                format!(
                    "{n} frames of {}x{}x{} voxels: 24·n² = {} bytes for the n² matrices D, D′ \
                     and F, {} bytes for one frame's column depths of --extinction auto and their file buffers, and {least} bytes for the stages' working set (two frames of \
                     {frame} bytes for the distance blocks with one frame and its encoder, or \
                     one input file and twice its frame)",
                    dims[0],
                    dims[1],
                    dims[2],
                    matrix_bytes(n),
                    scan_bytes(n, dims, opts)
                ),
            ));
        }
        let room = self.bytes - fixed;
        let blocks_room = room - encode;
        let block_frames = if blocks_room / frame.max(1) >= n as u64 {
            n
        } else {
            ((blocks_room / (2 * frame.max(1))) as usize).clamp(1, n)
        };
        let ingest_group =
            ((room / ingest_one.max(1)) as usize).clamp(1, rayon::current_num_threads().max(1));
        Ok(StagePlan {
            block_frames,
            ingest_group,
        })
    }
}

/// Where a bake runs: `None` = in memory; else the bounded bake's budget. `--memory` or
/// `--tmp` choose the bounded bake; otherwise, for npy and raw inputs, it is chosen when the
/// dense sequence, estimated from the input file sizes (raw: scaled by their voxel type; npy
/// as if f32), plus the matrices exceed the default budget, [`DEFAULT_SHARE`] of
/// [`ingest::machine_memory`]. VDB files say nothing of their dense size (sparse trees over a
/// union box known only after reading them all): they bake in memory unless told otherwise,
/// behind the in-memory path's union-box check, whose refusal names `--memory`.
pub fn choose_path(inputs: &[PathBuf], opts: &BakeOptions) -> Result<Option<Budget>, BakeError> {
    let res = &opts.resources;
    let default = || -> Result<Budget, BakeError> {
        let (bytes, what) = ingest::machine_memory()?.unwrap_or((8 << 30, "8 GiB".into()));
        Ok(Budget {
            bytes: bytes / DEFAULT_SHARE.1 * DEFAULT_SHARE.0,
            what: format!("the default memory budget (3/4 of {what})"),
            tmp: res.tmp.clone(),
        })
    };
    if let Some(bytes) = res.memory {
        return Ok(Some(Budget {
            bytes,
            what: "--memory".into(),
            tmp: res.tmp.clone(),
        }));
    }
    let budget = default()?;
    if res.tmp.is_some() {
        return Ok(Some(budget));
    }
    let scale = match (
        inputs.first().and_then(|p| InputKind::from_path(p)),
        opts.raw,
    ) {
        (Some(InputKind::Vdb), _) => return Ok(None),
        (Some(InputKind::Raw), Some(spec)) => 4 / spec.ty.size() as u64,
        _ => 1,
    };
    let files: u64 = inputs
        .iter()
        .map(|p| std::fs::metadata(p).map_or(0, |m| m.len()))
        .sum();
    let need = files
        .saturating_mul(scale)
        .saturating_add(matrix_bytes(inputs.len()));
    Ok((need > budget.bytes).then_some(budget))
}

/// Bytes the scan keeps resident for `--extinction auto` (nothing with an explicit K): one
/// frame's column depths toward the sun (one f64 per column of the largest face of the box,
/// [`crate::extinction::column_depths`]) and the buffer and histogram of
/// [`super::DepthSpill`], which keeps the depths of the other frames on disk. The same for any
/// number of frames `_n`.
pub fn scan_bytes(_n: usize, dims: [usize; 3], opts: &BakeOptions) -> u64 {
    if opts.extinction.is_some() {
        return 0;
    }
    let face = (dims[0] * dims[1])
        .max(dims[0] * dims[2])
        .max(dims[1] * dims[2]);
    face as u64 * 8 + super::depths::DEPTH_BYTES as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 8 bits, an explicit K: no scan bytes.
    fn opts() -> BakeOptions {
        BakeOptions {
            extinction: Some(0.5),
            ..Default::default()
        }
    }

    fn budget(bytes: u64) -> Budget {
        Budget {
            bytes,
            what: "--memory".into(),
            tmp: None,
        }
    }

    #[test]
    fn a_budget_too_small_is_refused_with_the_number() {
        let dims = [64, 64, 64];
        let frame = 4 * 64u64.pow(3);
        let e = budget(1 << 20)
            .plan(64, dims, &opts(), 1000)
            .unwrap_err()
            .to_string();
        // Two block frames with the per-frame stage (the frame, L and two planes with their
        // chunks: 3 frames) exceed one input file and twice its frame.
        let needed = matrix_bytes(64) + SCRATCH_BYTES as u64 + (1000 + 2 * frame).max(5 * frame);
        assert!(e.contains(&format!("at least {needed} bytes")), "{e}");
        assert!(e.contains("--memory of 1048576 bytes"), "{e}");
        assert!(e.contains("64 frames of 64x64x64 voxels"), "{e}");
        assert!(budget(needed).plan(64, dims, &opts(), 1000).is_ok());
        assert!(budget(needed - 1).plan(64, dims, &opts(), 1000).is_err());
        // --extinction auto also keeps one frame's f64 column depths (one per column of the
        // largest face) and the depth file's buffers, whatever the frame count.
        let auto = BakeOptions::default();
        let scan = 64 * 64 * 8 + super::super::depths::DEPTH_BYTES as u64;
        assert_eq!(scan_bytes(64, dims, &auto), scan);
        assert_eq!(scan_bytes(100_000, dims, &auto), scan);
        assert!(budget(needed).plan(64, dims, &auto, 1000).is_err());
        assert!(budget(needed + scan).plan(64, dims, &auto, 1000).is_ok());
        // The matrices alone: 100000 frames need 24e10 bytes before any frame is read.
        let e = budget(1 << 30)
            .check_before_ingest(100_000, 10)
            .unwrap_err()
            .to_string();
        assert!(e.contains("24·n² = 240000000000 bytes"), "{e}");
    }

    #[test]
    fn blocks_grow_with_the_budget() {
        let dims = [32, 32, 32];
        let frame = 4 * 32u64.pow(3);
        let fixed = matrix_bytes(100) + SCRATCH_BYTES as u64;
        // 3 frames for the per-frame stage, the rest for two blocks.
        let p = budget(fixed + 13 * frame)
            .plan(100, dims, &opts(), 0)
            .unwrap();
        assert_eq!(p.block_frames, 5);
        let p = budget(fixed + 103 * frame)
            .plan(100, dims, &opts(), 0)
            .unwrap();
        assert_eq!(p.block_frames, 100);
    }
}
