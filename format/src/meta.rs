//! Serde-encoded (postcard) sections: metadata, transition table, per-frame summaries.
//!
//! Forward compatibility: postcard is not self-describing, so a newer *minor* format version may
//! only append fields at the end of these structs (a reader ignores trailing bytes of a section).
//! A reader of a newer minor decodes an older section by the older layout ([`Metadata::decode`]).
//! Any other change is a major version bump. Enumerations stored here are open: a value this
//! version does not know decodes as `Unknown(n)` and is reported, never a decode failure.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// What a frame channel holds. Stored as a varint `u32` code (the same bytes as the 1.0 enum
/// variant index): 0 density, 1 attenuation, 128 skylight (ancillary); any other code decodes as
/// [`ChannelKind::Unknown`].
///
/// The channel rule (FORMAT.md): channels 0 and 1 are always density and attenuation; a newer
/// minor version may append channels. A code below [`ChannelKind::ANCILLARY`] is *required*: a
/// reader that does not know it refuses the package, naming the channel. A code at or above it is
/// *ancillary*: a reader that does not know it skips the channel (its chunks are still indexed,
/// checksummed and verified) and inspect lists it as `unknown(n)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ChannelKind {
    /// Density (eq. 1 input), dequantized value = q * scale.
    Density,
    /// Sun attenuation L = exp(-tau) (eq. 3), in [0, 1], dequantized value = q * scale.
    Attenuation,
    /// Sky visibility S = Σ_k c_k exp(-τ(ω_k)) over the upper hemisphere (issue 14), in [0, 1],
    /// dequantized value = q * scale. Code 128: ancillary, so a reader that predates it skips it
    /// and still plays the package with sun light only.
    Skylight,
    /// A kind this version does not know (its code).
    Unknown(u32),
}

impl ChannelKind {
    /// First code of the ancillary kinds (skipped by readers that do not know them).
    pub const ANCILLARY: u32 = 128;
    /// The code of [`ChannelKind::Skylight`] (the first ancillary code).
    pub const SKYLIGHT: u32 = 128;

    /// The stored code.
    pub fn code(self) -> u32 {
        match self {
            ChannelKind::Density => 0,
            ChannelKind::Attenuation => 1,
            ChannelKind::Skylight => Self::SKYLIGHT,
            ChannelKind::Unknown(c) => c,
        }
    }
    /// The kind of a stored code.
    pub fn from_code(code: u32) -> ChannelKind {
        match code {
            0 => ChannelKind::Density,
            1 => ChannelKind::Attenuation,
            Self::SKYLIGHT => ChannelKind::Skylight,
            c => ChannelKind::Unknown(c),
        }
    }
    /// Whether a reader that does not know this kind must refuse the package.
    pub fn is_required(self) -> bool {
        self.code() < Self::ANCILLARY
    }
    /// "density", "attenuation", "skylight" or "unknown(n)", for messages and inspect.
    pub fn name(self) -> String {
        match self {
            ChannelKind::Density => "density".into(),
            ChannelKind::Attenuation => "attenuation".into(),
            ChannelKind::Skylight => "skylight".into(),
            ChannelKind::Unknown(c) => format!("unknown({c})"),
        }
    }
}

impl Serialize for ChannelKind {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u32(self.code())
    }
}

impl<'de> Deserialize<'de> for ChannelKind {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<ChannelKind, D::Error> {
        u32::deserialize(d).map(ChannelKind::from_code)
    }
}

/// One bake option that affects the package bytes, in canonical text form (see
/// [`Metadata::bake_options`]).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct BakeOption {
    pub key: String,
    pub value: String,
}

/// The row-major affine map `world = M · (x, y, z, 1)` of a grid whose voxel index `p` (voxel
/// `[0, 0, 0]` = the first stored voxel) sits at source index `p + index_origin`, with world
/// position `voxel_size * (p + index_origin) + translation` per axis (the VDB linear/scale
/// transforms cloudloop reads).
pub fn index_to_world(
    index_origin: [i32; 3],
    voxel_size: [f64; 3],
    translation: [f64; 3],
) -> [[f64; 4]; 4] {
    let mut m = [[0.0; 4]; 4];
    for a in 0..3 {
        m[a][a] = voxel_size[a];
        m[a][3] = voxel_size[a] * index_origin[a] as f64 + translation[a];
    }
    m[3][3] = 1.0;
    m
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
    /// Content hash of the source file's bytes, as 16 lowercase hex digits: XXH3-64 when the
    /// bake options record `source_hash = xxh3-64`, else (1.0 and earlier 1.1 bakes) FNV-1a-64.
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
    /// Channel 0 is density, channel 1 attenuation; further channels follow the channel rule of
    /// [`ChannelKind`].
    pub channels: Vec<ChannelInfo>,
    /// z-slices per chunk (the last chunk of a plane may hold fewer).
    pub chunk_slices: u32,
    /// Source frames in frame order (`frames` entries).
    pub sources: Vec<SourceInfo>,
    /// Name and version of the tool that baked the package.
    pub tool_version: String,
    // ---- Appended in format 1.1 (a 1.0 META ends here; see [`Metadata::decode`]). ----
    /// Row-major affine map from the package's voxel index `(x, y, z, 1)` to world coordinates
    /// ([`index_to_world`]). 1.0 packages: derived from `index_origin` and `voxel_size` (their
    /// translation was not recorded).
    pub index_to_world: [[f64; 4]; 4],
    /// The source grid's background value (VDB; 0 for npy/raw and 1.0 packages). Inactive voxels
    /// were read as 0 regardless.
    pub background: f32,
    /// Every bake option that affects the package bytes, as `(key, value)` text pairs sorted by
    /// key, keys unique: the canonical record a later bake compares to decide whether the package
    /// is up to date. Empty for 1.0 packages. FORMAT.md lists the keys and value forms.
    pub bake_options: Vec<BakeOption>,
}

