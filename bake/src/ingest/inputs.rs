//! Inputs → frame files: file, folder and glob expansion, the frame-file kinds, natural order.

use std::collections::HashSet;
use std::fmt;
use std::path::{Path, PathBuf};

use super::IngestError;

/// Extensions (lower case, compared case-insensitively) of files taken from folders and globs.
pub const FRAME_EXTENSIONS: [&str; 3] = ["vdb", "npy", "raw"];

/// The kind of a frame file, from its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum InputKind {
    Vdb,
    Npy,
    Raw,
}

impl InputKind {
    /// Kind by (case-insensitive) extension, `None` for anything else.
    pub fn from_path(path: &Path) -> Option<InputKind> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "vdb" => Some(InputKind::Vdb),
            "npy" => Some(InputKind::Npy),
            "raw" => Some(InputKind::Raw),
            _ => None,
        }
    }
}

impl fmt::Display for InputKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            InputKind::Vdb => "OpenVDB (.vdb)",
            InputKind::Npy => "NumPy (.npy)",
            InputKind::Raw => "raw (.raw)",
        })
    }
}

/// What `p` is when it is not a regular file (following links): a folder, a FIFO, a device, a
/// dangling link; `None` for a regular file.
pub(super) fn not_a_file(p: &Path) -> Option<String> {
    match std::fs::metadata(p) {
        Ok(m) if m.is_file() => None,
        Ok(m) if m.is_dir() => Some("is a folder, not a frame file".to_owned()),
        Ok(m) => Some(format!(
            "is {}, not a regular file: refusing to read it",
            cloudloop_format::atomic::kind_of(m.file_type())
        )),
        Err(_)
            if p.symlink_metadata()
                .is_ok_and(|m| m.file_type().is_symlink()) =>
        {
            Some("is a link to nothing (dangling symlink)".to_owned())
        }
        Err(e) => Some(format!("cannot be read: {e}")),
    }
}

/// A frame-named entry of a folder or glob must be a regular file: a folder, a FIFO, a device
/// or a dangling link named like a frame is an error, never a silently missing frame.
fn require_regular_file(p: &Path) -> Result<(), IngestError> {
    let Some(what) = not_a_file(p) else {
        return Ok(());
    };
    Err(IngestError::Io {
        path: p.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidInput, what),
    })
}

/// Expands inputs into frame files: each input is a file (taken as is), a folder (its entries with
/// a [`FRAME_EXTENSIONS`] extension, not recursive) or a glob pattern (its matching frame files).
/// The result is ordered by natural sort of the file name (`frame_2` before `frame_10`; ties by
/// the full path) with duplicates (same canonical path) removed. A missing path, a folder without
/// frame files or a glob without matching frame files is an error naming that input, and so is a
/// frame-named entry that is not a regular file (a folder or a dangling link).
pub fn expand_inputs(inputs: &[String]) -> Result<Vec<PathBuf>, IngestError> {
    if inputs.is_empty() {
        return Err(IngestError::Empty);
    }
    let mut found: Vec<PathBuf> = Vec::new();
    for input in inputs {
        let path = Path::new(input);
        let form = InputForm::of(input);
        if form == Some(InputForm::File) {
            found.push(path.to_path_buf());
        } else if form == Some(InputForm::Folder) {
            let before = found.len();
            let entries = std::fs::read_dir(path).map_err(|source| IngestError::Io {
                path: path.to_path_buf(),
                source,
            })?;
            for entry in entries {
                let entry = entry.map_err(|source| IngestError::Io {
                    path: path.to_path_buf(),
                    source,
                })?;
                let p = entry.path();
                if InputKind::from_path(&p).is_some() {
                    require_regular_file(&p)?;
                    found.push(p);
                }
            }
            if found.len() == before {
                return Err(IngestError::NoInputs {
                    input: input.clone(),
                    reason: "folder contains no .vdb, .npy or .raw files".to_owned(),
                });
            }
        } else if form == Some(InputForm::Glob) {
            let paths = glob::glob(input).map_err(|e| IngestError::NoInputs {
                input: input.clone(),
                reason: format!("invalid glob pattern: {e}"),
            })?;
            let before = found.len();
            let mut matched = 0usize;
            for entry in paths {
                let p = entry.map_err(|e| IngestError::Io {
                    path: e.path().to_path_buf(),
                    source: e.into(),
                })?;
                if InputKind::from_path(&p).is_some() {
                    require_regular_file(&p)?;
                    matched += 1;
                    found.push(p);
                } else if p.is_file() {
                    matched += 1;
                }
            }
            if found.len() == before {
                let reason = if matched == 0 {
                    "glob pattern matched no files".to_owned()
                } else {
                    format!(
                        "glob pattern matched {matched} file(s), none of them .vdb, .npy or .raw"
                    )
                };
                return Err(IngestError::NoInputs {
                    input: input.clone(),
                    reason,
                });
            }
        } else if path.symlink_metadata().is_ok() {
            // It exists but is neither a file nor a folder: a FIFO, a device, a dangling link.
            require_regular_file(path)?;
        } else {
            return Err(IngestError::NoInputs {
                input: input.clone(),
                reason: "no such file or folder".to_owned(),
            });
        }
    }
    sort_natural(&mut found);
    let mut seen = HashSet::new();
    found.retain(|p| seen.insert(std::fs::canonicalize(p).unwrap_or_else(|_| p.clone())));
    Ok(found)
}

