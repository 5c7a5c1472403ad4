//! Ingest: simulated density frames on disk → a sequence of dense f32 volumes.
//!
//! Three input kinds, one kind per sequence:
//!
//! * **OpenVDB** (`.vdb`, one file per frame, e.g. Mantaflow's `fluid_data_0016.vdb`), read with
//!   `vdb-rs` 0.6 behind a defensive header parser and a panic guard (what vdb-rs does and does
//!   not check is documented at the top of `ingest/vdb.rs`). The named float grid (default `density`) is read; its active voxels and
//!   active tiles are the data, inactive voxels are 0. Frames are baked over the **union** of the
//!   active bounding boxes of all frames ([`Sequence::union_box`], [`Sequence::index_origin`]).
//! * **NumPy** (`.npy`), 3-D arrays of `f4`, `f8`, `f2` or `u1` (u8 is mapped to `v / 255`).
//!   Axis convention: a C-ordered array is indexed `arr[z][y][x]` (shape `(nz, ny, nx)`, the
//!   contract's "zyx"); a Fortran-ordered array with shape `(a, b, c)` stores its *first* axis
//!   fastest and is read as `(x, y, z)`, i.e. `nx = a, ny = b, nz = c`. In both cases the
//!   element order in the file is exactly our x-fastest layout, so `np.save(vol_zyx)` and
//!   `np.save(np.asfortranarray(vol_zyx.T))` give the same volume.
//! * **raw** (`.raw`): headerless little-endian voxels, x fastest, dims and type given by
//!   [`RawSpec`] (`f32`, `f16` or `u8`, the latter mapped to `v / 255`).
//!
//! Dense layout everywhere: `idx = x + nx * (y + ny * z)`, `dims = [nx, ny, nz]`.
//!
//! Every frame is validated: non-finite values and negative densities are errors naming the file
//! and the voxel (negatives are clamped to 0 with one warning per file when
//! [`IngestOptions::clamp`] is set); all-zero frames give a warning. Files are read in parallel;
//! the first error in frame order is reported. [`SourceInfo::hash`] is the 64-bit FNV-1a of the
//! file bytes ([`fnv1a64`]).
//!
//! Memory: NumPy/raw frames are decoded straight into their final dense arrays. A VDB frame is
//! first densified over its *own* active bounding box, then copied into the union box and the
//! own-box copy dropped, so the peak stays below about twice the dense f32 sequence.

mod npy;
mod raw;
mod vdb;

use std::collections::HashSet;
use std::fmt;
use std::path::{Path, PathBuf};

use cloudloop_format::SourceInfo;
use rayon::prelude::*;

/// Extensions (lower case, compared case-insensitively) of files taken from folders and globs.
pub const FRAME_EXTENSIONS: [&str; 3] = ["vdb", "npy", "raw"];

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
}

impl Default for IngestOptions {
    fn default() -> Self {
        IngestOptions {
            grid: "density".to_owned(),
            raw: None,
            clamp: false,
            min_frames: 1,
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
    /// The VDB grid transform's translation (world = voxel_size * index + translation); 0 for
    /// npy/raw.
    pub translation: [f64; 3],
    /// The VDB grid's background value (of the first frame); 0 for npy/raw.
    pub background: f32,
    /// Dense f32 frames in input order, `idx = x + nx * (y + ny * z)`.
    pub frames: Vec<Vec<f32>>,
    /// One entry per frame: file name and FNV-1a 64 hash of the file bytes.
    pub sources: Vec<SourceInfo>,
    /// Non-fatal findings, in frame order, each naming its file.
    pub warnings: Vec<String>,
    /// VDB only: inclusive index bounding box `(min, max)` of the union of all frames' active
    /// voxels and tiles; `dims = max - min + 1`, `index_origin = min`.
    pub union_box: Option<([i32; 3], [i32; 3])>,
}

/// The kind of a frame file, from its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum InputKind {
    Vdb,
    Npy,
    Raw,
}

impl InputKind {
    /// Kind by (case-insensitive) extension, `None` for anything else.
    pub fn from_path(path: &Path) -> Option<InputKind> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "vdb" => Some(InputKind::Vdb),
            "npy" => Some(InputKind::Npy),
            "raw" => Some(InputKind::Raw),
            _ => None,
        }
    }
}

