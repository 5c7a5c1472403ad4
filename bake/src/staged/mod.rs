//! The bake as explicit stages over frames that need not all be in memory: the bounded bake of
//! `cloudloop-bake --memory BYTES` (and of any sequence too large for the default budget).
//!
//! 1. **scan + spill** ([`ingest::scan_sequence`]): each input is read once, a few files at a
//!    time, validated, and written over its own box to the [`spill::SpillCache`]; the scan
//!    collects the global quantities that need every frame before a later stage can run (the
//!    union box; [`ScanTotals`]: whether the f32 distance kernel applies).
//! 2. **distances** (eq. 1): D in blocks of `b` frames ([`budget::StagePlan`]), each block
//!    computed by [`distance::distance_block`] under the plan of the whole sequence, so every
//!    D_ij has the bytes of the in-memory [`distance::distance_matrix`]. Row block `I` is read
//!    once, then each later column block `J > I`: frames read back = `n + Σ_I (n - end_I)`
//!    `≤ n + b·B(B-1)/2` with `B = ⌈n/b⌉` blocks, about `n²/(2b)`; bytes read = that × 4·N. While a row block is
//!    resident its frames' summaries are taken ([`crate::pipeline::frame_summary`]: min, max, mean
//!    over the union box), whose fold gives the density scale of the quantization.
//! 3. **transitions**: the existing model on D (in memory: 24·n² bytes).
//! 4. **frames**: each frame read back once and run through the per-frame stage
//!    (`pipeline::FrameEncoder`: attenuation, quantization, chunked compression), streamed to
//!    the package writer; then the writer's finish (atomic).
//!
//! The package is byte-identical to the in-memory bake's (tested). A new global quantity is a
//! field of [`ScanTotals`] (from the own-box data of the scan) or a fold of the summaries of
//! stage 2 (over the union box); a new per-frame channel is one more plane of the encoder.

pub mod budget;
pub mod depths;
pub mod spill;

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use cloudloop_format::{EncodedChunk, FrameSummary, PackageWriter};

use crate::distance::{self, DistancePlan};
use crate::ingest::{self, OwnFrame};
use crate::pipeline::{
    check_options, frame_summary, ingest_options, metadata, summarise, transitions_stage,
    BakeError, BakeOptions, BakeSummary, FrameEncoder, Observer, Stage, StageClock,
};

pub use budget::{choose_path, matrix_bytes, scan_bytes, Budget, StagePlan};
pub use depths::DepthSpill;
use spill::SpillCache;

/// What the bake may use: a memory budget and a folder for the spill cache (not recorded in
/// the package: every choice gives the same bytes). Either one chooses the bounded bake.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Resources {
    /// `--memory BYTES`.
    pub memory: Option<u64>,
    /// `--tmp DIR` (default: the output's folder).
    pub tmp: Option<PathBuf>,
}

/// The bounded bake's report (in the summary and `--json`).
#[derive(Debug, Clone, Serialize)]
pub struct MemoryReport {
    pub budget_bytes: u64,
    /// Frames per block of the distance stage.
    pub block_frames: usize,
    /// Files read in parallel by the scan.
    pub ingest_group: usize,
    /// Bytes written to the spill cache (each frame's own box as f32).
    pub spill_bytes: u64,
    /// Frames read back from the spill cache by the distance stage.
    pub distance_frame_reads: u64,
    /// Bytes read back from the spill cache by all stages.
    pub spill_bytes_read: u64,
    /// The process's peak resident set (VmHWM of /proc/self/status) at the end, if known.
    pub peak_rss_bytes: Option<u64>,
}

/// Global quantities the scan collects from every frame's own-box data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanTotals {
    /// Every value suits the f32 distance kernel ([`distance::fits_f32_kernel`]).
    pub fits_f32: bool,
}

impl Default for ScanTotals {
    fn default() -> Self {
        ScanTotals { fits_f32: true }
    }
}

