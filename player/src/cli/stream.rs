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
use cloudloop_cli::npy::{write_npy, zyx};
use cloudloop_cli::paths::{check_outputs, is_numbered, prepare_frame_dir, reject_dash};
use cloudloop_cli::{note, write_file, OutputFile, Usage};
use cloudloop_player::{BlendMode, FrameView, Player, PlayerOptions};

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

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OutFormat {
    /// float32 .npy, dequantized, shape (nz, ny, nx).
    Npy,
    /// The quantized bytes as stored (little-endian u16 for 16-bit channels).
    Raw,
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

struct Outputs {
    trace: Option<OutputFile>,
    dir: Option<(PathBuf, OutFormat)>,
    f32buf: Vec<f32>,
}

impl Outputs {
    fn write(&mut self, f: &FrameView<'_>) -> Result<()> {
        if let Some(w) = &mut self.trace {
            let written = serde_json::to_writer(&mut *w, &f.spec)
                .map_err(std::io::Error::from)
                .and_then(|()| w.write_all(b"\n"));
            written.with_context(|| format!("cannot write {}", w.path().display()))?;
        }
        if let Some((dir, format)) = &self.dir {
            let l = f.spec.frame;
            match format {
                OutFormat::Npy => {
                    let shape = zyx(f.dims);
                    self.f32buf.resize(f.voxels(), 0.0);
                    f.density_f32(&mut self.f32buf)?;
                    write_npy(
                        dir.join(format!("density_{l:06}.npy")),
                        &shape,
                        &self.f32buf,
                    )?;
                    f.attenuation_f32(&mut self.f32buf)?;
                    write_npy(
                        dir.join(format!("attenuation_{l:06}.npy")),
                        &shape,
                        &self.f32buf,
                    )?;
                }
                OutFormat::Raw => {
                    write_file(dir.join(format!("density_{l:06}.raw")), f.density)?;
                    write_file(dir.join(format!("attenuation_{l:06}.raw")), f.attenuation)?;
                }
            }
        }
        Ok(())
    }
}

/// The most worker threads `--threads` may ask for (decoding is memory-bound well before that;
/// more only costs memory and scheduling).
pub const MAX_THREADS: usize = 256;

/// Whether `name` is one of the frame files `--out` writes.
fn is_frame_file(name: &str) -> bool {
    let ext = ["npy", "raw"];
    is_numbered(name, "density_", &ext) || is_numbered(name, "attenuation_", &ext)
}

pub fn run(a: &StreamArgs) -> Result<ExitCode> {
    if a.threads > MAX_THREADS {
        return Err(Usage(format!(
            "--threads {}: at most {MAX_THREADS} (0 = one per core)",
            a.threads
        ))
        .into());
    }
    if let Some(t) = &a.trace {
        reject_dash("--trace", t)?;
        check_outputs(&[("the package", &a.package)], &[("--trace", t)])?;
    }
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
    if let Some(dir) = &a.out {
        let mut others: Vec<&std::path::Path> = vec![&a.package];
        others.extend(a.trace.as_deref());
        prepare_frame_dir("--out", dir, is_frame_file, a.force, &others)?;
    }
    let trace = a.trace.as_ref().map(OutputFile::create).transpose()?;
    let mut out = Outputs {
        trace,
        dir: a.out.clone().map(|d| (d, a.format)),
        f32buf: Vec::new(),
    };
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
    note!(
        "cloudloop-play: {frames} frames in {secs:.3} s ({:.1} fps), {crossfades} crossfades{}",
        frames as f64 / secs.max(1e-9),
        if closed { "; stdout closed" } else { "" }
    );
    Ok(ExitCode::SUCCESS)
}
