//! The bake: ingest → distances (eq. 1) → transitions → attenuation (eq. 3) → quantize, chunk,
//! compress → package. Stages are explicit functions of their inputs so a farm could run them
//! as separate tasks; this module only sequences them, times them, and writes the package.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use cloudloop_format::{
    encode_chunk, index_to_world, Codec, FrameSummary, Metadata, PackageWriter,
};

use crate::attenuation;
use crate::distance;
use crate::ingest::{self, IngestOptions, RawSpec};
use crate::quantize::{attenuation_channel, density_channel, quantize_into, skylight_channel};
use crate::skylight;
use crate::transition::{self, TransitionOptions};

/// Default sun direction (toward the sun, index space, z up): high and from the +x/-y side.
pub const DEFAULT_SUN: [f32; 3] = [0.45, -0.3, 0.84];
/// Extinction K per unit density per voxel length for a sequence without density under
/// `--extinction auto` (the default; see [`crate::extinction`]).
pub const DEFAULT_EXTINCTION: f32 = 0.5;
/// Default number of sky directions of the skylight channel ([`skylight::sky_directions`]);
/// 0 bakes no skylight channel.
pub const DEFAULT_SKYLIGHT: u32 = 0;
/// Default leap interval m.
pub const DEFAULT_INTERVAL: usize = 5;
/// Target raw bytes per chunk.
pub const CHUNK_TARGET_BYTES: usize = 128 * 1024;

/// Everything the bake can be told.
#[derive(Debug, Clone)]
pub struct BakeOptions {
    pub grid: String,
    pub raw: Option<RawSpec>,
    pub clamp: bool,
    /// Toward the sun; normalised by the bake.
    pub sun: [f32; 3],
    /// K per unit density per voxel length (eq. 3); `None`: `--extinction auto`, chosen from
    /// the data ([`crate::extinction::auto_extinction`]).
    pub extinction: Option<f32>,
    /// Sky directions N of the skylight channel (`--skylight N`); 0: no channel.
    pub skylight: usize,
    pub transition: TransitionOptions,
    pub codec: Codec,
    pub level: i32,
    pub bits: u8,
    /// Bits of the attenuation channel; `None`: `bits`. See [`BakeOptions::attenuation_bits`].
    pub attenuation_bits: Option<u8>,
    /// z-slices per chunk; None chooses from [`CHUNK_TARGET_BYTES`].
    pub chunk_slices: Option<usize>,
}

impl BakeOptions {
    /// The attenuation channel's bits: `attenuation_bits`, else `bits`.
    pub fn attenuation_bits(&self) -> u8 {
        self.attenuation_bits.unwrap_or(self.bits)
    }
}

impl Default for BakeOptions {
    fn default() -> Self {
        BakeOptions {
            grid: "density".into(),
            raw: None,
            clamp: false,
            sun: DEFAULT_SUN,
            extinction: None,
            skylight: DEFAULT_SKYLIGHT as usize,
            transition: TransitionOptions {
                interval: DEFAULT_INTERVAL,
                ..TransitionOptions::default()
            },
            codec: Codec::Zstd,
            level: 3,
            bits: 8,
            attenuation_bits: None,
            chunk_slices: None,
        }
    }
}

/// The stages, for progress reporting and timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    Ingest,
    Distances,
    Transitions,
    Frames,
    Write,
}

impl Stage {
    pub fn name(self) -> &'static str {
        match self {
            Stage::Ingest => "ingest",
            Stage::Distances => "distances",
            Stage::Transitions => "transitions",
            Stage::Frames => "attenuation+encode",
            Stage::Write => "write",
        }
    }
}

/// Progress callbacks (the CLI draws bars; tests pass [`Silent`]).
pub trait Observer: Sync {
    fn stage_start(&self, _stage: Stage, _total: u64) {}
    fn advance(&self, _n: u64) {}
    fn stage_end(&self, _stage: Stage, _secs: f64) {}
    fn warn(&self, _msg: &str) {}
}

