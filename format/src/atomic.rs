//! Atomic output files: every output of every cloudloop binary goes through [`AtomicFile`].
//!
//! [`AtomicFile::create`] opens a temporary file `.<name>.tmp-<pid>` in the target's folder (so
//! the final rename never crosses file systems), [`AtomicFile::commit`] fsyncs it, renames it over
//! the target and fsyncs the folder, so the target path holds either its previous content or the
//! complete new file, never a partial one. Dropping an uncommitted file (an error, a panic that
//! unwinds) removes the temporary file. A process killed outright (SIGKILL, power loss) cannot
//! clean up: its temporary file stays until the next [`AtomicFile::create`] for the same target
//! removes it ([`remove_stale_temps`], only for writers whose process is known to be gone).
//!
//! Target rules, checked by [`AtomicFile::create`] and [`check_target`] before anything is
//! written (hostile-use hardening):
//! * the path has a file name and its folder exists and is a folder;
//! * an existing target must be a regular file: a folder, FIFO, socket, character or block
//!   device is refused, naming what it is (writing a "file" into a FIFO or a device would block
//!   or hit the device, and a rename would replace the special file);
//! * a symbolic link at the target is **not followed**: the rename replaces the link itself with
//!   the new file and whatever it pointed to is never written (so an output path cannot be used
//!   to overwrite a file elsewhere through a planted link). A link that resolves to something
//!   other than a regular file (`/dev/stdout`, a FIFO, a folder) is refused like that thing; a
//!   dangling link is replaced.
//!
//! Temporary names fit the 255-byte file-name limit: a target name too long for
//! `.<name>.tmp-<pid>` is cut (at a character boundary) and a hash of the whole name added,
//! `.<start of name>~<16 hex digits>.tmp-<pid>` ([`temp_name`]).
//!
//! Signals: every live temporary file is listed in a process-wide registry;
//! [`remove_live_temps`] removes them all. The binaries call it from their SIGINT/SIGTERM/SIGHUP
//! handling (`cloudloop-cli`'s `signals` module) before re-raising the signal, so an
//! interrupted command leaves no temporary file either. This library installs no handler.
//!
//! One process writes a given target through one `AtomicFile` at a time (the temporary name is
//! per target and process). [`same_file`] compares two paths by (device, inode), for callers
//! that must refuse to overwrite one of their inputs.

use std::fs::{File, OpenOptions};
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use crate::error::{Error, Result};

/// The longest file name most file systems accept, in bytes.
pub const MAX_NAME_BYTES: usize = 255;

/// Bytes a temporary name adds to the target name: `.`, `.tmp-` and a pid of up to 10 digits.
const TEMP_OVERHEAD: usize = 1 + 5 + 10;

/// The part of a temporary name before the pid: `.<name>.tmp-`, or, when that would not leave
/// room for a pid within [`MAX_NAME_BYTES`], `.<start of name>~<fnv-1a 64 of name>.tmp-`.
fn temp_prefix(name: &str) -> String {
    if name.len() + TEMP_OVERHEAD <= MAX_NAME_BYTES {
        return format!(".{name}.tmp-");
    }
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    // `~` and 16 hex digits replace the cut end.
    let mut keep = MAX_NAME_BYTES - TEMP_OVERHEAD - 17;
    while !name.is_char_boundary(keep) {
        keep -= 1;
    }
    format!(".{}~{h:016x}.tmp-", &name[..keep])
}

/// The temporary name a writer of process `pid` uses for the target file `name` (at most
/// [`MAX_NAME_BYTES`] bytes; see the module docs).
pub fn temp_name(name: &str, pid: u32) -> String {
    format!("{}{pid}", temp_prefix(name))
}

/// The temporary files of this process's uncommitted [`AtomicFile`]s.
static LIVE_TEMPS: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn live_temps() -> MutexGuard<'static, Vec<PathBuf>> {
    // A panic while the list was held leaves it usable: it is only a list of paths.
    LIVE_TEMPS.lock().unwrap_or_else(|e| e.into_inner())
}

fn forget_temp(path: &Path) {
    let mut live = live_temps();
    if let Some(i) = live.iter().position(|p| p == path) {
        live.swap_remove(i);
    }
}

