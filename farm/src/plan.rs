//! The plan: the inputs (with their content hashes), the bake options, the frame blocks and
//! the stages, in `DIR/plan.json`. Every task output is stamped with the XXH3-64 of the plan
//! file's bytes (returned by [`Plan::write`] and [`Plan::read`]), so a changed plan makes every
//! earlier output stale.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use cloudloop_bake::ingest::{self, InputKind};
use cloudloop_bake::pipeline::{check_options, ingest_options, BakeOptions};
use cloudloop_bake::record::options_record;
use cloudloop_format::BakeOption;

use crate::FarmError;
use cloudloop_bake::args::BakeArgs;

/// The plan file's name in the work folder.
pub const PLAN_FILE: &str = "plan.json";
/// The version of the plan's layout.
pub const PLAN_FORMAT: u32 = 1;

/// One input frame and the hash of its bytes (`ingest::source_hash_file`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlanInput {
    pub path: PathBuf,
    pub hash: String,
}

/// One stage: a job array of `tasks` elements, run after every earlier stage has finished.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StageInfo {
    pub stage: u32,
    pub tasks: usize,
}

/// `DIR/plan.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub format: u32,
    pub tool_version: String,
    /// The package `link` writes.
    pub output: PathBuf,
    pub inputs: Vec<PlanInput>,
    /// The bake options as `cloudloop-bake` flags (every option, `BakeArgs::to_words`), parsed
    /// again by every task.
    pub bake_args: Vec<String>,
    /// Their canonical record (what the package records; `source_hash` names the hash).
    pub bake_options: Vec<BakeOption>,
    /// Frame blocks `[start, end)`: stage-1 task `k` ingests block `k`, stage-2 task `k`
    /// encodes it; the distance tiles are the pairs of blocks.
    pub blocks: Vec<[usize; 2]>,
    /// The stages in order (scripts read this).
    pub stages: Vec<StageInfo>,
}

/// Splits `n` frames into `k` contiguous blocks whose sizes differ by at most one.
pub fn split(n: usize, k: usize) -> Vec<[usize; 2]> {
    let k = k.clamp(1, n.max(1));
    (0..k).map(|i| [i * n / k, (i + 1) * n / k]).collect()
}

/// The distance tiles `(I, J)`, `I ≤ J`, of `blocks` blocks, in order; tile `t` belongs to
/// stage-2 task `t % blocks`.
pub fn tiles(blocks: usize) -> Vec<(usize, usize)> {
    (0..blocks)
        .flat_map(|i| (i..blocks).map(move |j| (i, j)))
        .collect()
}

impl Plan {
    /// Plans the bake of `inputs` (expanded, in order) into `output` in `tasks` blocks.
    pub fn new(
        inputs: &[PathBuf],
        output: &Path,
        tasks: usize,
        args: &BakeArgs,
    ) -> Result<Plan, FarmError> {
        args.check().map_err(FarmError::Options)?;
        let bake_args = args.to_words();
        let opts = args.options();
        check_options(&opts, output)?;
        check_inputs(inputs, &opts)?;
        if tasks == 0 {
            return Err(FarmError::Options("--tasks must be at least 1".into()));
        }
        let hashed: Vec<PlanInput> = inputs
            .par_iter()
            .map(|p| {
                let path = std::path::absolute(p).map_err(|source| FarmError::Io {
                    path: p.clone(),
                    action: "cannot resolve",
                    source,
                })?;
                let hash = ingest::source_hash_file(p).map_err(|source| FarmError::Io {
                    path: p.clone(),
                    action: "cannot read",
                    source,
                })?;
                Ok(PlanInput { path, hash })
            })
            .collect::<Result<_, FarmError>>()?;
        let output = std::path::absolute(output).map_err(|source| FarmError::Io {
            path: output.to_path_buf(),
            action: "cannot resolve",
            source,
        })?;
        let blocks = split(inputs.len(), tasks);
        let k = blocks.len();
        Ok(Plan {
            format: PLAN_FORMAT,
            tool_version: cloudloop_bake::pipeline::tool_version(),
            output,
            inputs: hashed,
            bake_args,
            bake_options: options_record(&opts),
            blocks,
            stages: vec![
                StageInfo { stage: 1, tasks: k },
                StageInfo { stage: 2, tasks: k },
            ],
        })
    }

