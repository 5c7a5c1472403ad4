//! `--extinction auto` in a bounded bake: the column depths of every frame
//! ([`crate::extinction::column_depths`]) go to a temporary file as each frame is read once, and
//! the percentile that sets K is selected from that file exactly
//! ([`crate::extinction::select_rank`], four passes through a bounded buffer). Kept in memory
//! they were 8 bytes per column of the largest face per frame: 32 MiB for 1024 frames of 64³,
//! half of a 64 MiB budget, which left 2-frame distance blocks. What stays resident now is one
//! frame's depths, the buffer and the selection's histogram ([`DEPTH_BYTES`] plus a face).
//!
//! The file is an uncommitted [`AtomicFile`] beside the spill cache (`.<OUT name>.depths.tmp-<pid>`),
//! removed like it: when dropped, by a signal's cleanup, or by the next bake after a SIGKILL.

use std::fs::File;
use std::io::Write;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use cloudloop_format::atomic::AtomicFile;

use crate::pipeline::BakeError;

/// Bytes of the file buffer plus the selection's histogram (2^16 counts of 8 bytes).
pub const DEPTH_BYTES: usize = BUFFER + (8 << 16);
/// Bytes of the read and write buffer.
const BUFFER: usize = 1 << 20;

/// The column depths of a bounded bake, on disk (see the module docs).
#[derive(Debug)]
pub struct DepthSpill {
    file: AtomicFile,
    reader: File,
    path: PathBuf,
    count: u64,
    frame: Vec<f64>,
    buf: Vec<u8>,
}

impl DepthSpill {
    /// Creates the file for output `out` in `dir` (removing those of killed bakes first).
    pub fn create(dir: &Path, out: &Path) -> Result<DepthSpill, BakeError> {
        let (file, reader, path) =
            super::spill::temporary(dir, out, "depths", "the column depths")?;
        Ok(DepthSpill {
            file,
            reader,
            path,
            count: 0,
            frame: Vec::new(),
            buf: Vec::with_capacity(BUFFER),
        })
    }

    /// Appends the column depths of one frame (`dims`, x fastest) toward `sun`.
    pub fn push_frame(
        &mut self,
        frame: &[f32],
        dims: [usize; 3],
        sun: [f32; 3],
    ) -> Result<(), BakeError> {
        self.frame.clear();
        crate::extinction::column_depths(frame, dims, sun, &mut self.frame);
        for piece in self.frame.chunks(BUFFER / 8) {
            self.buf.clear();
            self.buf.extend(piece.iter().flat_map(|d| d.to_le_bytes()));
            if let Err(source) = self.file.write_all(&self.buf) {
                return Err(BakeError::Spill {
                    path: self.path.clone(),
                    action: format!(
                        "cannot write the column depths of --extinction auto (after {} \
                         values; --tmp DIR puts them on another file system)",
                        self.count
                    ),
                    source,
                });
            }
            self.count += piece.len() as u64;
        }
        Ok(())
    }

    /// K for `--extinction auto`: [`crate::extinction::extinction_from_depths`] of every depth
    /// pushed, the same value, selected from the file.
    pub fn extinction(&mut self) -> Result<f32, BakeError> {
        if self.count == 0 {
            return Ok(crate::pipeline::DEFAULT_EXTINCTION);
        }
        if let Err(source) = self.file.flush() {
            return Err(self.error("cannot write the column depths", source));
        }
        let k = crate::extinction::percentile_rank(self.count);
        let (reader, buf, count) = (&self.reader, &mut self.buf, self.count);
        let p = crate::extinction::select_rank(count, k, |f| {
            let mut at = 0u64;
            while at < count * 8 {
                let len = (count * 8 - at).min(BUFFER as u64) as usize;
                buf.resize(len, 0);
                reader.read_exact_at(buf, at)?;
                for b in buf.chunks_exact(8) {
                    f(f64::from_le_bytes(b.try_into().expect("8 bytes")));
                }
                at += len as u64;
            }
            Ok(())
        })
        .map_err(|source| self.error("cannot read the column depths back", source))?;
        Ok(crate::extinction::extinction_from_percentile(p))
    }

    fn error(&self, action: &str, source: std::io::Error) -> BakeError {
        BakeError::Spill {
            path: self.path.clone(),
            action: action.into(),
            source,
        }
    }
}
