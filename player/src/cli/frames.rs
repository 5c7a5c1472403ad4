//! Per-frame output files of `--out DIR --format ...`, one writer for every subcommand that
//! writes frames (`stream`, and `loop`): npy and raw planes, or one OpenVDB / NanoVDB file per
//! frame (`frame_%06d.vdb` / `.nvdb`, written by `cloudloop-vdbout`).

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use cloudloop_cli::npy::{write_npy, zyx};
use cloudloop_cli::write_file;
use cloudloop_format::atomic::same_file;
use cloudloop_format::Metadata;
use cloudloop_player::FrameView;
use cloudloop_vdbout::{Frame, VdbCodec, VdbOptions};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OutFormat {
    /// float32 .npy, dequantized, shape (nz, ny, nx): density_%06d.npy, attenuation_%06d.npy.
    Npy,
    /// The quantized bytes as stored (little-endian u16 for 16-bit channels).
    Raw,
    /// OpenVDB frame_%06d.vdb: float grids `density` and `sun_transmittance`, sparse, in the
    /// source's world transform (Blender, Houdini, Unreal).
    Vdb,
    /// NanoVDB 32.4 frame_%06d.nvdb with the same two grids, uncompressed.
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

/// Writes each frame it is given into one folder in one format (every file atomically).
#[derive(Debug)]
pub struct FrameFiles {
    dir: PathBuf,
    input: PathBuf,
    format: OutFormat,
    vdb: VdbOptions,
    index_origin: [i32; 3],
    index_to_world: [[f64; 4]; 4],
    density: Vec<f32>,
    attenuation: Vec<f32>,
}

impl FrameFiles {
    /// Creates `dir` (and parents) for frames of the package `input` described by `meta`.
    pub fn create(
        dir: &Path,
        format: OutFormat,
        vdb: &VdbArgs,
        input: &Path,
        meta: &Metadata,
    ) -> Result<Self> {
        cloudloop_cli::create_dir_all(dir)?;
        Ok(FrameFiles {
            dir: dir.to_path_buf(),
            input: input.to_path_buf(),
            format,
            vdb: vdb.options(),
            index_origin: meta.index_origin,
            index_to_world: meta.index_to_world,
            density: Vec::new(),
            attenuation: Vec::new(),
        })
    }

    /// Writes output frame `f` (named by its output frame number).
    pub fn write(&mut self, f: &FrameView<'_>) -> Result<()> {
        let l = f.spec.frame;
        let dir = &self.dir;
        let names: [String; 2] = match self.format {
            OutFormat::Npy => [
                format!("density_{l:06}.npy"),
                format!("attenuation_{l:06}.npy"),
            ],
            OutFormat::Raw => [
                format!("density_{l:06}.raw"),
                format!("attenuation_{l:06}.raw"),
            ],
            OutFormat::Vdb => [format!("frame_{l:06}.vdb"), String::new()],
            OutFormat::Nvdb => [format!("frame_{l:06}.nvdb"), String::new()],
        };
        for n in names.iter().filter(|n| !n.is_empty()) {
            let p = dir.join(n);
            if same_file(&p, &self.input) {
                bail!("{}: refusing to overwrite the input package", p.display());
            }
        }
        match self.format {
            OutFormat::Raw => {
                write_file(dir.join(format!("density_{l:06}.raw")), f.density)?;
                write_file(dir.join(format!("attenuation_{l:06}.raw")), f.attenuation)?;
                return Ok(());
            }
            OutFormat::Npy | OutFormat::Vdb | OutFormat::Nvdb => {}
        }
        self.density.resize(f.voxels(), 0.0);
        self.attenuation.resize(f.voxels(), 0.0);
        f.density_f32(&mut self.density)?;
        f.attenuation_f32(&mut self.attenuation)?;
        let frame = Frame {
            dims: f.dims,
            index_origin: self.index_origin,
            index_to_world: self.index_to_world,
            density: &self.density,
            transmittance: &self.attenuation,
        };
        match self.format {
            OutFormat::Npy => {
                let shape = zyx(f.dims);
                write_npy(
                    dir.join(format!("density_{l:06}.npy")),
                    &shape,
                    &self.density,
                )?;
                write_npy(
                    dir.join(format!("attenuation_{l:06}.npy")),
                    &shape,
                    &self.attenuation,
                )?;
            }
            OutFormat::Vdb => {
                cloudloop_vdbout::write_vdb(
                    dir.join(format!("frame_{l:06}.vdb")),
                    &frame,
                    self.vdb,
                )?;
            }
            OutFormat::Nvdb => {
                cloudloop_vdbout::write_nvdb(dir.join(format!("frame_{l:06}.nvdb")), &frame)?;
            }
            OutFormat::Raw => {}
        }
        Ok(())
    }
}
