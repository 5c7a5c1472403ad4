//! Ingest: simulated density frames on disk → a sequence of dense f32 volumes.
//!
//! Three input kinds, one kind per sequence:
//!
//! * **OpenVDB** (`.vdb`, one file per frame, e.g. Mantaflow's `fluid_data_0016.vdb`), read with
//!   `vdb-rs` 0.6 behind a defensive header parser and a panic guard (what vdb-rs does and does
//!   not check is documented at the top of `ingest/vdb/mod.rs`). The named scalar grid (default
//!   `density`; `float`, half-float or `double`, the latter converted to f32) is read; its
//!   active voxels and active tiles are the data, inactive voxels are 0, and a grid whose
//!   background is not 0 is refused. Frames are baked over the **union** of the active bounding
//!   boxes of all frames ([`Sequence::union_box`], [`Sequence::index_origin`]); before the
//!   dense frames are allocated, frames × union voxels × 4 bytes plus the bake's working set is
//!   checked against the memory limit ([`IngestOptions::memory_limit`]), naming the union box
//!   and the frame that stretches it.
//! * **NumPy** (`.npy`), 3-D arrays of `f4`, `f8`, `f2` or `u1` (u8 is mapped to `v / 255`).
//!   Axis convention: the array as `np.load` returns it is indexed `arr[z][y][x]` (shape
//!   `(nz, ny, nx)`, the contract's "zyx"), whatever its memory order: a C-ordered array's
//!   elements are already in our x-fastest layout; a Fortran-ordered one (first axis fastest)
//!   is transposed on reading, so `np.save(vol)` and `np.save(np.asfortranarray(vol))` give
//!   the same volume.
//! * **raw** (`.raw`): headerless little-endian voxels, x fastest, dims and type given by
//!   [`RawSpec`] (`f32`, `f16` or `u8`, the latter mapped to `v / 255`).
//!
//! Dense layout everywhere: `idx = x + nx * (y + ny * z)`, `dims = [nx, ny, nz]`.
//!
//! Every frame is validated: non-finite values and negative densities are errors naming the file
//! and the voxel (negatives are clamped to 0 with one warning per file when
//! [`IngestOptions::clamp`] is set); all-zero frames give a warning. Files are read in parallel;
//! the first error in frame order is reported. [`SourceInfo::hash`] is the XXH3-64 digest of the
//! file bytes ([`source_hash`], named by [`SOURCE_HASH`]).
//!
//! Memory: NumPy/raw frames are decoded straight into their final dense arrays. A VDB frame is
//! first densified over its *own* active bounding box, then copied into the union box and the
//! own-box copy dropped, so the peak stays below about twice the dense f32 sequence.
//!
//! Code map: `hash` (the source content hash), `inputs` (paths, folders, globs → ordered frame
//! files), `npy`, `raw` and `vdb` (one decoder per kind; `vdb` is the only caller of vdb-rs),
//! `guard` (the panic boundary around vdb-rs and npyz), `values` (per-frame validation and
//! clamping), `union` (VDB frames aligned on the union of their active boxes), `memory` (the
//! union box's memory estimate and limit), `error` ([`IngestError`]), and here the options, the
//! [`Sequence`] and [`load_sequence`], which runs them.

mod error;
mod guard;
mod hash;
mod inputs;
mod memory;
mod npy;
mod raw;
mod stream;
mod union;
mod values;
mod vdb;

use std::fmt;
use std::path::{Path, PathBuf};

use cloudloop_format::SourceInfo;
use rayon::prelude::*;

pub use error::{IngestError, UnionTooLarge};
pub use hash::{source_hash, source_hash_file, SOURCE_HASH};
pub use inputs::{expand_inputs, expanded_folders, sort_natural, InputKind, FRAME_EXTENSIONS};
pub use memory::{machine_memory, parse_bytes, BAKE_WORKING_BYTES_PER_VOXEL, MEMORY_LIMIT_ENV};
pub use stream::{offset_in_union, scan_sequence, OwnFrame};
use values::validate_values;

/// Largest dense frame (voxels) ingest will allocate: 2^30 voxels = 4 GiB of f32 per frame.
pub const MAX_FRAME_VOXELS: u64 = 1 << 30;

/// Element type of a `.raw` file (little endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RawType {
    /// IEEE 754 binary32.
    F32,
    /// IEEE 754 binary16.
    F16,
    /// Unsigned byte, mapped to `v / 255`.
    U8,
}

