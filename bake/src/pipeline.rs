//! The bake: ingest → distances (eq. 1) → transitions → attenuation (eq. 3) → quantize, chunk,
//! compress → package. Stages are explicit functions of their inputs so a farm could run them
//! as separate tasks; this module only sequences them, times them, and writes the package.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use cloudloop_format::{
    encode_chunk, index_to_world, ChannelInfo, Codec, EncodedChunk, FrameSummary, Metadata,
    PackageWriter,
};

use crate::attenuation;
use crate::distance;
use crate::ingest::{self, IngestOptions, RawSpec};
use crate::quantize::{attenuation_channel, density_channel, quantize_into, skylight_channel};
use crate::skylight;
pub(crate) use crate::stages::{transitions_stage, StageClock};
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
    /// Where the bake may run and how much memory it may hold (not recorded in the package:
    /// every choice gives the same bytes).
    pub resources: crate::staged::Resources,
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
            resources: Default::default(),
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
    /// The bounded bake's memory report (`None` for the in-memory path).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memory: Option<crate::staged::MemoryReport>,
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
    /// The memory budget is too small for the sequence (the message gives the bytes needed).
    #[error("{0}")]
    Memory(String),
    /// Reading or writing the spill cache failed (a full disk, an unwritable --tmp).
    #[error("{}: {action}: {source}", path.display())]
    Spill {
        path: PathBuf,
        action: String,
        #[source]
        source: std::io::Error,
    },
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

/// The option checks every bake path makes before any work; returns the normalised sun.
pub fn check_options(opts: &BakeOptions, out: &Path) -> Result<[f32; 3], BakeError> {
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
    if opts.transition.interval == 0 {
        return Err(BakeError::Options("--interval must be at least 1".into()));
    }
    if opts.chunk_slices == Some(0) {
        return Err(BakeError::Options(
            "--chunk-slices must be at least 1".into(),
        ));
    }
    // Fail on an unusable output (missing or non-folder parent, a folder as the output, a
    // folder that refuses new files) before any work.
    PackageWriter::check_target(out)?;
    Ok(sun)
}

/// The ingest options of a bake (at least 2m + 2 frames).
pub fn ingest_options(opts: &BakeOptions) -> IngestOptions {
    IngestOptions {
        grid: opts.grid.clone(),
        raw: opts.raw,
        clamp: opts.clamp,
        min_frames: 2 * opts.transition.interval + 2,
        memory_limit: None,
    }
}

/// The per-frame statistics recorded in the package (min, max, mean over the union box). The
/// global quantities of the bake are folds of these (the density scale is the largest max).
pub fn frame_summary(f: &[f32]) -> FrameSummary {
    let (mut lo, mut hi, mut sum) = (f32::INFINITY, f32::NEG_INFINITY, 0f64);
    for &v in f.iter() {
        lo = lo.min(v);
        hi = hi.max(v);
        sum += v as f64;
    }
    FrameSummary {
        min: lo,
        max: hi,
        mean: (sum / f.len().max(1) as f64) as f32,
    }
}

/// The per-frame stage: attenuation (eq. 3), quantization and chunked compression of one frame
/// into its planes, one per channel, in reused buffers. Both bake paths (in memory and
/// bounded) and a farm task run frames through it; a new per-frame channel is one more entry
/// of `channels` and one more plane here.
#[derive(Debug)]
pub struct FrameEncoder {
    pub channels: Vec<ChannelInfo>,
    pub chunk_slices: usize,
    dims: [usize; 3],
    sun: [f32; 3],
    /// K (eq. 3): the `--extinction` given, or the one `auto` chose from the sequence.
    pub extinction: f32,
    codec: Codec,
    level: i32,
    out: PathBuf,
    l: Vec<f32>,
    /// The skylight channel's directions (empty: no channel), S and its scratch.
    sky_dirs: Vec<skylight::SkyDirection>,
    sky: Vec<f32>,
    sky_scratch: skylight::SkyScratch,
    q: Vec<Vec<u8>>,
}