/// An observer that ignores everything.
#[derive(Debug, Default)]
pub struct Silent;
impl Observer for Silent {}

/// Seconds spent in one stage.
#[derive(Debug, Clone, Serialize)]
pub struct StageTime {
    pub stage: &'static str,
    pub seconds: f64,
}

/// What the bake reports at the end (`--json` prints it).
#[derive(Debug, Clone, Serialize)]
pub struct BakeSummary {
    pub output: PathBuf,
    pub frames: usize,
    pub dims: [usize; 3],
    pub index_origin: [i32; 3],
    pub voxel_size: [f64; 3],
    /// Union of the frames' active boxes (index space, inclusive) for VDB input.
    pub union_box: Option<([i32; 3], [i32; 3])>,
    pub stages: Vec<StageTime>,
    pub total_seconds: f64,
    pub package_bytes: u64,
    pub f32_input_bytes: u64,
    /// f32 input bytes / package bytes.
    pub compression_ratio: f64,
    /// Leaps (not counting "no leap") kept in the transition table.
    pub transitions_kept: usize,
    pub component_nodes: usize,
    /// Distinct frames shown by endless playback.
    pub reachable_frames: u32,
    pub sigma: f64,
    /// K used (eq. 3): the `--extinction` given, or the one `auto` chose.
    pub extinction: f32,
    /// Whether K was chosen by `--extinction auto`.
    pub extinction_auto: bool,
    pub warnings: Vec<String>,
}

