//! Make-format dependency files (`cloudloop-bake --depfile OUT.d`), as GCC's `-MD -MP` writes
//! them, so make, ninja (`depfile =`, `deps = gcc`) and CMake (`DEPFILE`) learn what a bake read:
//!
//! ```text
//! build/cloud.cloudloop: \
//!  frames/frame_0001.npy \
//!  frames/frame_0002.npy \
//!  frames
//! frames/frame_0001.npy:
//! frames/frame_0002.npy:
//! frames:
//! ```
//!
//! One rule for the target (spelled as given), one prerequisite per continuation line, then one
//! empty rule per prerequisite (`-MP`: a deleted frame makes the rule re-run instead of failing
//! with "no rule to make target"). Paths are escaped by GCC's rules ([`escape`]). Written by hand:
//! it is a dozen lines, and the crates that exist parse depfiles rather than write them.

use std::io::Write;
use std::path::{Path, PathBuf};

use cloudloop_format::atomic::AtomicFile;

/// Dependency-file failures, each naming the depfile.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DepfileError {
    /// A path that a Make-format dependency file cannot spell.
    #[error("{}: cannot list {path:?} in a dependency file: {reason}", depfile.display())]
    Unrepresentable {
        depfile: PathBuf,
        path: PathBuf,
        reason: &'static str,
    },
    /// The depfile would overwrite the package or one of the bake's inputs.
    #[error("{}: the dependency file is the same file as {what} {}", depfile.display(), other.display())]
    SameFile {
        depfile: PathBuf,
        what: &'static str,
        other: PathBuf,
    },
    /// Writing failed (the message names the file).
    #[error(transparent)]
    Write(#[from] cloudloop_format::Error),
}

/// `path` escaped as GCC escapes a depfile name: `$` → `$$`, `#` → `\#`, a space or tab →
/// backslash + itself with the backslashes before it doubled (make reads 2N+1 backslashes before
/// a blank as N backslashes and a blank); other characters, backslashes included, as they are
/// (so a colon is written as is, as GCC does). `Err` with the reason for a path make cannot read:
/// one containing a newline or a carriage return, or one that is not UTF-8.
pub fn escape(path: &Path) -> Result<String, &'static str> {
    let s = path.to_str().ok_or("the path is not valid UTF-8")?;
    if s.contains(['\n', '\r']) {
        return Err("the path contains a line break");
    }
    let mut out = String::with_capacity(s.len() + 8);
    let mut slashes = 0usize;
    for c in s.chars() {
        match c {
            '\\' => slashes += 1,
            '$' => out.push('$'),
            ' ' | '\t' => {
                out.extend(std::iter::repeat_n('\\', slashes + 1));
            }
            '#' => out.push('\\'),
            _ => {}
        }
        if c != '\\' {
            slashes = 0;
        }
        out.push(c);
    }
    Ok(out)
}

/// The text of the dependency file `depfile` for `target` (see the module docs).
pub fn render(
    depfile: &Path,
    target: &Path,
    prerequisites: &[PathBuf],
) -> Result<String, DepfileError> {
    let esc = |p: &Path| {
        escape(p).map_err(|reason| DepfileError::Unrepresentable {
            depfile: depfile.to_path_buf(),
            path: p.to_path_buf(),
            reason,
        })
    };
    let names = prerequisites
        .iter()
        .map(|p| esc(p))
        .collect::<Result<Vec<_>, _>>()?;
    let mut text = format!("{}:", esc(target)?);
    for n in &names {
        text.push_str(" \\\n ");
        text.push_str(n);
    }
    text.push('\n');
    for n in &names {
        text.push_str(n);
        text.push_str(":\n");
    }
    Ok(text)
}

/// Writes `text` to `depfile` atomically ([`AtomicFile`]), refusing a depfile that is the
/// package `target` or one of `inputs`.
pub fn write(
    depfile: &Path,
    text: &str,
    target: &Path,
    inputs: &[PathBuf],
) -> Result<(), DepfileError> {
    check_distinct(depfile, target, inputs)?;
    let io = |source| cloudloop_format::Error::Io {
        path: depfile.to_path_buf(),
        action: "cannot write dependency file",
        source,
    };
    let mut f = AtomicFile::create(depfile)?;
    f.write_all(text.as_bytes()).map_err(io)?;
    f.commit()?;
    Ok(())
}