impl Metadata {
    /// Decode a `META` section written by format version `1.minor`. A 1.0 section is the 1.1
    /// layout without its 1.1 fields: it is decoded with their 1.0 values appended (identity
    /// transform, background 0, no options) and the transform is then derived from
    /// `index_origin` and `voxel_size`. Trailing bytes (fields of a newer minor) are ignored.
    pub fn decode(bytes: &[u8], minor: u16) -> postcard::Result<Metadata> {
        if minor >= 1 {
            return postcard::from_bytes(bytes);
        }
        let tail = postcard::to_stdvec(&([[0f64; 4]; 4], 0f32, Vec::<BakeOption>::new()))?;
        let mut b = Vec::with_capacity(bytes.len() + tail.len());
        b.extend_from_slice(bytes);
        b.extend_from_slice(&tail);
        let (mut m, rest): (Metadata, &[u8]) = postcard::take_from_bytes(&b)?;
        if !rest.is_empty() {
            // A 1.0 section has no trailing bytes: the appended tail must be consumed exactly.
            return Err(postcard::Error::DeserializeBadEncoding);
        }
        m.index_to_world = index_to_world(m.index_origin, m.voxel_size, [0.0; 3]);
        Ok(m)
    }

    /// The channel of `kind` (density is 0 and attenuation 1 in every 1.x package).
    pub fn channel_index(&self, kind: ChannelKind) -> Option<usize> {
        self.channels.iter().position(|c| c.kind == kind)
    }

    /// The value of bake option `key`, if recorded.
    pub fn bake_option(&self, key: &str) -> Option<&str> {
        self.bake_options
            .binary_search_by(|o| o.key.as_str().cmp(key))
            .ok()
            .map(|k| self.bake_options[k].value.as_str())
    }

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{test_metadata, TestSpec};

    #[test]
    fn channel_kinds_are_open_and_keep_the_1_0_bytes() {
        for (k, byte) in [(ChannelKind::Density, 0u8), (ChannelKind::Attenuation, 1)] {
            assert_eq!(postcard::to_stdvec(&k).unwrap(), vec![byte]);
        }
        let k: ChannelKind = postcard::from_bytes(&[0xc8, 0x01]).unwrap();
        assert_eq!(k, ChannelKind::Unknown(200));
        assert!(!k.is_required() && ChannelKind::Unknown(5).is_required());
        assert_eq!(postcard::to_stdvec(&k).unwrap(), vec![0xc8, 0x01]);
        // Skylight is code 128 (varint 0x80 0x01): ancillary, so readers before it skip it.
        assert_eq!(
            postcard::to_stdvec(&ChannelKind::Skylight).unwrap(),
            vec![0x80, 0x01]
        );
        let k: ChannelKind = postcard::from_bytes(&[0x80, 0x01]).unwrap();
        assert_eq!(k, ChannelKind::Skylight);
        assert!(!k.is_required());
        assert_eq!(k.name(), "skylight");
    }

    #[test]
    fn decode_by_minor_version() {
        let m = test_metadata(&TestSpec::default());
        let full = postcard::to_stdvec(&m).unwrap();
        // A newer minor appends fields: trailing bytes are ignored.
        let mut newer = full.clone();
        newer.extend_from_slice(&[7, 7, 7]);
        assert_eq!(Metadata::decode(&newer, 9).unwrap(), m);
        // A 1.0 section is the 1.1 one without the 1.1 fields.
        let tail = postcard::to_stdvec(&(m.index_to_world, m.background, &m.bake_options)).unwrap();
        let old = &full[..full.len() - tail.len()];
        let d = Metadata::decode(old, 0).unwrap();
        assert_eq!(
            d.index_to_world,
            index_to_world(m.index_origin, m.voxel_size, [0.0; 3])
        );
        assert_eq!((d.background, d.bake_options.len()), (0.0, 0));
        assert_eq!(d.sources, m.sources);
        assert!(Metadata::decode(&full[..full.len() / 2], 0).is_err());
    }

    #[test]
    fn index_to_world_scales_the_source_index_then_translates() {
        let t = index_to_world([-3, 0, 7], [0.5, 1.0, 2.0], [10.0, 0.0, -1.0]);
        let p = [1.0, 2.0, 3.0, 1.0];
        let w: Vec<f64> = (0..4)
            .map(|r| (0..4).map(|c| t[r][c] * p[c]).sum())
            .collect();
        assert_eq!(
            w,
            vec![0.5 * (1.0 - 3.0) + 10.0, 2.0, 2.0 * 10.0 - 1.0, 1.0]
        );
    }
}
