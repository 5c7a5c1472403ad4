//! Writes cloudloop frames as **OpenVDB** (`.vdb`) and **NanoVDB** (`.nvdb`) files, so a baked
//! cloud opens in Blender, Houdini, Unreal's Sparse Volume Textures or a NanoVDB GPU renderer.
//!
//! No maintained Rust crate writes either format (vdb-rs only reads OpenVDB), so both writers
//! are hand-written here from the file-format facts of the reference implementation, each fact
//! cited where it is used: [`openvdb`] (file version 224, what OpenVDB 10 writes) and [`nanovdb`]
//! (the 32.4 layout that Debian's `nanovdb_print`/`nanovdb_validate` 32.4.2 read; 32.6 changed
//! the file format, so the version is pinned).
//!
//! A frame holds two float grids, `density` and `sun_transmittance` (the blended attenuation
//! L), and a third, `sky_visibility` (the blended sky visibility S, issue 14), when the package
//! has a skylight channel, all with the density's active topology: a voxel is active where
//! density > 0; the density background is 0, the transmittance and sky visibility backgrounds
//! 1 (so a voxel outside the cloud reads as 1, unshadowed). Only the 8³ leaves that hold an active voxel are stored
//! (the standard 5-4-3 tree). The package voxel `p` is stored at index coordinate
//! `p + index_origin` and the grid transform is the package's `index_to_world` shifted by that
//! origin, so an exported frame overlays the source simulation exactly in world space (and
//! re-ingesting it gives the package's own index origin).
//!
//! Every file is written atomically (`cloudloop_format::atomic::AtomicFile`).
//! This crate does not depend on the bake or the player.

pub mod nanovdb;
pub mod openvdb;
mod sparse;

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use cloudloop_format::atomic::AtomicFile;

/// Name of the density grid in every file.
pub const DENSITY_GRID: &str = "density";
/// Name of the transmittance grid in every file.
pub const TRANSMITTANCE_GRID: &str = "sun_transmittance";

/// Name of the sky visibility grid (frames with a skylight channel).
pub const SKY_GRID: &str = "sky_visibility";

/// Why a frame could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The frame handed to the writer is inconsistent (sizes, non-finite values, transform).
    #[error("{}: cannot export the frame: {reason}", path.display())]
    Input { path: PathBuf, reason: String },
    /// Creating, writing or committing the output file failed.
    #[error("{}: {action}: {source}", path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// The atomic output file refused the target (folder, FIFO, missing folder, ...).
    #[error(transparent)]
    Target(#[from] cloudloop_format::Error),
}

impl Error {
    fn input(reason: impl Into<String>) -> Error {
        Error::Input {
            path: PathBuf::from("<memory>"),
            reason: reason.into(),
        }
    }

    fn at(self, path: &Path) -> Error {
        match self {
            Error::Input { reason, .. } => Error::Input {
                path: path.to_path_buf(),
                reason,
            },
            other => other,
        }
    }
}

/// One dense output frame, as the player produces it (x fastest: `idx = x + nx·(y + ny·z)`).
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// Voxel counts [x, y, z].
    pub dims: [usize; 3],
    /// Index coordinate of voxel [0, 0, 0] in the written grids (the package's `index_origin`).
    pub index_origin: [i32; 3],
    /// Row-major affine `world = M · (x, y, z, 1)` of the package voxel index (the package's
    /// `index_to_world`, FORMAT.md).
    pub index_to_world: [[f64; 4]; 4],
    /// Density per voxel (≥ 0; > 0 is active).
    pub density: &'a [f32],
    /// Sun transmittance L per voxel.
    pub transmittance: &'a [f32],
    /// Sky visibility S per voxel (the `sky_visibility` grid), when the package has one.
    pub sky_visibility: Option<&'a [f32]>,
}

impl Frame<'_> {
    /// Checks sizes, values and the transform; the error says what is wrong.
    fn check(&self) -> Result<(), Error> {
        let [nx, ny, nz] = self.dims;
        let n = nx
            .checked_mul(ny)
            .and_then(|v| v.checked_mul(nz))
            .filter(|&n| n > 0)
            .ok_or_else(|| Error::input(format!("invalid grid size {nx}x{ny}x{nz}")))?;
        if self.density.len() != n || self.transmittance.len() != n {
            return Err(Error::input(format!(
                "grid {nx}x{ny}x{nz} needs {n} voxels per grid, got {} density and {} \
                 transmittance values",
                self.density.len(),
                self.transmittance.len()
            )));
        }
        for a in 0..3 {
            let end = self.index_origin[a] as i64 + self.dims[a] as i64;
            if end > i32::MAX as i64 {
                return Err(Error::input(format!(
                    "index origin {:?} + size {:?} leaves the 32-bit index space",
                    self.index_origin, self.dims
                )));
            }
        }
        if let Some(i) = self.density.iter().position(|v| !v.is_finite()) {
            return Err(Error::input(format!(
                "density voxel {i} is {}",
                self.density[i]
            )));
        }
        if let Some(i) = self.transmittance.iter().position(|v| !v.is_finite()) {
            return Err(Error::input(format!(
                "transmittance voxel {i} is {}",
                self.transmittance[i]
            )));
        }
        if let Some(sky) = self.sky_visibility {
            if sky.len() != n {
                return Err(Error::input(format!(
                    "grid {nx}x{ny}x{nz} needs {n} sky visibility values, got {}",
                    sky.len()
                )));
            }
            if let Some(i) = sky.iter().position(|v| !v.is_finite()) {
                return Err(Error::input(format!(
                    "sky visibility voxel {i} is {}",
                    sky[i]
                )));
            }
        }
        GridTransform::of(self).map(|_| ())
    }
}

