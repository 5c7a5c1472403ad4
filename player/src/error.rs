//! Player errors. Every message names the package file.

use std::path::PathBuf;

use crate::loops::LoopError;
use crate::schedule::ScheduleError;

/// Any failure of the player.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlayerError {
    /// Opening, reading or decoding the package failed (the message names the file, and the
    /// section or frame/channel/chunk).
    #[error(transparent)]
    Format(#[from] cloudloop_format::Error),
    /// The package's transition table cannot be played.
    #[error("{}: cannot play: {source}", path.display())]
    Schedule {
        path: PathBuf,
        #[source]
        source: ScheduleError,
    },
    /// No seamless loop could be found ([`crate::find_loop`]).
    #[error("{}: {source}", path.display())]
    Loop {
        path: PathBuf,
        #[source]
        source: LoopError,
    },
    /// The operating system refused a resource (threads, a zstd context).
    #[error("{}: {action}: {source}", path.display())]
    Resource {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// A caller's buffer has the wrong length.
    #[error("{}: {what} buffer holds {got} values, the frame has {expected}", path.display())]
    BufferSize {
        path: PathBuf,
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// The frame producer stopped (its thread ended or panicked).
    #[error("{}: frame producer stopped: {reason}", path.display())]
    Stopped { path: PathBuf, reason: String },
}
