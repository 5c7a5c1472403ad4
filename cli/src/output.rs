//! Output files, all written atomically ([`cloudloop_format::atomic`]): the target holds its
//! previous content (or nothing) until the complete new file is renamed over it, and an error
//! or an early exit leaves no partial file. Every error names the output file.

use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use cloudloop_format::atomic::AtomicFile;

/// A buffered output file; nothing appears under its path before [`OutputFile::commit`].
#[derive(Debug)]
pub struct OutputFile {
    path: PathBuf,
    w: BufWriter<AtomicFile>,
}

impl OutputFile {
    /// Starts `path` (refused if it is a folder, FIFO or device, or its folder is missing; see
    /// [`cloudloop_format::atomic`]).
    pub fn create(path: impl AsRef<Path>) -> Result<OutputFile> {
        let path = path.as_ref().to_path_buf();
        // The format error names the file already.
        let file = AtomicFile::create(&path)?;
        Ok(OutputFile {
            w: BufWriter::with_capacity(1 << 20, file),
            path,
        })
    }

    /// The final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes, fsyncs and renames the file into place.
    pub fn commit(self) -> Result<PathBuf> {
        let ctx = || format!("cannot write {}", self.path.display());
        let file = self
            .w
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(ctx)?;
        file.commit().with_context(ctx)
    }
}

impl Write for OutputFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.w.write(buf)
    }
    fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        self.w.write_all(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.w.flush()
    }
}

/// Writes `path` atomically with what `fill` writes into it.
pub fn write_with(
    path: impl AsRef<Path>,
    fill: impl FnOnce(&mut OutputFile) -> io::Result<()>,
) -> Result<()> {
    let path = path.as_ref();
    let mut f = OutputFile::create(path)?;
    fill(&mut f).with_context(|| format!("cannot write {}", path.display()))?;
    f.commit()?;
    Ok(())
}

/// Writes `bytes` to `path` atomically.
pub fn write_file(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    write_with(path, |w| w.write_all(bytes))
}

/// Writes `value` as pretty-printed JSON plus a final newline to `path`, atomically.
pub fn write_json_pretty<T: serde::Serialize + ?Sized>(
    path: impl AsRef<Path>,
    value: &T,
) -> Result<()> {
    write_with(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value)?;
        w.write_all(b"\n")
    })
}

/// Creates a folder and its parents, naming it in the error.
pub fn create_dir_all(dir: impl AsRef<Path>) -> Result<()> {
    let dir = dir.as_ref();
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))
}

static STDOUT_CLOSED: AtomicBool = AtomicBool::new(false);

/// Whether a write to stdout found it closed (its reader went away) earlier in this run.
pub fn stdout_closed() -> bool {
    STDOUT_CLOSED.load(Ordering::Relaxed)
}

/// Writes `text` to stdout and flushes. Closed stdout (a broken pipe: the reader went away,
/// e.g. `| head`) is not an error: the text is dropped, this and later calls return `Ok` and
/// the command goes on to finish its work with the exit status it would have had. Any other
/// failure (a full disk, `> /dev/full`) is an error, exit 1. Never panics (unlike `println!`).
pub fn print_stdout(text: &str) -> Result<()> {
    if stdout_closed() {
        return Ok(());
    }
    let mut out = io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|_| out.flush()) {
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => {
            STDOUT_CLOSED.store(true, Ordering::Relaxed);
            Ok(())
        }
        r => r.context("cannot write to stdout"),
    }
}

/// Writes `text` to stderr, ignoring failure: a closed or full stderr never aborts the work
/// (there is nowhere left to report it). Never panics (unlike `eprintln!`). See [`crate::note`].
pub fn print_stderr(text: &str) {
    let mut err = io::stderr().lock();
    let _ = err.write_all(text.as_bytes()).and_then(|_| err.flush());
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn files_appear_complete_or_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_file(&p, b"hello").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"hello");
        let err = write_with(&p, |w| {
            w.write_all(b"half")?;
            Err(io::Error::other("disk full"))
        })
        .unwrap_err();
        let msg = crate::message(&err);
        assert!(msg.contains("a.txt") && msg.contains("disk full"), "{msg}");
        assert_eq!(
            std::fs::read(&p).unwrap(),
            b"hello",
            "previous content kept"
        );
        assert_eq!(names(dir.path()), ["a.txt"]);

        let j = dir.path().join("t.json");
        write_json_pretty(&j, &serde_json::json!({"a": [1, 2]})).unwrap();
        assert_eq!(
            std::fs::read_to_string(&j).unwrap(),
            "{\n  \"a\": [\n    1,\n    2\n  ]\n}\n"
        );
        let mut f = OutputFile::create(dir.path().join("trace.jsonl")).unwrap();
        writeln!(f, "line").unwrap();
        assert!(!dir.path().join("trace.jsonl").exists());
        f.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.path().join("trace.jsonl")).unwrap(),
            "line\n"
        );
        let err = write_file(dir.path(), b"x").unwrap_err();
        assert!(crate::message(&err).contains("is a folder"));
        create_dir_all(dir.path().join("x/y")).unwrap();
        assert!(dir.path().join("x/y").is_dir());
    }
}