/// Bake failures.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BakeError {
    #[error(transparent)]
    Ingest(#[from] ingest::IngestError),
    #[error(transparent)]
    Transition(#[from] transition::TransitionError),
    #[error(transparent)]
    Format(#[from] cloudloop_format::Error),
    #[error("{0}")]
    Options(String),
}

/// Smallest raw chunk worth splitting a plane for (smaller chunks compress worse).
pub const CHUNK_MIN_BYTES: usize = 16 * 1024;

/// Chunk size in z-slices: about [`CHUNK_TARGET_BYTES`] per chunk, and at least 8 chunks per
/// plane where that keeps chunks of [`CHUNK_MIN_BYTES`] or more, so a frame decodes in parallel.
pub fn choose_chunk_slices(dims: [usize; 3], bytes_per_voxel: usize) -> usize {
    let slice = (dims[0] * dims[1] * bytes_per_voxel).max(1);
    let by_size = (CHUNK_TARGET_BYTES / slice).max(1);
    let by_min = CHUNK_MIN_BYTES.div_ceil(slice);
    by_size
        .min(dims[2].div_ceil(8))
        .max(by_min)
        .clamp(1, dims[2].max(1))
}

/// Normalise the sun direction in f64, so any finite nonzero length works (the f32 square of a
/// component of 1e30 overflows, one of 1e-30 underflows), refusing zero or non-finite vectors.
pub fn normalise_sun(s: [f32; 3]) -> Result<[f32; 3], BakeError> {
    let v = s.map(f64::from);
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if !(n.is_finite() && n > 0.0) {
        return Err(BakeError::Options(format!(
            "--sun {},{},{}: the direction must be finite and nonzero",
            s[0], s[1], s[2]
        )));
    }
    Ok(v.map(|c| (c / n) as f32))
}

/// The `tool_version` this bake records (`cloudloop-bake X.Y.Z`).
pub fn tool_version() -> String {
    format!("cloudloop-bake {}", env!("CARGO_PKG_VERSION"))
}

/// Run the whole bake and write the package at `out` atomically.
pub fn bake(
    inputs: &[PathBuf],
    out: &Path,
    opts: &BakeOptions,
    obs: &dyn Observer,
) -> Result<BakeSummary, BakeError> {
    let t_all = Instant::now();
    let sun = normalise_sun(opts.sun)?;
    if let Some(k) = opts.extinction.filter(|k| !(k.is_finite() && *k >= 0.0)) {
        return Err(BakeError::Options(format!(
            "--extinction {k} must be a finite number ≥ 0 (or auto)"
        )));
    }
    for (flag, bits) in [
        ("--bits", opts.bits),
        ("--attenuation-bits", opts.attenuation_bits()),
    ] {
        if bits != 8 && bits != 16 {
            return Err(BakeError::Options(format!("{flag} {bits} (use 8 or 16)")));
        }
    }
    let m = opts.transition.interval;
    if m == 0 {
        return Err(BakeError::Options("--interval must be at least 1".into()));
    }
    // Fail on an unusable output (missing or non-folder parent, a folder as the output, a
    // folder that refuses new files) before any work.
    PackageWriter::check_target(out)?;
    let mut stages = Vec::new();
    let mut timed = |stage: Stage, t: Instant| {
        let s = t.elapsed().as_secs_f64();
        obs.stage_end(stage, s);
        stages.push(StageTime {
            stage: stage.name(),
            seconds: s,
        });
    };

    // Ingest.
    let t = Instant::now();
    obs.stage_start(Stage::Ingest, inputs.len() as u64);
    let iopts = IngestOptions {
        grid: opts.grid.clone(),
        raw: opts.raw,
        clamp: opts.clamp,
        min_frames: 2 * m + 2,
        memory_limit: None,
    };
    let seq = ingest::load_sequence(inputs, &iopts)?;
    let mut warnings = seq.warnings.clone();
    for w in &seq.warnings {
        obs.warn(w);
    }
    timed(Stage::Ingest, t);
    let n = seq.frames.len();
    let dims = seq.dims;
    let voxels = dims[0] * dims[1] * dims[2];

    // Distances (eq. 1).
    let t = Instant::now();
    obs.stage_start(Stage::Distances, 1);
    let refs: Vec<&[f32]> = seq.frames.iter().map(|f| f.as_slice()).collect();
    let d = distance::distance_matrix(&refs);
    obs.advance(1);
    timed(Stage::Distances, t);

    // Transitions.
    let t = Instant::now();
    obs.stage_start(Stage::Transitions, 1);
    let model = transition::build_transitions(&d, n, &opts.transition)?;
    for w in &model.warnings {
        obs.warn(w);
    }
    warnings.extend(model.warnings.iter().cloned());
    obs.advance(1);
    timed(Stage::Transitions, t);

    // Per-frame attenuation (eq. 3), quantization, chunked compression, streamed to the writer.
    let t = Instant::now();
    obs.stage_start(Stage::Frames, n as u64);
    let summaries: Vec<FrameSummary> = seq
        .frames
        .par_iter()
        .map(|f| {
            let (mut lo, mut hi, mut sum) = (f32::INFINITY, f32::NEG_INFINITY, 0f64);
            for &v in f.iter() {
                lo = lo.min(v);
                hi = hi.max(v);
                sum += v as f64;
            }
            FrameSummary {
                min: lo,
                max: hi,
                mean: (sum / voxels.max(1) as f64) as f32,
            }
        })
        .collect();
    let max_density = summaries.iter().map(|s| s.max).fold(0f32, f32::max);
    let extinction = opts
        .extinction
        .unwrap_or_else(|| crate::extinction::auto_extinction(&seq.frames, dims, sun));
    let mut channels = vec![
        density_channel(opts.bits, max_density),
        attenuation_channel(opts.attenuation_bits()),
    ];
    let sky_dirs = skylight::sky_directions(opts.skylight);
    if !sky_dirs.is_empty() {
        channels.push(skylight_channel(opts.bits));
    }
    let bpv = channels
        .iter()
        .map(|c| c.bytes_per_voxel())
        .max()
        .unwrap_or(1);
    let chunk_slices = match opts.chunk_slices {
        Some(c) if c >= 1 => c.min(dims[2]),
        Some(_) => {
            return Err(BakeError::Options(
                "--chunk-slices must be at least 1".into(),
            ))
        }
        None => choose_chunk_slices(dims, bpv),
    };
    let meta = Metadata {
        frames: n as u32,
        dims: dims.map(|v| v as u32),
        axis_order: "zyx".into(),
        index_origin: seq.index_origin,
        voxel_size: seq.voxel_size,
        sun_direction: sun,
        extinction,
        interval: m as u32,
        transition: model.params.clone(),
        channels: channels.clone(),
        chunk_slices: chunk_slices as u32,
        sources: seq.sources.clone(),
        tool_version: tool_version(),
        index_to_world: index_to_world(seq.index_origin, seq.voxel_size, seq.translation),
        background: seq.background,
        bake_options: crate::record::options_record(opts),
    };
    let mut writer = PackageWriter::create(out, &meta)?;
    let mut l = vec![0f32; voxels];
    let mut q = channels
        .iter()
        .map(|c| vec![0u8; voxels * c.bytes_per_voxel()])
        .collect::<Vec<_>>();
    // Skylight: S and one direction's transmittance (only allocated when baked).
    let sky_len = if sky_dirs.is_empty() { 0 } else { voxels };
    let (mut sky, mut sky_scratch) = (vec![0f32; sky_len], skylight::SkyScratch::new());
    let slice_voxels = chunk_slices * dims[0] * dims[1];
    for frame in &seq.frames {
        attenuation::attenuation(frame, dims, sun, extinction, &mut l);
        if !sky_dirs.is_empty() {
            skylight::sky_visibility(
                frame,
                dims,
                &sky_dirs,
                extinction,
                &mut sky,
                &mut sky_scratch,
            );
        }
        let values: [&[f32]; 3] = [frame, &l, &sky];
        q.par_iter_mut()
            .zip(&channels)
            .zip(values)
            .for_each(|((plane, info), v)| quantize_into(v, info, plane));
        let encoded: Vec<Vec<_>> = q
            .iter()
            .zip(&channels)
            .map(|(plane, c)| {
                plane
                    .par_chunks(slice_voxels * c.bytes_per_voxel())
                    .map(|raw| encode_chunk(raw, opts.codec, opts.level))
                    .collect::<Result<Vec<_>, _>>()
            })
            .collect::<Result<_, _>>()
            .map_err(|e| {
                BakeError::Options(format!("{}: compression failed: {e}", out.display()))
            })?;
        let planes: Vec<&[_]> = encoded.iter().map(|e| &e[..]).collect();
        writer.append_frame(&planes)?;
        obs.advance(1);
    }
    timed(Stage::Frames, t);

    let t = Instant::now();
    obs.stage_start(Stage::Write, 1);
    writer.finish(&d, &model.table, Some(&summaries))?;
    obs.advance(1);
    timed(Stage::Write, t);

    let package_bytes = std::fs::metadata(out).map(|m| m.len()).unwrap_or(0);
    let f32_input_bytes = (n * voxels * 4) as u64;
    let transitions_kept = model
        .table
        .rows
        .iter()
        .enumerate()
        .map(|(i, r)| r.targets.iter().filter(|&&j| j as usize != i).count())
        .sum();
    Ok(BakeSummary {
        output: out.to_path_buf(),
        frames: n,
        dims,
        index_origin: seq.index_origin,
        voxel_size: seq.voxel_size,
        union_box: seq.union_box,
        stages,
        total_seconds: t_all.elapsed().as_secs_f64(),
        package_bytes,
        f32_input_bytes,
        compression_ratio: f32_input_bytes as f64 / package_bytes.max(1) as f64,
        transitions_kept,
        component_nodes: model.table.in_component.iter().filter(|&&c| c).count(),
        reachable_frames: model.table.reachable_frames,
        sigma: model.params.sigma,
        extinction,
        extinction_auto: opts.extinction.is_none(),
        warnings,
    })
}