/// Proof that [`remove_live_temps`] ran: while it is alive, no [`AtomicFile`] of this process
/// can create a temporary file or commit.
#[derive(Debug)]
pub struct TempsRemoved {
    _live: MutexGuard<'static, Vec<PathBuf>>,
    /// The temporary files removed.
    pub removed: Vec<PathBuf>,
}

/// Remove the temporary file of every uncommitted [`AtomicFile`] of this process, for a process
/// about to die from a signal. The returned guard holds the registry: while the caller keeps
/// it, no new temporary file can be created (and none committed), so nothing appears between
/// the cleanup and the caller's exit. Errors are ignored (a temporary file already renamed or
/// removed is fine).
pub fn remove_live_temps() -> TempsRemoved {
    let mut live = live_temps();
    let removed: Vec<PathBuf> = live
        .drain(..)
        .filter(|p| std::fs::remove_file(p).is_ok())
        .collect();
    TempsRemoved {
        _live: live,
        removed,
    }
}

/// Whether process `pid` may still be running. `false` only when the system says for sure that
/// it is not: on Linux, when `/proc` is mounted and has no entry for it. Elsewhere, always `true`.
pub(crate) fn may_be_running(pid: u32) -> bool {
    if cfg!(target_os = "linux") && Path::new("/proc/self").exists() {
        Path::new("/proc").join(pid.to_string()).exists()
    } else {
        true
    }
}

/// Remove the temporary files that writers of `name` left in `dir` when they were killed
/// (SIGKILL, power loss: no destructor ran). A temporary file is only removed when its process is
/// known to be gone, so a writer still running into the same target is never disturbed. Best
/// effort: failures are ignored (the new write does not depend on them). Returns what it removed.
pub fn remove_stale_temps(dir: &Path, name: &str) -> Vec<PathBuf> {
    let prefix = temp_prefix(name);
    let own = std::process::id();
    let mut removed = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return removed;
    };
    for entry in entries.flatten() {
        let file_name = entry.file_name();
        let Some(pid) = file_name
            .to_str()
            .and_then(|n| n.strip_prefix(&prefix))
            .filter(|p| !p.is_empty() && p.bytes().all(|c| c.is_ascii_digit()))
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        let is_file = entry.file_type().map(|t| t.is_file()).unwrap_or(false);
        if pid == own || !is_file || may_be_running(pid) {
            continue;
        }
        let path = entry.path();
        if std::fs::remove_file(&path).is_ok() {
            removed.push(path);
        }
    }
    removed
}

/// What a non-regular file system entry is, in words (for error messages): "a FIFO (named
/// pipe)", "a socket", "a character device", "a block device", "a folder".
pub fn kind_of(ft: std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if ft.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if ft.is_socket() {
            return "a socket";
        }
        if ft.is_char_device() {
            return "a character device";
        }
        if ft.is_block_device() {
            return "a block device";
        }
    }
    if ft.is_dir() {
        "a folder"
    } else {
        "not a regular file"
    }
}

/// Where an output file will be written: its folder, its file name and the temporary file.
#[derive(Debug, Clone)]
struct Target {
    final_path: PathBuf,
    dir: PathBuf,
    name: String,
    tmp_path: PathBuf,
}

