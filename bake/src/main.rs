//! `cloudloop-bake`: frames on disk → a `.cloudloop` package. Thin: parsing, progress, errors.
//!
//! Before any work: every explicit input must be a frame file or a folder (a FIFO or a device
//! is refused, saying what it is), the output must not be one of the input frames (same device
//! and inode) and the options are range-checked (`--level` in zstd's range, `--interval` at most
//! [`MAX_INTERVAL`], `--raw-dims` at least 1 each and only with `.raw` inputs). All text goes
//! through `cloudloop-cli`'s non-panicking writers.
#![deny(clippy::print_stdout, clippy::print_stderr)]

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;

use clap::{Parser, ValueEnum};
use cloudloop_bake::incremental::{BuildStep, Outcome};
use cloudloop_bake::ingest::{self, RawSpec, RawType};
use cloudloop_bake::pipeline::{self, BakeOptions, BakeSummary, Observer, Stage};
use cloudloop_bake::staged::Resources;
use cloudloop_bake::transition::TransitionOptions;
use cloudloop_cli::paths::{check_input_file, check_outputs, reject_dash};
use cloudloop_cli::{note, parse_vec3, Usage};
use cloudloop_format::Codec;
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum CodecArg {
    Zstd,
    Raw,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum RawTypeArg {
    F32,
    F16,
    U8,
}

fn parse_memory(s: &str) -> Result<u64, String> {
    match ingest::parse_bytes(s) {
        Some(b) if b > 0 => Ok(b),
        _ => Err(format!(
            "{s:?}: a byte count, optionally with K, M, G or T (powers of 1024), e.g. 2G"
        )),
    }
}

fn parse_bits(s: &str) -> Result<u8, String> {
    match s {
        "8" => Ok(8),
        "16" => Ok(16),
        _ => Err(format!("{s:?}: use 8 or 16")),
    }
}

/// Bake a simulated cloud sequence into an endless, randomly playable, pre-lit cloud-loop package
/// (Eguchi, Dobashi & Yamamoto: D_ij, leap probabilities, sun attenuation per voxel).
#[derive(Debug, Parser)]
#[command(name = "cloudloop-bake", version, long_version = cloudloop_cli::long_version())]
struct Args {
    /// Frames: files, folders (every .vdb/.npy/.raw in them) or glob patterns; natural order.
    #[arg(required = true)]
    inputs: Vec<String>,
    /// Output package.
    #[arg(short, long, value_name = "OUT.cloudloop")]
    output: PathBuf,
    /// OpenVDB grid to read.
    #[arg(long, default_value = "density")]
    grid: String,
    /// Direction toward the sun in grid index space (x,y,z; z up for Blender), any length.
    #[arg(long, value_parser = parse_vec3::<f32>, allow_hyphen_values = true, default_value = "0.45,-0.3,0.84")]
    sun: [f32; 3],
    /// Extinction K per unit density per voxel length (eq. 3), or `auto`: chosen from the data
    /// so that the 95th percentile of the column optical depth toward the sun is 4 (printed,
    /// and stored like an explicit K).
    #[arg(long, value_name = "K|auto", default_value = "auto", value_parser = parse_extinction)]
    extinction: Extinction,
    /// Sky directions N of the skylight channel: the sky visibility S = Σ c_k exp(-τ(ω_k)) over
    /// N directions of the upper hemisphere, one eq. 3 sweep each (N× the sun attenuation's
    /// cost); 0 bakes no skylight channel. At most 4096.
    #[arg(long, value_name = "N", default_value_t = pipeline::DEFAULT_SKYLIGHT,
          value_parser = clap::value_parser!(u32).range(0..=4096))]
    skylight: u32,
    /// Leap interval m: a leap may happen every m frames, crossfaded over m frames (eq. 2);
    /// 1 to 1000000.
    #[arg(long, default_value_t = pipeline::DEFAULT_INTERVAL)]
    interval: usize,
    /// sigma as a multiple of the mean nonzero window cost D' (P ∝ exp(-F/sigma), F = D' plus
    /// the future cost).
    #[arg(long)]
    sigma: Option<f64>,
    /// Drop transitions less likely than this, then renormalise.
    #[arg(long)]
    prune: Option<f64>,
    /// Future-cost discount alpha (Schödl's Q-learning).
    #[arg(long)]
    alpha: Option<f64>,
    /// Chunk codec.
    #[arg(long, value_enum, default_value = "zstd")]
    codec: CodecArg,
    /// zstd level (zstd's range: negative levels are faster, up to 22).
    #[arg(long, default_value_t = 3, allow_hyphen_values = true)]
    level: i32,
    /// Quantization bits per channel.
    #[arg(long, default_value_t = 8, value_parser = parse_bits)]
    bits: u8,
    /// Quantization bits of the attenuation channel alone (default: --bits). 16 resolves
    /// L = exp(-τ) up to τ ≈ 11.8 (8 bits: 6.2), which the renderer's multiple-scattering
    /// octaves need (L^{1/4}); it costs one more byte per voxel.
    #[arg(long, value_parser = parse_bits)]
    attenuation_bits: Option<u8>,
    /// z-slices per chunk (default: about 128 KiB per chunk, at least 8 chunks per frame).
    #[arg(long)]
    chunk_slices: Option<usize>,
    /// Raw grids: dimensions x,y,z (x fastest), each at least 1; only with .raw inputs.
    #[arg(long, value_parser = parse_vec3::<usize>)]
    raw_dims: Option<[usize; 3]>,
    /// Raw grids: voxel type.
    #[arg(long, value_enum, default_value = "f32")]
    raw_type: RawTypeArg,
    /// Clamp negative densities to 0 (with a warning) instead of refusing them.
    #[arg(long)]
    clamp: bool,
    /// Bake in bounded memory: at most BYTES resident (suffix K, M, G or T for powers of
    /// 1024), frames spilled to a temporary cache (next to the output, or in --tmp). Default: in
    /// memory when the sequence fits 3/4 of the available memory, else bounded by that.
    #[arg(long, value_name = "BYTES", value_parser = parse_memory)]
    memory: Option<u64>,
    /// Folder for the bounded bake's spill cache (default: the output's folder); implies the
    /// bounded bake.
    #[arg(long, value_name = "DIR")]
    tmp: Option<PathBuf>,
    /// Print nothing but errors.
    #[arg(short, long)]
    quiet: bool,
    /// Print the final summary as JSON (with "up_to_date" and "inputs").
    #[arg(long)]
    json: bool,
    /// Build step: do nothing (but touch OUT) when OUT was baked from the same inputs (names,
    /// order, content hashes) with the same options by this version.
    #[arg(long)]
    if_changed: bool,
    /// With --if-changed: leave an up-to-date OUT's modification time alone (ninja restat = 1).
    #[arg(long, requires = "if_changed")]
    no_touch: bool,
    /// Build step: write a Make-format dependency file (inputs and input folders) for make,
    /// ninja or CMake.
    #[arg(long, value_name = "OUT.d")]
    depfile: Option<PathBuf>,
}

