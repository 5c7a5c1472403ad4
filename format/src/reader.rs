//! Validated, memory-mapped package reader.
//!
//! [`Package::open`] maps the file and validates the header, the section table, every offset and
//! length (checked arithmetic), the metadata, transition table and chunk index (their checksums
//! included) before anything is handed out. After that, accessors return borrowed views that
//! cannot fail; decoding a chunk checks its checksum and bounds decompression by the length the
//! index declares (itself bounded by the grid dimensions and [`Limits`]). [`Package::verify`]
//! checks every byte of the file.

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::layout::{
    kind, kind_name, u64_at, ChunkRecord, Codec, Header, SectionEntry, CHUNK_RECORD_LEN,
    HEADER_LEN, MAGIC, SECTION_ENTRY_LEN, SECTION_FLAG_CHUNKED, VERSION_MAJOR,
};
use crate::meta::{FrameSummary, Metadata, TransitionTable};
use crate::validate::{self, Limits};

/// How the reader holds the file's bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ReadMode {
    /// Memory-map the file (default): nothing is loaded until it is touched.
    #[default]
    Map,
    /// Read the whole file into memory: immune to the file changing on disk, costs its size in RAM.
    Read,
}

/// Options for [`Package::open_with`].
#[derive(Debug, Clone, Copy, Default)]
pub struct OpenOptions {
    pub mode: ReadMode,
    pub limits: Limits,
}

#[derive(Debug)]
enum Storage {
    Map(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl Storage {
    fn bytes(&self) -> &[u8] {
        match self {
            Storage::Map(m) => m,
            Storage::Owned(v) => v,
        }
    }
}

/// Map `file` read-only.
///
/// # Safety
///
/// This is the one `unsafe` operation of cloudloop. A memory map is only sound while no one
/// modifies the mapped file. If another process truncates the file while it is mapped, touching
/// a page past the new end raises SIGBUS and kills the process; if it rewrites bytes in place,
/// the reader sees them change underneath it. The package reader mitigates this as follows:
/// replacing a package by rename (what the bake does) is harmless, because the map keeps the old
/// inode alive; in-place modification is detected by the chunk checksums on decode; truncation
/// is detected by [`Package::check_unchanged`] (one `fstat`), which the player calls before
/// decoding each frame. Callers that cannot rule out in-place truncation between that check and
/// the decode use [`ReadMode::Read`].
fn map_file(file: &File) -> std::io::Result<memmap2::Mmap> {
    // SAFETY: read-only private map of a regular file; the hazards of concurrent modification
    // are documented above and handled by `check_unchanged`, checksums, and `ReadMode::Read`.
    unsafe { memmap2::Mmap::map(file) }
}

/// An open, validated package.
#[derive(Debug)]
pub struct Package {
    path: PathBuf,
    storage: Storage,
    file: Option<File>,
    header: Header,
    sections: Vec<SectionEntry>,
    meta: Metadata,
    transitions: TransitionTable,
    summaries: Option<Vec<FrameSummary>>,
    records: Vec<ChunkRecord>,
    dist: SectionEntry,
    data: SectionEntry,
}

/// A borrowed view of one chunk's stored bytes.
#[derive(Debug, Clone, Copy)]
pub struct Chunk<'a> {
    path: &'a Path,
    pub frame: usize,
    pub channel: usize,
    pub index: usize,
    /// Slice range `[z0, z1)` this chunk covers.
    pub z0: usize,
    pub z1: usize,
    pub record: ChunkRecord,
    /// The stored (possibly compressed) bytes, borrowed from the map.
    pub stored: &'a [u8],
}

/// A reusable zstd decompression context: keep one per thread so decoding allocates nothing.
pub struct Decoder {
    zstd: zstd::bulk::Decompressor<'static>,
}

impl std::fmt::Debug for Decoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Decoder")
    }
}

impl Decoder {
    pub fn new() -> std::io::Result<Decoder> {
        Ok(Decoder {
            zstd: zstd::bulk::Decompressor::new()?,
        })
    }
}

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

/// Channel name for messages.
pub fn channel_name(c: usize) -> &'static str {
    match c {
        0 => "density",
        1 => "attenuation",
        _ => "channel",
    }
}