impl Target {
    /// Check the output path against the rules of the module docs.
    fn resolve(final_path: &Path) -> Result<Target> {
        let invalid = |reason: String| Error::Invalid {
            path: final_path.to_path_buf(),
            reason,
        };
        let name = final_path
            .file_name()
            .ok_or_else(|| invalid("output path has no file name".into()))?
            .to_string_lossy()
            .into_owned();
        let dir = match final_path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        if !dir.exists() {
            return Err(Error::Io {
                path: final_path.to_path_buf(),
                action: "output folder does not exist",
                source: std::io::Error::from(std::io::ErrorKind::NotFound),
            });
        }
        if !dir.is_dir() {
            return Err(invalid(format!(
                "the output folder {} is not a folder",
                dir.display()
            )));
        }
        match std::fs::symlink_metadata(final_path) {
            Ok(m) if m.file_type().is_dir() => {
                return Err(invalid(
                    "is a folder: give the output's file name, e.g. out/clouds.cloudloop".into(),
                ))
            }
            Ok(m) if m.file_type().is_symlink() => {
                // Not followed, but a link to a special file (`/dev/stdout`, a FIFO, a folder)
                // is refused like the special file itself: replacing it is never what was meant.
                if let Ok(t) = std::fs::metadata(final_path) {
                    if !t.file_type().is_file() {
                        return Err(invalid(format!(
                            "is a symbolic link to {}, not to a regular file: refusing to \
                             replace it",
                            kind_of(t.file_type())
                        )));
                    }
                }
            }
            Ok(m) if !m.file_type().is_file() => {
                return Err(invalid(format!(
                    "exists and is {}, not a regular file: refusing to replace it",
                    kind_of(m.file_type())
                )))
            }
            _ => {}
        }
        let tmp_path = dir.join(temp_name(&name, std::process::id()));
        Ok(Target {
            final_path: final_path.to_path_buf(),
            dir,
            name,
            tmp_path,
        })
    }

    /// Create the temporary file and list it in the registry of live temporary files (under
    /// the registry's lock, so a signal's cleanup sees every file created before it).
    fn create_temp(&self) -> Result<File> {
        let mut live = live_temps();
        let file = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(&self.tmp_path)
            .map_err(|source| Error::Io {
                path: self.tmp_path.clone(),
                action: "cannot create temporary output file",
                source,
            })?;
        live.push(self.tmp_path.clone());
        Ok(file)
    }
}

/// Check, leaving nothing behind, that an output file can be written at `path`: the rules of
/// the module docs hold and a file can be created in its folder (the temporary file is created
/// and removed again). Long jobs call this first, so an unusable output fails at once.
pub fn check_target(path: impl AsRef<Path>) -> Result<()> {
    let target = Target::resolve(path.as_ref())?;
    drop(target.create_temp()?);
    let removed = std::fs::remove_file(&target.tmp_path);
    forget_temp(&target.tmp_path);
    removed.map_err(|source| Error::Io {
        path: target.tmp_path.clone(),
        action: "cannot remove temporary output file",
        source,
    })
}

/// An output file written to a temporary file beside its target and renamed into place by
/// [`AtomicFile::commit`]. Unbuffered: wrap it in a `BufWriter` for small writes.
#[derive(Debug)]
pub struct AtomicFile {
    target: Target,
    /// `None` once committed.
    file: Option<File>,
}

impl AtomicFile {
    /// Start writing `path` (checked as in the module docs). Temporary files of the same target
    /// left by killed writers (their process is gone) are removed first.
    pub fn create(path: impl AsRef<Path>) -> Result<AtomicFile> {
        let target = Target::resolve(path.as_ref())?;
        remove_stale_temps(&target.dir, &target.name);
        let file = target.create_temp()?;
        Ok(AtomicFile {
            target,
            file: Some(file),
        })
    }

    /// The path the file will have once committed.
    pub fn path(&self) -> &Path {
        &self.target.final_path
    }

    /// The temporary file being written.
    pub fn temp_path(&self) -> &Path {
        &self.target.tmp_path
    }

    fn file(&mut self) -> &mut File {
        self.file.as_mut().expect("AtomicFile used after commit")
    }

    /// Fsync the file, rename it over the target and fsync the folder (best effort: a folder
    /// that cannot be opened or synced does not undo the rename). Returns the final path.
    pub fn commit(mut self) -> Result<PathBuf> {
        let file = self.file.take().expect("AtomicFile committed twice");
        let tmp = self.target.tmp_path.clone();
        let synced = file.sync_all();
        drop(file);
        if let Err(source) = synced {
            let _ = std::fs::remove_file(&tmp);
            forget_temp(&tmp);
            return Err(Error::Io {
                path: tmp,
                action: "cannot sync the output file",
                source,
            });
        }
        let renamed = {
            // Under the registry's lock: a signal's cleanup runs wholly before or after this.
            let mut live = live_temps();
            let r = std::fs::rename(&tmp, &self.target.final_path);
            if r.is_err() {
                let _ = std::fs::remove_file(&tmp);
            }
            if let Some(i) = live.iter().position(|p| *p == tmp) {
                live.swap_remove(i);
            }
            r
        };
        if let Err(source) = renamed {
            return Err(Error::Io {
                path: self.target.final_path.clone(),
                action: "cannot move the finished file into place",
                source,
            });
        }
        // Make the rename durable.
        if let Ok(d) = File::open(&self.target.dir) {
            let _ = d.sync_all();
        }
        Ok(self.target.final_path.clone())
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file().write(buf)
    }
    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.file().write_all(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file().flush()
    }
}

