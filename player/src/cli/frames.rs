//! Output frames on disk, shared by `stream --out` and `loop --out`: the trace (`--trace`) and
//! one set of files per output frame in the `--format` of [`OutFormat`].
//!
//! Extension point: a new format is one [`OutFormat`] variant plus one writer function called
//! from [`FrameSink::write`] (the frame's planes come as a [`FrameView`]; dequantize with
//! [`FrameView::density_f32`] / [`FrameView::attenuation_f32`] into the sink's reused buffer).
//! Every file goes through cloudloop-cli's atomic writers.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use cloudloop_cli::npy::{write_npy, zyx};
use cloudloop_cli::paths::{check_outputs, is_numbered, prepare_frame_dir, reject_dash};
use cloudloop_cli::{write_file, OutputFile};
use cloudloop_player::{FrameSpec, FrameView};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OutFormat {
    /// float32 .npy, dequantized, shape (nz, ny, nx).
    Npy,
    /// The quantized bytes as stored (little-endian u16 for 16-bit channels).
    Raw,
}

/// Where output frames go: an optional trace (one JSON [`FrameSpec`] line per frame) and an
/// optional folder of frame files.
///
/// [`FrameSpec`]: cloudloop_player::FrameSpec
pub struct FrameSink {
    trace: Option<OutputFile>,
    dir: Option<(PathBuf, OutFormat)>,
    f32buf: Vec<f32>,
}

impl FrameSink {
    /// Check the outputs against the package and each other, prepare the folder (created; one
    /// holding frame files of ours is refused unless `force`, which deletes only those), and
    /// open the trace file (atomic: in place on [`FrameSink::finish`]). Nothing is written
    /// before every check has passed.
    pub fn new(
        package: &Path,
        trace: Option<&Path>,
        dir: Option<&Path>,
        format: OutFormat,
        force: bool,
    ) -> Result<FrameSink> {
        if let Some(t) = trace {
            reject_dash("--trace", t)?;
            check_outputs(&[("the package", package)], &[("--trace", t)])?;
        }
        if let Some(dir) = dir {
            let mut others: Vec<&Path> = vec![package];
            others.extend(trace);
            prepare_frame_dir("--out", dir, is_frame_file, force, &others)?;
        }
        let trace = trace.map(OutputFile::create).transpose()?;
        Ok(FrameSink {
            trace,
            dir: dir.map(|d| (d.to_path_buf(), format)),
            f32buf: Vec::new(),
        })
    }

    /// Whether frame files are written (else only the trace, which needs no frame data).
    pub fn wants_frames(&self) -> bool {
        self.dir.is_some()
    }

    /// Write the trace line of `spec` (nothing without a trace).
    pub fn trace(&mut self, spec: &FrameSpec) -> Result<()> {
        if let Some(w) = &mut self.trace {
            let written = serde_json::to_writer(&mut *w, spec)
                .map_err(std::io::Error::from)
                .and_then(|()| w.write_all(b"\n"));
            written.with_context(|| format!("cannot write {}", w.path().display()))?;
        }
        Ok(())
    }

    /// Write output frame `f.spec.frame`: its trace line and its files.
    pub fn write(&mut self, f: &FrameView<'_>) -> Result<()> {
        self.trace(&f.spec)?;
        if let Some((dir, format)) = &self.dir {
            match format {
                OutFormat::Npy => write_npy_frame(dir, f, &mut self.f32buf)?,
                OutFormat::Raw => write_raw_frame(dir, f)?,
            }
        }
        Ok(())
    }

    /// Put the trace in place.
    pub fn finish(mut self) -> Result<()> {
        if let Some(w) = self.trace.take() {
            w.commit()?;
        }
        Ok(())
    }
}

/// Whether `name` is one of the frame files `--out` writes.
fn is_frame_file(name: &str) -> bool {
    let ext = ["npy", "raw"];
    is_numbered(name, "density_", &ext) || is_numbered(name, "attenuation_", &ext)
}

/// `DIR/density_%06d.npy` and `DIR/attenuation_%06d.npy`: float32, dequantized, (nz, ny, nx).
fn write_npy_frame(dir: &Path, f: &FrameView<'_>, buf: &mut Vec<f32>) -> Result<()> {
    let l = f.spec.frame;
    let shape = zyx(f.dims);
    buf.resize(f.voxels(), 0.0);
    f.density_f32(buf)?;
    write_npy(dir.join(format!("density_{l:06}.npy")), &shape, buf)?;
    f.attenuation_f32(buf)?;
    write_npy(dir.join(format!("attenuation_{l:06}.npy")), &shape, buf)
}

/// `DIR/density_%06d.raw` and `DIR/attenuation_%06d.raw`: the quantized bytes as stored.
fn write_raw_frame(dir: &Path, f: &FrameView<'_>) -> Result<()> {
    let l = f.spec.frame;
    write_file(dir.join(format!("density_{l:06}.raw")), f.density)?;
    write_file(dir.join(format!("attenuation_{l:06}.raw")), f.attenuation)
}