struct Bars {
    enabled: bool,
    bar: Mutex<Option<ProgressBar>>,
    quiet: bool,
}

impl Observer for Bars {
    fn stage_start(&self, stage: Stage, total: u64) {
        if !self.enabled {
            return;
        }
        let pb = ProgressBar::new(total);
        pb.set_style(
            ProgressStyle::with_template("{prefix:>20} [{bar:30}] {pos}/{len} {elapsed}")
                .expect("template")
                .progress_chars("=> "),
        );
        pb.set_prefix(stage.name());
        *self.bar.lock().expect("bar") = Some(pb);
    }
    fn advance(&self, n: u64) {
        if let Some(pb) = &*self.bar.lock().expect("bar") {
            pb.inc(n);
        }
    }
    fn stage_end(&self, _stage: Stage, _secs: f64) {
        if let Some(pb) = self.bar.lock().expect("bar").take() {
            pb.finish();
        }
    }
    fn warn(&self, msg: &str) {
        if !self.quiet {
            match &*self.bar.lock().expect("bar") {
                Some(pb) => pb.println(format!("warning: {msg}")),
                None => note!("warning: {msg}"),
            }
        }
    }
}

/// `--extinction`: `auto` or a number (checked by the pipeline).
#[derive(Debug, Clone, Copy)]
struct Extinction(Option<f32>);

