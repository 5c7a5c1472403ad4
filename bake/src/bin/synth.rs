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
    run(Args::parse())
}

fn run(args: Args) -> Result<()> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_frames_are_zyx_c_order_float32() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frame_0000.npy");
        let dims = [4, 3, 2];
        let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5).collect();
        write_npy(&path, dims, &data).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
        assert_eq!(npy.shape(), &[2, 3, 4]);
        assert_eq!(npy.order(), npyz::Order::C);
        assert_eq!(npy.dtype(), npyz::DType::Plain("<f4".parse().unwrap()));
        let back: Vec<f32> = npy.into_vec().unwrap();
        assert_eq!(back, data);
    }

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
