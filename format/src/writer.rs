//! Streaming, deterministic, atomic package writer.
//!
//! Frames are appended one by one as already-encoded chunks (the bake encodes chunks in parallel
//! with [`encode_chunk`]; this crate stays free of thread pools). The file is an
//! [`AtomicFile`](crate::atomic::AtomicFile): written to a temporary name in the target folder,
//! fsynced and renamed over the target by [`PackageWriter::finish`]; dropping an unfinished
//! writer removes the temporary file, so a failed or interrupted bake never leaves a partial
//! package under the output name and never touches a previous package there. A writer killed
//! outright (SIGKILL) cannot clean up: its temporary file stays until the next
//! [`PackageWriter::create`] for the same target removes it. The target rules (no folder, FIFO
//! or device; symlinks to regular files replaced, not followed) are those of [`crate::atomic`].

use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use crate::atomic::AtomicFile;
use crate::error::{Error, Result};
use crate::layout::{
    align_up, kind, ChunkRecord, Codec, Header, SectionEntry, ALIGN, HEADER_LEN, SECTION_ENTRY_LEN,
    SECTION_FLAG_CHUNKED, VERSION_MAJOR, VERSION_MINOR,
};
use crate::meta::{FrameSummary, Metadata, TransitionTable};
use crate::validate;

/// One chunk, encoded and checksummed, ready for [`PackageWriter::append_frame`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EncodedChunk {
    pub codec: Codec,
    pub raw_len: u32,
    /// CRC-32 of `bytes`.
    pub crc: u32,
    pub bytes: Vec<u8>,
}

/// Encode one chunk. With `Codec::Zstd`, a chunk that zstd does not shrink is stored raw
/// (deterministically), so random data never grows the package.
pub fn encode_chunk(raw: &[u8], codec: Codec, level: i32) -> std::io::Result<EncodedChunk> {
    let raw_len = u32::try_from(raw.len()).map_err(|_| {
        std::io::Error::new(std::io::ErrorKind::InvalidInput, "chunk larger than 4 GiB")
    })?;
    let (codec, bytes) = match codec {
        Codec::Raw => (Codec::Raw, raw.to_vec()),
        Codec::Zstd => {
            let z = zstd::bulk::compress(raw, level)?;
            if z.len() < raw.len() {
                (Codec::Zstd, z)
            } else {
                (Codec::Raw, raw.to_vec())
            }
        }
        Codec::Unknown(b) => {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("cannot encode with unknown codec {b}"),
            ))
        }
    };
    Ok(EncodedChunk {
        codec,
        raw_len,
        crc: crc32fast::hash(&bytes),
        bytes,
    })
}

/// Streaming writer. See the module docs for the atomicity guarantee.
#[derive(Debug)]
pub struct PackageWriter {
    final_path: PathBuf,
    tmp_path: PathBuf,
    out: Option<BufWriter<AtomicFile>>,
    pos: u64,
    meta: Metadata,
    meta_bytes: Vec<u8>,
    records: Vec<ChunkRecord>,
    frames_written: u32,
    data_start: u64,
    gap: crc32fast::Hasher,
}

const ZEROS: [u8; ALIGN as usize] = [0u8; ALIGN as usize];

impl PackageWriter {
    /// Start a package at `path` with the given metadata (validated now, so a bad parameter fails
    /// before any work). Writes to `.<name>.tmp-<pid>` beside `path`. Temporary files of the same
    /// target left by writers that were killed (their process is gone) are removed first.
    pub fn create(path: impl AsRef<Path>, meta: &Metadata) -> Result<PackageWriter> {
        let final_path = path.as_ref().to_path_buf();
        validate::metadata(&final_path, meta)?;
        let meta_bytes = postcard::to_stdvec(meta).map_err(|e| Error::Invalid {
            path: final_path.clone(),
            reason: format!("cannot encode metadata: {e}"),
        })?;
        let file = AtomicFile::create(&final_path)?;
        let mut w = PackageWriter {
            final_path,
            tmp_path: file.temp_path().to_path_buf(),
            out: Some(BufWriter::with_capacity(1 << 20, file)),
            pos: 0,
            meta: meta.clone(),
            meta_bytes,
            records: Vec::new(),
            frames_written: 0,
            data_start: ALIGN,
            gap: crc32fast::Hasher::new(),
        };
        // Placeholder header (rewritten by finish), then padding to the first plane.
        w.write_covered(&[0u8; HEADER_LEN])?;
        w.pad_to(ALIGN)?;
        Ok(w)
    }

    /// Check, leaving nothing behind, that a package can be written at `path`: it has a file
    /// name, is not a folder, its folder exists and a file can be created in it (the writer's
    /// temporary file is created and removed again). The bake calls this before its work, so
    /// an unusable output fails at once instead of after the whole bake.
    pub fn check_target(path: impl AsRef<Path>) -> Result<()> {
        crate::atomic::check_target(path)
    }

    /// The path the package will have once finished.
    pub fn path(&self) -> &Path {
        &self.final_path
    }

    /// Frames appended so far.
    pub fn frames_written(&self) -> u32 {
        self.frames_written
    }