/// Refuses a depfile path that names the package `target` (existing or not) or an input.
pub fn check_distinct(
    depfile: &Path,
    target: &Path,
    inputs: &[PathBuf],
) -> Result<(), DepfileError> {
    let same = |what, other: &Path| DepfileError::SameFile {
        depfile: depfile.to_path_buf(),
        what,
        other: other.to_path_buf(),
    };
    if same_target(depfile, target) {
        return Err(same("the package", target));
    }
    if let Some(p) = inputs
        .iter()
        .find(|p| cloudloop_format::atomic::same_file(depfile, p))
    {
        return Err(same("the input", p));
    }
    Ok(())
}

/// Whether two output paths name the same file, also when neither exists yet (same folder, same
/// name).
fn same_target(a: &Path, b: &Path) -> bool {
    if cloudloop_format::atomic::same_file(a, b) {
        return true;
    }
    let folder = |p: &Path| {
        let parent = match p.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        std::fs::canonicalize(parent).ok()
    };
    a.file_name() == b.file_name() && a.file_name().is_some() && folder(a) == folder(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn e(s: &str) -> String {
        escape(Path::new(s)).unwrap()
    }

    #[test]
    fn escapes_as_gcc() {
        assert_eq!(e("frames/f_0001.npy"), "frames/f_0001.npy");
        assert_eq!(e("my frames/a b.npy"), "my\\ frames/a\\ b.npy");
        assert_eq!(e("a\tb"), "a\\\tb");
        assert_eq!(e("cost$1.npy"), "cost$$1.npy");
        assert_eq!(e("take#2.npy"), "take\\#2.npy");
        // Backslashes before a blank are doubled; elsewhere they stay single.
        assert_eq!(e("a\\ b"), "a\\\\\\ b");
        assert_eq!(e("a\\b"), "a\\b");
        assert_eq!(e("a:b"), "a:b");
        assert!(escape(Path::new("a\nb")).is_err());
        assert!(escape(Path::new("a\rb")).is_err());
        #[cfg(unix)]
        {
            use std::os::unix::ffi::OsStrExt;
            let p = Path::new(std::ffi::OsStr::from_bytes(b"a\xffb.npy"));
            assert_eq!(escape(p), Err("the path is not valid UTF-8"));
        }
    }

    #[test]
    fn renders_target_prerequisites_and_phony_rules() {
        let t = render(
            Path::new("out.d"),
            Path::new("build/cloud x.cloudloop"),
            &["f/a.npy".into(), "f/b $.npy".into(), "f".into()],
        )
        .unwrap();
        assert_eq!(
            t,
            "build/cloud\\ x.cloudloop: \\\n f/a.npy \\\n f/b\\ $$.npy \\\n f\n\
             f/a.npy:\nf/b\\ $$.npy:\nf:\n"
        );
        let err = render(Path::new("out.d"), Path::new("o"), &["a\nb".into()]).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.starts_with("out.d: ") && msg.contains("line break"),
            "{msg}"
        );
    }

    #[test]
    fn refuses_to_overwrite_the_package_or_an_input() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("a.npy");
        std::fs::write(&input, b"x").unwrap();
        let pkg = dir.path().join("cloud.cloudloop");
        // The package need not exist yet.
        let err = write(&pkg, "", &pkg, &[]).unwrap_err();
        assert!(err.to_string().contains("the package"), "{err}");
        let err = write(&input, "", &pkg, std::slice::from_ref(&input)).unwrap_err();
        assert!(err.to_string().contains("the input"), "{err}");
        assert_eq!(std::fs::read(&input).unwrap(), b"x");
        let dep = dir.path().join("cloud.cloudloop.d");
        write(&dep, "t: a\n", &pkg, &[input]).unwrap();
        assert_eq!(std::fs::read_to_string(&dep).unwrap(), "t: a\n");
    }
}