impl RawType {
    /// Bytes per voxel.
    pub fn size(self) -> usize {
        match self {
            RawType::F32 => 4,
            RawType::F16 => 2,
            RawType::U8 => 1,
        }
    }
}

impl fmt::Display for RawType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            RawType::F32 => "f32",
            RawType::F16 => "f16",
            RawType::U8 => "u8",
        })
    }
}

/// Layout of headerless `.raw` frames: `dims = [nx, ny, nz]`, x fastest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RawSpec {
    pub dims: [usize; 3],
    pub ty: RawType,
}

/// How to read a sequence.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IngestOptions {
    /// Name of the float grid read from VDB files (default `"density"`).
    pub grid: String,
    /// Layout of `.raw` files; required when the inputs are `.raw`.
    pub raw: Option<RawSpec>,
    /// Clamp negative densities to 0 (one warning per file) instead of refusing them.
    pub clamp: bool,
    /// Refuse sequences with fewer frames (the bake sets 2m + 2 for crossfade length m).
    /// Default 1; an empty sequence is always refused.
    pub min_frames: usize,
    /// VDB only: bytes the dense sequence over the union box (plus the bake's working set,
    /// [`BAKE_WORKING_BYTES_PER_VOXEL`]) may take. `None`: [`MEMORY_LIMIT_ENV`] if set, else
    /// the machine's available memory (/proc/meminfo).
    pub memory_limit: Option<u64>,
}

impl Default for IngestOptions {
    fn default() -> Self {
        IngestOptions {
            grid: "density".to_owned(),
            raw: None,
            clamp: false,
            min_frames: 1,
            memory_limit: None,
        }
    }
}

/// A loaded sequence of dense frames, all with the same dims.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    /// `[nx, ny, nz]` of every frame.
    pub dims: [usize; 3],
    /// Grid index of voxel (0, 0, 0): the union box minimum for VDB, `[0, 0, 0]` for npy/raw.
    pub index_origin: [i32; 3],
    /// World size of a voxel: the VDB transform's voxel size, `[1, 1, 1]` for npy/raw.
    pub voxel_size: [f64; 3],
    /// World position of grid index (0, 0, 0): the VDB transform's translation (0 for a
    /// `UniformScaleMap`), `[0, 0, 0]` for npy/raw. The world position of dense voxel
    /// (x, y, z) is `translation + voxel_size * (index_origin + (x, y, z))`, per axis.
    pub translation: [f64; 3],
    /// Value of the source grid's inactive voxels: always 0 (a VDB grid with another background
    /// is refused, see the module docs), recorded in the package.
    pub background: f32,
    /// Dense f32 frames in input order, `idx = x + nx * (y + ny * z)`.
    pub frames: Vec<Vec<f32>>,
    /// One entry per frame: file name and [`source_hash`] of the file bytes.
    pub sources: Vec<SourceInfo>,
    /// Non-fatal findings, in frame order, each naming its file.
    pub warnings: Vec<String>,
    /// VDB only: inclusive index bounding box `(min, max)` of the union of all frames' active
    /// voxels and tiles; `dims = max - min + 1`, `index_origin = min`.
    pub union_box: Option<([i32; 3], [i32; 3])>,
}

/// One file after reading and validation, before cross-frame checks.
struct Loaded<B> {
    source: SourceInfo,
    warnings: Vec<String>,
    body: B,
}

/// Loads, validates and aligns a sequence of frame files (see the module docs). The paths are
/// used in the given order (use [`expand_inputs`] for natural order).
pub fn load_sequence(paths: &[PathBuf], opts: &IngestOptions) -> Result<Sequence, IngestError> {
    let kind = check_kinds(paths, opts)?;
    let first = &paths[0];
    match kind {
        InputKind::Vdb => {
            let (sources, warnings, bodies) = load_all(paths, |p| union::load_vdb_frame(p, opts))?;
            union::assemble_vdb(paths, opts, bodies, sources, warnings)
        }
        InputKind::Npy | InputKind::Raw => {
            let raw = raw_spec(kind, paths, opts)?;
            let (sources, warnings, bodies) =
                load_all(paths, |p| load_dense_frame(p, raw, opts.clamp))?;
            let dims0 = bodies[0].0;
            let mut frames = Vec::with_capacity(bodies.len());
            for ((dims, data), path) in bodies.into_iter().zip(paths) {
                if dims != dims0 {
                    return Err(IngestError::DimsMismatch {
                        first: first.clone(),
                        first_dims: dims0,
                        path: path.clone(),
                        dims,
                    });
                }
                frames.push(data);
            }
            Ok(Sequence {
                dims: dims0,
                index_origin: [0; 3],
                voxel_size: [1.0; 3],
                translation: [0.0; 3],
                background: 0.0,
                frames,
                sources,
                warnings,
                union_box: None,
            })
        }
    }
}