    fn io_err(&self, action: &'static str) -> impl FnOnce(std::io::Error) -> Error + '_ {
        move |source| Error::Io {
            path: self.tmp_path.clone(),
            action,
            source,
        }
    }

    fn write_covered(&mut self, bytes: &[u8]) -> Result<()> {
        let out = self.out.as_mut().expect("writer used after finish");
        if let Err(e) = out.write_all(bytes) {
            return Err(self.io_err("write failed")(e));
        }
        self.pos += bytes.len() as u64;
        Ok(())
    }

    /// Zero padding up to `target`, fed to the gap checksum.
    fn pad_to(&mut self, target: u64) -> Result<()> {
        while self.pos < target {
            let n = ((target - self.pos) as usize).min(ZEROS.len());
            self.gap.update(&ZEROS[..n]);
            self.write_covered(&ZEROS[..n])?;
        }
        Ok(())
    }

    fn align(&mut self) -> Result<()> {
        let target = align_up(self.pos).ok_or_else(|| Error::Invalid {
            path: self.final_path.clone(),
            reason: "file offset overflow".into(),
        })?;
        self.pad_to(target)
    }

    /// Append the next frame: one list of encoded chunks per channel, in channel order, each list
    /// holding `chunks_per_plane` chunks in z order with the raw lengths the metadata implies.
    pub fn append_frame(&mut self, planes: &[&[EncodedChunk]]) -> Result<()> {
        let meta = &self.meta;
        let f = self.frames_written;
        let invalid = |reason: String| Error::Invalid {
            path: self.final_path.clone(),
            reason,
        };
        if f >= meta.frames {
            return Err(invalid(format!(
                "frame {f} appended but the metadata declares {} frames",
                meta.frames
            )));
        }
        if planes.len() != meta.channels.len() {
            return Err(invalid(format!(
                "frame {f}: {} channels given, metadata declares {}",
                planes.len(),
                meta.channels.len()
            )));
        }
        let cpp = meta.chunks_per_plane() as usize;
        for (c, chunks) in planes.iter().enumerate() {
            if chunks.len() != cpp {
                return Err(invalid(format!(
                    "frame {f} channel {c}: {} chunks given, expected {cpp}",
                    chunks.len()
                )));
            }
            for (k, ch) in chunks.iter().enumerate() {
                let want = validate::chunk_raw_len(meta, c, k);
                if ch.raw_len as u64 != want {
                    return Err(invalid(format!(
                        "frame {f} channel {c} chunk {k}: raw length {} but expected {want}",
                        ch.raw_len
                    )));
                }
                if ch.crc != crc32fast::hash(&ch.bytes)
                    || (ch.codec == Codec::Raw && ch.bytes.len() != ch.raw_len as usize)
                    || matches!(ch.codec, Codec::Unknown(_))
                {
                    return Err(invalid(format!(
                        "frame {f} channel {c} chunk {k}: inconsistent encoded chunk"
                    )));
                }
            }
        }
        for chunks in planes {
            // Raw planes start on a 4 KiB boundary (zero-copy upload); compressed planes are
            // packed, since they are decoded into a buffer anyway.
            if chunks.iter().all(|c| c.codec == Codec::Raw) {
                self.align()?;
            }
            for ch in chunks.iter() {
                let rec = ChunkRecord {
                    offset: self.pos,
                    stored_len: u32::try_from(ch.bytes.len()).map_err(|_| Error::Invalid {
                        path: self.final_path.clone(),
                        reason: "stored chunk larger than 4 GiB".into(),
                    })?,
                    raw_len: ch.raw_len,
                    crc: ch.crc,
                    codec: ch.codec,
                };
                self.write_covered(&ch.bytes)?;
                self.records.push(rec);
            }
        }
        self.frames_written += 1;
        Ok(())
    }

    fn section(&mut self, kind: [u8; 4], bytes: &[u8]) -> Result<SectionEntry> {
        self.align()?;
        let entry = SectionEntry {
            kind,
            flags: 0,
            offset: self.pos,
            length: bytes.len() as u64,
            crc: crc32fast::hash(bytes),
        };
        self.write_covered(bytes)?;
        Ok(entry)
    }

    /// Write the remaining sections, the table and the header; fsync; rename over the target.
    /// `distances` is D (n × n, row-major).
    pub fn finish(
        mut self,
        distances: &[f64],
        transitions: &TransitionTable,
        summaries: Option<&[FrameSummary]>,
    ) -> Result<PathBuf> {
        let n = self.meta.frames;
        let invalid = |p: &Path, reason: String| Error::Invalid {
            path: p.to_path_buf(),
            reason,
        };
        if self.frames_written != n {
            return Err(invalid(
                &self.final_path,
                format!("{} of {n} frames were appended", self.frames_written),
            ));
        }
        if distances.len() as u64 != n as u64 * n as u64 {
            return Err(invalid(
                &self.final_path,
                format!(
                    "distance matrix has {} entries, expected {n}²",
                    distances.len()
                ),
            ));
        }
        if let Some((_, _, reason)) = validate::distance_matrix_fault(distances, n as usize) {
            return Err(invalid(
                &self.final_path,
                format!("refusing to write distance matrix: {reason}"),
            ));
        }
        validate::transitions(
            &self.final_path,
            transitions,
            n as usize,
            self.meta.interval as usize,
        )?;
        if let Some(s) = summaries {
            if s.len() != n as usize {
                return Err(invalid(
                    &self.final_path,
                    format!("{} frame summaries for {n} frames", s.len()),
                ));
            }
        }
        let data_end = self.pos;
        let mut entries = vec![SectionEntry {
            kind: kind::DATA,
            flags: SECTION_FLAG_CHUNKED,
            offset: self.data_start,
            length: data_end - self.data_start,
            crc: 0,
        }];
        let meta_bytes = std::mem::take(&mut self.meta_bytes);
        entries.push(self.section(kind::META, &meta_bytes)?);
        let mut dist = Vec::with_capacity(distances.len() * 8);
        for d in distances {
            dist.extend_from_slice(&d.to_le_bytes());
        }
        entries.push(self.section(kind::DIST, &dist)?);
        drop(dist);
        let tran = postcard::to_stdvec(transitions)
            .map_err(|e| invalid(&self.final_path, format!("cannot encode transitions: {e}")))?;
        entries.push(self.section(kind::TRAN, &tran)?);
        if let Some(s) = summaries {
            let b = postcard::to_stdvec(&s.to_vec())
                .map_err(|e| invalid(&self.final_path, format!("cannot encode summaries: {e}")))?;
            entries.push(self.section(kind::SUMM, &b)?);
        }
        let mut fidx = Vec::with_capacity(self.records.len() * crate::layout::CHUNK_RECORD_LEN);
        for r in &self.records {
            fidx.extend_from_slice(&r.encode());
        }
        entries.push(self.section(kind::FIDX, &fidx)?);
        // Section table, 4 KiB-aligned like the sections.
        self.align()?;
        let table_offset = self.pos;
        let mut table = Vec::with_capacity(entries.len() * SECTION_ENTRY_LEN);
        for e in &entries {
            table.extend_from_slice(&e.encode());
        }
        self.write_covered(&table)?;
        let header = Header {
            version_major: VERSION_MAJOR,
            version_minor: VERSION_MINOR,
            header_len: HEADER_LEN as u32,
            file_len: self.pos,
            table_offset,
            table_count: entries.len() as u32,
            table_entry_len: SECTION_ENTRY_LEN as u32,
            flags: 0,
            table_crc: crc32fast::hash(&table),
            gap_crc: self.gap.clone().finalize(),
        };
        let out = self.out.take().expect("writer used after finish");
        let mut file = match out.into_inner() {
            Ok(f) => f,
            Err(e) => return Err(self.io_err("write failed")(e.into_error())),
        };
        let hdr = header.encode();
        file.seek(SeekFrom::Start(0))
            .and_then(|_| file.write_all(&hdr))
            .map_err(self.io_err("cannot write the package header"))?;
        file.commit()
    }
}

#[cfg(test)]
mod tests {
    use crate::atomic::{may_be_running, temp_name};
    use crate::testing::{dead_pid, write_test_package, TestSpec};

