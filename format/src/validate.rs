//! Consistency rules shared by the writer (refuse to write a bad package) and the reader (refuse
//! to hand out a bad one).

use std::path::Path;

use crate::error::{Error, Result};
use crate::meta::{ChannelKind, Metadata, TransitionTable};

/// Bounds a reader enforces before allocating or decoding anything.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Largest frame count.
    pub max_frames: u64,
    /// Largest voxel count of one frame.
    pub max_voxels: u64,
    /// Largest serde-encoded section (metadata, transitions, summaries).
    pub max_encoded_section: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_frames: 1 << 20,
            max_voxels: 1 << 32,
            max_encoded_section: 1 << 30,
        }
    }
}

/// Where the checked metadata is: in a file being read (its section starts at `offset`), or
/// handed to the writer (not in any file yet).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum At {
    Section(u64),
    Writing,
}

fn bad_at(path: &Path, section: &str, at: At, reason: String) -> Error {
    match at {
        At::Section(offset) => Error::Malformed {
            path: path.to_path_buf(),
            section: section.to_string(),
            offset,
            reason,
        },
        At::Writing => Error::Invalid {
            path: path.to_path_buf(),
            reason: format!("refusing to write a package with invalid {section}: {reason}"),
        },
    }
}

/// Raw (decoded) byte length of chunk `k` of channel `c`.
pub fn chunk_raw_len(meta: &Metadata, c: usize, k: usize) -> u64 {
    let (z0, z1) = chunk_slices(meta, k);
    (z1 - z0) as u64 * meta.slice_voxels() * meta.channels[c].bytes_per_voxel() as u64
}

/// Slice range `[z0, z1)` of chunk `k`.
pub fn chunk_slices(meta: &Metadata, k: usize) -> (usize, usize) {
    let cs = meta.chunk_slices as usize;
    let nz = meta.dims[2] as usize;
    let z0 = (k * cs).min(nz);
    (z0, (z0 + cs).min(nz))
}

/// Check a metadata block handed to the writer for internal consistency.
pub fn metadata(path: &Path, m: &Metadata) -> Result<()> {
    metadata_with(path, m, &Limits::default(), At::Writing)
}

/// Check a metadata block; errors name the field and, for a file, the META section's offset.
pub(crate) fn metadata_with(path: &Path, m: &Metadata, limits: &Limits, at: At) -> Result<()> {
    let s = "META";
    let bad = |path: &Path, s: &str, reason: String| bad_at(path, s, at, reason);
    if m.frames == 0 {
        return Err(bad(path, s, "zero frames".into()));
    }
    if m.frames as u64 > limits.max_frames {
        return Err(Error::Limits {
            path: path.to_path_buf(),
            what: "frame count",
            value: m.frames as u64,
            limit: limits.max_frames,
        });
    }
    if m.dims.contains(&0) {
        return Err(bad(
            path,
            s,
            format!("grid dimensions {:?} contain 0", m.dims),
        ));
    }
    let voxels = m
        .dims
        .iter()
        .try_fold(1u64, |a, &d| a.checked_mul(d as u64));
    match voxels {
        Some(v) if v <= limits.max_voxels => {}
        _ => {
            return Err(Error::Limits {
                path: path.to_path_buf(),
                what: "voxels per frame",
                value: voxels.unwrap_or(u64::MAX),
                limit: limits.max_voxels,
            })
        }
    }
    if m.axis_order != "zyx" {
        return Err(bad(
            path,
            s,
            format!("axis order {:?} (expected \"zyx\")", m.axis_order),
        ));
    }
    if m.voxel_size.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        return Err(bad(path, s, format!("voxel size {:?}", m.voxel_size)));
    }
    let norm = m.sun_direction.iter().map(|v| v * v).sum::<f32>().sqrt();
    if !norm.is_finite() || (norm - 1.0).abs() > 1e-3 {
        return Err(bad(
            path,
            s,
            format!("sun direction {:?} is not a unit vector", m.sun_direction),
        ));
    }
    if !(m.extinction.is_finite() && m.extinction >= 0.0) {
        return Err(bad(path, s, format!("extinction {}", m.extinction)));
    }
    if m.interval == 0 {
        return Err(bad(path, s, "leap interval 0".into()));
    }
    channels(path, m, at)?;
    let t = &m.index_to_world;
    if t.iter().flatten().any(|v| !v.is_finite()) || t[3] != [0.0, 0.0, 0.0, 1.0] || det3(t) == 0.0
    {
        return Err(bad(
            path,
            s,
            format!("index-to-world transform {t:?} is not an invertible affine map"),
        ));
    }
    if !m.background.is_finite() {
        return Err(bad(path, s, format!("background value {}", m.background)));
    }
    if let Some(w) = m.bake_options.windows(2).find(|w| w[0].key >= w[1].key) {
        return Err(bad(
            path,
            s,
            format!(
                "bake options not sorted by unique key ({:?} before {:?})",
                w[0].key, w[1].key
            ),
        ));
    }
    if m.bake_options.iter().any(|o| o.key.is_empty()) {
        return Err(bad(path, s, "bake option with an empty key".into()));
    }
    if m.chunk_slices == 0 || m.chunk_slices > m.dims[2] {
        return Err(bad(
            path,
            s,
            format!(
                "chunk of {} slices for {} slices",
                m.chunk_slices, m.dims[2]
            ),
        ));
    }
    // A chunk's raw length must fit the u32 of its record.
    if chunk_raw_len(m, 0, 0) > u32::MAX as u64 {
        return Err(bad(path, s, "chunks larger than 4 GiB".into()));
    }
    if m.sources.len() != m.frames as usize {
        return Err(bad(
            path,
            s,
            format!("{} source names for {} frames", m.sources.len(), m.frames),
        ));
    }
    Ok(())
}