impl FrameEncoder {
    /// The channels for the sequence's largest density, the chunking, and the buffers;
    /// `extinction` is K resolved for the sequence (`--extinction auto` chosen before).
    pub fn new(
        opts: &BakeOptions,
        dims: [usize; 3],
        sun: [f32; 3],
        max_density: f32,
        extinction: f32,
        out: &Path,
    ) -> FrameEncoder {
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
            Some(c) => c.clamp(1, dims[2].max(1)),
            None => choose_chunk_slices(dims, bpv),
        };
        let voxels = dims[0] * dims[1] * dims[2];
        FrameEncoder {
            q: channels
                .iter()
                .map(|c| vec![0u8; voxels * c.bytes_per_voxel()])
                .collect(),
            channels,
            chunk_slices,
            dims,
            sun,
            extinction,
            codec: opts.codec,
            level: opts.level,
            out: out.to_path_buf(),
            l: vec![0f32; voxels],
            sky: vec![0f32; if sky_dirs.is_empty() { 0 } else { voxels }],
            sky_dirs,
            sky_scratch: skylight::SkyScratch::new(),
        }
    }

    /// Bytes one encoder holds per voxel, for memory budgets: the attenuation field (f32),
    /// the quantized planes and, at most about as large again, their compressed chunks; with
    /// a skylight channel also S and one direction's transmittance (f32 each) and its plane.
    pub fn bytes_per_voxel(bits: u8, skylight: bool) -> u64 {
        let bpv = u64::from(bits.div_ceil(8));
        if skylight {
            4 + 8 + 3 * 2 * bpv
        } else {
            4 + 2 * 2 * bpv
        }
    }

    /// Encode one dense frame into one list of chunks per channel.
    pub fn encode(&mut self, frame: &[f32]) -> Result<Vec<Vec<EncodedChunk>>, BakeError> {
        attenuation::attenuation(frame, self.dims, self.sun, self.extinction, &mut self.l);
        if !self.sky_dirs.is_empty() {
            skylight::sky_visibility(
                frame,
                self.dims,
                &self.sky_dirs,
                self.extinction,
                &mut self.sky,
                &mut self.sky_scratch,
            );
        }
        let values: [&[f32]; 3] = [frame, &self.l, &self.sky];
        self.q
            .par_iter_mut()
            .zip(&self.channels)
            .zip(values)
            .for_each(|((plane, info), v)| quantize_into(v, info, plane));
        let (codec, level) = (self.codec, self.level);
        let slice_voxels = self.dims[0] * self.dims[1];
        self.q
            .iter()
            .zip(&self.channels)
            .map(|(plane, info)| {
                let chunk_bytes = self.chunk_slices * slice_voxels * info.bytes_per_voxel();
                plane
                    .par_chunks(chunk_bytes)
                    .map(|raw| encode_chunk(raw, codec, level))
                    .collect::<Result<Vec<_>, _>>()
            })
            .collect::<Result<_, _>>()
            .map_err(|e| {
                BakeError::Options(format!("{}: compression failed: {e}", self.out.display()))
            })
    }
}

/// The package metadata of a bake: the sequence's layout and sources (`seq.frames` unused),
/// the options, the transition parameters and the encoder's channels and chunking.
pub fn metadata(
    opts: &BakeOptions,
    seq: &ingest::Sequence,
    frames: usize,
    sun: [f32; 3],
    params: &cloudloop_format::TransitionParams,
    enc: &FrameEncoder,
) -> Metadata {
    Metadata {
        frames: frames as u32,
        dims: seq.dims.map(|v| v as u32),
        axis_order: "zyx".into(),
        index_origin: seq.index_origin,
        voxel_size: seq.voxel_size,
        sun_direction: sun,
        extinction: enc.extinction,
        interval: opts.transition.interval as u32,
        transition: params.clone(),
        channels: enc.channels.clone(),
        chunk_slices: enc.chunk_slices as u32,
        sources: seq.sources.clone(),
        tool_version: tool_version(),
        index_to_world: index_to_world(seq.index_origin, seq.voxel_size, seq.translation),
        background: seq.background,
        bake_options: crate::record::options_record(opts),
    }
}

