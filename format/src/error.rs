//! Errors by cause. Every message names the file (or `<memory>`) and, for a malformed file, the
//! section and byte offset where the problem is.

use std::path::PathBuf;

/// Any failure of the writer or the reader.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The operating system refused an operation on `path`.
    #[error("{}: {action}: {source}", path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// The file is not a well-formed package.
    #[error("{}: malformed package: {section} at byte {offset}: {reason}", path.display())]
    Malformed {
        path: PathBuf,
        /// Header, section table, a section kind, or a frame/channel/chunk.
        section: String,
        offset: u64,
        reason: String,
    },
    /// A checksum does not match: the bytes were damaged after the bake.
    #[error("{}: damaged: {what} (bytes {offset}..{end}) fails its checksum", path.display())]
    Checksum {
        path: PathBuf,
        what: String,
        offset: u64,
        end: u64,
    },
    /// A major version this reader does not know.
    #[error(
        "{}: unsupported package version {major}.{minor} (this reader reads {supported}.x)",
        path.display()
    )]
    UnsupportedVersion {
        path: PathBuf,
        major: u16,
        minor: u16,
        supported: u16,
    },
    /// A chunk uses a codec this version does not know.
    #[error("{}: {what} uses codec {codec} which this reader does not support", path.display())]
    UnsupportedCodec {
        path: PathBuf,
        what: String,
        codec: String,
    },
    /// A size declared in the file exceeds the reader's [`crate::Limits`].
    #[error("{}: {what} is {value}, over the limit of {limit}", path.display())]
    Limits {
        path: PathBuf,
        what: &'static str,
        value: u64,
        limit: u64,
    },
    /// The file changed on disk (truncated or rewritten in place) while it was mapped.
    #[error("{}: the package changed on disk while in use ({reason}); reopen it", path.display())]
    Changed { path: PathBuf, reason: String },
    /// The caller passed inconsistent data to the writer or a too-small buffer to the reader.
    #[error("{}: {reason}", path.display())]
    Invalid { path: PathBuf, reason: String },
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
