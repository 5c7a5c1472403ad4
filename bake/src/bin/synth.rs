//! `cloudloop-synth`: writes a deterministic simulated cloud sequence as `.npy` frames
//! (float32, C order, shape `(nz, ny, nx)`, x fastest) named `frame_0000.npy`, ...
#![forbid(unsafe_code)]

use anyhow::{Context, Result};
use clap::Parser;
use cloudloop_bake::synth::{generate, SynthOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Generate a loopable simulated smoke/cloud sequence (an orbiting emitter).
#[derive(Debug, Parser)]
#[command(name = "cloudloop-synth", version)]
struct Args {
    /// Grid size N (the volume is N x N x N, z up).
    #[arg(long, default_value_t = 64)]
    size: usize,
    /// Number of frames to write (after the warm-up).
    #[arg(long, default_value_t = 64)]
    frames: usize,
    /// Output folder (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Orbit period of the emitter, in frames.
    #[arg(long, default_value_t = 20)]
    period: usize,
    /// Seed of the emitter noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Solver steps per frame.
    #[arg(long)]
    steps_per_frame: Option<usize>,
    /// Warm-up frames simulated and discarded (default: max(3 * period, 80)).
    #[arg(long)]
    warmup: Option<usize>,
    /// Jacobi iterations of the pressure projection per step.
    #[arg(long)]
    pressure_iterations: Option<usize>,
    /// Relative amplitude of the emitter noise in [0, 1].
    #[arg(long)]
    noise: Option<f32>,
    /// Do not print progress.
    #[arg(long)]
    quiet: bool,
}

fn write_npy(path: &Path, dims: [usize; 3], data: &[f32]) -> Result<()> {
    use npyz::WriterBuilder;
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut buf = BufWriter::new(file);
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[dims[2] as u64, dims[1] as u64, dims[0] as u64])
        .writer(&mut buf)
        .begin_nd()
        .with_context(|| format!("writing {}", path.display()))?;
    w.extend(data.iter().copied())
        .with_context(|| format!("writing {}", path.display()))?;
    w.finish()
        .with_context(|| format!("writing {}", path.display()))?;
    buf.flush()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

fn main() -> Result<()> {
    let args = Args::parse();
    let defaults = SynthOptions::default();
    let opts = SynthOptions {
        size: args.size,
        frames: args.frames,
        period: args.period,
        seed: args.seed,
        steps_per_frame: args.steps_per_frame.unwrap_or(defaults.steps_per_frame),
        warmup: args.warmup,
        pressure_iterations: args
            .pressure_iterations
            .unwrap_or(defaults.pressure_iterations),
        noise: args.noise.unwrap_or(defaults.noise),
        ..defaults
    };
    opts.validate()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating output folder {}", args.out.display()))?;
    let dims = opts.dims();
    let start = Instant::now();
    if !args.quiet {
        eprintln!(
            "cloudloop-synth: {}^3, {} frames after {} warm-up frames, period {}, {} steps/frame",
            opts.size,
            opts.frames,
            opts.effective_warmup(),
            opts.period,
            opts.steps_per_frame
        );
    }
    generate(&opts, |i, frame| -> Result<()> {
        let path = args.out.join(format!("frame_{i:04}.npy"));
        write_npy(&path, dims, frame)?;
        if !args.quiet {
            eprintln!(
                "  {} ({:.1} s)",
                path.display(),
                start.elapsed().as_secs_f64()
            );
        }
        Ok(())
    })?;
    if !args.quiet {
        eprintln!(
            "cloudloop-synth: {} frames in {:.1} s",
            opts.frames,
            start.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
