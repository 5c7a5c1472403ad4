//! `stream`: N output frames to a trace, files, and/or stdout.
//!
//! Checked before any work: `--trace` is not the package, `--out` holds no frame files of an
//! earlier run (unless `--force`, which deletes those files only), `--threads` is at most
//! [`MAX_THREADS`].

use std::io::{ErrorKind, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use cloudloop_cli::{note, Usage};
use cloudloop_player::{BlendMode, Player, PlayerOptions};

use super::frames::{FrameSink, OutFormat, VdbArgs};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BlendArg {
    /// eq. 6 read as w·L_a + (1-w)·L_b (default).
    Linear,
    /// eq. 5, L_a^w · L_b^(1-w).
    Exact,
}

impl From<BlendArg> for BlendMode {
    fn from(b: BlendArg) -> BlendMode {
        match b {
            BlendArg::Linear => BlendMode::Linear,
            BlendArg::Exact => BlendMode::Exact,
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct StreamArgs {
    /// The package.
    pub package: PathBuf,
    /// Output frames to produce.
    #[arg(long)]
    pub frames: u64,
    /// Seed of the random walk.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Source frame of output frame 0.
    #[arg(long, default_value_t = 0)]
    pub start: u32,
    /// Attenuation blend in crossfades.
    #[arg(long, value_enum, default_value_t = BlendArg::Linear)]
    pub blend: BlendArg,
    /// Write one JSON object per output frame: {"frame", "a", "b", "w"}.
    #[arg(long, value_name = "FILE.jsonl")]
    pub trace: Option<PathBuf>,
    /// Write every frame's density and attenuation into DIR (created). A DIR that already
    /// holds density_N / attenuation_N files is refused unless --force.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// With --out: delete the density_N / attenuation_N files of an earlier run first (other
    /// files in DIR are left alone).
    #[arg(long, requires = "out")]
    pub force: bool,
    /// File format for --out.
    #[arg(long, value_enum, default_value_t = OutFormat::Npy, requires = "out")]
    pub format: OutFormat,
    #[command(flatten)]
    pub vdb: VdbArgs,
    /// Write raw quantized frames (density plane, then attenuation plane) to stdout.
    #[arg(long)]
    pub stdout: bool,
    /// Worker threads (0: one per core, 1: inline; at most 256).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Skip the CRC check of raw chunks.
    #[arg(long)]
    pub no_crc: bool,
}

/// The most worker threads `--threads` may ask for (decoding is memory-bound well before that;
/// more only costs memory and scheduling).
pub const MAX_THREADS: usize = 256;

/// Refuse a `--threads` beyond [`MAX_THREADS`] (a usage error).
pub fn check_threads(threads: usize) -> Result<()> {
    if threads > MAX_THREADS {
        return Err(Usage(format!(
            "--threads {threads}: at most {MAX_THREADS} (0 = one per core)"
        ))
        .into());
    }
    Ok(())
}

pub fn run(a: &StreamArgs) -> Result<ExitCode> {
    check_threads(a.threads)?;
    let opts = PlayerOptions {
        seed: a.seed,
        start: a.start,
        blend: a.blend.into(),
        check_raw_crc: !a.no_crc,
        threads: a.threads,
        ..PlayerOptions::default()
    };
    let mut player = Player::open_with(&a.package, opts)?;
    let s = player.schedule();
    if s.start_adjusted() {
        note!(
            "cloudloop-play: {}: start frame {} is past the reachable region; starting at {}",
            a.package.display(),
            s.requested_start(),
            s.start()
        );
    }
    let mut out = FrameSink::new(
        &a.package,
        player.package().meta(),
        a.trace.as_deref(),
        a.out.as_deref(),
        (a.format, &a.vdb),
        a.force,
    )?;
    let stdout = std::io::stdout();
    let mut so = stdout.lock();
    let t0 = Instant::now();
    let (mut frames, mut crossfades, mut closed) = (0u64, 0u64, false);
    for _ in 0..a.frames {
        let f = player.next_frame()?;
        out.write(&f)?;
        if a.stdout {
            match so
                .write_all(f.density)
                .and_then(|_| so.write_all(f.attenuation))
            {
                Ok(()) => {}
                Err(e) if e.kind() == ErrorKind::BrokenPipe => {
                    closed = true;
                    break;
                }
                Err(e) => return Err(e).context("cannot write frames to stdout"),
            }
        }
        frames += 1;
        crossfades += f.spec.is_crossfade() as u64;
    }
    if a.stdout && !closed {
        match so.flush() {
            Err(e) if e.kind() != ErrorKind::BrokenPipe => {
                return Err(e).context("cannot write frames to stdout")
            }
            _ => {}
        }
    }
    out.finish()?;
    let secs = t0.elapsed().as_secs_f64();
    note!(
        "cloudloop-play: {frames} frames in {secs:.3} s ({:.1} fps), {crossfades} crossfades{}",
        frames as f64 / secs.max(1e-9),
        if closed { "; stdout closed" } else { "" }
    );
    Ok(ExitCode::SUCCESS)
}
