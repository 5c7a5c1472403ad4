//! Validation of a whole package before anything is handed out, in named steps:
//! [`header`](Parser::header), [`section_table`](Parser::section_table),
//! [`section_checksums`](Parser::section_checksums), [`metadata`](Parser::metadata),
//! [`chunk_index`](Parser::chunk_index), [`distances`](Parser::distances),
//! [`transitions`](Parser::transitions), [`summaries`](Parser::summaries).

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::layout::{
    kind, kind_name, u16_at, u32_at, ChunkRecord, Codec, Header, SectionEntry, CHUNK_RECORD_LEN,
    HEADER_LEN, MAGIC, SECTION_ENTRY_LEN, SECTION_FLAG_CHUNKED, VERSION_MAJOR,
};
use crate::meta::{FrameSummary, Metadata, TransitionTable};
use crate::validate::{self, Limits};

use super::mmap::Storage;
use super::stamp::{Checked, Stamp};
use super::Package;

/// The bytes being validated, their name for messages, and the reader's limits.
struct Parser<'a> {
    path: &'a Path,
    b: &'a [u8],
    limits: &'a Limits,
}

impl Package {
    pub(super) fn parse(
        path: PathBuf,
        storage: Storage,
        file: Option<(File, Stamp)>,
        limits: &Limits,
    ) -> Result<Package> {
        let p = Parser {
            path: &path,
            b: storage.bytes(),
            limits,
        };
        let header = p.header()?;
        let sections = p.section_table(&header)?;
        p.section_checksums(&sections)?;
        let meta = p.metadata(&sections, header.version_minor)?;
        let (data, records) = p.chunk_index(&sections, &meta)?;
        let dist = p.distances(&sections, &meta)?;
        let transitions = p.transitions(&sections, &meta)?;
        let summaries = p.summaries(&sections, &meta)?;
        let (file, stamp) = file.unzip();
        let checked = Checked::new(records.len(), stamp.as_ref());
        Ok(Package {
            path,
            storage,
            file,
            checked,
            header,
            sections,
            meta,
            transitions,
            summaries,
            records,
            dist,
            data,
        })
    }
}