    /// The plan's bytes as written to `plan.json`.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut b = serde_json::to_vec_pretty(self).expect("a plan serialises");
        b.push(b'\n');
        b
    }

    /// Writes `DIR/plan.json` atomically; returns the plan's hash.
    pub fn write(&self, dir: &Path) -> Result<u64, FarmError> {
        for sub in ["s1", "s2"] {
            let d = dir.join(sub);
            std::fs::create_dir_all(&d).map_err(|source| FarmError::Io {
                path: d,
                action: "cannot create the work folder",
                source,
            })?;
        }
        let bytes = self.to_bytes();
        let path = dir.join(PLAN_FILE);
        let mut f = cloudloop_format::atomic::AtomicFile::create(&path)?;
        std::io::Write::write_all(&mut f, &bytes).map_err(|source| FarmError::Io {
            path: path.clone(),
            action: "cannot write",
            source,
        })?;
        f.commit()?;
        Ok(xxhash_rust::xxh3::xxh3_64(&bytes))
    }

    /// Reads `DIR/plan.json` and its hash.
    pub fn read(dir: &Path) -> Result<(Plan, u64), FarmError> {
        let path = dir.join(PLAN_FILE);
        let bytes = std::fs::read(&path).map_err(|source| FarmError::Io {
            path: path.clone(),
            action: "cannot read the plan (run `cloudloop-farm plan` first)",
            source,
        })?;
        let plan: Plan = serde_json::from_slice(&bytes).map_err(|e| {
            FarmError::Plan(format!(
                "{}: not a cloudloop-farm plan: {e}",
                path.display()
            ))
        })?;
        if plan.format != PLAN_FORMAT {
            return Err(FarmError::Plan(format!(
                "{}: plan format {} (this cloudloop-farm reads {PLAN_FORMAT})",
                path.display(),
                plan.format
            )));
        }
        Ok((plan, xxhash_rust::xxh3::xxh3_64(&bytes)))
    }

    /// The bake options the plan records.
    pub fn options(&self) -> Result<BakeOptions, FarmError> {
        Ok(BakeArgs::from_words(&self.bake_args)
            .map_err(FarmError::Options)?
            .options())
    }

    /// The tasks of `stage` (0 if there is no such stage).
    pub fn tasks(&self, stage: u32) -> usize {
        self.stages
            .iter()
            .find(|s| s.stage == stage)
            .map_or(0, |s| s.tasks)
    }

    /// Stage-1 output: frame `i`'s f32 voxels.
    pub fn frame_path(dir: &Path, i: usize) -> PathBuf {
        dir.join("s1").join(format!("frame-{i:06}.f32"))
    }
    /// Stage-1 output: task `k`'s report (sources, summaries, warnings).
    pub fn ingest_path(dir: &Path, k: usize) -> PathBuf {
        dir.join("s1").join(format!("task-{k:04}.json"))
    }
    /// Stage-2 output: the distance tile of blocks `(i, j)`.
    pub fn tile_path(dir: &Path, i: usize, j: usize) -> PathBuf {
        dir.join("s2").join(format!("tile-{i:04}-{j:04}.f64"))
    }
    /// Stage-2 output: block `k`'s encoded frames.
    pub fn frames_path(dir: &Path, k: usize) -> PathBuf {
        dir.join("s2").join(format!("frames-{k:04}.enc"))
    }
}

/// The checks `plan` makes before reading any frame: the farm takes `.raw` and `.npy` frames
/// (one kind, `--raw-dims` for raw), at least 2m + 2 of them.
fn check_inputs(inputs: &[PathBuf], opts: &BakeOptions) -> Result<(), FarmError> {
    let Some(first) = inputs.first() else {
        return Err(FarmError::Plan("no input frames".into()));
    };
    let kind = InputKind::from_path(first);
    for p in inputs {
        match InputKind::from_path(p) {
            Some(InputKind::Vdb) => {
                return Err(FarmError::Plan(format!(
                    "{}: the farm bake takes .raw and .npy frames (a VDB sequence's union box \
                     is not yet planned across tasks): bake it with cloudloop-bake",
                    p.display()
                )))
            }
            None => {
                return Err(FarmError::Plan(format!(
                    "{}: not a frame file (.raw or .npy)",
                    p.display()
                )))
            }
            k if k != kind => {
                return Err(FarmError::Plan(format!(
                    "{}: mixes frame kinds with {}",
                    p.display(),
                    first.display()
                )))
            }
            _ => {}
        }
    }
    if kind == Some(InputKind::Raw) && opts.raw.is_none() {
        return Err(FarmError::Plan(format!(
            "{}: .raw frames need --raw-dims",
            first.display()
        )));
    }
    let min = ingest_options(opts).min_frames;
    if inputs.len() < min {
        return Err(FarmError::Plan(format!(
            "{} frames: interval {} needs at least {min}",
            inputs.len(),
            opts.transition.interval
        )));
    }
    Ok(())
}