    #[test]
    #[cfg(target_os = "linux")]
    fn create_removes_temp_files_of_dead_writers_only() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("a.cloudloop");
        let (dead, dead2) = (dead_pid(), dead_pid());
        for pid in [dead, dead2] {
            assert!(!may_be_running(pid), "pid {pid} was reused already");
        }
        let parent = std::os::unix::process::parent_id();
        let own = std::process::id();
        let stale = dir.path().join(temp_name("a.cloudloop", dead));
        let live = dir.path().join(temp_name("a.cloudloop", parent));
        let other_target = dir.path().join(temp_name("b.cloudloop", dead));
        let not_a_pid = dir.path().join(".a.cloudloop.tmp-12x");
        let folder = dir.path().join(temp_name("a.cloudloop", dead2));
        for p in [&stale, &live, &other_target, &not_a_pid] {
            std::fs::write(p, b"partial").unwrap();
        }
        std::fs::create_dir(&folder).unwrap();

        write_test_package(&target, &TestSpec::default()).unwrap();

        assert!(!stale.exists(), "stale temp of a dead writer is removed");
        assert!(live.exists(), "temp of a running process is kept");
        assert!(other_target.exists(), "temps of other targets are kept");
        assert!(
            not_a_pid.exists(),
            "names that are not a writer's temp are kept"
        );
        assert!(folder.is_dir(), "only regular files are removed");
        assert!(!dir.path().join(temp_name("a.cloudloop", own)).exists());
        crate::Package::open(&target).unwrap();
        // Nothing else was touched.
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        let mut want = vec![
            "a.cloudloop".to_string(),
            temp_name("a.cloudloop", parent),
            temp_name("b.cloudloop", dead),
            ".a.cloudloop.tmp-12x".to_string(),
            temp_name("a.cloudloop", dead2),
        ];
        want.sort();
        assert_eq!(names, want);
    }
}