/// How [`expand_inputs`] reads one input: a file as is, a folder by listing it, a glob pattern
/// by walking the folders it names; `None`: none of these (an error).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum InputForm {
    File,
    Folder,
    Glob,
}

impl InputForm {
    fn of(input: &str) -> Option<InputForm> {
        let path = Path::new(input);
        if path.is_file() {
            Some(InputForm::File)
        } else if path.is_dir() {
            Some(InputForm::Folder)
        } else if has_wildcard(input) {
            Some(InputForm::Glob)
        } else {
            None
        }
    }
}

fn has_wildcard(s: &str) -> bool {
    s.contains(['*', '?', '['])
}

/// The folders whose listing [`expand_inputs`] reads for `inputs`, for a dependency file: a frame
/// added to or removed from one of them changes that folder's modification time, so a build
/// system that depends on the folders re-runs the bake. A folder input gives itself; a glob
/// pattern gives its literal leading folder (`.` when it starts with a wildcard component) and
/// every folder matched by a longer prefix of its folder part (`sim/run*/f_*.vdb`: `sim` and
/// each `sim/run*` folder). A file input gives nothing. Sorted, without duplicates;
/// inputs that [`expand_inputs`] refuses give nothing either.
pub fn expanded_folders(inputs: &[String]) -> Vec<PathBuf> {
    let mut folders = Vec::new();
    for input in inputs {
        match InputForm::of(input) {
            Some(InputForm::Folder) => folders.push(Path::new(input).components().collect()),
            Some(InputForm::Glob) => glob_folders(input, &mut folders),
            Some(InputForm::File) | None => {}
        }
    }
    folders.sort();
    folders.dedup();
    folders
}

/// The folders a glob pattern walks (see [`expanded_folders`]).
fn glob_folders(pattern: &str, out: &mut Vec<PathBuf>) {
    let comps: Vec<_> = Path::new(pattern).components().collect();
    let Some((_, dirs)) = comps.split_last() else {
        return;
    };
    let literal = dirs
        .iter()
        .take_while(|c| !has_wildcard(&c.as_os_str().to_string_lossy()))
        .count();
    let lead: PathBuf = dirs[..literal].iter().collect();
    out.push(if lead.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        lead
    });
    for k in literal..dirs.len() {
        let prefix: PathBuf = dirs[..=k].iter().collect();
        let Some(prefix) = prefix.to_str() else {
            continue;
        };
        if let Ok(paths) = glob::glob(prefix) {
            out.extend(paths.filter_map(Result::ok).filter(|p| p.is_dir()));
        }
    }
}

/// Sorts paths by natural order of their file names (digit runs compare as numbers, letters
/// case-insensitively), ties by the case-sensitive name, then by the natural order of the path.
pub fn sort_natural(paths: &mut [PathBuf]) {
    let name = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    paths.sort_by(|a, b| {
        let (na, nb) = (name(a), name(b));
        natord::compare_ignore_case(&na, &nb)
            .then_with(|| natord::compare(&na, &nb))
            .then_with(|| natord::compare(&a.to_string_lossy(), &b.to_string_lossy()))
    });
}