fn parse_extinction(s: &str) -> Result<Extinction, String> {
    if s == "auto" {
        return Ok(Extinction(None));
    }
    s.parse::<f32>()
        .map(|k| Extinction(Some(k)))
        .map_err(|e| format!("{s:?}: {e} (a number, or auto)"))
}

fn summary_text(s: &BakeSummary) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    let _ = writeln!(t, "baked {}", s.output.display());
    let _ = writeln!(
        t,
        "  frames {}  grid {} x {} x {}  origin {:?}  voxel {:?}",
        s.frames, s.dims[0], s.dims[1], s.dims[2], s.index_origin, s.voxel_size
    );
    if let Some((lo, hi)) = s.union_box {
        let _ = writeln!(
            t,
            "  union of active boxes {lo:?} -> {hi:?} (index space, inclusive)"
        );
    }
    let _ = writeln!(
        t,
        "  extinction K {}{}",
        s.extinction,
        if s.extinction_auto {
            " (auto: the 95th percentile of the column optical depth toward the sun is 4)"
        } else {
            ""
        }
    );
    for st in &s.stages {
        let _ = writeln!(t, "  {:<20} {:>8.3} s", st.stage, st.seconds);
    }
    let _ = writeln!(t, "  {:<20} {:>8.3} s", "total", s.total_seconds);
    let _ = writeln!(
        t,
        "  package {} bytes, {:.1}x smaller than the f32 input ({} bytes)",
        s.package_bytes, s.compression_ratio, s.f32_input_bytes
    );
    if let Some(m) = &s.memory {
        let _ = writeln!(
            t,
            "  bounded: budget {} bytes, blocks of {} frames, spill {} bytes written, {} read back{}",
            m.budget_bytes,
            m.block_frames,
            m.spill_bytes,
            m.spill_bytes_read,
            m.peak_rss_bytes
                .map_or_else(String::new, |p| format!(", peak RSS {p} bytes"))
        );
    }
    let _ = writeln!(
        t,
        "  transitions kept {}  (sigma {:.4}), component {} decision frames, {} of {} frames reachable forever",
        s.transitions_kept, s.sigma, s.component_nodes, s.reachable_frames, s.frames
    );
    let _ = writeln!(
        t,
        "  vector unit {} (CLOUDLOOP_ISA forces one; the package is the same on every one)",
        cloudloop_isa::active()
    );
    t
}

/// The largest `--interval`: far beyond any useful value (it needs 2m + 2 frames), small enough
/// that the frame counts derived from it cannot overflow.
const MAX_INTERVAL: usize = 1_000_000;

/// The option checks of the module docs that need no file.
fn check_options(args: &Args) -> anyhow::Result<()> {
    let levels = zstd::compression_level_range();
    if !levels.contains(&args.level) {
        return Err(Usage(format!(
            "--level {}: zstd levels are {} to {}",
            args.level,
            levels.start(),
            levels.end()
        ))
        .into());
    }
    if !(1..=MAX_INTERVAL).contains(&args.interval) {
        return Err(Usage(format!(
            "--interval {}: must be between 1 and {MAX_INTERVAL}",
            args.interval
        ))
        .into());
    }
    // A usable sun (a usage error here; the pipeline normalises it, in f64).
    pipeline::normalise_sun(args.sun).map_err(|e| Usage(e.to_string()))?;
    if let Some(d) = args.raw_dims {
        if d.contains(&0) {
            return Err(Usage(format!(
                "--raw-dims {},{},{}: every dimension must be at least 1",
                d[0], d[1], d[2]
            ))
            .into());
        }
    }
    if let Some(d) = &args.tmp {
        if !d.is_dir() {
            return Err(Usage(format!(
                "--tmp {}: not a folder (give an existing folder for the spill cache)",
                d.display()
            ))
            .into());
        }
    }
    reject_dash("-o", &args.output)
}

