//! The body of the `package` fuzz target, shared with `format/tests/regressions.rs` (which
//! includes this file with `#[path]`, so it must only use `cloudloop_format` and `crc32fast`).
//!
//! Every input is tried twice:
//!
//! 1. as given, which mostly exercises the checksum and bounds checks of [`Package::from_bytes`];
//! 2. with its checksums (header, section table, sections, chunk records) and declared file
//!    length recomputed by [`fix_checksums`], so mutations of the metadata, the transition table,
//!    the chunk index and the chunk bytes reach the decoders and validators behind the checksums.
//!
//! A package that opens is then read completely: every distance, the transition table (which must
//! satisfy the playback contract), the summaries, the inspect report, every chunk of every frame
//! and channel, and [`Package::verify`]. Besides "no panic",
//! the harness checks that error messages name the input, that the accessors agree with each
//! other, and that `verify` reports exactly the chunks that fail to decode.

use std::collections::BTreeSet;

use cloudloop_format::layout::{
    kind, CHUNK_RECORD_LEN, HEADER_LEN, MAGIC, SECTION_ENTRY_LEN, SECTION_FLAG_CHUNKED,
};
use cloudloop_format::{Decoder, Package};

/// The name the input is opened under; every error message must start with it.
pub const NAME: &str = "fuzz";

/// Largest total of decoded bytes (all frames, both channels) the harness decodes. A package may
/// legitimately declare planes of up to `Limits::max_voxels` voxels (a few bytes of zstd can
/// claim gigabytes of zeros); such an input is opened and read, but its chunks are not decoded,
/// which is what a caller with a smaller voxel limit would do.
pub const MAX_DECODE_BYTES: u64 = 64 << 20;

/// What one attempt did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// `from_bytes` refused the input with this message.
    Refused(String),
    /// The package opened; `decoded` is false when its frames exceed [`MAX_DECODE_BYTES`].
    Opened {
        decoded: bool,
        damaged_chunks: usize,
        intact: bool,
    },
}

/// Both attempts on one input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Report {
    pub as_given: Outcome,
    /// `None` when the input is not recognisably a package or fixing changed nothing.
    pub checksums_fixed: Option<Outcome>,
}

/// Run the whole harness on `data`. Panics only when the reader misbehaves.
pub fn exercise(data: &[u8]) -> Report {
    let as_given = exercise_one(data.to_vec());
    let checksums_fixed = fix_checksums(data).filter(|f| f != data).map(exercise_one);
    Report {
        as_given,
        checksums_fixed,
    }
}

/// Open `bytes` and read everything the package exposes.
pub fn exercise_one(bytes: Vec<u8>) -> Outcome {
    let pkg = match Package::from_bytes(bytes, NAME) {
        Ok(p) => p,
        Err(e) => {
            let msg = e.to_string();
            assert!(
                msg.starts_with(NAME),
                "error message does not name the input: {msg}"
            );
            return Outcome::Refused(msg);
        }
    };
    let meta = pkg.meta();
    let n = pkg.frames();
    let channels = meta.channels.len();
    let cpp = pkg.chunks_per_plane();
    assert_eq!(pkg.records().len(), n * channels * cpp);
    assert_eq!(pkg.dims().iter().product::<usize>(), pkg.voxels());

    let d = pkg.distances();
    assert_eq!(d.len(), n * n);
    for i in 0..n {
        for j in 0..n {
            assert_eq!(pkg.distance(i, j).to_bits(), d[i * n + j].to_bits());
        }
    }
    let t = pkg.transitions();
    assert_eq!(t.rows.len(), n);
    for row in &t.rows {
        assert_eq!(row.targets.len(), row.probs.len());
        assert!(row.targets.iter().all(|&j| (j as usize) < n));
    }
    if let Some(s) = pkg.summaries() {
        assert_eq!(s.len(), n);
    }
    // An opened package is playable: the playback contract holds, and inspect (which computes the
    // stationary distribution of the decision chain) works on it.
    let m = meta.interval as usize;
    assert_eq!(cloudloop_format::playback::check_table(t, n, m), Ok(()));
    let seg = cloudloop_format::Inspection::of(&pkg)
        .transitions
        .expected_segment_length;
    assert!(
        seg >= m as f64 * (1.0 - 1e-6),
        "expected segment length {seg} for interval {m}"
    );

    let total = (0..channels).map(|c| pkg.plane_len(c) as u64).sum::<u64>() * n as u64;
    if total > MAX_DECODE_BYTES {
        return Outcome::Opened {
            decoded: false,
            damaged_chunks: 0,
            intact: false,
        };
    }
    let mut dec = Decoder::new().expect("zstd decoder");
    let mut failed = BTreeSet::new();
    let mut chunk = Vec::new();
    let mut plane = Vec::new();
    for f in 0..n {
        for c in 0..channels {
            plane.clear();
            let mut plane_ok = true;
            for k in 0..cpp {
                let ch = pkg.chunk(f, c, k);
                assert_eq!((ch.frame, ch.channel, ch.index), (f, c, k));
                assert!(ch.z0 < ch.z1 && ch.z1 <= pkg.dims()[2]);
                assert_eq!(ch.stored.len(), ch.record.stored_len as usize);
                chunk.clear();
                chunk.resize(ch.record.raw_len as usize, 0);
                match ch.decode(&mut dec, &mut chunk) {
                    Ok(()) => plane.extend_from_slice(&chunk),
                    Err(e) => {
                        let msg = e.to_string();
                        assert!(msg.starts_with(NAME), "{msg}");
                        failed.insert(ch.describe());
                        plane_ok = false;
                    }
                }
            }
            if plane_ok {
                assert_eq!(plane.len(), pkg.plane_len(c));
                // The zero-copy view, where there is one, shows the same bytes.
                if let Some(view) = pkg.plane_bytes(f, c) {
                    assert!(view == plane.as_slice(), "plane_bytes differs from decode");
                }
            }
            let mut whole = vec![0u8; pkg.plane_len(c)];
            let r = pkg.decode_plane(&mut dec, f, c, &mut whole);
            assert_eq!(
                r.is_ok(),
                plane_ok,
                "decode_plane disagrees with chunk decode"
            );
            if plane_ok {
                assert!(whole == plane, "decode_plane differs from chunk decode");
            }
        }
    }
    let rep = pkg.verify().expect("verify of an in-memory package");
    assert_eq!(rep.chunks_checked, pkg.records().len());
    assert_eq!(rep.bytes_checked, pkg.file_len());
    let reported: BTreeSet<String> = rep
        .damage
        .iter()
        .filter(|d| d.what.starts_with("frame "))
        .map(|d| d.what.clone())
        .collect();
    assert_eq!(
        reported, failed,
        "verify and decode disagree on damaged chunks"
    );
    Outcome::Opened {
        decoded: true,
        damaged_chunks: failed.len(),
        intact: rep.is_intact(),
    }
}

