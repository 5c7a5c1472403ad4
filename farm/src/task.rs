//! One array element of a stage. Stage 1 ingests a block of frames; stage 2 computes its share
//! of the distance tiles (eq. 1, [`distance::distance_block`] under the whole sequence's plan)
//! and runs its block through the per-frame stage ([`FrameEncoder`]: attenuation (eq. 3),
//! quantization, chunked compression). Every output is written atomically and stamped with the
//! plan's hash; a rerun rewrites the same bytes.

use std::path::Path;
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use cloudloop_bake::distance::{self, DistancePlan};
use cloudloop_bake::ingest::{self, OwnFrame};
use cloudloop_bake::pipeline::{frame_summary, ingest_options, normalise_sun, FrameEncoder};
use cloudloop_format::{Codec, EncodedChunk, FrameSummary, SourceInfo};

use crate::artifact;
use crate::plan::{tiles, Plan};
use crate::FarmError;

/// What a stage-1 task reports about its block (`s1/task-K.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IngestReport {
    pub dims: [usize; 3],
    pub sources: Vec<SourceInfo>,
    /// Per frame, over the grid: min, max, mean.
    pub summaries: Vec<FrameSummary>,
    /// Every value suits the f32 distance kernel.
    pub fits_f32: bool,
    pub warnings: Vec<String>,
    /// `--extinction auto`: the block's column depths toward the sun
    /// ([`cloudloop_bake::extinction::column_depths`]) as f64 bit patterns (exact in JSON);
    /// empty with an explicit K.
    #[serde(default)]
    pub column_depths: Vec<u64>,
}

/// The global quantities of the sequence, from every stage-1 report.
#[derive(Debug, Clone)]
pub struct Globals {
    pub dims: [usize; 3],
    pub sources: Vec<SourceInfo>,
    pub summaries: Vec<FrameSummary>,
    pub fits_f32: bool,
    pub warnings: Vec<String>,
    /// K (eq. 3): the plan's, or the one `--extinction auto` chose from every block's column
    /// depths (the same value as a one-shot bake's).
    pub extinction: f32,
}

impl Globals {
    /// The density scale of the quantization: the largest max (as the one-shot bake folds it).
    pub fn max_density(&self) -> f32 {
        self.summaries.iter().map(|s| s.max).fold(0f32, f32::max)
    }
}

/// What one task did and how long each part took (the per-task costs of docs/FARM.md).
#[derive(Debug, Clone, Default, Serialize)]
pub struct TaskReport {
    pub stage: u32,
    pub index: usize,
    /// Frames this task ingested (stage 1) or encoded (stage 2).
    pub frames: usize,
    /// Voxels per frame.
    pub voxels: usize,
    /// Stage 2: distance tiles and frame pairs (i < j) computed.
    pub tiles: usize,
    pub pairs: usize,
    /// Stage 2: frames read back from the stage-1 outputs (its block and each tile's blocks).
    pub frames_read: usize,
    /// Seconds: stage 1 reading + writing the frames; stage 2 reading the frames back, the
    /// tiles, the per-frame stage.
    pub ingest_seconds: f64,
    pub read_seconds: f64,
    pub tile_seconds: f64,
    pub encode_seconds: f64,
}