impl fmt::Display for InputKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            InputKind::Vdb => "OpenVDB (.vdb)",
            InputKind::Npy => "NumPy (.npy)",
            InputKind::Raw => "raw (.raw)",
        })
    }
}

/// Why a sequence could not be ingested. Every message names the file (or input) at fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IngestError {
    /// An input names nothing usable: missing path, folder without frame files, glob without
    /// matches or a malformed glob.
    #[error("input '{input}': {reason}")]
    NoInputs { input: String, reason: String },
    /// No inputs / no frames at all.
    #[error("no input frames given")]
    Empty,
    /// Reading the file failed.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Extension is not .vdb, .npy or .raw.
    #[error("{}: unknown frame file type (expected .vdb, .npy or .raw)", path.display())]
    UnknownKind { path: PathBuf },
    /// One sequence mixes input kinds.
    #[error(
        "mixed input kinds in one sequence: {} is {first_kind} but {} is {kind}",
        first.display(),
        path.display()
    )]
    MixedKinds {
        first: PathBuf,
        first_kind: InputKind,
        path: PathBuf,
        kind: InputKind,
    },
    /// The OpenVDB file is malformed, truncated, unsupported, or vdb-rs failed/panicked on it.
    #[error("{}: OpenVDB: {message}", path.display())]
    Vdb { path: PathBuf, message: String },
    /// The requested grid is not in the VDB file.
    #[error(
        "{}: no grid named '{grid}'; grids in the file: {}",
        path.display(),
        if available.is_empty() { "(none)".to_owned() } else { available.join(", ") }
    )]
    MissingGrid {
        path: PathBuf,
        grid: String,
        available: Vec<String>,
    },
    /// The requested grid does not hold scalar floats (e.g. `Tree_vec3s_5_4_3` velocity).
    #[error(
        "{}: grid '{grid}' has type '{type_name}', but a scalar float grid (Tree_float_5_4_3) is needed",
        path.display()
    )]
    NotFloatGrid {
        path: PathBuf,
        grid: String,
        type_name: String,
    },
    /// The .npy file is malformed or has an unsupported shape/dtype.
    #[error("{}: NumPy: {message}", path.display())]
    Npy { path: PathBuf, message: String },
    /// The .raw file size does not match its RawSpec.
    #[error(
        "{}: raw file has {actual} bytes, but {}x{}x{} voxels of {ty} need {expected}",
        path.display(), dims[0], dims[1], dims[2]
    )]
    RawSize {
        path: PathBuf,
        dims: [usize; 3],
        ty: RawType,
        expected: u64,
        actual: u64,
    },
    /// `.raw` inputs were given without a RawSpec.
    #[error("{}: .raw input needs its dims and element type (raw spec)", path.display())]
    RawSpecMissing { path: PathBuf },
    /// NaN or infinity. `voxel` is (x, y, z): the grid index coordinate for VDB, the array
    /// position for npy/raw.
    #[error("{}: non-finite value {value} at voxel (x, y, z) = {voxel:?}", path.display())]
    NonFinite {
        path: PathBuf,
        voxel: [i64; 3],
        value: f32,
    },
    /// A negative density (not clamped). `voxel` as for `NonFinite`.
    #[error(
        "{}: negative density {value} at voxel (x, y, z) = {voxel:?} (enable clamping to set negative values to 0)",
        path.display()
    )]
    Negative {
        path: PathBuf,
        voxel: [i64; 3],
        value: f32,
    },
    /// npy/raw frames of one sequence must share dims.
    #[error(
        "{}: dims {dims:?} differ from {first_dims:?} of the first frame {}",
        path.display(),
        first.display()
    )]
    DimsMismatch {
        first: PathBuf,
        first_dims: [usize; 3],
        path: PathBuf,
        dims: [usize; 3],
    },
    /// VDB frames of one sequence must share their index-to-world transform.
    #[error(
        "{}: transform {other} differs from {first_transform} of the first frame {}",
        path.display(),
        first.display()
    )]
    TransformMismatch {
        first: PathBuf,
        first_transform: String,
        path: PathBuf,
        other: String,
    },
    /// Fewer frames than `IngestOptions::min_frames`.
    #[error(
        "only {frames} frame(s) given (first: {}), but at least {min} are needed \
         (the bake needs 2m + 2 frames for crossfade length m: m before and after a leap)",
        first.display()
    )]
    TooFewFrames {
        first: PathBuf,
        frames: usize,
        min: usize,
    },
    /// Every VDB frame's grid is empty: there is no volume to bake.
    #[error(
        "grid '{grid}' is empty in every frame ({} ... {}): nothing to bake",
        first.display(),
        last.display()
    )]
    AllEmpty {
        first: PathBuf,
        last: PathBuf,
        grid: String,
    },
    /// A dense frame would exceed [`MAX_FRAME_VOXELS`].
    #[error(
        "{}: {what} spans {}x{}x{} voxels, more than the limit of {} per frame",
        path.display(), dims[0], dims[1], dims[2], MAX_FRAME_VOXELS
    )]
    TooLarge {
        path: PathBuf,
        what: &'static str,
        dims: [u64; 3],
    },
    /// An npy array or raw spec with a zero-length axis.
    #[error("{}: volume {dims:?} has a zero-length axis", path.display())]
    EmptyVolume { path: PathBuf, dims: [usize; 3] },
    /// Allocating a dense frame failed.
    #[error("{}: cannot allocate {bytes} bytes for a dense frame", path.display())]
    OutOfMemory { path: PathBuf, bytes: u64 },
}