fn u32_at(b: &[u8], at: u64) -> Option<u32> {
    let at = usize::try_from(at).ok()?;
    Some(u32::from_le_bytes(
        b.get(at..at.checked_add(4)?)?.try_into().ok()?,
    ))
}

fn u64_at(b: &[u8], at: u64) -> Option<u64> {
    let at = usize::try_from(at).ok()?;
    Some(u64::from_le_bytes(
        b.get(at..at.checked_add(8)?)?.try_into().ok()?,
    ))
}

fn put_u32(b: &mut [u8], at: u64, v: u32) {
    if let Some(s) = usize::try_from(at)
        .ok()
        .and_then(|a| b.get_mut(a..a.checked_add(4)?))
    {
        s.copy_from_slice(&v.to_le_bytes());
    }
}

fn span(b: &[u8], offset: u64, len: u64) -> Option<&[u8]> {
    let o = usize::try_from(offset).ok()?;
    let l = usize::try_from(len).ok()?;
    b.get(o..o.checked_add(l)?)
}

/// Recompute every checksum of a package-shaped input, and set the declared file length to the
/// real one, so that the reader looks past them. `None` when there is no header to fix.
/// Tolerant of any garbage: whatever is out of bounds is left as it is.
pub fn fix_checksums(data: &[u8]) -> Option<Vec<u8>> {
    if data.len() < HEADER_LEN || data[..8] != MAGIC {
        return None;
    }
    let mut b = data.to_vec();
    let len = b.len() as u64;
    let hl = u32_at(&b, 12)? as usize;
    if hl < HEADER_LEN || hl > b.len() {
        return None;
    }
    b[16..24].copy_from_slice(&len.to_le_bytes());
    let table_offset = u64_at(&b, 24)?;
    let count = u32_at(&b, 32)? as u64;
    let el = u32_at(&b, 36)? as u64;
    if el < SECTION_ENTRY_LEN as u64 || count > 4096 {
        return None;
    }
    let table_len = count.checked_mul(el)?;
    span(&b, table_offset, table_len)?;
    // (entry position, kind, flags, offset, length)
    let entries: Vec<(u64, [u8; 4], u32, u64, u64)> = (0..count)
        .filter_map(|i| {
            let at = table_offset + i * el;
            let k: [u8; 4] = span(&b, at, 4)?.try_into().ok()?;
            Some((
                at,
                k,
                u32_at(&b, at + 4)?,
                u64_at(&b, at + 8)?,
                u64_at(&b, at + 16)?,
            ))
        })
        .collect();
    // Chunk checksums first: they live inside FIDX, whose own checksum comes next.
    for &(_, k, _, offset, length) in &entries {
        if k == kind::FIDX && span(&b, offset, length).is_some() {
            let records = length / CHUNK_RECORD_LEN as u64;
            for r in 0..records {
                let at = offset + r * CHUNK_RECORD_LEN as u64;
                let (Some(o), Some(l)) = (u64_at(&b, at), u32_at(&b, at + 8)) else {
                    continue;
                };
                if let Some(stored) = span(&b, o, l as u64) {
                    let crc = crc32fast::hash(stored);
                    put_u32(&mut b, at + 16, crc);
                }
            }
        }
    }
    for &(at, _, flags, offset, length) in &entries {
        if flags & SECTION_FLAG_CHUNKED == 0 {
            if let Some(s) = span(&b, offset, length) {
                let crc = crc32fast::hash(s);
                put_u32(&mut b, at + 24, crc);
            }
        }
    }
    let table_crc = crc32fast::hash(span(&b, table_offset, table_len)?);
    put_u32(&mut b, 44, table_crc);
    let header_crc = crc32fast::hash(&b[..hl - 4]);
    put_u32(&mut b, hl as u64 - 4, header_crc);
    Some(b)
}
