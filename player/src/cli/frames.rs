//! Output frames on disk, shared by every subcommand that writes frames (`stream --out`,
//! `loop --out`): the trace (`--trace`) and one set of files per output frame in the `--format`
//! of [`OutFormat`]: npy and raw planes, or one OpenVDB / NanoVDB file per frame
//! (`frame_%06d.vdb` / `.nvdb`, written by `cloudloop-vdbout`).
//!
//! Extension point: a new format is one [`OutFormat`] variant, its names in [`frame_names`] and
//! one writer arm in [`FrameFiles::write`]. Every file goes through cloudloop-cli's atomic
//! writers, and every output is checked against the package and the other outputs before
//! anything is written ([`FrameSink::new`]).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use cloudloop_cli::npy::{write_npy, zyx};
use cloudloop_cli::paths::{check_outputs, is_numbered, prepare_frame_dir, reject_dash};
use cloudloop_cli::{write_file, OutputFile};
use cloudloop_format::Metadata;
use cloudloop_player::{FrameSpec, FrameView};
use cloudloop_vdbout::{Frame, VdbCodec, VdbOptions};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OutFormat {
    /// float32 .npy, dequantized, shape (nz, ny, nx): density_%06d.npy, attenuation_%06d.npy
    /// (and skylight_%06d.npy for packages with a skylight channel).
    Npy,
    /// The quantized bytes as stored (little-endian u16 for 16-bit channels).
    Raw,
    /// OpenVDB frame_%06d.vdb: float grids `density` and `sun_transmittance` (and
    /// `sky_visibility`), sparse, in the source's world transform (Blender, Houdini, Unreal).
    Vdb,
    /// NanoVDB 32.4 frame_%06d.nvdb with the same grids, uncompressed.
    Nvdb,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CodecArg {
    /// Raw leaf buffers.
    None,
    /// zlib (deflate) leaf buffers (OpenVDB's default).
    Zip,
}

/// The `--vdb-*` options shared by the subcommands that write frames.
#[derive(Debug, Clone, clap::Args)]
pub struct VdbArgs {
    /// --format vdb: store half floats (grid type suffix `_HalfFloat`).
    #[arg(long)]
    pub vdb_half: bool,
    /// --format vdb: leaf-buffer compression.
    #[arg(long, value_enum, default_value_t = CodecArg::Zip)]
    pub vdb_codec: CodecArg,
}

impl VdbArgs {
    pub fn options(&self) -> VdbOptions {
        VdbOptions {
            half: self.vdb_half,
            codec: match self.vdb_codec {
                CodecArg::None => VdbCodec::None,
                CodecArg::Zip => VdbCodec::Zip,
            },
        }
    }
}

/// The file names of output frame `l` in `format`: density, attenuation, skylight (vdb and
/// nvdb hold every grid in one file; the skylight file is only written for packages with the
/// channel).
fn frame_names(format: OutFormat, l: u64) -> [Option<String>; 3] {
    match format {
        OutFormat::Npy => [
            Some(format!("density_{l:06}.npy")),
            Some(format!("attenuation_{l:06}.npy")),
            Some(format!("skylight_{l:06}.npy")),
        ],
        OutFormat::Raw => [
            Some(format!("density_{l:06}.raw")),
            Some(format!("attenuation_{l:06}.raw")),
            Some(format!("skylight_{l:06}.raw")),
        ],
        OutFormat::Vdb => [Some(format!("frame_{l:06}.vdb")), None, None],
        OutFormat::Nvdb => [Some(format!("frame_{l:06}.nvdb")), None, None],
    }
}

/// Whether `name` is one of the frame files `--out` writes, in any format.
fn is_frame_file(name: &str) -> bool {
    let planes = ["npy", "raw"];
    is_numbered(name, "density_", &planes)
        || is_numbered(name, "attenuation_", &planes)
        || is_numbered(name, "skylight_", &planes)
        || is_numbered(name, "frame_", &["vdb", "nvdb"])
}

/// Writes each frame it is given into one folder in one format (every file atomically).
#[derive(Debug)]
pub struct FrameFiles {
    dir: PathBuf,
    format: OutFormat,
    vdb: VdbOptions,
    index_origin: [i32; 3],
    index_to_world: [[f64; 4]; 4],
    density: Vec<f32>,
    attenuation: Vec<f32>,
    skylight: Vec<f32>,
}

impl FrameFiles {
    /// Frames of the package described by `meta` into the folder `dir`, which must exist
    /// (prepared by [`FrameSink::new`]).
    fn new(dir: &Path, format: OutFormat, vdb: &VdbArgs, meta: &Metadata) -> FrameFiles {
        FrameFiles {
            dir: dir.to_path_buf(),
            format,
            vdb: vdb.options(),
            index_origin: meta.index_origin,
            index_to_world: meta.index_to_world,
            density: Vec::new(),
            attenuation: Vec::new(),
            skylight: Vec::new(),
        }
    }

    /// Writes output frame `f` (named by its output frame number).
    pub fn write(&mut self, f: &FrameView<'_>) -> Result<()> {
        let [first, second, third] = frame_names(self.format, f.spec.frame);
        let first = self
            .dir
            .join(first.expect("every format names its first file"));
        if self.format == OutFormat::Raw {
            write_file(&first, f.density)?;
            let second = second.expect("raw writes two planes");
            write_file(self.dir.join(second), f.attenuation)?;
            if let (Some(sky), Some(third)) = (f.skylight, third) {
                write_file(self.dir.join(third), sky)?;
            }
            return Ok(());
        }
        self.density.resize(f.voxels(), 0.0);
        self.attenuation.resize(f.voxels(), 0.0);
        f.density_f32(&mut self.density)?;
        f.attenuation_f32(&mut self.attenuation)?;
        let sky = if f.has_skylight() {
            self.skylight.resize(f.voxels(), 0.0);
            f.skylight_f32(&mut self.skylight)?;
            Some(&self.skylight[..])
        } else {
            None
        };
        let frame = Frame {
            dims: f.dims,
            index_origin: self.index_origin,
            index_to_world: self.index_to_world,
            density: &self.density,
            transmittance: &self.attenuation,
            sky_visibility: sky,
        };
        match self.format {
            OutFormat::Npy => {
                let shape = zyx(f.dims);
                write_npy(&first, &shape, &self.density)?;
                let second = second.expect("npy writes two planes");
                write_npy(self.dir.join(second), &shape, &self.attenuation)?;
                if let (Some(sky), Some(third)) = (sky, third) {
                    write_npy(self.dir.join(third), &shape, sky)?;
                }
            }
            OutFormat::Vdb => {
                cloudloop_vdbout::write_vdb(&first, &frame, self.vdb)?;
            }
            OutFormat::Nvdb => {
                cloudloop_vdbout::write_nvdb(&first, &frame)?;
            }
            OutFormat::Raw => unreachable!("written above"),
        }
        Ok(())
    }
}

/// Where output frames go: an optional trace (one JSON [`FrameSpec`] line per frame) and an
/// optional folder of frame files.
pub struct FrameSink {
    trace: Option<OutputFile>,
    files: Option<FrameFiles>,
}

impl FrameSink {
    /// Check the outputs against the package and each other, prepare the folder (created; one
    /// holding frame files of ours is refused unless `force`, which deletes only those), and
    /// open the trace file (atomic: in place on [`FrameSink::finish`]). Nothing is written
    /// before every check has passed.
    pub fn new(
        package: &Path,
        meta: &Metadata,
        trace: Option<&Path>,
        dir: Option<&Path>,
        (format, vdb): (OutFormat, &VdbArgs),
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
            files: dir.map(|d| FrameFiles::new(d, format, vdb, meta)),
        })
    }

    /// Whether frame files are written (else only the trace, which needs no frame data).
    pub fn wants_frames(&self) -> bool {
        self.files.is_some()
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
        if let Some(files) = &mut self.files {
            files.write(f)?;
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
