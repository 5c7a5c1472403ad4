//! Serde-encoded (postcard) sections: metadata, transition table, per-frame summaries.
//!
//! Forward compatibility: postcard is not self-describing, so a newer *minor* format version may
//! only append fields at the end of these structs (a reader ignores trailing bytes of a section).
//! Any other change is a major version bump.

use serde::{Deserialize, Serialize};

/// What a frame channel holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ChannelKind {
    /// Density (eq. 1 input), dequantized value = q * scale.
    Density,
    /// Sun attenuation L = exp(-tau) (eq. 3), in [0, 1], dequantized value = q * scale.
    Attenuation,
}

/// Quantization of one channel: `value = q as f32 * scale`, q an unsigned integer of `bits` bits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChannelInfo {
    pub kind: ChannelKind,
    /// 8 or 16. Voxels of a 16-bit channel are little-endian u16.
    pub bits: u8,
    /// Dequantization scale: value = q * scale.
    pub scale: f32,
}

impl ChannelInfo {
    /// Bytes per voxel (1 or 2).
    pub fn bytes_per_voxel(&self) -> usize {
        if self.bits > 8 {
            2
        } else {
            1
        }
    }
    /// Largest quantized value.
    pub fn qmax(&self) -> u32 {
        (1u32 << self.bits) - 1
    }
}

/// One source frame, in frame order.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SourceInfo {
    /// File name (no directory) of the source frame.
    pub name: String,
    /// Content hash of the source file: 64-bit FNV-1a of its bytes, as 16 lowercase hex digits.
    pub hash: String,
}

/// Parameters the transition model was built with (recorded for inspection and reproducibility).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionParams {
    /// `--sigma`: sigma = sigma_factor * mean of the nonzero window costs D'.
    pub sigma_factor: f64,
    /// The resulting absolute sigma.
    pub sigma: f64,
    /// Rows drop targets whose probability falls below this, then renormalise.
    pub prune_threshold: f64,
    /// Future-cost discount (Schödl's alpha).
    pub alpha: f64,
    /// Window weights c_k, k = 0..m-1, of D'_ij = sum c_k D_{i-k, j-k}.
    pub window_weights: Vec<f64>,
}

/// All package metadata (section `META`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metadata {
    /// Number of frames n.
    pub frames: u32,
    /// Voxel counts [x, y, z].
    pub dims: [u32; 3],
    /// Axes of the dense arrays, slowest first: always "zyx" in this version (x fastest).
    pub axis_order: String,
    /// Source index-space coordinate [x, y, z] of voxel [0, 0, 0].
    pub index_origin: [i32; 3],
    /// World size of one voxel along [x, y, z].
    pub voxel_size: [f64; 3],
    /// Unit vector toward the sun, in index space [x, y, z].
    pub sun_direction: [f32; 3],
    /// Extinction coefficient K per unit density per voxel length (eq. 3).
    pub extinction: f32,
    /// Leap interval m.
    pub interval: u32,
    pub transition: TransitionParams,
    /// Channel 0 is density, channel 1 attenuation.
    pub channels: Vec<ChannelInfo>,
    /// z-slices per chunk (the last chunk of a plane may hold fewer).
    pub chunk_slices: u32,
    /// Source frames in frame order (`frames` entries).
    pub sources: Vec<SourceInfo>,
    /// Name and version of the tool that baked the package.
    pub tool_version: String,
}

impl Metadata {
    /// Voxels per frame.
    pub fn voxel_count(&self) -> u64 {
        self.dims.iter().map(|&d| d as u64).product()
    }
    /// Voxels per z-slice.
    pub fn slice_voxels(&self) -> u64 {
        self.dims[0] as u64 * self.dims[1] as u64
    }
    /// Chunks per (frame, channel) plane.
    pub fn chunks_per_plane(&self) -> u32 {
        if self.chunk_slices == 0 {
            return 0;
        }
        self.dims[2].div_ceil(self.chunk_slices)
    }
}

/// One row of the transition table: the choices at a decision point whose natural continuation is
/// source frame `i` (the row index). `targets[k] == i` means "no leap".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct TransitionRow {
    /// Target frames j, ascending.
    pub targets: Vec<u32>,
    /// Probabilities, same length as `targets`, summing to 1 (empty row: never visited).
    pub probs: Vec<f32>,
}

/// The transition table (section `TRAN`): one row per source frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct TransitionTable {
    pub rows: Vec<TransitionRow>,
    /// Per frame: is it a decision node of the kept strongly connected component
    /// (playback can continue forever from it).
    pub in_component: Vec<bool>,
    /// Number of distinct source frames shown by endless playback inside the component.
    pub reachable_frames: u32,
}

/// Per-frame statistics of the *float* density before quantization (section `SUMM`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct FrameSummary {
    pub min: f32,
    pub max: f32,
    pub mean: f32,
}
