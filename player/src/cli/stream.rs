//! `stream`: N output frames to a trace, files, and/or stdout.

use std::io::{ErrorKind, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use cloudloop_cli::OutputFile;
use cloudloop_player::{BlendMode, FrameView, Player, PlayerOptions};

use super::frames::{FrameFiles, OutFormat, VdbArgs};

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
    /// Write every frame's density and attenuation into DIR (created).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// File format for --out.
    #[arg(long, value_enum, default_value_t = OutFormat::Npy, requires = "out")]
    pub format: OutFormat,
    #[command(flatten)]
    pub vdb: VdbArgs,
    /// Write raw quantized frames (density plane, then attenuation plane) to stdout.
    #[arg(long)]
    pub stdout: bool,
    /// Worker threads (0: one per core, 1: inline).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Skip the CRC check of raw chunks.
    #[arg(long)]
    pub no_crc: bool,
}

struct Outputs {
    trace: Option<OutputFile>,
    files: Option<FrameFiles>,
}

impl Outputs {
    fn write(&mut self, f: &FrameView<'_>) -> Result<()> {
        if let Some(w) = &mut self.trace {
            let written = serde_json::to_writer(&mut *w, &f.spec)
                .map_err(std::io::Error::from)
                .and_then(|()| w.write_all(b"\n"));
            written.with_context(|| format!("cannot write {}", w.path().display()))?;
        }
        if let Some(files) = &mut self.files {
            files.write(f)?;
        }
        Ok(())
    }
}

pub fn run(a: &StreamArgs) -> Result<ExitCode> {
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
        eprintln!(
            "cloudloop-play: {}: start frame {} is past the reachable region; starting at {}",
            a.package.display(),
            s.requested_start(),
            s.start()
        );
    }
    let trace = a.trace.as_ref().map(OutputFile::create).transpose()?;
    let files = a
        .out
        .as_deref()
        .map(|dir| FrameFiles::create(dir, a.format, &a.vdb, &a.package, player.package().meta()))
        .transpose()?;
    let mut out = Outputs { trace, files };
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
    if let Some(w) = out.trace.take() {
        w.commit()?;
    }
    let secs = t0.elapsed().as_secs_f64();
    eprintln!(
        "cloudloop-play: {frames} frames in {secs:.3} s ({:.1} fps), {crossfades} crossfades{}",
        frames as f64 / secs.max(1e-9),
        if closed { "; stdout closed" } else { "" }
    );
    Ok(ExitCode::SUCCESS)
}
