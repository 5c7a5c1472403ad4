//! Validated, memory-mapped package reader.
//!
//! [`Package::open`] maps the file and validates the header, the section table, every offset and
//! length (checked arithmetic), the metadata, transition table and chunk index (their checksums
//! included) before anything is handed out. After that, accessors return borrowed views that
//! cannot fail; decoding a chunk checks its checksum and bounds decompression by the length the
//! index declares (itself bounded by the grid dimensions and [`Limits`]). [`Package::verify`]
//! checks every byte of the file.

//!
//! Layout: `parse.rs` (validation at open, in named steps), `chunk.rs` (chunk views and decode),
//! `verify.rs` ([`Package::verify`]), `mmap.rs` (the memory map: the only `unsafe` of the crate).

mod chunk;
#[allow(unsafe_code)]
mod mmap;
mod parse;
mod stamp;
mod verify;

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::layout::{u64_at, ChunkRecord, Codec, Header, SectionEntry};
use crate::meta::{FrameSummary, Metadata, TransitionTable};
use crate::validate::{self, Limits};

pub use chunk::{Chunk, Decoder};
use mmap::{map_file, Storage};
use stamp::{Checked, Stamp};
pub use stamp::{RACY_COARSE, RACY_FINE};
pub use verify::{Damage, VerifyReport};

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

/// An open, validated package.
#[derive(Debug)]
pub struct Package {
    path: PathBuf,
    storage: Storage,
    file: Option<File>,
    /// The file's length, mtime and ctime at open (mapped packages only), and the raw chunks
    /// whose checksum [`Package::check_chunk`] has checked since.
    checked: Checked,
    header: Header,
    sections: Vec<SectionEntry>,
    meta: Metadata,
    transitions: TransitionTable,
    summaries: Option<Vec<FrameSummary>>,
    records: Vec<ChunkRecord>,
    dist: SectionEntry,
    data: SectionEntry,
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
        let keep = matches!(storage, Storage::Map(_)).then(|| (file, Stamp::of(&md)));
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
            kind: self.meta.channels[channel].kind,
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

    /// Check that the file is the one that was opened (one `fstat` of the open descriptor): the
    /// same length and modification time as at open, else [`Error::Changed`] naming what
    /// changed. A shorter file would fault when a mapped page past its end is touched; a write
    /// in place, even of the same length, moves the mtime. A new status-change time alone (a
    /// rename, `chmod`, a hard link, the path replaced by a new bake — or a writer that set
    /// the mtime back) is not an error, but makes the package forget the checks
    /// [`Package::check_chunk`] remembered, so a rewritten chunk fails its checksum when next
    /// used. The player calls this before each frame, which is what makes the remembered
    /// checks sound. Always `Ok` for bytes read into memory. See "Faults and hazards" in
    /// FORMAT.md.
    pub fn check_unchanged(&self) -> Result<()> {
        let Some(now) = self.stamp_now()? else {
            return Ok(());
        };
        self.changed(self.checked.stamp().and_then(|s| s.content_change(&now)))?;
        self.checked.status_changed(now.ctime);
        Ok(())
    }

    /// [`Package::check_unchanged`] for the length alone: what keeps a truncation from faulting
    /// ([`Package::verify`], which reports rewritten bytes itself).
    fn check_length(&self) -> Result<()> {
        let Some(now) = self.stamp_now()? else {
            return Ok(());
        };
        self.changed(self.checked.stamp().and_then(|s| s.length_change(&now)))
    }

    fn stamp_now(&self) -> Result<Option<Stamp>> {
        let Some(f) = &self.file else {
            return Ok(None);
        };
        let md = f.metadata().map_err(|source| Error::Io {
            path: self.path.clone(),
            action: "cannot stat package",
            source,
        })?;
        Ok(Some(Stamp::of(&md)))
    }

    fn changed(&self, reason: Option<String>) -> Result<()> {
        match reason {
            Some(reason) => Err(Error::Changed {
                path: self.path.clone(),
                reason,
            }),
            None => Ok(()),
        }
    }

    /// Check chunk `k` of `channel` of `frame` against its CRC-32, once per open package: a
    /// chunk that passed is not hashed again ([`Package::is_chunk_checked`]) while the file is
    /// unchanged, which the caller confirms with [`Package::check_unchanged`] before using the
    /// bytes (the player does, before every frame). Checks are remembered only once the file's
    /// timestamps are old enough that any further write must change them ([`RACY_FINE`],
    /// [`RACY_COARSE`]); until then every call hashes. A mismatch is [`Error::Checksum`]
    /// naming the chunk, and is never remembered. Panics on an index out of range, like
    /// [`Package::chunk`].
    pub fn check_chunk(&self, frame: usize, channel: usize, k: usize) -> Result<()> {
        let record = self.record_index(frame, channel, k);
        if self.checked.is_checked(record) {
            return Ok(());
        }
        let generation = self.checked.generation();
        match self.chunk(frame, channel, k).check() {
            Ok(()) => {
                self.checked.passed(record, generation);
                Ok(())
            }
            Err(e) => {
                self.checked.failed();
                Err(e)
            }
        }
    }

    /// Whether [`Package::check_chunk`] has checked this chunk and remembers it.
    pub fn is_chunk_checked(&self, frame: usize, channel: usize, k: usize) -> bool {
        self.checked
            .is_checked(self.record_index(frame, channel, k))
    }

    /// How many checksums [`Package::check_chunk`] has computed (not counting remembered ones).
    pub fn chunk_checks_computed(&self) -> u64 {
        self.checked.computed()
    }
}
