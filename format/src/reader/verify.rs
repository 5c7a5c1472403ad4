//! [`Package::verify`]: every checksum of the file, every chunk decoded, every padding byte.

use crate::error::{Error, Result};
use crate::layout::SECTION_FLAG_CHUNKED;

use super::{Decoder, Package};

/// One damaged place found by [`Package::verify`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// Section, or frame / channel / chunk.
    pub what: String,
    pub offset: u64,
    pub end: u64,
    pub reason: String,
}

/// Result of [`Package::verify`].
#[derive(Debug, Clone, Default)]
pub struct VerifyReport {
    pub sections_checked: usize,
    pub chunks_checked: usize,
    pub bytes_checked: u64,
    pub damage: Vec<Damage>,
}

impl VerifyReport {
    pub fn is_intact(&self) -> bool {
        self.damage.is_empty()
    }
}

impl Package {
    /// Check every checksum and decode every chunk: a single changed byte anywhere in the file is
    /// reported with the section or frame/channel/chunk it falls in.
    pub fn verify(&self) -> Result<VerifyReport> {
        self.check_length()?;
        let b = self.storage.bytes();
        let mut rep = VerifyReport::default();
        let hl = self.header.header_len as u64;
        if crc32fast::hash(&b[..hl as usize - 4]) != crate::layout::u32_at(b, hl as usize - 4) {
            rep.damage.push(Damage {
                what: "header".into(),
                offset: 0,
                end: hl,
                reason: "checksum mismatch".into(),
            });
        }
        let tab_end = self.header.table_offset
            + self.header.table_count as u64 * self.header.table_entry_len as u64;
        if crc32fast::hash(&b[self.header.table_offset as usize..tab_end as usize])
            != self.header.table_crc
        {
            rep.damage.push(Damage {
                what: "section table".into(),
                offset: self.header.table_offset,
                end: tab_end,
                reason: "checksum mismatch".into(),
            });
        }
        let mut covered: Vec<(u64, u64)> = vec![(0, hl), (self.header.table_offset, tab_end)];
        for s in &self.sections {
            if s.flags & SECTION_FLAG_CHUNKED != 0 {
                continue;
            }
            rep.sections_checked += 1;
            let end = s.offset + s.length;
            covered.push((s.offset, end));
            if crc32fast::hash(&b[s.offset as usize..end as usize]) != s.crc {
                rep.damage.push(Damage {
                    what: format!("section {}", s.kind_name()),
                    offset: s.offset,
                    end,
                    reason: "checksum mismatch".into(),
                });
            }
        }
        // Eq. 1's invariants of the distance matrix (O(n²), hence here and not at open).
        // Attenuation L in [0, 1] needs no pass: codes are unsigned and the scale check at open
        // bounds the top code's value by 1.
        let n = self.frames();
        let d = self.distances();
        if d.len() == n * n {
            if let Some((i, j, reason)) = crate::validate::distance_matrix_fault(&d, n) {
                let at = self.dist.offset + ((i * n + j) * 8) as u64;
                rep.damage.push(Damage {
                    what: "section DIST".into(),
                    offset: at,
                    end: at + 8,
                    reason,
                });
            }
        }
        let mut dec = Decoder::new().map_err(|source| Error::Io {
            path: self.path.clone(),
            action: "cannot create a zstd decoder",
            source,
        })?;
        let mut scratch = Vec::new();
        for f in 0..self.frames() {
            for c in 0..self.meta.channels.len() {
                for k in 0..self.chunks_per_plane() {
                    let ch = self.chunk(f, c, k);
                    let (o, e) = (
                        ch.record.offset,
                        ch.record.offset + ch.record.stored_len as u64,
                    );
                    covered.push((o, e));
                    scratch.resize(ch.record.raw_len as usize, 0);
                    rep.chunks_checked += 1;
                    if let Err(err) = ch.decode(&mut dec, &mut scratch) {
                        rep.damage.push(Damage {
                            what: ch.describe(),
                            offset: o,
                            end: e,
                            reason: err.to_string(),
                        });
                    }
                }
            }
        }
        // Every other byte (padding) is covered by the gap checksum.
        covered.sort_unstable();
        let mut gap = crc32fast::Hasher::new();
        let mut at = 0u64;
        for (o, e) in covered {
            if o > at {
                gap.update(&b[at as usize..o as usize]);
            }
            at = at.max(e);
        }
        gap.update(&b[at as usize..]);
        if gap.finalize() != self.header.gap_crc {
            rep.damage.push(Damage {
                what: "padding between sections and frames".into(),
                offset: 0,
                end: self.header.file_len,
                reason: "gap checksum mismatch".into(),
            });
        }
        rep.bytes_checked = self.header.file_len;
        Ok(rep)
    }
}
