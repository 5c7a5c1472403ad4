//! `cloudloop-bake`: frames on disk → a `.cloudloop` package. Thin: parsing, progress, errors.
//!
//! Before any work: every explicit input must be a frame file or a folder (a FIFO or a device
//! is refused, saying what it is), the output must not be one of the input frames (same device
//! and inode) and the options are range-checked ([`BakeArgs::check`]; `--raw-dims` only with
//! `.raw` inputs). All text goes
//! through `cloudloop-cli`'s non-panicking writers.
#![deny(clippy::print_stdout, clippy::print_stderr)]

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;

use clap::Parser;
use cloudloop_bake::args::BakeArgs;
use cloudloop_bake::incremental::{BuildStep, Outcome};
use cloudloop_bake::ingest;
use cloudloop_bake::pipeline::{BakeOptions, BakeSummary, Observer, Stage};
use cloudloop_bake::staged::Resources;
use cloudloop_cli::paths::{check_input_file, check_outputs, reject_dash};
use cloudloop_cli::{note, Usage};
use indicatif::{ProgressBar, ProgressStyle};

fn parse_memory(s: &str) -> Result<u64, String> {
    match ingest::parse_bytes(s) {
        Some(b) if b > 0 => Ok(b),
        _ => Err(format!(
            "{s:?}: a byte count, optionally with K, M, G or T (powers of 1024), e.g. 2G"
        )),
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
    /// The options that decide the package's bytes (shared with `cloudloop-farm plan`).
    #[command(flatten)]
    bake: BakeArgs,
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

/// The option checks of the module docs that need no file.
fn check_options(args: &Args) -> anyhow::Result<()> {
    args.bake.check().map_err(Usage)?;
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
    if args.bake.raw_dims.is_some()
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
    let opts = BakeOptions {
        resources: Resources {
            memory: args.memory,
            tmp: args.tmp.clone(),
        },
        ..args.bake.options()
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
