//! Task outputs in the work folder: one file each, written atomically, stamped with the hash of
//! the plan that asked for it and the hash of its payload, so that `link` (and a later stage)
//! tells a missing output from a stale one (another plan's) and from a damaged one.
//!
//! Layout: `CLFARM01` (8 bytes), plan hash (u64 LE), payload length (u64 LE), XXH3-64 of the
//! payload (u64 LE), payload.

use std::path::{Path, PathBuf};

use xxhash_rust::xxh3::xxh3_64;

/// The first 8 bytes of every task output.
pub const MAGIC: &[u8; 8] = b"CLFARM01";
const HEADER: usize = 32;

/// Why a task output cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ArtifactError {
    #[error("{}: missing ({what}): run that task (again)", path.display())]
    Missing { path: PathBuf, what: String },
    #[error(
        "{}: stale ({what}): written for another plan (hash {found:016x}, the plan is \
         {plan:016x}); run that task again",
        path.display()
    )]
    Stale {
        path: PathBuf,
        what: String,
        found: u64,
        plan: u64,
    },
    #[error("{}: damaged ({what}): {why}; run that task again", path.display())]
    Damaged {
        path: PathBuf,
        what: String,
        why: String,
    },
    #[error("{}: {action}: {source}", path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Format(#[from] cloudloop_format::Error),
}

/// Writes `payload` to `path` atomically, stamped with `plan`.
pub fn write(path: &Path, plan: u64, payload: &[u8]) -> Result<(), ArtifactError> {
    let mut bytes = Vec::with_capacity(HEADER + payload.len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&plan.to_le_bytes());
    bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&xxh3_64(payload).to_le_bytes());
    bytes.extend_from_slice(payload);
    let mut f = cloudloop_format::atomic::AtomicFile::create(path)?;
    std::io::Write::write_all(&mut f, &bytes).map_err(|source| ArtifactError::Io {
        path: path.to_path_buf(),
        action: "cannot write",
        source,
    })?;
    f.commit()?;
    Ok(())
}

/// The payload of `path` if it was written whole for `plan`; `what` names the task.
pub fn read(path: &Path, plan: u64, what: &str) -> Result<Vec<u8>, ArtifactError> {
    let mut bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(ArtifactError::Missing {
                path: path.to_path_buf(),
                what: what.into(),
            })
        }
        Err(source) => {
            return Err(ArtifactError::Io {
                path: path.to_path_buf(),
                action: "cannot read",
                source,
            })
        }
    };
    check_header(path, plan, what, &bytes)?;
    bytes.drain(..HEADER);
    Ok(bytes)
}

/// Checks that `path` exists and carries `plan`'s stamp and its full length, reading only the
/// header (the payload's hash is checked when [`read`] reads it).
pub fn check(path: &Path, plan: u64, what: &str) -> Result<(), ArtifactError> {
    use std::io::Read;
    let io = |source: std::io::Error| match source.kind() {
        std::io::ErrorKind::NotFound => ArtifactError::Missing {
            path: path.to_path_buf(),
            what: what.into(),
        },
        _ => ArtifactError::Io {
            path: path.to_path_buf(),
            action: "cannot read",
            source,
        },
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let mut head = Vec::with_capacity(HEADER);
    (&mut f)
        .take(HEADER as u64)
        .read_to_end(&mut head)
        .map_err(io)?;
    let damaged = |why: String| ArtifactError::Damaged {
        path: path.to_path_buf(),
        what: what.into(),
        why,
    };
    stamp(path, plan, what, &head)?;
    let want = u64::from_le_bytes(head[16..24].try_into().expect("8 bytes"));
    if len != HEADER as u64 + want {
        return Err(damaged(format!(
            "{} payload bytes, the header says {want}",
            len.saturating_sub(HEADER as u64)
        )));
    }
    Ok(())
}

/// Checks the magic and the plan hash of a header.
fn stamp(path: &Path, plan: u64, what: &str, bytes: &[u8]) -> Result<(), ArtifactError> {
    if bytes.len() < HEADER || &bytes[..8] != MAGIC {
        return Err(ArtifactError::Damaged {
            path: path.to_path_buf(),
            what: what.into(),
            why: "not a cloudloop-farm task output".into(),
        });
    }
    let found = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes"));
    if found != plan {
        return Err(ArtifactError::Stale {
            path: path.to_path_buf(),
            what: what.into(),
            found,
            plan,
        });
    }
    Ok(())
}

/// Checks the stamp and the payload's hash of an output already read.
fn check_header(path: &Path, plan: u64, what: &str, bytes: &[u8]) -> Result<(), ArtifactError> {
    let damaged = |why: String| ArtifactError::Damaged {
        path: path.to_path_buf(),
        what: what.into(),
        why,
    };
    stamp(path, plan, what, bytes)?;
    let word = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().expect("8 bytes"));
    let len = word(16);
    if len != (bytes.len() - HEADER) as u64 {
        return Err(damaged(format!(
            "{} payload bytes, the header says {len}",
            bytes.len() - HEADER
        )));
    }
    if xxh3_64(&bytes[HEADER..]) != word(24) {
        return Err(damaged("the payload does not match its hash".into()));
    }
    Ok(())
}
