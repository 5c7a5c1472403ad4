//! `cloudloop-synth`: writes a deterministic simulated cloud sequence as `.npy` frames
//! (float32, C order, shape `(nz, ny, nx)`, x fastest) named `frame_0000.npy`, ..., each written
//! atomically. Errors: `cloudloop-synth: error: ...`, exit 1; bad options (including values
//! that `SynthOptions::validate` refuses) exit 2. `--warmup` is at most [`MAX_WARMUP`]; an
//! output folder that already holds `frame_N.npy` files is refused unless `--force`.
#![forbid(unsafe_code)]
#![deny(clippy::print_stdout, clippy::print_stderr)]

use anyhow::Result;
use clap::Parser;
use cloudloop_cli::npy::{write_npy, zyx};
use cloudloop_cli::paths::{is_numbered, prepare_frame_dir};
use cloudloop_cli::{note, Usage};
use cloudloop_synth::{generate, SynthOptions};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Generate a loopable simulated smoke/cloud sequence (an orbiting emitter).
#[derive(Debug, Parser)]
#[command(name = "cloudloop-synth", version, long_version = cloudloop_cli::long_version())]
struct Args {
    /// Grid size N (the volume is N x N x N, z up).
    #[arg(long, default_value_t = 64)]
    size: usize,
    /// Number of frames to write (after the warm-up).
    #[arg(long, default_value_t = 64)]
    frames: usize,
    /// Output folder (created if missing). One that already holds frame_N.npy files is
    /// refused unless --force.
    #[arg(long)]
    out: PathBuf,
    /// Delete the frame_N.npy files of an earlier run in --out first (other files are kept).
    #[arg(long)]
    force: bool,
    /// Orbit period of the emitter, in frames.
    #[arg(long, default_value_t = 20)]
    period: usize,
    /// Seed of the emitter noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Solver steps per frame.
    #[arg(long)]
    steps_per_frame: Option<usize>,
    /// Warm-up frames simulated and discarded (default: max(3 * period, 80); at most 100000).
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

fn main() -> ExitCode {
    cloudloop_cli::main("cloudloop-synth", || {
        run(Args::parse()).map(|()| ExitCode::SUCCESS)
    })
}

/// The most warm-up frames `--warmup` may ask for (each costs as much as an output frame).
const MAX_WARMUP: usize = 100_000;

fn run(args: Args) -> Result<()> {
    if let Some(w) = args.warmup.filter(|&w| w > MAX_WARMUP) {
        return Err(Usage(format!("--warmup {w}: at most {MAX_WARMUP} frames")).into());
    }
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
    opts.validate()
        .map_err(|e| Usage(cloudloop_cli::message(&e.into())))?;
    prepare_frame_dir(
        "--out",
        &args.out,
        |n| is_numbered(n, "frame_", &["npy"]),
        args.force,
        &[],
    )?;
    let dims = opts.dims();
    let start = Instant::now();
    if !args.quiet {
        note!(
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
        write_npy(&path, &zyx(dims), frame)?;
        if !args.quiet {
            note!(
                "  {} ({:.1} s)",
                path.display(),
                start.elapsed().as_secs_f64()
            );
        }
        Ok(())
    })?;
    if !args.quiet {
        note!(
            "cloudloop-synth: {} frames in {:.1} s",
            opts.frames,
            start.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cli_writes_numbered_frames() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("new/sub");
        let args = Args::try_parse_from([
            "cloudloop-synth",
            "--size",
            "12",
            "--frames",
            "3",
            "--warmup",
            "2",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
        .unwrap();
        run(args).unwrap();
        let mut names: Vec<String> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(
            names,
            ["frame_0000.npy", "frame_0001.npy", "frame_0002.npy"]
        );
        let bytes = std::fs::read(out.join("frame_0002.npy")).unwrap();
        let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
        assert_eq!(npy.shape(), &[12, 12, 12]);
        let v: Vec<f32> = npy.into_vec().unwrap();
        assert!(v.iter().all(|x| x.is_finite() && *x >= 0.0) && v.iter().any(|x| *x > 0.0));
        let bad = Args::try_parse_from(["cloudloop-synth", "--size", "2", "--out", "x"]).unwrap();
        assert!(run(bad).is_err());
    }
}