/// The checks made before any file is read: inputs given, of known kinds, one kind, at least
/// `opts.min_frames` of them. Returns the kind.
fn check_kinds(paths: &[PathBuf], opts: &IngestOptions) -> Result<InputKind, IngestError> {
    let Some(first) = paths.first() else {
        return Err(IngestError::Empty);
    };
    let mut kind = None;
    for p in paths {
        let k =
            InputKind::from_path(p).ok_or_else(|| IngestError::UnknownKind { path: p.clone() })?;
        match kind {
            None => kind = Some(k),
            Some(first_kind) if first_kind != k => {
                return Err(IngestError::MixedKinds {
                    first: first.clone(),
                    first_kind,
                    path: p.clone(),
                    kind: k,
                })
            }
            Some(_) => {}
        }
    }
    let kind = kind.unwrap_or(InputKind::Vdb);
    if paths.len() < opts.min_frames {
        return Err(IngestError::TooFewFrames {
            first: first.clone(),
            frames: paths.len(),
            min: opts.min_frames,
        });
    }
    Ok(kind)
}

/// The raw layout for `.raw` inputs (required), `None` for npy.
fn raw_spec(
    kind: InputKind,
    paths: &[PathBuf],
    opts: &IngestOptions,
) -> Result<Option<RawSpec>, IngestError> {
    match kind {
        InputKind::Raw => Ok(Some(opts.raw.ok_or_else(|| {
            IngestError::RawSpecMissing {
                path: paths[0].clone(),
            }
        })?)),
        _ => Ok(None),
    }
}

/// Loads every file in parallel; returns the first error in frame order, else the sources,
/// the warnings (in frame order) and the bodies.
type LoadedAll<B> = (Vec<SourceInfo>, Vec<String>, Vec<B>);
fn load_all<B: Send>(
    paths: &[PathBuf],
    load: impl Fn(&Path) -> Result<Loaded<B>, IngestError> + Sync,
) -> Result<LoadedAll<B>, IngestError> {
    let results: Vec<Result<Loaded<B>, IngestError>> = paths.par_iter().map(|p| load(p)).collect();
    let mut sources = Vec::with_capacity(results.len());
    let mut warnings = Vec::new();
    let mut bodies = Vec::with_capacity(results.len());
    for r in results {
        let f = r?;
        sources.push(f.source);
        warnings.extend(f.warnings);
        bodies.push(f.body);
    }
    Ok((sources, warnings, bodies))
}

/// Reads a file and its [`SourceInfo`] (name and [`source_hash`]). Anything but a regular file
/// (a FIFO would block, a device never end) is refused before it is opened, saying what it is.
fn read_file(path: &Path) -> Result<(Vec<u8>, SourceInfo), IngestError> {
    if let Some(what) = inputs::not_a_file(path) {
        return Err(IngestError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, what),
        });
    }
    let bytes = std::fs::read(path).map_err(|source| IngestError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let source = SourceInfo {
        name: path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| path.display().to_string()),
        hash: source_hash(&bytes),
    };
    Ok((bytes, source))
}

/// A decoded npy/raw frame: dims and dense data.
type DenseBody = ([usize; 3], Vec<f32>);

/// Reads, decodes and validates one npy (`raw == None`) or raw frame.
fn load_dense_frame(
    path: &Path,
    raw: Option<RawSpec>,
    clamp: bool,
) -> Result<Loaded<DenseBody>, IngestError> {
    let (bytes, source) = read_file(path)?;
    let (dims, mut data) = match raw {
        None => npy::decode(path, &bytes)?,
        Some(spec) => (spec.dims, raw::decode(path, &bytes, spec)?),
    };
    drop(bytes);
    if dims.contains(&0) {
        return Err(IngestError::EmptyVolume {
            path: path.to_path_buf(),
            dims,
        });
    }
    let mut warnings = Vec::new();
    validate_values(path, &mut data, dims, [0; 3], clamp, &mut warnings)?;
    Ok(Loaded {
        source,
        warnings,
        body: (dims, data),
    })
}

#[cfg(test)]
mod tests;