/// Runs task `index` of `stage`.
pub fn run(dir: &Path, stage: u32, index: usize) -> Result<TaskReport, FarmError> {
    let (plan, hash) = Plan::read(dir)?;
    let tasks = plan.tasks(stage);
    if tasks == 0 {
        return Err(FarmError::Options(format!(
            "--stage {stage}: the plan has stages {}",
            plan.stages
                .iter()
                .map(|s| s.stage.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    if index >= tasks {
        return Err(FarmError::Options(format!(
            "--index {index}: stage {stage} has tasks 0 to {}",
            tasks - 1
        )));
    }
    match stage {
        1 => ingest_block(dir, &plan, hash, index),
        _ => distances_and_frames(dir, &plan, hash, index),
    }
}

/// Stage 1: read block `k`'s frames, check them against the plan's hashes, write each frame's
/// f32 voxels and the block's report.
fn ingest_block(dir: &Path, plan: &Plan, hash: u64, k: usize) -> Result<TaskReport, FarmError> {
    let t0 = Instant::now();
    let opts = plan.options()?;
    let [a, b] = plan.blocks[k];
    let paths: Vec<_> = plan.inputs[a..b].iter().map(|i| i.path.clone()).collect();
    let mut iopts = ingest_options(&opts);
    iopts.min_frames = 1;
    let mut summaries = Vec::with_capacity(b - a);
    let mut fits_f32 = true;
    let mut bytes = Vec::new();
    let mut depths = Vec::new();
    let sun = normalise_sun(opts.sun)?;
    let seq = ingest::scan_sequence(&paths, &iopts, 1, |f: OwnFrame| {
        summaries.push(frame_summary(&f.data));
        if opts.extinction.is_none() {
            cloudloop_bake::extinction::column_depths(&f.data, f.dims, sun, &mut depths);
        }
        fits_f32 &= distance::fits_f32_kernel(&f.data);
        bytes.clear();
        bytes.extend(f.data.iter().flat_map(|v| v.to_le_bytes()));
        artifact::write(&Plan::frame_path(dir, a + f.index), hash, &bytes)?;
        Ok::<(), FarmError>(())
    })?;
    for (input, source) in plan.inputs[a..b].iter().zip(&seq.sources) {
        if input.hash != source.hash {
            return Err(FarmError::Plan(format!(
                "{}: changed since the plan (hash {}, planned {}): plan the bake again",
                input.path.display(),
                source.hash,
                input.hash
            )));
        }
    }
    let report = IngestReport {
        dims: seq.dims,
        sources: seq.sources,
        summaries,
        fits_f32,
        warnings: seq.warnings,
        column_depths: depths.iter().map(|d| d.to_bits()).collect(),
    };
    let json = serde_json::to_vec(&report).expect("a report serialises");
    artifact::write(&Plan::ingest_path(dir, k), hash, &json)?;
    Ok(TaskReport {
        stage: 1,
        index: k,
        frames: b - a,
        voxels: report.dims.iter().product(),
        ingest_seconds: t0.elapsed().as_secs_f64(),
        ..TaskReport::default()
    })
}

/// Every stage-1 report, checked against each other (one grid for the whole sequence).
pub fn globals(dir: &Path, plan: &Plan, hash: u64) -> Result<Globals, FarmError> {
    let mut g = Globals {
        dims: [0; 3],
        sources: Vec::with_capacity(plan.inputs.len()),
        summaries: Vec::with_capacity(plan.inputs.len()),
        fits_f32: true,
        warnings: Vec::new(),
        extinction: 0.0,
    };
    let explicit = plan.options()?.extinction;
    let mut depths: Vec<f64> = Vec::new();
    for (k, &[a, b]) in plan.blocks.iter().enumerate() {
        let path = Plan::ingest_path(dir, k);
        let bytes = artifact::read(&path, hash, &format!("stage 1 task {k}"))?;
        let r: IngestReport = serde_json::from_slice(&bytes).map_err(|e| {
            FarmError::Plan(format!("{}: not a stage-1 report: {e}", path.display()))
        })?;
        if r.sources.len() != b - a || r.summaries.len() != b - a {
            return Err(FarmError::Plan(format!(
                "{}: {} frames, the plan's block has {}",
                path.display(),
                r.sources.len(),
                b - a
            )));
        }
        if k == 0 {
            g.dims = r.dims;
        } else if r.dims != g.dims {
            return Err(FarmError::Plan(format!(
                "{}: grid {:?}, but {} has {:?}: every frame needs the same dimensions",
                plan.inputs[a].path.display(),
                r.dims,
                plan.inputs[0].path.display(),
                g.dims
            )));
        }
        g.sources.extend(r.sources);
        g.summaries.extend(r.summaries);
        g.fits_f32 &= r.fits_f32;
        g.warnings.extend(r.warnings);
        if explicit.is_none() {
            depths.extend(r.column_depths.iter().map(|&b| f64::from_bits(b)));
        }
    }
    g.extinction =
        explicit.unwrap_or_else(|| cloudloop_bake::extinction::extinction_from_depths(&mut depths));
    Ok(g)
}

/// Frames `[a, b)` from the stage-1 outputs.
fn load_frames(
    dir: &Path,
    hash: u64,
    [a, b]: [usize; 2],
    voxels: usize,
) -> Result<Vec<Vec<f32>>, FarmError> {
    (a..b)
        .into_par_iter()
        .map(|i| {
            let path = Plan::frame_path(dir, i);
            let bytes = artifact::read(&path, hash, &format!("stage 1, frame {i}"))?;
            if bytes.len() != voxels * 4 {
                return Err(FarmError::Plan(format!(
                    "{}: {} bytes, the grid needs {}",
                    path.display(),
                    bytes.len(),
                    voxels * 4
                )));
            }
            Ok(bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect())
        })
        .collect()
}

/// Stage 2: this task's distance tiles, then block `k`'s frames encoded.
fn distances_and_frames(
    dir: &Path,
    plan: &Plan,
    hash: u64,
    k: usize,
) -> Result<TaskReport, FarmError> {
    let mut rep = TaskReport {
        stage: 2,
        index: k,
        ..TaskReport::default()
    };
    let opts = plan.options()?;
    let sun = normalise_sun(opts.sun)?;
    let g = globals(dir, plan, hash)?;
    let dims = g.dims;
    let voxels = dims[0] * dims[1] * dims[2];
    let n = plan.inputs.len();
    let nb = plan.blocks.len();
    let dplan = DistancePlan::new(n, voxels, g.fits_f32);
    rep.voxels = voxels;
    // The tiles first, then the own block: at most two blocks of frames resident at a time.
    for (t, (i, j)) in tiles(nb).into_iter().enumerate() {
        if t % nb != k {
            continue;
        }
        let t = Instant::now();
        let rows = load_frames(dir, hash, plan.blocks[i], voxels)?;
        let cols = if i == j {
            None
        } else {
            Some(load_frames(dir, hash, plan.blocks[j], voxels)?)
        };
        rep.read_seconds += t.elapsed().as_secs_f64();
        rep.frames_read += rows.len() + cols.as_ref().map_or(0, |c| c.len());
        let t = Instant::now();
        let rrefs: Vec<&[f32]> = rows.iter().map(|f| f.as_slice()).collect();
        let block = match &cols {
            None => {
                rep.pairs += rows.len() * rows.len().saturating_sub(1) / 2;
                distance::distance_block(&dplan, &rrefs, None)
            }
            Some(cols) => {
                rep.pairs += rows.len() * cols.len();
                let crefs: Vec<&[f32]> = cols.iter().map(|f| f.as_slice()).collect();
                distance::distance_block(&dplan, &rrefs, Some(&crefs))
            }
        };
        let bytes: Vec<u8> = block.iter().flat_map(|v| v.to_le_bytes()).collect();
        artifact::write(&Plan::tile_path(dir, i, j), hash, &bytes)?;
        rep.tiles += 1;
        rep.tile_seconds += t.elapsed().as_secs_f64();
    }
    let t = Instant::now();
    let own = load_frames(dir, hash, plan.blocks[k], voxels)?;
    rep.read_seconds += t.elapsed().as_secs_f64();
    rep.frames_read += own.len();
    let t = Instant::now();
    rep.frames = own.len();
    let mut enc = FrameEncoder::new(
        &opts,
        dims,
        sun,
        g.max_density(),
        g.extinction,
        &plan.output,
    );
    let mut bytes = Vec::new();
    for frame in &own {
        let planes = enc.encode(frame)?;
        put_u32(&mut bytes, planes.len());
        for plane in &planes {
            put_u32(&mut bytes, plane.len());
            for c in plane {
                bytes.push(c.codec.to_byte());
                put_u32(&mut bytes, c.raw_len as usize);
                put_u32(&mut bytes, c.crc as usize);
                put_u32(&mut bytes, c.bytes.len());
                bytes.extend_from_slice(&c.bytes);
            }
        }
    }
    artifact::write(&Plan::frames_path(dir, k), hash, &bytes)?;
    rep.encode_seconds = t.elapsed().as_secs_f64();
    Ok(rep)
}

fn put_u32(out: &mut Vec<u8>, v: usize) {
    out.extend_from_slice(&(v as u32).to_le_bytes());
}

/// The frames of a stage-2 `frames-K.enc` payload: per frame, one chunk list per plane.
pub fn decode_frames(bytes: &[u8], frames: usize) -> Option<Vec<Vec<Vec<EncodedChunk>>>> {
    let mut at = 0usize;
    let u32_at = |at: &mut usize| -> Option<u32> {
        let v = u32::from_le_bytes(bytes.get(*at..*at + 4)?.try_into().ok()?);
        *at += 4;
        Some(v)
    };
    let mut out = Vec::with_capacity(frames);
    for _ in 0..frames {
        let planes = u32_at(&mut at)?;
        let mut f = Vec::with_capacity(planes as usize);
        for _ in 0..planes {
            let chunks = u32_at(&mut at)?;
            let mut p = Vec::with_capacity(chunks as usize);
            for _ in 0..chunks {
                let codec = Codec::from_byte(*bytes.get(at)?);
                at += 1;
                let raw_len = u32_at(&mut at)?;
                let crc = u32_at(&mut at)?;
                let len = u32_at(&mut at)? as usize;
                let data = bytes.get(at..at + len)?.to_vec();
                at += len;
                p.push(EncodedChunk {
                    codec,
                    raw_len,
                    crc,
                    bytes: data,
                });
            }
            f.push(p);
        }
        out.push(f);
    }
    (at == bytes.len()).then_some(out)
}