/// Every input frame must be a regular file, checked before the expansion so that the message
/// says what it is instead (a FIFO, a device, a dangling link): inputs named directly, and the
/// frame-named entries of folders and glob matches.
fn check_named_inputs(args: &Args) -> anyhow::Result<()> {
    let frame_named = |p: &Path| ingest::InputKind::from_path(p).is_some();
    for input in &args.inputs {
        let p = Path::new(input);
        if p.is_dir() {
            // Unreadable folders are reported by the expansion.
            let Ok(entries) = std::fs::read_dir(p) else {
                continue;
            };
            for e in entries.flatten() {
                let q = e.path();
                if frame_named(&q) {
                    check_input_file(&q)?;
                }
            }
        } else if std::fs::symlink_metadata(p).is_ok() {
            check_input_file(p)?;
        } else if input.contains(['*', '?', '[']) {
            // Invalid patterns are reported by the expansion.
            for q in glob::glob(input).into_iter().flatten().flatten() {
                if frame_named(&q) {
                    check_input_file(&q)?;
                }
            }
        }
    }
    Ok(())
}

/// The output must not be one of the expanded input frames; `--raw-dims` needs a .raw input.
fn check_paths(args: &Args, inputs: &[PathBuf]) -> anyhow::Result<()> {
    let named: Vec<(&str, &Path)> = inputs
        .iter()
        .map(|p| ("input frame", p.as_path()))
        .collect();
    check_outputs(&named, &[("-o", &args.output)])?;
    if args.raw_dims.is_some()
        && !inputs
            .iter()
            .any(|p| ingest::InputKind::from_path(p) == Some(ingest::InputKind::Raw))
    {
        return Err(Usage(
            "--raw-dims is for .raw inputs only (.npy and .vdb files carry their own \
             dimensions), and no input is a .raw file"
                .into(),
        )
        .into());
    }
    Ok(())
}

fn run(args: Args) -> anyhow::Result<()> {
    check_options(&args)?;
    check_named_inputs(&args)?;
    let inputs = ingest::expand_inputs(&args.inputs)?;
    check_paths(&args, &inputs)?;
    let mut t = TransitionOptions {
        interval: args.interval,
        ..TransitionOptions::default()
    };
    if let Some(s) = args.sigma {
        t.sigma_factor = s;
    }
    if let Some(p) = args.prune {
        t.prune_threshold = p;
    }
    if let Some(a) = args.alpha {
        t.alpha = a;
    }
    let opts = BakeOptions {
        grid: args.grid,
        raw: args.raw_dims.map(|dims| RawSpec {
            dims,
            ty: match args.raw_type {
                RawTypeArg::F32 => RawType::F32,
                RawTypeArg::F16 => RawType::F16,
                RawTypeArg::U8 => RawType::U8,
            },
        }),
        clamp: args.clamp,
        sun: args.sun,
        extinction: args.extinction.0,
        skylight: args.skylight as usize,
        transition: t,
        codec: match args.codec {
            CodecArg::Zstd => Codec::Zstd,
            CodecArg::Raw => Codec::Raw,
        },
        level: args.level,
        bits: args.bits,
        attenuation_bits: args.attenuation_bits,
        chunk_slices: args.chunk_slices,
        resources: Resources {
            memory: args.memory,
            tmp: args.tmp.clone(),
        },
    };
    let obs = Bars {
        enabled: !args.quiet && !args.json && std::io::stderr().is_terminal(),
        bar: Mutex::new(None),
        quiet: args.quiet,
    };
    let step = BuildStep {
        output: &args.output,
        depfile: args.depfile.as_deref(),
        if_changed: args.if_changed,
        touch: !args.no_touch,
        patterns: &args.inputs,
        inputs: &inputs,
    };
    let quiet = args.quiet;
    let outcome = step.run(&opts, &obs, &|m| {
        if !quiet {
            note!("cloudloop-bake: {m}");
        }
    })?;
    if args.json {
        let json = serde_json::to_string_pretty(&outcome.to_json(&args.output, &inputs)?)?;
        cloudloop_cli::output::print_stdout(&format!("{json}\n"))?;
    } else if !args.quiet {
        let text = match &outcome {
            Outcome::UpToDate { frames, .. } => {
                format!(
                    "{} is up to date ({frames} frames)\n",
                    args.output.display()
                )
            }
            Outcome::Baked { summary, .. } => summary_text(summary),
        };
        cloudloop_cli::output::print_stdout(&text)?;
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    cloudloop_cli::main("cloudloop-bake", || run(args).map(|()| ExitCode::SUCCESS))
}