/// The grid's index-to-world map, in the index space of the written grids (`q = p + origin`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum GridTransform {
    /// `world = scale ⊙ q + translation` (a diagonal `index_to_world`).
    ScaleTranslate {
        scale: [f64; 3],
        translation: [f64; 3],
    },
    /// Any other invertible affine map, row-major column-vector form `world = A · (q, 1)`.
    Affine([[f64; 4]; 4]),
}

impl GridTransform {
    fn of(frame: &Frame<'_>) -> Result<GridTransform, Error> {
        let m = &frame.index_to_world;
        if m.iter().flatten().any(|v| !v.is_finite()) || m[3] != [0.0, 0.0, 0.0, 1.0] {
            return Err(Error::input(format!(
                "index_to_world {m:?} is not a finite affine map"
            )));
        }
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        if det.abs() < 1e-300 {
            return Err(Error::input(format!(
                "index_to_world {m:?} is not invertible"
            )));
        }
        let o = frame.index_origin.map(f64::from);
        // world = L·p + c with p = q − o  ⇒  world = L·q + (c − L·o).
        let mut a = *m;
        for (r, row) in a.iter_mut().enumerate().take(3) {
            row[3] = m[r][3] - (0..3).map(|c| m[r][c] * o[c]).sum::<f64>();
        }
        let diagonal = (0..3).all(|r| (0..3).all(|c| r == c || m[r][c] == 0.0));
        Ok(if diagonal && (0..3).all(|i| m[i][i] > 0.0) {
            GridTransform::ScaleTranslate {
                scale: [m[0][0], m[1][1], m[2][2]],
                translation: [a[0][3], a[1][3], a[2][3]],
            }
        } else {
            GridTransform::Affine(a)
        })
    }

    /// The row-major column-vector matrix of the map.
    pub(crate) fn matrix(&self) -> [[f64; 4]; 4] {
        match *self {
            GridTransform::Affine(a) => a,
            GridTransform::ScaleTranslate { scale, translation } => {
                let mut a = [[0.0; 4]; 4];
                for i in 0..3 {
                    a[i][i] = scale[i];
                    a[i][3] = translation[i];
                }
                a[3][3] = 1.0;
                a
            }
        }
    }
}

/// Leaf-buffer compression of a `.vdb` file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VdbCodec {
    /// Raw values.
    None,
    /// zlib (deflate) per buffer, OpenVDB's `COMPRESS_ZIP` (the default).
    #[default]
    Zip,
}

/// Options of the OpenVDB writer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct VdbOptions {
    /// Store values as half floats (`_HalfFloat` grid type, `is_saved_as_half_float`).
    pub half: bool,
    pub codec: VdbCodec,
}

/// What a written file holds, for messages and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Written {
    /// Stored 8³ leaves per grid.
    pub leaves: usize,
    /// Active voxels per grid.
    pub active_voxels: u64,
    /// File size in bytes.
    pub bytes: u64,
}

/// Writes `frame` to `path` as an OpenVDB file ([`openvdb`]), atomically.
pub fn write_vdb(
    path: impl AsRef<Path>,
    frame: &Frame<'_>,
    opts: VdbOptions,
) -> Result<Written, Error> {
    let path = path.as_ref();
    let mut bytes = Vec::new();
    let (leaves, active_voxels) =
        openvdb::encode(frame, opts, &mut bytes).map_err(|e| e.at(path))?;
    write_atomic(path, &bytes)?;
    Ok(Written {
        leaves,
        active_voxels,
        bytes: bytes.len() as u64,
    })
}

/// Writes `frame` to `path` as a NanoVDB file ([`nanovdb`]), atomically.
pub fn write_nvdb(path: impl AsRef<Path>, frame: &Frame<'_>) -> Result<Written, Error> {
    let path = path.as_ref();
    let mut bytes = Vec::new();
    let (leaves, active_voxels) = nanovdb::encode(frame, &mut bytes).map_err(|e| e.at(path))?;
    write_atomic(path, &bytes)?;
    Ok(Written {
        leaves,
        active_voxels,
        bytes: bytes.len() as u64,
    })
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    let file = AtomicFile::create(path)?;
    let mut w = BufWriter::with_capacity(1 << 20, file);
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        action: "cannot write the output file",
        source,
    };
    w.write_all(bytes).map_err(io)?;
    let file = w.into_inner().map_err(|e| io(e.into_error()))?;
    file.commit()?;
    Ok(())
}

#[cfg(test)]
pub(crate) fn identity() -> [[f64; 4]; 4] {
    let mut m = [[0.0; 4]; 4];
    for (i, row) in m.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    m
}
