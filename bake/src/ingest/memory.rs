//! The up-front memory estimate for a VDB sequence: a union box far larger than the inputs (a
//! frame with one voxel far away from the others) is refused before its dense frames are
//! allocated, with a message naming the box, the frame that stretches it and the bytes needed.

use std::path::PathBuf;

use super::error::UnionTooLarge;
use super::IngestError;

/// Environment variable that replaces the machine's available memory as the limit (bytes, or
/// with a `K`, `M`, `G` or `T` suffix for powers of 1024), e.g. to bake on a machine that
/// overcommits or to leave room for other jobs.
pub const MEMORY_LIMIT_ENV: &str = "CLOUDLOOP_MEMORY_LIMIT";

/// Bytes per voxel the bake holds besides the dense f32 frames while it writes frames: the
/// attenuation field (f32), two quantized planes (up to 2 bytes each) and their compressed
/// chunks (at most about as large again).
pub const BAKE_WORKING_BYTES_PER_VOXEL: u64 = 4 + 2 * 2 + 2 * 2;

/// Parses a byte count with an optional binary suffix (`512M`, `2G`, `1048576`).
pub fn parse_bytes(s: &str) -> Option<u64> {
    let s = s.trim();
    let (digits, shift) = match s.char_indices().last()? {
        (i, 'k' | 'K') => (&s[..i], 10),
        (i, 'm' | 'M') => (&s[..i], 20),
        (i, 'g' | 'G') => (&s[..i], 30),
        (i, 't' | 'T') => (&s[..i], 40),
        _ => (s, 0),
    };
    digits
        .trim()
        .parse::<u64>()
        .ok()?
        .checked_mul(1u64 << shift)
}

/// The memory limit and where it comes from: an explicit limit, else [`MEMORY_LIMIT_ENV`],
/// else `MemAvailable` (or `MemTotal`) of /proc/meminfo; `None` when none is known (then no
/// check is made beyond the per-frame limit).
pub(super) fn memory_limit(explicit: Option<u64>) -> Result<Option<(u64, String)>, IngestError> {
    if let Some(b) = explicit {
        return Ok(Some((b, "the memory limit".to_owned())));
    }
    if let Ok(v) = std::env::var(MEMORY_LIMIT_ENV) {
        return match parse_bytes(&v) {
            Some(b) => Ok(Some((b, MEMORY_LIMIT_ENV.to_owned()))),
            None => Err(IngestError::BadMemoryLimit { value: v }),
        };
    }
    let Ok(info) = std::fs::read_to_string("/proc/meminfo") else {
        return Ok(None);
    };
    let field = |name: &str| {
        info.lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|rest| rest.trim().strip_suffix("kB"))
            .and_then(|kb| kb.trim().parse::<u64>().ok())
            .map(|kb| kb.saturating_mul(1024))
    };
    Ok(field("MemAvailable:")
        .map(|b| (b, "the available memory (MemAvailable)".to_owned()))
        .or_else(|| field("MemTotal:").map(|b| (b, "the memory (MemTotal)".to_owned()))))
}

/// The memory a bake may assume, and where that figure comes from: [`MEMORY_LIMIT_ENV`] if set,
/// else `MemAvailable` (or `MemTotal`) of /proc/meminfo; `None` when none is known.
pub fn machine_memory() -> Result<Option<(u64, String)>, IngestError> {
    memory_limit(None)
}

/// Inclusive index boxes, one per frame (`None` = empty frame).
pub(super) type FrameBox = Option<([i64; 3], [i64; 3])>;

fn volume(b: FrameBox) -> u64 {
    b.map_or(0, |(lo, hi)| {
        (0..3).fold(1u64, |acc, a| {
            acc.saturating_mul((hi[a] - lo[a] + 1).max(0) as u64)
        })
    })
}