impl Parser<'_> {
    fn bad(&self, section: &str, offset: u64, reason: String) -> Error {
        Error::Malformed {
            path: self.path.to_path_buf(),
            section: section.to_string(),
            offset,
            reason,
        }
    }

    fn checksum(&self, what: String, offset: u64, end: u64) -> Error {
        Error::Checksum {
            path: self.path.to_path_buf(),
            what,
            offset,
            end,
        }
    }

    fn len(&self) -> u64 {
        self.b.len() as u64
    }

    fn slice(&self, s: &SectionEntry) -> &[u8] {
        &self.b[s.offset as usize..(s.offset + s.length) as usize]
    }

    fn find(&self, sections: &[SectionEntry], k: [u8; 4]) -> Option<SectionEntry> {
        sections.iter().copied().find(|s| s.kind == k)
    }

    fn need(&self, sections: &[SectionEntry], k: [u8; 4]) -> Result<SectionEntry> {
        self.find(sections, k)
            .ok_or_else(|| self.bad(&kind_name(k), 0, "section missing".into()))
    }

    /// A serde-encoded section must fit [`Limits::max_encoded_section`] before it is decoded.
    fn decode_limit(&self, s: &SectionEntry) -> Result<()> {
        if s.length > self.limits.max_encoded_section {
            return Err(Error::Limits {
                path: self.path.to_path_buf(),
                what: "encoded section length",
                value: s.length,
                limit: self.limits.max_encoded_section,
            });
        }
        Ok(())
    }

    /// Magic, major version, header length, header checksum, declared file length.
    fn header(&self) -> Result<Header> {
        let (b, len) = (self.b, self.len());
        if b.len() < 12 || b[0..8] != MAGIC {
            return Err(self.bad(
                "header",
                0,
                if b.len() < 8 {
                    format!("file is {len} bytes, too short for a package")
                } else {
                    "not a cloudloop package (bad magic)".into()
                },
            ));
        }
        let major = u16_at(b, 8);
        let minor = u16_at(b, 10);
        if major != VERSION_MAJOR {
            return Err(Error::UnsupportedVersion {
                path: self.path.to_path_buf(),
                major,
                minor,
                supported: VERSION_MAJOR,
            });
        }
        if b.len() < HEADER_LEN {
            return Err(self.bad(
                "header",
                0,
                format!("file is {len} bytes, shorter than the header"),
            ));
        }
        let header = Header::decode_fields(b);
        let hl = header.header_len as usize;
        if hl < HEADER_LEN || hl > b.len() {
            return Err(self.bad("header", 12, format!("header length {hl} out of range")));
        }
        if crc32fast::hash(&b[..hl - 4]) != u32_at(b, hl - 4) {
            return Err(self.checksum("header".into(), 0, hl as u64));
        }
        if header.file_len != len {
            return Err(self.bad(
                "header",
                16,
                format!(
                    "file is {len} bytes but the header declares {} (truncated or extended)",
                    header.file_len
                ),
            ));
        }
        Ok(header)
    }

    /// The section table: bounds, checksum, every entry in bounds, no duplicate kind, no overlap.
    fn section_table(&self, header: &Header) -> Result<Vec<SectionEntry>> {
        let (len, hl) = (self.len(), header.header_len as u64);
        let el = header.table_entry_len as u64;
        if el < SECTION_ENTRY_LEN as u64 || header.table_count > 4096 {
            return Err(self.bad(
                "section table",
                header.table_offset,
                format!("{} entries of {el} bytes", header.table_count),
            ));
        }
        let table_end = (header.table_count as u64)
            .checked_mul(el)
            .and_then(|t| t.checked_add(header.table_offset))
            .filter(|&e| e <= len && header.table_offset >= hl)
            .ok_or_else(|| {
                self.bad("section table", header.table_offset, "out of bounds".into())
            })?;
        let table = &self.b[header.table_offset as usize..table_end as usize];
        if crc32fast::hash(table) != header.table_crc {
            return Err(self.checksum("section table".into(), header.table_offset, table_end));
        }
        let mut sections = Vec::with_capacity(header.table_count as usize);
        for e in table.chunks_exact(el as usize) {
            let s = SectionEntry::decode(e);
            let end = s.offset.checked_add(s.length).filter(|&e| e <= len);
            if end.is_none() || s.offset < hl {
                return Err(self.bad(&s.kind_name(), s.offset, "section out of bounds".into()));
            }
            if sections.iter().any(|o: &SectionEntry| o.kind == s.kind) {
                return Err(self.bad(&s.kind_name(), s.offset, "duplicate section".into()));
            }
            sections.push(s);
        }
        // Sections must not overlap each other or the table.
        let mut spans: Vec<(u64, u64, String)> = sections
            .iter()
            .map(|s| (s.offset, s.offset + s.length, s.kind_name()))
            .collect();
        spans.push((header.table_offset, table_end, "section table".into()));
        spans.sort();
        for w in spans.windows(2) {
            if w[1].0 < w[0].1 {
                return Err(self.bad(&w[1].2, w[1].0, format!("overlaps {}", w[0].2)));
            }
        }
        Ok(sections)
    }

    /// Every section's checksum, except the chunked frame data (covered by chunk checksums).
    /// Sections of kinds this version does not know are checked and otherwise skipped.
    fn section_checksums(&self, sections: &[SectionEntry]) -> Result<()> {
        for s in sections {
            if s.flags & SECTION_FLAG_CHUNKED == 0 {
                if crc32fast::hash(self.slice(s)) != s.crc {
                    return Err(self.checksum(
                        format!("section {}", s.kind_name()),
                        s.offset,
                        s.offset + s.length,
                    ));
                }
            } else if s.kind != kind::DATA {
                return Err(self.bad(&s.kind_name(), s.offset, "unexpected chunked flag".into()));
            }
        }
        Ok(())
    }

    /// Decode `META` by the layout of the file's minor version, and validate it.
    fn metadata(&self, sections: &[SectionEntry], minor: u16) -> Result<Metadata> {
        let ms = self.need(sections, kind::META)?;
        self.decode_limit(&ms)?;
        let meta = Metadata::decode(self.slice(&ms), minor)
            .map_err(|e| self.bad("META", ms.offset, format!("cannot decode metadata: {e}")))?;
        validate::metadata_with(
            self.path,
            &meta,
            self.limits,
            validate::At::Section(ms.offset),
        )?;
        Ok(meta)
    }

    /// `DATA` and `FIDX`: one record per frame, channel and chunk, each with the raw length the
    /// grid implies, its stored bytes inside the frame data and in file order.
    fn chunk_index(
        &self,
        sections: &[SectionEntry],
        meta: &Metadata,
    ) -> Result<(SectionEntry, Vec<ChunkRecord>)> {
        let n = meta.frames as usize;
        let data = self.need(sections, kind::DATA)?;
        if data.flags & SECTION_FLAG_CHUNKED == 0 {
            return Err(self.bad("DATA", data.offset, "frame data must be chunked".into()));
        }
        let fi = self.need(sections, kind::FIDX)?;
        let cpp = meta.chunks_per_plane() as u64;
        let channels = meta.channels.len() as u64;
        let want = (n as u64)
            .checked_mul(channels * cpp)
            .and_then(|r| r.checked_mul(CHUNK_RECORD_LEN as u64));
        if want != Some(fi.length) {
            return Err(self.bad(
                "FIDX",
                fi.offset,
                format!(
                    "chunk index is {} bytes, expected {n} frames × {channels} channels × {cpp} chunks × {CHUNK_RECORD_LEN}",
                    fi.length
                ),
            ));
        }
        let mut records = Vec::with_capacity((fi.length / CHUNK_RECORD_LEN as u64) as usize);
        let data_end = data.offset + data.length;
        let mut prev_end = data.offset;
        for (r, rb) in self.slice(&fi).chunks_exact(CHUNK_RECORD_LEN).enumerate() {
            let rec = ChunkRecord::decode(rb);
            let k = r % cpp as usize;
            let c = (r / cpp as usize) % channels as usize;
            let f = r / (cpp as usize * channels as usize);
            let what = format!("frame {f} {} chunk {k}", meta.channels[c].kind.name());
            let at = fi.offset + (r * CHUNK_RECORD_LEN) as u64;
            if !ChunkRecord::reserved_ok(rb) {
                return Err(self.bad("FIDX", at, format!("{what}: reserved bytes not zero")));
            }
            let expect = validate::chunk_raw_len(meta, c, k);
            if rec.raw_len as u64 != expect {
                return Err(self.bad(
                    "FIDX",
                    at,
                    format!(
                        "{what}: raw length {} but the grid implies {expect}",
                        rec.raw_len
                    ),
                ));
            }
            if rec.codec == Codec::Raw && rec.stored_len != rec.raw_len {
                return Err(self.bad(
                    "FIDX",
                    at,
                    format!("{what}: raw chunk with stored length ≠ raw length"),
                ));
            }
            match rec.offset.checked_add(rec.stored_len as u64) {
                Some(e) if rec.offset >= prev_end && e <= data_end => prev_end = e,
                _ => {
                    return Err(self.bad(
                        "FIDX",
                        at,
                        format!(
                            "{what}: bytes {}..+{} outside the frame data or out of order",
                            rec.offset, rec.stored_len
                        ),
                    ))
                }
            }
            records.push(rec);
        }
        Ok((data, records))
    }

    /// `DIST`: n × n little-endian f64.
    fn distances(&self, sections: &[SectionEntry], meta: &Metadata) -> Result<SectionEntry> {
        let n = meta.frames as u64;
        let dist = self.need(sections, kind::DIST)?;
        if Some(dist.length) != n.checked_mul(n).and_then(|x| x.checked_mul(8)) {
            return Err(self.bad(
                "DIST",
                dist.offset,
                format!(
                    "distance matrix is {} bytes, expected {n}×{n}×8",
                    dist.length
                ),
            ));
        }
        Ok(dist)
    }

    /// `TRAN`, checked against the playback contract ([`crate::playback::check_table`]).
    fn transitions(&self, sections: &[SectionEntry], meta: &Metadata) -> Result<TransitionTable> {
        let ts = self.need(sections, kind::TRAN)?;
        self.decode_limit(&ts)?;
        let t: TransitionTable = postcard::from_bytes(self.slice(&ts))
            .map_err(|e| self.bad("TRAN", ts.offset, format!("cannot decode transitions: {e}")))?;
        crate::playback::check_table(&t, meta.frames as usize, meta.interval as usize)
            .map_err(|e| self.bad("TRAN", ts.offset, e.to_string()))?;
        Ok(t)
    }

    /// `SUMM` (optional): one summary per frame.
    fn summaries(
        &self,
        sections: &[SectionEntry],
        meta: &Metadata,
    ) -> Result<Option<Vec<FrameSummary>>> {
        let n = meta.frames as usize;
        let Some(s) = self.find(sections, kind::SUMM) else {
            return Ok(None);
        };
        self.decode_limit(&s)?;
        let v: Vec<FrameSummary> = postcard::from_bytes(self.slice(&s))
            .map_err(|e| self.bad("SUMM", s.offset, format!("cannot decode summaries: {e}")))?;
        if v.len() != n {
            return Err(self.bad(
                "SUMM",
                s.offset,
                format!("{} summaries for {n} frames", v.len()),
            ));
        }
        Ok(Some(v))
    }
}