impl ScanTotals {
    /// Adds one frame.
    pub fn add(&mut self, data: &[f32]) {
        self.fits_f32 &= distance::fits_f32_kernel(data);
    }
}

/// The process's peak resident set in bytes (VmHWM), where /proc says.
pub fn peak_rss() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .trim()
        .strip_suffix("kB")?
        .trim()
        .parse::<u64>()
        .ok()?;
    Some(kb * 1024)
}

/// A zeroed frame buffer; failure to allocate is an error naming the budget.
fn frame_buffer(voxels: usize) -> Result<Vec<f32>, BakeError> {
    let mut v = Vec::new();
    v.try_reserve_exact(voxels).map_err(|_| {
        BakeError::Memory(format!(
            "cannot allocate a frame buffer of {} bytes",
            voxels as u64 * 4
        ))
    })?;
    v.resize(voxels, 0.0);
    Ok(v)
}

/// Run the bounded bake (see the module docs) and write the package at `out` atomically.
pub fn bake_bounded(
    inputs: &[PathBuf],
    out: &Path,
    opts: &BakeOptions,
    budget: &Budget,
    obs: &dyn Observer,
) -> Result<BakeSummary, BakeError> {
    let t_all = Instant::now();
    let sun = check_options(opts, out)?;
    let n = inputs.len();
    let largest_file = inputs
        .iter()
        .map(|p| std::fs::metadata(p).map_or(0, |m| m.len()))
        .max()
        .unwrap_or(0);
    // Raw frames declare their dims: the whole plan is checked before any file is read; for
    // other kinds what is known (the matrices, the files), the rest once the scan knows the
    // union box.
    let raw_input = inputs.first().and_then(|p| ingest::InputKind::from_path(p))
        == Some(ingest::InputKind::Raw);
    let group = match (raw_input, opts.raw) {
        (true, Some(spec)) => budget.plan(n, spec.dims, opts, largest_file)?.ingest_group,
        _ => {
            budget.check_before_ingest(n, largest_file)?;
            1
        }
    };
    let mut clock = StageClock::new(obs);

    // 1. Scan and spill: `group` files at a time where the frame size is known up front (raw),
    // else one at a time (a VDB frame's dense size is unknown until it is read).
    let t = clock.start(Stage::Ingest, n as u64);
    let mut spill = SpillCache::create(&budget.spill_dir(out), out)?;
    let mut totals = ScanTotals::default();
    // `--extinction auto`: every frame's column depths, written to disk as it is read once.
    let mut depths = match opts.extinction {
        None => Some(DepthSpill::create(&budget.spill_dir(out), out)?),
        Some(_) => None,
    };
    let seq = ingest::scan_sequence(inputs, &ingest_options(opts), group, |f: OwnFrame| {
        totals.add(&f.data);
        if let Some(depths) = depths.as_mut() {
            depths.push_frame(&f.data, f.dims, sun)?;
        }
        spill.push(&f)?;
        obs.advance(1);
        Ok::<(), BakeError>(())
    })?;
    let mut warnings = seq.warnings.clone();
    for w in &seq.warnings {
        obs.warn(w);
    }
    clock.end(Stage::Ingest, t);
    let dims = seq.dims;
    let voxels = dims[0] * dims[1] * dims[2];
    let plan = budget.plan(n, dims, opts, largest_file)?;
    let origin = seq.index_origin;

    // 2. Distances in blocks, and the per-frame summaries of the row blocks.
    let t = clock.start(Stage::Distances, n as u64);
    let dplan = DistancePlan::new(n, voxels, totals.fits_f32);
    let b = plan.block_frames;
    let mut d = vec![0.0f64; n * n];
    let mut summaries: Vec<FrameSummary> = Vec::with_capacity(n);
    {
        let mut rows: Vec<Vec<f32>> = (0..b)
            .map(|_| frame_buffer(voxels))
            .collect::<Result<_, _>>()?;
        let mut cols: Vec<Vec<f32>> = if b < n {
            (0..b)
                .map(|_| frame_buffer(voxels))
                .collect::<Result<_, _>>()?
        } else {
            Vec::new()
        };
        let place = |d: &mut [f64], r0: usize, c0: usize, block: &[f64], nc: usize| {
            for (i, row) in block.chunks_exact(nc).enumerate() {
                for (j, &v) in row.iter().enumerate() {
                    let (gi, gj) = (r0 + i, c0 + j);
                    if gi < gj {
                        d[gi * n + gj] = v;
                        d[gj * n + gi] = v;
                    }
                }
            }
        };
        for r0 in (0..n).step_by(b) {
            let r1 = (r0 + b).min(n);
            for (k, buf) in rows.iter_mut().take(r1 - r0).enumerate() {
                spill.read_into(r0 + k, origin, dims, buf)?;
            }
            let rrefs: Vec<&[f32]> = rows[..r1 - r0].iter().map(|f| f.as_slice()).collect();
            summaries.extend(
                rrefs
                    .par_iter()
                    .map(|f| frame_summary(f))
                    .collect::<Vec<_>>(),
            );
            let block = distance::distance_block(&dplan, &rrefs, None);
            place(&mut d, r0, r0, &block, r1 - r0);
            for c0 in (r1..n).step_by(b) {
                let c1 = (c0 + b).min(n);
                for (k, buf) in cols.iter_mut().take(c1 - c0).enumerate() {
                    spill.read_into(c0 + k, origin, dims, buf)?;
                }
                let crefs: Vec<&[f32]> = cols[..c1 - c0].iter().map(|f| f.as_slice()).collect();
                let block = distance::distance_block(&dplan, &rrefs, Some(&crefs));
                place(&mut d, r0, c0, &block, c1 - c0);
            }
            obs.advance((r1 - r0) as u64);
        }
    }
    let distance_frame_reads = spill.frame_reads;
    clock.end(Stage::Distances, t);

    // 3. Transitions.
    let model = transitions_stage(&d, n, opts, obs, &mut clock, &mut warnings)?;

    // 4. Per frame: read back, attenuation + quantize + encode, append.
    let t = clock.start(Stage::Frames, n as u64);
    let max_density = summaries.iter().map(|s| s.max).fold(0f32, f32::max);
    let extinction = match (opts.extinction, depths.take()) {
        (Some(k), _) => k,
        (None, Some(mut depths)) => depths.extinction()?,
        (None, None) => unreachable!("auto extinction keeps its depths"),
    };
    let mut enc = FrameEncoder::new(opts, dims, sun, max_density, extinction, out);
    let meta = metadata(opts, &seq, n, sun, &model.params, &enc);
    let mut writer = PackageWriter::create(out, &meta)?;
    let mut frame = frame_buffer(voxels)?;
    for i in 0..n {
        spill.read_into(i, origin, dims, &mut frame)?;
        let planes = enc.encode(&frame)?;
        let refs: Vec<&[EncodedChunk]> = planes.iter().map(|p| p.as_slice()).collect();
        writer.append_frame(&refs)?;
        obs.advance(1);
    }
    drop(frame);
    clock.end(Stage::Frames, t);

    let t = clock.start(Stage::Write, 1);
    writer.finish(&d, &model.table, Some(&summaries))?;
    obs.advance(1);
    clock.end(Stage::Write, t);
    let report = MemoryReport {
        budget_bytes: budget.bytes,
        block_frames: b,
        ingest_group: group,
        spill_bytes: spill.bytes(),
        distance_frame_reads,
        spill_bytes_read: spill.bytes_read,
        peak_rss_bytes: peak_rss(),
    };
    drop(spill);
    let mut s = summarise(
        out,
        &seq,
        n,
        &model,
        clock.stages,
        warnings,
        t_all,
        (extinction, opts.extinction.is_none()),
    );
    s.memory = Some(report);
    Ok(s)
}
