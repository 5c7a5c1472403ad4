//! The spill cache of a bounded bake: every frame is read from its source once and written here
//! over its own box (f32 little-endian, x fastest), then read back through a bounded buffer
//! (positioned reads, no memory map: mapped pages would count against the budget) whenever a
//! stage needs it, placed into the union box.
//!
//! The cache is an uncommitted [`AtomicFile`] (`.<OUT name>.spill.tmp-<pid>` beside the output or
//! in `--tmp DIR`): dropping it, on success or on an error, removes it; a signal's cleanup
//! removes it with the other live temporary files; and one left by a SIGKILLed bake is removed
//! by the next bake that spills for the same output there (the writer's stale-temp rule: only
//! when its process is gone).

use std::fs::File;
use std::io::Write;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use cloudloop_format::atomic::AtomicFile;

use crate::ingest::{offset_in_union, OwnFrame};
use crate::pipeline::BakeError;

/// Bytes of the conversion buffer between f32 frames and the file.
pub const SCRATCH_BYTES: usize = 1 << 20;

#[derive(Debug, Clone, Copy)]
struct Entry {
    offset: u64,
    min: [i64; 3],
    dims: [usize; 3],
}

/// The spill cache (see the module docs).
#[derive(Debug)]
pub struct SpillCache {
    file: AtomicFile,
    reader: File,
    path: PathBuf,
    entries: Vec<Entry>,
    len: u64,
    scratch: Vec<u8>,
    /// Frames read back so far (the I/O the bake reports).
    pub frame_reads: u64,
    /// Bytes read back so far.
    pub bytes_read: u64,
}

/// A bounded bake's temporary file for output `out` in `dir`: an uncommitted [`AtomicFile`]
/// whose target is `<OUT name>.<kind>` (its temporary name is what exists; those of killed bakes
/// are removed first), a reader on it, and its temporary path. `what` names it in errors.
pub(super) fn temporary(
    dir: &Path,
    out: &Path,
    kind: &str,
    what: &str,
) -> Result<(AtomicFile, File, PathBuf), BakeError> {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "cloudloop".into());
    let file = AtomicFile::create(dir.join(format!("{name}.{kind}")))?;
    let path = file.temp_path().to_path_buf();
    let reader = File::open(&path).map_err(|source| BakeError::Spill {
        path: path.clone(),
        action: format!("cannot open {what} for reading"),
        source,
    })?;
    Ok((file, reader, path))
}

impl SpillCache {
    /// Creates the cache for output `out` in `dir` (removing caches of killed bakes first).
    pub fn create(dir: &Path, out: &Path) -> Result<SpillCache, BakeError> {
        let (file, reader, path) = temporary(dir, out, "spill", "the spill cache")?;
        Ok(SpillCache {
            file,
            reader,
            path,
            entries: Vec::new(),
            len: 0,
            scratch: Vec::with_capacity(SCRATCH_BYTES),
            frame_reads: 0,
            bytes_read: 0,
        })
    }

    /// The cache file (its temporary path).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Bytes written so far.
    pub fn bytes(&self) -> u64 {
        self.len
    }

    /// Appends a frame (its own box); frames must come in order.
    pub fn push(&mut self, f: &OwnFrame) -> Result<(), BakeError> {
        debug_assert_eq!(f.index, self.entries.len());
        self.entries.push(Entry {
            offset: self.len,
            min: f.min,
            dims: f.dims,
        });
        for piece in f.data.chunks(SCRATCH_BYTES / 4) {
            self.scratch.clear();
            self.scratch
                .extend(piece.iter().flat_map(|v| v.to_le_bytes()));
            if let Err(source) = self.file.write_all(&self.scratch) {
                return Err(BakeError::Spill {
                    path: self.path.clone(),
                    action: format!(
                        "cannot write the spill cache (frame {} after {} bytes; the frames \
                         need room for their f32 voxels there: --tmp DIR puts the cache on \
                         another file system)",
                        f.index, self.len
                    ),
                    source,
                });
            }
            self.len += self.scratch.len() as u64;
        }
        Ok(())
    }

    /// Reads frame `i` into `out`, the union box starting at index `union_lo` with `dims`
    /// (voxels outside the frame's own box are 0).
    pub fn read_into(
        &mut self,
        i: usize,
        union_lo: [i32; 3],
        dims: [usize; 3],
        out: &mut [f32],
    ) -> Result<(), BakeError> {
        let e = self.entries[i];
        let [ox, oy, oz] = e.dims;
        let own = ox * oy * oz;
        self.frame_reads += 1;
        self.bytes_read += own as u64 * 4;
        if e.dims != dims {
            out.fill(0.0);
        }
        if own == 0 {
            return Ok(());
        }
        let off = offset_in_union(e.min, union_lo, e.dims);
        // Whole rows per read, at most the scratch size (at least one row).
        let rows_per_read = (SCRATCH_BYTES / (ox * 4)).max(1);
        let rows = oy * oz;
        let mut row = 0;
        while row < rows {
            let take = rows_per_read.min(rows - row);
            self.scratch.resize(take * ox * 4, 0);
            let at = e.offset + (row * ox * 4) as u64;
            if let Err(source) = self.reader.read_exact_at(&mut self.scratch, at) {
                return Err(BakeError::Spill {
                    path: self.path.clone(),
                    action: format!("cannot read frame {i} back from the spill cache"),
                    source,
                });
            }
            for (k, bytes) in self.scratch.chunks_exact(ox * 4).enumerate() {
                let (y, z) = ((row + k) % oy, (row + k) / oy);
                let dst = off[0] + dims[0] * ((off[1] + y) + dims[1] * (off[2] + z));
                for (d, b) in out[dst..dst + ox].iter_mut().zip(bytes.chunks_exact(4)) {
                    *d = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                }
            }
            row += take;
        }
        Ok(())
    }
}