fn join(a: FrameBox, b: FrameBox) -> FrameBox {
    match (a, b) {
        (None, x) | (x, None) => x,
        (Some((l1, h1)), Some((l2, h2))) => Some((
            [0, 1, 2].map(|i| l1[i].min(l2[i])),
            [0, 1, 2].map(|i| h1[i].max(h2[i])),
        )),
    }
}

/// Refuses a sequence whose dense frames over `union` (plus the bake's working set) exceed the
/// memory limit, before anything is allocated for them.
pub(super) fn check_union_memory(
    paths: &[PathBuf],
    boxes: &[FrameBox],
    union: ([i64; 3], [i64; 3]),
    explicit: Option<u64>,
) -> Result<(), IngestError> {
    let voxels = volume(Some(union));
    let frames = paths.len() as u64;
    let needed = voxels
        .saturating_mul(4)
        .saturating_mul(frames)
        .saturating_add(voxels.saturating_mul(BAKE_WORKING_BYTES_PER_VOXEL));
    let Some((available, available_what)) = memory_limit(explicit)? else {
        return Ok(());
    };
    if needed <= available {
        return Ok(());
    }
    // The frame whose removal shrinks the union most: prefix and suffix unions.
    let n = boxes.len();
    let mut prefix = vec![None; n + 1];
    let mut suffix = vec![None; n + 1];
    for i in 0..n {
        prefix[i + 1] = join(prefix[i], boxes[i]);
        suffix[n - 1 - i] = join(suffix[n - i], boxes[n - 1 - i]);
    }
    let (best, without) = (0..n)
        .filter(|&i| boxes[i].is_some())
        .map(|i| (i, volume(join(prefix[i], suffix[i + 1]))))
        .min_by_key(|&(_, v)| v)
        .unwrap_or((0, voxels));
    let (stretch_min, stretch_max) = boxes[best].unwrap_or(union);
    Err(IngestError::UnionTooLarge(Box::new(UnionTooLarge {
        union_min: union.0,
        union_max: union.1,
        dims: [0, 1, 2].map(|a| (union.1[a] - union.0[a] + 1) as u64),
        frames: paths.len(),
        needed,
        available,
        available_what,
        stretcher: paths[best].clone(),
        stretch_min,
        stretch_max,
        without,
    })))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_counts_parse_with_binary_suffixes() {
        assert_eq!(parse_bytes("1048576"), Some(1 << 20));
        assert_eq!(parse_bytes("512M"), Some(512 << 20));
        assert_eq!(parse_bytes("2g"), Some(2 << 30));
        assert_eq!(parse_bytes(" 3 K "), Some(3 << 10));
        assert_eq!(parse_bytes("x"), None);
        assert_eq!(parse_bytes(""), None);
        assert_eq!(parse_bytes("99999999999999T"), None);
    }

    #[test]
    fn the_frame_that_stretches_the_box_is_named() {
        let paths: Vec<PathBuf> = (0..4).map(|i| PathBuf::from(format!("f{i}.vdb"))).collect();
        let mut boxes: Vec<FrameBox> = vec![Some(([0; 3], [1; 3])); 4];
        boxes[2] = Some(([600; 3], [600; 3]));
        let union = ([0; 3], [600; 3]);
        let e = check_union_memory(&paths, &boxes, union, Some(1 << 20)).unwrap_err();
        let m = e.to_string();
        assert!(m.contains("f2.vdb stretches the box"), "{m}");
        assert!(m.contains("[0, 0, 0]..[600, 600, 600]"), "{m}");
        assert!(m.contains("601x601x601 voxels, 4 frames"), "{m}");
        let needed = 601u64.pow(3) * (4 * 4 + BAKE_WORKING_BYTES_PER_VOXEL);
        assert!(m.contains(&format!("needs about {needed} bytes")), "{m}");
        assert!(m.contains("without it the box is 8 voxels"), "{m}");
        assert!(check_union_memory(&paths, &boxes, union, Some(needed)).is_ok());
    }
}