/// The channel rule (see [`ChannelKind`]): channel 0 is density, channel 1 attenuation; further
/// channels are of other kinds, and a kind this version does not know must be ancillary. Every
/// channel has 8 or 16 bits and a positive finite scale whose largest value `scale · qmax` is a
/// finite f32; attenuation and skylight (transmittances) reach at most 1 ([`ATTENUATION_MAX`]);
/// at most one skylight channel.
fn channels(path: &Path, m: &Metadata, at: At) -> Result<()> {
    let s = "META";
    let bad = |path: &Path, s: &str, reason: String| bad_at(path, s, at, reason);
    let kinds: Vec<ChannelKind> = m.channels.iter().map(|c| c.kind).collect();
    if kinds.len() < 2 || kinds[..2] != [ChannelKind::Density, ChannelKind::Attenuation] {
        let names: Vec<String> = kinds.iter().map(|k| k.name()).collect();
        return Err(bad(
            path,
            s,
            format!(
                "channels [{}] (expected density, attenuation first)",
                names.join(", ")
            ),
        ));
    }
    for (c, info) in m.channels.iter().enumerate() {
        let name = info.kind.name();
        match info.kind {
            ChannelKind::Density | ChannelKind::Attenuation if c >= 2 => {
                return Err(bad(
                    path,
                    s,
                    format!("channel {c}: a second {name} channel"),
                ));
            }
            ChannelKind::Skylight if kinds[..c].contains(&ChannelKind::Skylight) => {
                return Err(bad(
                    path,
                    s,
                    format!("channel {c}: a second {name} channel"),
                ));
            }
            ChannelKind::Unknown(code) if info.kind.is_required() => {
                return Err(bad(
                    path,
                    s,
                    format!(
                        "channel {c} has kind {code}, which this reader does not know and \
                         which is required to play the package (kinds below {} are required; \
                         a newer cloudloop reads it)",
                        ChannelKind::ANCILLARY
                    ),
                ));
            }
            _ => {}
        }
        if info.bits != 8 && info.bits != 16 {
            return Err(bad(
                path,
                s,
                format!("channel {c} ({name}) has {} bits", info.bits),
            ));
        }
        if !(info.scale.is_finite() && info.scale > 0.0) {
            return Err(bad(
                path,
                s,
                format!(
                    "channel {c} ({name}) scale {} is not a positive finite number",
                    info.scale
                ),
            ));
        }
        // The largest decoded value, computed as the reader does (f32).
        let qmax = ((1u32 << info.bits) - 1) as f32;
        let top = info.scale * qmax;
        if !top.is_finite() {
            return Err(bad(
                path,
                s,
                format!(
                    "channel {c} ({name}) scale {} times its top code {qmax} overflows f32",
                    info.scale
                ),
            ));
        }
        let fraction = matches!(info.kind, ChannelKind::Attenuation | ChannelKind::Skylight);
        if fraction && f64::from(top) > ATTENUATION_MAX {
            return Err(bad(
                path,
                s,
                format!(
                    "channel {c} ({name}) scale {} reaches {top} at code {qmax}; \
                     {name} is a transmittance in [0, 1]",
                    info.scale
                ),
            ));
        }
    }
    Ok(())
}

/// Largest value the attenuation channel's scale may reach at its top code: 1 plus room for
/// f32 rounding of `1 / qmax`.
pub const ATTENUATION_MAX: f64 = 1.0 + 1e-6;

/// Determinant of the linear part of an affine map.
fn det3(t: &[[f64; 4]; 4]) -> f64 {
    t[0][0] * (t[1][1] * t[2][2] - t[1][2] * t[2][1])
        - t[0][1] * (t[1][0] * t[2][2] - t[1][2] * t[2][0])
        + t[0][2] * (t[1][0] * t[2][1] - t[1][1] * t[2][0])
}

/// Check a transition table against the frame count `n` and interval `m`: the playback contract's
/// [`crate::playback::check_table`], so that a package that opens is playable.
pub fn transitions(path: &Path, t: &TransitionTable, n: usize, m: usize) -> Result<()> {
    crate::playback::check_table(t, n, m)
        .map_err(|e| bad_at(path, "transitions", At::Writing, e.to_string()))
}

/// The first way a distance matrix (row-major, `n`×`n`) breaks eq. 1's invariants: every entry
/// finite and ≥ 0, symmetric (bitwise), exactly 0 on the diagonal. `(i, j, reason)`; O(n²).
pub fn distance_matrix_fault(d: &[f64], n: usize) -> Option<(usize, usize, String)> {
    for i in 0..n {
        for j in 0..n {
            let v = d[i * n + j];
            if !(v.is_finite() && v >= 0.0) {
                return Some((
                    i,
                    j,
                    format!("D[{i}][{j}] = {v} is not a finite number >= 0"),
                ));
            }
            if i == j && v != 0.0 {
                return Some((i, j, format!("diagonal D[{i}][{i}] = {v} is not 0")));
            }
            let w = d[j * n + i];
            if j > i && v.to_bits() != w.to_bits() {
                return Some((
                    i,
                    j,
                    format!("D[{i}][{j}] = {v} but D[{j}][{i}] = {w}: not symmetric"),
                ));
            }
        }
    }
    None
}