impl Package {
    /// Map and validate the package at `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<Package> {
        Package::open_with(path, OpenOptions::default())
    }

    /// Open with explicit [`ReadMode`] and [`Limits`].
    pub fn open_with(path: impl AsRef<Path>, opts: OpenOptions) -> Result<Package> {
        let path = path.as_ref().to_path_buf();
        let io = |action: &'static str| {
            let path = path.clone();
            move |source| Error::Io {
                path,
                action,
                source,
            }
        };
        let file = File::open(&path).map_err(io("cannot open package"))?;
        let md = file.metadata().map_err(io("cannot stat package"))?;
        if !md.is_file() {
            return Err(Error::Invalid {
                path,
                reason: "not a regular file".into(),
            });
        }
        let storage = match opts.mode {
            ReadMode::Map if md.len() > 0 => {
                Storage::Map(map_file(&file).map_err(io("cannot map package"))?)
            }
            _ => Storage::Owned(std::fs::read(&path).map_err(io("cannot read package"))?),
        };
        let keep = matches!(storage, Storage::Map(_)).then_some(file);
        Package::parse(path, storage, keep, &opts.limits)
    }

    /// Validate a package held in memory (used by the fuzzer and by tests). `name` appears in
    /// error messages in place of a path.
    pub fn from_bytes(bytes: Vec<u8>, name: &str) -> Result<Package> {
        Package::parse(
            PathBuf::from(name),
            Storage::Owned(bytes),
            None,
            &Limits::default(),
        )
    }

    fn parse(
        path: PathBuf,
        storage: Storage,
        file: Option<File>,
        limits: &Limits,
    ) -> Result<Package> {
        let b = storage.bytes();
        let len = b.len() as u64;
        let bad = |section: &str, offset: u64, reason: String| Error::Malformed {
            path: path.clone(),
            section: section.to_string(),
            offset,
            reason,
        };
        // Header.
        if b.len() < 12 || b[0..8] != MAGIC {
            return Err(bad(
                "header",
                0,
                if b.len() < 8 {
                    format!("file is {len} bytes, too short for a package")
                } else {
                    "not a cloudloop package (bad magic)".into()
                },
            ));
        }
        let major = crate::layout::u16_at(b, 8);
        let minor = crate::layout::u16_at(b, 10);
        if major != VERSION_MAJOR {
            return Err(Error::UnsupportedVersion {
                path: path.clone(),
                major,
                minor,
                supported: VERSION_MAJOR,
            });
        }
        if b.len() < HEADER_LEN {
            return Err(bad(
                "header",
                0,
                format!("file is {len} bytes, shorter than the header"),
            ));
        }
        let header = Header::decode_fields(b);
        let hl = header.header_len as usize;
        if hl < HEADER_LEN || hl > b.len() {
            return Err(bad(
                "header",
                12,
                format!("header length {hl} out of range"),
            ));
        }
        let stored_crc = crate::layout::u32_at(b, hl - 4);
        if crc32fast::hash(&b[..hl - 4]) != stored_crc {
            return Err(Error::Checksum {
                path: path.clone(),
                what: "header".into(),
                offset: 0,
                end: hl as u64,
            });
        }
        if header.file_len != len {
            return Err(bad(
                "header",
                16,
                format!(
                    "file is {len} bytes but the header declares {} (truncated or extended)",
                    header.file_len
                ),
            ));
        }
        // Section table.
        let el = header.table_entry_len as u64;
        if el < SECTION_ENTRY_LEN as u64 || header.table_count > 4096 {
            return Err(bad(
                "section table",
                header.table_offset,
                format!("{} entries of {el} bytes", header.table_count),
            ));
        }
        let table_end = (header.table_count as u64)
            .checked_mul(el)
            .and_then(|t| t.checked_add(header.table_offset))
            .filter(|&e| e <= len && header.table_offset >= hl as u64)
            .ok_or_else(|| bad("section table", header.table_offset, "out of bounds".into()))?;
        let table = &b[header.table_offset as usize..table_end as usize];
        if crc32fast::hash(table) != header.table_crc {
            return Err(Error::Checksum {
                path: path.clone(),
                what: "section table".into(),
                offset: header.table_offset,
                end: table_end,
            });
        }
        let mut sections = Vec::with_capacity(header.table_count as usize);
        for e in table.chunks_exact(el as usize) {
            let s = SectionEntry::decode(e);
            let end = s.offset.checked_add(s.length).filter(|&e| e <= len);
            if end.is_none() || s.offset < hl as u64 {
                return Err(bad(
                    &s.kind_name(),
                    s.offset,
                    "section out of bounds".into(),
                ));
            }
            if sections.iter().any(|o: &SectionEntry| o.kind == s.kind) {
                return Err(bad(&s.kind_name(), s.offset, "duplicate section".into()));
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
                return Err(bad(&w[1].2, w[1].0, format!("overlaps {}", w[0].2)));
            }
        }
        let find = |k: [u8; 4]| sections.iter().copied().find(|s| s.kind == k);
        let need =
            |k: [u8; 4]| find(k).ok_or_else(|| bad(&kind_name(k), 0, "section missing".into()));
        for s in &sections {
            if s.flags & SECTION_FLAG_CHUNKED == 0 {
                let bytes = &b[s.offset as usize..(s.offset + s.length) as usize];
                if crc32fast::hash(bytes) != s.crc {
                    return Err(Error::Checksum {
                        path: path.clone(),
                        what: format!("section {}", s.kind_name()),
                        offset: s.offset,
                        end: s.offset + s.length,
                    });
                }
            } else if s.kind != kind::DATA {
                return Err(bad(
                    &s.kind_name(),
                    s.offset,
                    "unexpected chunked flag".into(),
                ));
            }
        }
        let slice = |s: &SectionEntry| &b[s.offset as usize..(s.offset + s.length) as usize];
        let decode_limit = |s: &SectionEntry| {
            if s.length > limits.max_encoded_section {
                Err(Error::Limits {
                    path: path.clone(),
                    what: "encoded section length",
                    value: s.length,
                    limit: limits.max_encoded_section,
                })
            } else {
                Ok(())
            }
        };
        // Metadata.
        let ms = need(kind::META)?;
        decode_limit(&ms)?;
        let meta: Metadata = postcard::from_bytes(slice(&ms))
            .map_err(|e| bad("META", ms.offset, format!("cannot decode metadata: {e}")))?;
        validate::metadata_with(&path, &meta, limits)?;
        let n = meta.frames as usize;
        // Data and chunk index.
        let data = need(kind::DATA)?;
        if data.flags & SECTION_FLAG_CHUNKED == 0 {
            return Err(bad(
                "DATA",
                data.offset,
                "frame data must be chunked".into(),
            ));
        }
        let fi = need(kind::FIDX)?;
        let cpp = meta.chunks_per_plane() as u64;
        let channels = meta.channels.len() as u64;
        let want = (n as u64)
            .checked_mul(channels * cpp)
            .and_then(|r| r.checked_mul(CHUNK_RECORD_LEN as u64));
        if want != Some(fi.length) {
            return Err(bad(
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
        for (r, rb) in slice(&fi).chunks_exact(CHUNK_RECORD_LEN).enumerate() {
            let rec = ChunkRecord::decode(rb);
            let k = r % cpp as usize;
            let c = (r / cpp as usize) % channels as usize;
            let f = r / (cpp as usize * channels as usize);
            let what = format!("frame {f} {} chunk {k}", channel_name(c));
            let at = fi.offset + (r * CHUNK_RECORD_LEN) as u64;
            if !ChunkRecord::reserved_ok(rb) {
                return Err(bad("FIDX", at, format!("{what}: reserved bytes not zero")));
            }
            let expect = validate::chunk_raw_len(&meta, c, k);
            if rec.raw_len as u64 != expect {
                return Err(bad(
                    "FIDX",
                    at,
                    format!(
                        "{what}: raw length {} but the grid implies {expect}",
                        rec.raw_len
                    ),
                ));
            }
            if rec.codec == Codec::Raw && rec.stored_len != rec.raw_len {
                return Err(bad(
                    "FIDX",
                    at,
                    format!("{what}: raw chunk with stored length ≠ raw length"),
                ));
            }
            let end = rec.offset.checked_add(rec.stored_len as u64);
            match end {
                Some(e) if rec.offset >= prev_end && e <= data_end => prev_end = e,
                _ => {
                    return Err(bad(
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
        // Distances.
        let dist = need(kind::DIST)?;
        if Some(dist.length)
            != (n as u64)
                .checked_mul(n as u64)
                .and_then(|x| x.checked_mul(8))
        {
            return Err(bad(
                "DIST",
                dist.offset,
                format!(
                    "distance matrix is {} bytes, expected {n}×{n}×8",
                    dist.length
                ),
            ));
        }
        // Transitions.
        let ts = need(kind::TRAN)?;
        decode_limit(&ts)?;
        let transitions: TransitionTable = postcard::from_bytes(slice(&ts))
            .map_err(|e| bad("TRAN", ts.offset, format!("cannot decode transitions: {e}")))?;
        validate::transitions(&path, &transitions, n, meta.interval as usize)?;
        // Summaries (optional).
        let summaries = match find(kind::SUMM) {
            None => None,
            Some(s) => {
                decode_limit(&s)?;
                let v: Vec<FrameSummary> = postcard::from_bytes(slice(&s))
                    .map_err(|e| bad("SUMM", s.offset, format!("cannot decode summaries: {e}")))?;
                if v.len() != n {
                    return Err(bad(
                        "SUMM",
                        s.offset,
                        format!("{} summaries for {n} frames", v.len()),
                    ));
                }
                Some(v)
            }
        };
        Ok(Package {
            path,
            storage,
            file,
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

    /// The path (or name) the package was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }
    pub fn header(&self) -> &Header {
        &self.header
    }
    pub fn sections(&self) -> &[SectionEntry] {
        &self.sections
    }
    pub fn meta(&self) -> &Metadata {
        &self.meta
    }
    pub fn transitions(&self) -> &TransitionTable {
        &self.transitions
    }
    pub fn summaries(&self) -> Option<&[FrameSummary]> {
        self.summaries.as_deref()
    }
    pub fn frames(&self) -> usize {
        self.meta.frames as usize
    }
    pub fn dims(&self) -> [usize; 3] {
        self.meta.dims.map(|d| d as usize)
    }
    pub fn voxels(&self) -> usize {
        self.meta.voxel_count() as usize
    }
    pub fn file_len(&self) -> u64 {
        self.header.file_len
    }
    /// Bytes of one decoded plane of `channel`.
    pub fn plane_len(&self, channel: usize) -> usize {
        self.voxels() * self.meta.channels[channel].bytes_per_voxel()
    }
    pub fn chunks_per_plane(&self) -> usize {
        self.meta.chunks_per_plane() as usize
    }
    /// Whether the bytes come from a memory map (else they were read into memory).
    pub fn is_mapped(&self) -> bool {
        matches!(self.storage, Storage::Map(_))
    }
    /// The frame-data section.
    pub fn data_section(&self) -> SectionEntry {
        self.data
    }
    /// All chunk records in file order (frame, channel, chunk).
    pub fn records(&self) -> &[ChunkRecord] {
        &self.records
    }

    /// D_ij (eq. 1) as stored. Panics if `i` or `j` ≥ frames (a programmer error).
    pub fn distance(&self, i: usize, j: usize) -> f64 {
        let n = self.frames();
        assert!(
            i < n && j < n,
            "distance({i}, {j}) out of range for {n} frames"
        );
        let at = self.dist.offset as usize + (i * n + j) * 8;
        f64::from_bits(u64_at(self.storage.bytes(), at))
    }

    /// The whole distance matrix, row-major.
    pub fn distances(&self) -> Vec<f64> {
        let s = &self.storage.bytes()[self.dist.offset as usize..][..self.dist.length as usize];
        s.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect()
    }

    fn record_index(&self, frame: usize, channel: usize, k: usize) -> usize {
        let cpp = self.chunks_per_plane();
        assert!(
            frame < self.frames() && channel < self.meta.channels.len() && k < cpp,
            "chunk ({frame}, {channel}, {k}) out of range"
        );
        (frame * self.meta.channels.len() + channel) * cpp + k
    }

    /// Chunk `k` of `channel` of `frame`. Panics on an index out of range (a programmer error:
    /// the ranges are `frames()`, 2 channels, `chunks_per_plane()`).
    pub fn chunk(&self, frame: usize, channel: usize, k: usize) -> Chunk<'_> {
        let rec = self.records[self.record_index(frame, channel, k)];
        let (z0, z1) = validate::chunk_slices(&self.meta, k);
        Chunk {
            path: &self.path,
            frame,
            channel,
            index: k,
            z0,
            z1,
            record: rec,
            stored: &self.storage.bytes()[rec.offset as usize..][..rec.stored_len as usize],
        }
    }

    /// Zero-copy view of a whole decoded plane, when every chunk of it is stored raw and
    /// contiguous (always the case for a `raw` bake). Checksums are not checked here: call
    /// [`Chunk::check`] or [`Package::verify`] where that matters.
    pub fn plane_bytes(&self, frame: usize, channel: usize) -> Option<&[u8]> {
        let first = self.record_index(frame, channel, 0);
        let recs = &self.records[first..first + self.chunks_per_plane()];
        let start = recs[0].offset;
        let mut at = start;
        for r in recs {
            if r.codec != Codec::Raw || r.offset != at {
                return None;
            }
            at += r.stored_len as u64;
        }
        Some(&self.storage.bytes()[start as usize..at as usize])
    }

    /// Decode a whole plane into `out` (length [`Package::plane_len`]), chunk by chunk.
    pub fn decode_plane(
        &self,
        dec: &mut Decoder,
        frame: usize,
        channel: usize,
        out: &mut [u8],
    ) -> Result<()> {
        if out.len() != self.plane_len(channel) {
            return Err(Error::Invalid {
                path: self.path.clone(),
                reason: format!(
                    "plane buffer of {} bytes, need {}",
                    out.len(),
                    self.plane_len(channel)
                ),
            });
        }
        let mut at = 0;
        for k in 0..self.chunks_per_plane() {
            let ch = self.chunk(frame, channel, k);
            let n = ch.record.raw_len as usize;
            ch.decode(dec, &mut out[at..at + n])?;
            at += n;
        }
        Ok(())
    }

    /// Check that the file still has the length it had at open (one `fstat`). See the safety
    /// notes on mapping: this is what keeps an in-place truncation from killing the process.
    pub fn check_unchanged(&self) -> Result<()> {
        if let Some(f) = &self.file {
            let len = f
                .metadata()
                .map_err(|source| Error::Io {
                    path: self.path.clone(),
                    action: "cannot stat package",
                    source,
                })?
                .len();
            if len != self.header.file_len {
                return Err(Error::Changed {
                    path: self.path.clone(),
                    reason: format!("length {} is now {len}", self.header.file_len),
                });
            }
        }
        Ok(())
    }

    /// Check every checksum and decode every chunk: a single changed byte anywhere in the file is
    /// reported with the section or frame/channel/chunk it falls in.
    pub fn verify(&self) -> Result<VerifyReport> {
        self.check_unchanged()?;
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

impl Chunk<'_> {
    /// "frame F density chunk K", for messages.
    pub fn describe(&self) -> String {
        format!(
            "frame {} {} chunk {}",
            self.frame,
            channel_name(self.channel),
            self.index
        )
    }

    /// Check the stored bytes against the index checksum.
    pub fn check(&self) -> Result<()> {
        if crc32fast::hash(self.stored) != self.record.crc {
            return Err(Error::Checksum {
                path: self.path.to_path_buf(),
                what: self.describe(),
                offset: self.record.offset,
                end: self.record.offset + self.record.stored_len as u64,
            });
        }
        Ok(())
    }

    /// The stored bytes when the chunk is raw (zero-copy; checksum not checked).
    pub fn raw_bytes(&self) -> Option<&[u8]> {
        (self.record.codec == Codec::Raw).then_some(self.stored)
    }

    /// Check and decode into `out`, which must be exactly `record.raw_len` bytes. Decompression
    /// never writes past `out`, and a chunk that decodes to any other length is an error.
    pub fn decode(&self, dec: &mut Decoder, out: &mut [u8]) -> Result<()> {
        if out.len() != self.record.raw_len as usize {
            return Err(Error::Invalid {
                path: self.path.to_path_buf(),
                reason: format!(
                    "{}: output buffer of {} bytes, chunk decodes to {}",
                    self.describe(),
                    out.len(),
                    self.record.raw_len
                ),
            });
        }
        self.check()?;
        match self.record.codec {
            Codec::Raw => {
                out.copy_from_slice(self.stored);
                Ok(())
            }
            Codec::Zstd => {
                let malformed = |reason: String| Error::Malformed {
                    path: self.path.to_path_buf(),
                    section: self.describe(),
                    offset: self.record.offset,
                    reason,
                };
                match dec.zstd.decompress_to_buffer(self.stored, out) {
                    Ok(n) if n == out.len() => Ok(()),
                    Ok(n) => Err(malformed(format!(
                        "decodes to {n} bytes, index says {}",
                        out.len()
                    ))),
                    Err(e) => Err(malformed(format!("zstd: {e}"))),
                }
            }
            Codec::Unknown(_) => Err(Error::UnsupportedCodec {
                path: self.path.to_path_buf(),
                what: self.describe(),
                codec: self.record.codec.name(),
            }),
        }
    }
}