/// 64-bit FNV-1a hash: start from the offset basis 0xcbf29ce484222325; for every byte, xor it
/// into the low bits, then multiply by the FNV prime 0x100000001b3 (mod 2^64).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// [`fnv1a64`] as 16 lowercase hex digits (the format of [`SourceInfo::hash`]).
pub fn fnv1a64_hex(bytes: &[u8]) -> String {
    format!("{:016x}", fnv1a64(bytes))
}

/// A frame-named entry of a folder or glob must be a regular file: a folder or a dangling link
/// named like a frame is an error, never a silently missing frame.
fn require_regular_file(p: &Path) -> Result<(), IngestError> {
    if p.is_file() {
        return Ok(());
    }
    let what = if p.is_dir() {
        "is a folder, not a frame file"
    } else if p.symlink_metadata().is_ok() {
        "is a link to nothing (dangling symlink)"
    } else {
        "cannot be read"
    };
    Err(IngestError::Io {
        path: p.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidInput, what),
    })
}

/// Expands inputs into frame files: each input is a file (taken as is), a folder (its entries with
/// a [`FRAME_EXTENSIONS`] extension, not recursive) or a glob pattern (its matching frame files).
/// The result is ordered by natural sort of the file name (`frame_2` before `frame_10`; ties by
/// the full path) with duplicates (same canonical path) removed. A missing path, a folder without
/// frame files or a glob without matching frame files is an error naming that input, and so is a
/// frame-named entry that is not a regular file (a folder or a dangling link).
pub fn expand_inputs(inputs: &[String]) -> Result<Vec<PathBuf>, IngestError> {
    if inputs.is_empty() {
        return Err(IngestError::Empty);
    }
    let mut found: Vec<PathBuf> = Vec::new();
    for input in inputs {
        let path = Path::new(input);
        if path.is_file() {
            found.push(path.to_path_buf());
        } else if path.is_dir() {
            let before = found.len();
            let entries = std::fs::read_dir(path).map_err(|source| IngestError::Io {
                path: path.to_path_buf(),
                source,
            })?;
            for entry in entries {
                let entry = entry.map_err(|source| IngestError::Io {
                    path: path.to_path_buf(),
                    source,
                })?;
                let p = entry.path();
                if InputKind::from_path(&p).is_some() {
                    require_regular_file(&p)?;
                    found.push(p);
                }
            }
            if found.len() == before {
                return Err(IngestError::NoInputs {
                    input: input.clone(),
                    reason: "folder contains no .vdb, .npy or .raw files".to_owned(),
                });
            }
        } else if input.contains(['*', '?', '[']) {
            let paths = glob::glob(input).map_err(|e| IngestError::NoInputs {
                input: input.clone(),
                reason: format!("invalid glob pattern: {e}"),
            })?;
            let before = found.len();
            let mut matched = 0usize;
            for entry in paths {
                let p = entry.map_err(|e| IngestError::Io {
                    path: e.path().to_path_buf(),
                    source: e.into(),
                })?;
                if InputKind::from_path(&p).is_some() {
                    require_regular_file(&p)?;
                    matched += 1;
                    found.push(p);
                } else if p.is_file() {
                    matched += 1;
                }
            }
            if found.len() == before {
                let reason = if matched == 0 {
                    "glob pattern matched no files".to_owned()
                } else {
                    format!(
                        "glob pattern matched {matched} file(s), none of them .vdb, .npy or .raw"
                    )
                };
                return Err(IngestError::NoInputs {
                    input: input.clone(),
                    reason,
                });
            }
        } else {
            return Err(IngestError::NoInputs {
                input: input.clone(),
                reason: "no such file or folder".to_owned(),
            });
        }
    }
    sort_natural(&mut found);
    let mut seen = HashSet::new();
    found.retain(|p| seen.insert(std::fs::canonicalize(p).unwrap_or_else(|_| p.clone())));
    Ok(found)
}

