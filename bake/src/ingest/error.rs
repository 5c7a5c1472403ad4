//! The ingest error type: every variant names the file (or input) at fault.

use std::path::PathBuf;

use super::{InputKind, RawType, MAX_FRAME_VOXELS};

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
        "{}: grid '{grid}' has type '{type_name}', but a scalar float grid (Tree_float_5_4_3, or Tree_double_5_4_3 read as f32) is needed",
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
    #[error(
        "{}: volume {dims:?} (x, y, z) has a zero-length axis: every dimension must be at least 1",
        path.display()
    )]
    EmptyVolume { path: PathBuf, dims: [usize; 3] },
    /// Allocating a dense frame failed.
    #[error("{}: cannot allocate {bytes} bytes for a dense frame", path.display())]
    OutOfMemory { path: PathBuf, bytes: u64 },
    /// A VDB grid whose background (the value of every inactive voxel, out to infinity) is not
    /// 0: a density that does not fall to 0 outside the active voxels has no bounded box.
    #[error(
        "{}: grid '{grid}' has background value {background}, but a density grid's inactive \
         voxels must be 0 (a non-zero background fills all space outside the active voxels); \
         re-export the grid with background 0",
        path.display()
    )]
    NonZeroBackground {
        path: PathBuf,
        grid: String,
        background: f32,
    },
    /// The memory-limit environment variable is not a byte count.
    #[error(
        "{}={value:?} is not a byte count (digits with an optional K, M, G or T suffix)",
        super::memory::MEMORY_LIMIT_ENV
    )]
    BadMemoryLimit { value: String },
    /// The dense sequence over the VDB union box would need more memory than there is.
    #[error("{0}")]
    UnionTooLarge(Box<UnionTooLarge>),
}

/// Details of [`IngestError::UnionTooLarge`]: the union box (inclusive index corners), its
/// extent, the frame count, the bytes needed and available (and what the limit is), and the
/// frame whose removal shrinks the box most, with its own box and the box without it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the union of the frames' active boxes {union_min:?}..{union_max:?} ({}x{}x{} voxels, \
     {frames} frames) needs about {needed} bytes ({frames} x {} voxels x 4 bytes, plus the \
     bake's working set), but {available_what} is {available} bytes; {} stretches the box \
     most (its active box {stretch_min:?}..{stretch_max:?}; without it the box is {} voxels); \
     cloudloop-bake --memory BYTES bakes it in bounded memory instead",
    dims[0], dims[1], dims[2], dims[0] * dims[1] * dims[2], stretcher.display(), without
)]
pub struct UnionTooLarge {
    pub union_min: [i64; 3],
    pub union_max: [i64; 3],
    pub dims: [u64; 3],
    pub frames: usize,
    pub needed: u64,
    pub available: u64,
    pub available_what: String,
    pub stretcher: PathBuf,
    pub stretch_min: [i64; 3],
    pub stretch_max: [i64; 3],
    pub without: u64,
}
