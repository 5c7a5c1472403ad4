//! The bytes of an open package: a read-only memory map or an owned copy. The map is the one
//! `unsafe` operation of the `format` crate, and this module is the only place allowed to use
//! `unsafe` (see `#![deny(unsafe_code)]` in lib.rs and the allow on this module).

use std::fs::File;

#[derive(Debug)]
pub(super) enum Storage {
    Map(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl Storage {
    pub(super) fn bytes(&self) -> &[u8] {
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
/// is detected by [`crate::Package::check_unchanged`] (one `fstat`), which the player calls before
/// decoding each frame. Callers that cannot rule out in-place truncation between that check and
/// the decode use [`crate::ReadMode::Read`].
pub(super) fn map_file(file: &File) -> std::io::Result<memmap2::Mmap> {
    // SAFETY: read-only private map of a regular file; the hazards of concurrent modification
    // are documented above and handled by `check_unchanged`, checksums, and `ReadMode::Read`.
    unsafe { memmap2::Mmap::map(file) }
}