/// Sorts paths by natural order of their file names (digit runs compare as numbers, letters
/// case-insensitively), ties by the case-sensitive name, then by the natural order of the path.
pub fn sort_natural(paths: &mut [PathBuf]) {
    let name = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    paths.sort_by(|a, b| {
        let (na, nb) = (name(a), name(b));
        natord::compare_ignore_case(&na, &nb)
            .then_with(|| natord::compare(&na, &nb))
            .then_with(|| natord::compare(&a.to_string_lossy(), &b.to_string_lossy()))
    });
}

/// One file after reading and validation, before cross-frame checks.
struct Loaded<B> {
    source: SourceInfo,
    warnings: Vec<String>,
    body: B,
}

/// A VDB frame: dense over its own active box (None = empty grid), and its transform.
struct VdbBody {
    own: Option<vdb::OwnBox>,
    transform: vdb::Transform,
    background: f32,
}

/// Loads, validates and aligns a sequence of frame files (see the module docs). The paths are
/// used in the given order (use [`expand_inputs`] for natural order).
pub fn load_sequence(paths: &[PathBuf], opts: &IngestOptions) -> Result<Sequence, IngestError> {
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
    match kind {
        InputKind::Vdb => {
            let (sources, warnings, bodies) = load_all(paths, |p| load_vdb_frame(p, opts))?;
            assemble_vdb(paths, opts, bodies, sources, warnings)
        }
        InputKind::Npy | InputKind::Raw => {
            let raw = match kind {
                InputKind::Raw => Some(opts.raw.ok_or_else(|| IngestError::RawSpecMissing {
                    path: first.clone(),
                })?),
                _ => None,
            };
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

/// Cross-frame checks for VDB frames (transforms), the union box, and placement into it.
fn assemble_vdb(
    paths: &[PathBuf],
    opts: &IngestOptions,
    bodies: Vec<VdbBody>,
    sources: Vec<SourceInfo>,
    warnings: Vec<String>,
) -> Result<Sequence, IngestError> {
    let first = &paths[0];
    let last = &paths[paths.len() - 1];
    let transform = bodies[0].transform.clone();
    let background = bodies[0].background;
    let mut owns = Vec::with_capacity(bodies.len());
    let mut lo = [i64::MAX; 3];
    let mut hi = [i64::MIN; 3];
    for (body, path) in bodies.into_iter().zip(paths) {
        if !transform.same_as(&body.transform) {
            return Err(IngestError::TransformMismatch {
                first: first.clone(),
                first_transform: transform.to_string(),
                path: path.clone(),
                other: body.transform.to_string(),
            });
        }
        if let Some(o) = &body.own {
            for a in 0..3 {
                lo[a] = lo[a].min(o.min[a]);
                hi[a] = hi[a].max(o.min[a] + o.dims[a] as i64 - 1);
            }
        }
        owns.push(body.own);
    }
    if lo[0] > hi[0] {
        return Err(IngestError::AllEmpty {
            first: first.clone(),
            last: last.clone(),
            grid: opts.grid.clone(),
        });
    }
    let ext = [
        (hi[0] - lo[0] + 1) as u64,
        (hi[1] - lo[1] + 1) as u64,
        (hi[2] - lo[2] + 1) as u64,
    ];
    check_voxels(first, "the union of all frames' active boxes", ext)?;
    let to_i32 = |v: i64, path: &Path| {
        i32::try_from(v).map_err(|_| IngestError::Vdb {
            path: path.to_path_buf(),
            message: format!("index coordinate {v} of the union box is outside the i32 range"),
        })
    };
    let min = [
        to_i32(lo[0], first)?,
        to_i32(lo[1], first)?,
        to_i32(lo[2], first)?,
    ];
    let max = [
        to_i32(hi[0], last)?,
        to_i32(hi[1], last)?,
        to_i32(hi[2], last)?,
    ];
    let dims = [ext[0] as usize, ext[1] as usize, ext[2] as usize];

    let placed: Vec<Result<Vec<f32>, IngestError>> = owns
        .into_par_iter()
        .zip(paths.par_iter())
        .map(|(own, path)| place_in_union(own, lo, dims, path))
        .collect();
    let mut frames = Vec::with_capacity(placed.len());
    for p in placed {
        frames.push(p?);
    }
    Ok(Sequence {
        dims,
        index_origin: min,
        voxel_size: transform.voxel_size,
        translation: transform.translation,
        background,
        frames,
        sources,
        warnings,
        union_box: Some((min, max)),
    })
}

/// Copies an own-box frame into a zeroed union-box frame (row by row), consuming the own box.
fn place_in_union(
    own: Option<vdb::OwnBox>,
    union_min: [i64; 3],
    dims: [usize; 3],
    path: &Path,
) -> Result<Vec<f32>, IngestError> {
    let mut out = alloc_zeroed(dims[0] * dims[1] * dims[2], path)?;
    if let Some(o) = own {
        let off = [
            (o.min[0] - union_min[0]) as usize,
            (o.min[1] - union_min[1]) as usize,
            (o.min[2] - union_min[2]) as usize,
        ];
        let [ox, oy, oz] = o.dims;
        for z in 0..oz {
            for y in 0..oy {
                let src = ox * (y + oy * z);
                let dst = off[0] + dims[0] * ((off[1] + y) + dims[1] * (off[2] + z));
                out[dst..dst + ox].copy_from_slice(&o.data[src..src + ox]);
            }
        }
    }
    Ok(out)
}

/// Reads a file and its [`SourceInfo`] (name and FNV-1a hash).
fn read_file(path: &Path) -> Result<(Vec<u8>, SourceInfo), IngestError> {
    let bytes = std::fs::read(path).map_err(|source| IngestError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let source = SourceInfo {
        name: path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| path.display().to_string()),
        hash: fnv1a64_hex(&bytes),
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

/// Reads one VDB frame's grid over its own active box and validates it.
fn load_vdb_frame(path: &Path, opts: &IngestOptions) -> Result<Loaded<VdbBody>, IngestError> {
    let (bytes, source) = read_file(path)?;
    let frame = vdb::read_float_grid(path, &bytes, &opts.grid)?;
    drop(bytes);
    let mut warnings = frame.warnings;
    let mut own = frame.own;
    match &mut own {
        Some(o) => validate_values(path, &mut o.data, o.dims, o.min, opts.clamp, &mut warnings)?,
        None => warnings.push(format!(
            "{}: grid '{}' is empty (no active voxels); using an all-zero frame",
            path.display(),
            opts.grid
        )),
    }
    Ok(Loaded {
        source,
        warnings,
        body: VdbBody {
            own,
            transform: frame.transform,
            background: frame.background,
        },
    })
}

/// Refuses non-finite values (always) and negative values (unless `clamp`, which sets them to 0
/// and warns once); warns when the frame is all zero. `origin` is the coordinate of element 0,
/// so errors report `origin + (x, y, z)`.
fn validate_values(
    path: &Path,
    data: &mut [f32],
    dims: [usize; 3],
    origin: [i64; 3],
    clamp: bool,
    warnings: &mut Vec<String>,
) -> Result<(), IngestError> {
    let voxel = |i: usize| {
        let x = i % dims[0];
        let y = (i / dims[0]) % dims[1];
        let z = i / (dims[0] * dims[1]);
        [
            origin[0] + x as i64,
            origin[1] + y as i64,
            origin[2] + z as i64,
        ]
    };
    let mut negatives = 0usize;
    let mut most_negative = 0.0f32;
    let mut any_nonzero = false;
    for (i, v) in data.iter_mut().enumerate() {
        let value = *v;
        if !value.is_finite() {
            return Err(IngestError::NonFinite {
                path: path.to_path_buf(),
                voxel: voxel(i),
                value,
            });
        }
        if value < 0.0 {
            if !clamp {
                return Err(IngestError::Negative {
                    path: path.to_path_buf(),
                    voxel: voxel(i),
                    value,
                });
            }
            negatives += 1;
            most_negative = most_negative.min(value);
            *v = 0.0;
        } else if value > 0.0 {
            any_nonzero = true;
        }
    }
    if negatives > 0 {
        warnings.push(format!(
            "{}: clamped {negatives} negative voxel(s) to 0 (most negative {most_negative})",
            path.display()
        ));
    }
    if !any_nonzero {
        warnings.push(format!("{}: frame is all zero", path.display()));
    }
    Ok(())
}

/// Errors with `TooLarge` when `dims` exceeds [`MAX_FRAME_VOXELS`].
fn check_voxels(path: &Path, what: &'static str, dims: [u64; 3]) -> Result<usize, IngestError> {
    let n = dims[0]
        .checked_mul(dims[1])
        .and_then(|n| n.checked_mul(dims[2]))
        .filter(|&n| n <= MAX_FRAME_VOXELS);
    match n {
        Some(n) => Ok(n as usize),
        None => Err(IngestError::TooLarge {
            path: path.to_path_buf(),
            what,
            dims,
        }),
    }
}

/// A zeroed f32 buffer; allocation failure is an error instead of an abort.
fn alloc_zeroed(n: usize, path: &Path) -> Result<Vec<f32>, IngestError> {
    let mut v = Vec::new();
    v.try_reserve_exact(n)
        .map_err(|_| IngestError::OutOfMemory {
            path: path.to_path_buf(),
            bytes: (n as u64).saturating_mul(4),
        })?;
    v.resize(n, 0.0);
    Ok(v)
}

#[cfg(test)]
mod tests;