impl Seek for AtomicFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.file().seek(pos)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if let Some(f) = self.file.take() {
            drop(f);
            let _ = std::fs::remove_file(&self.target.tmp_path);
            forget_temp(&self.target.tmp_path);
        }
    }
}

/// Whether `a` and `b` name the same existing file (same device and inode on Unix; elsewhere the
/// same canonical path). `false` when either does not exist.
pub fn same_file(a: impl AsRef<Path>, b: impl AsRef<Path>) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (std::fs::metadata(a), std::fs::metadata(b)) {
            (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
            (Ok(x), Ok(y)) => x == y,
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::dead_pid;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn commit_replaces_the_target_and_drop_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.bin");
        std::fs::write(&p, b"old").unwrap();
        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(b"new content").unwrap();
        assert_eq!(
            std::fs::read(&p).unwrap(),
            b"old",
            "target untouched until commit"
        );
        assert!(f.temp_path().exists());
        assert_eq!(f.commit().unwrap(), p);
        assert_eq!(std::fs::read(&p).unwrap(), b"new content");
        assert_eq!(names(dir.path()), ["out.bin"]);

        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(b"partial").unwrap();
        drop(f);
        assert_eq!(std::fs::read(&p).unwrap(), b"new content");
        assert_eq!(names(dir.path()), ["out.bin"], "no temporary file left");
    }

    #[test]
    fn seek_rewrites_in_the_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("h.bin");
        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(b"0000abcd").unwrap();
        f.seek(SeekFrom::Start(0)).unwrap();
        f.write_all(b"HEAD").unwrap();
        f.commit().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"HEADabcd");
    }

    #[test]
    fn bad_targets_are_refused_with_what_they_are() {
        let dir = tempfile::tempdir().unwrap();
        let err = AtomicFile::create(dir.path()).unwrap_err().to_string();
        assert!(err.contains("is a folder"), "{err}");
        let err = AtomicFile::create(dir.path().join("missing/x.bin"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("output folder does not exist"), "{err}");
        let file = dir.path().join("f");
        std::fs::write(&file, b"x").unwrap();
        let err = AtomicFile::create(file.join("x.bin"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("is not a folder"), "{err}");
        #[cfg(unix)]
        {
            let err = AtomicFile::create("/dev/null").unwrap_err().to_string();
            assert!(err.contains("a character device"), "{err}");
            let fifo = dir.path().join("pipe");
            let ok = std::process::Command::new("mkfifo")
                .arg(&fifo)
                .status()
                .map(|s| s.success())
                .unwrap_or(false);
            if ok {
                let err = AtomicFile::create(&fifo).unwrap_err().to_string();
                assert!(err.contains("FIFO"), "{err}");
                assert!(check_target(&fifo).is_err());
            }
        }
        assert!(check_target(dir.path().join("fine.bin")).is_ok());
        assert!(!dir.path().join("fine.bin").exists());
    }

    #[test]
    #[cfg(unix)]
    fn a_symlink_target_is_replaced_not_followed() {
        let dir = tempfile::tempdir().unwrap();
        let victim = dir.path().join("victim");
        std::fs::write(&victim, b"precious").unwrap();
        let link = dir.path().join("out.bin");
        std::os::unix::fs::symlink(&victim, &link).unwrap();
        let mut f = AtomicFile::create(&link).unwrap();
        f.write_all(b"output").unwrap();
        f.commit().unwrap();
        assert_eq!(std::fs::read(&victim).unwrap(), b"precious");
        assert!(!std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(&link).unwrap(), b"output");

        // Links to special files are refused, dangling links replaced.
        let to_dir = dir.path().join("to_dir");
        std::os::unix::fs::symlink(dir.path(), &to_dir).unwrap();
        let err = AtomicFile::create(&to_dir).unwrap_err().to_string();
        assert!(err.contains("symbolic link to a folder"), "{err}");
        let to_null = dir.path().join("to_null");
        std::os::unix::fs::symlink("/dev/null", &to_null).unwrap();
        let err = AtomicFile::create(&to_null).unwrap_err().to_string();
        assert!(err.contains("symbolic link to a character device"), "{err}");
        let dangling = dir.path().join("dangling");
        std::os::unix::fs::symlink(dir.path().join("gone"), &dangling).unwrap();
        AtomicFile::create(&dangling).unwrap().commit().unwrap();
        assert!(std::fs::symlink_metadata(&dangling).unwrap().is_file());
        assert!(!dir.path().join("gone").exists());
    }

    #[test]
    fn same_file_compares_identity() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a");
        let b = dir.path().join("b");
        std::fs::write(&a, b"1").unwrap();
        std::fs::write(&b, b"1").unwrap();
        assert!(same_file(&a, &a));
        assert!(same_file(&a, dir.path().join(".").join("a")));
        assert!(!same_file(&a, &b), "equal content is not the same file");
        assert!(!same_file(&a, dir.path().join("missing")));
        #[cfg(unix)]
        {
            let h = dir.path().join("hard");
            std::fs::hard_link(&a, &h).unwrap();
            assert!(same_file(&a, &h));
        }
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn create_removes_temp_files_of_dead_writers_only() {
        let dir = tempfile::tempdir().unwrap();
        let dead = dead_pid();
        assert!(!may_be_running(dead), "pid {dead} was reused already");
        let stale = dir.path().join(temp_name("x.npy", dead));
        let live = dir
            .path()
            .join(temp_name("x.npy", std::os::unix::process::parent_id()));
        std::fs::write(&stale, b"old").unwrap();
        std::fs::write(&live, b"running").unwrap();
        let f = AtomicFile::create(dir.path().join("x.npy")).unwrap();
        assert!(!stale.exists());
        assert!(live.exists());
        f.commit().unwrap();
    }

    #[test]
    fn temp_names_fit_the_name_limit() {
        let dir = tempfile::tempdir().unwrap();
        for len in [1usize, 200, 239, 240, 250, 254, 255] {
            let name = "é".repeat(len / 2) + &"n".repeat(len % 2);
            assert_eq!(name.len(), len);
            let t = temp_name(&name, u32::MAX);
            assert!(t.len() <= MAX_NAME_BYTES, "{len}: {} bytes", t.len());
            assert!(t.starts_with('.') && t.ends_with(".tmp-4294967295"));
            let p = dir.path().join(&name);
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"x").unwrap();
            f.commit().unwrap();
            assert_eq!(std::fs::read(&p).unwrap(), b"x");
        }
        // Two long names differing only at the end get different temporary names.
        let a = "a".repeat(250) + "1";
        let b = "a".repeat(250) + "2";
        assert_ne!(temp_name(&a, 7), temp_name(&b, 7));
        #[cfg(target_os = "linux")]
        {
            let stale = dir.path().join(temp_name(&a, dead_pid()));
            std::fs::write(&stale, b"old").unwrap();
            assert_eq!(remove_stale_temps(dir.path(), &a), vec![stale]);
        }
    }

    #[test]
    fn remove_stale_temps_reports_what_it_removed() {
        let dir = tempfile::tempdir().unwrap();
        assert!(remove_stale_temps(dir.path(), "x").is_empty());
        assert!(remove_stale_temps(&dir.path().join("missing"), "x").is_empty());
        let own = dir.path().join(temp_name("x", std::process::id()));
        std::fs::write(&own, b"mine").unwrap();
        assert!(remove_stale_temps(dir.path(), "x").is_empty());
        assert!(
            own.exists(),
            "the calling process's own temp name is never removed"
        );
        #[cfg(target_os = "linux")]
        {
            let stale = dir.path().join(temp_name("x", dead_pid()));
            std::fs::write(&stale, b"old").unwrap();
            assert_eq!(remove_stale_temps(dir.path(), "x"), vec![stale]);
        }
    }
}