/// The end-of-bake report of either path.
#[allow(clippy::too_many_arguments)] // one report of both paths: each field from its stage
pub(crate) fn summarise(
    out: &Path,
    seq: &ingest::Sequence,
    frames: usize,
    model: &transition::TransitionModel,
    stages: Vec<StageTime>,
    warnings: Vec<String>,
    t_all: Instant,
    extinction: (f32, bool),
) -> BakeSummary {
    let dims = seq.dims;
    let voxels = dims[0] * dims[1] * dims[2];
    let package_bytes = std::fs::metadata(out).map(|m| m.len()).unwrap_or(0);
    let f32_input_bytes = (frames * voxels * 4) as u64;
    let transitions_kept = model
        .table
        .rows
        .iter()
        .enumerate()
        .map(|(i, r)| r.targets.iter().filter(|&&j| j as usize != i).count())
        .sum();
    BakeSummary {
        output: out.to_path_buf(),
        frames,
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
        extinction: extinction.0,
        extinction_auto: extinction.1,
        warnings,
        memory: None,
    }
}

/// Run the whole bake and write the package at `out` atomically: in memory when the dense
/// sequence fits the memory budget ([`crate::staged::Budget`]), else the bounded bake of
/// [`crate::staged`], which gives the same bytes.
pub fn bake(
    inputs: &[PathBuf],
    out: &Path,
    opts: &BakeOptions,
    obs: &dyn Observer,
) -> Result<BakeSummary, BakeError> {
    match crate::staged::choose_path(inputs, opts)? {
        Some(budget) => crate::staged::bake_bounded(inputs, out, opts, &budget, obs),
        None => bake_in_memory(inputs, out, opts, obs),
    }
}

/// The bake with every dense frame in memory (the fastest path when they fit).
pub fn bake_in_memory(
    inputs: &[PathBuf],
    out: &Path,
    opts: &BakeOptions,
    obs: &dyn Observer,
) -> Result<BakeSummary, BakeError> {
    let t_all = Instant::now();
    let sun = check_options(opts, out)?;
    let mut clock = StageClock::new(obs);

    // Ingest.
    let t = clock.start(Stage::Ingest, inputs.len() as u64);
    let seq = ingest::load_sequence(inputs, &ingest_options(opts))?;
    let mut warnings = seq.warnings.clone();
    for w in &seq.warnings {
        obs.warn(w);
    }
    clock.end(Stage::Ingest, t);
    let n = seq.frames.len();

    // Distances (eq. 1).
    let t = clock.start(Stage::Distances, 1);
    let refs: Vec<&[f32]> = seq.frames.iter().map(|f| f.as_slice()).collect();
    let d = distance::distance_matrix(&refs);
    obs.advance(1);
    clock.end(Stage::Distances, t);

    // Transitions.
    let model = transitions_stage(&d, n, opts, obs, &mut clock, &mut warnings)?;

    // Per-frame attenuation (eq. 3), quantization, chunked compression, streamed to the writer.
    let t = clock.start(Stage::Frames, n as u64);
    let summaries: Vec<FrameSummary> = seq.frames.par_iter().map(|f| frame_summary(f)).collect();
    let max_density = summaries.iter().map(|s| s.max).fold(0f32, f32::max);
    let extinction = opts
        .extinction
        .unwrap_or_else(|| crate::extinction::auto_extinction(&seq.frames, seq.dims, sun));
    let mut enc = FrameEncoder::new(opts, seq.dims, sun, max_density, extinction, out);
    let meta = metadata(opts, &seq, n, sun, &model.params, &enc);
    let mut writer = PackageWriter::create(out, &meta)?;
    for frame in &seq.frames {
        let planes = enc.encode(frame)?;
        let refs: Vec<&[EncodedChunk]> = planes.iter().map(|p| p.as_slice()).collect();
        writer.append_frame(&refs)?;
        obs.advance(1);
    }
    clock.end(Stage::Frames, t);

    let t = clock.start(Stage::Write, 1);
    writer.finish(&d, &model.table, Some(&summaries))?;
    obs.advance(1);
    clock.end(Stage::Write, t);
    Ok(summarise(
        out,
        &seq,
        n,
        &model,
        clock.stages,
        warnings,
        t_all,
        (enc.extinction, opts.extinction.is_none()),
    ))
}
