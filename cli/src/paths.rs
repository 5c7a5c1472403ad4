//! Checks of a command's input and output paths, made before any work starts (hostile-use
//! hardening, issue 16):
//!
//! * [`check_input_file`]: an input must be a regular file (a FIFO would block the reader, a
//!   device would be read forever); the error says what it is instead.
//! * [`check_outputs`]: no output may be one of the inputs (the same file by device and inode,
//!   [`cloudloop_format::atomic::same_file`], so hard links and `./x` spellings are caught) and
//!   no two outputs may name the same file (the same inode, or the same file name in the same
//!   folder for files that do not exist yet).
//! * [`reject_dash`] and [`require_extension`]: `-` is not a file name for binary outputs, and
//!   an image output must be named after its format (`.png`, `.gif`).
//! * [`prepare_frame_dir`]: a folder of numbered frame files (`stream --out`, `render --out`,
//!   `cloudloop-synth --out`) that already holds frame files by our names (from an earlier,
//!   perhaps longer, run) is refused unless `--force`, which deletes those files (and only
//!   those) first; other files in the folder are left alone.
//!
//! Output files themselves are written through [`cloudloop_format::atomic::AtomicFile`], which
//! refuses a special file at the target and replaces (never follows) a symbolic link.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use cloudloop_format::atomic::kind_of;
use cloudloop_format::atomic::same_file;

use crate::Usage;

/// Refuse an input that is missing or not a regular file (following symbolic links), without
/// opening it: opening a FIFO would block until a writer appears.
pub fn check_input_file(path: &Path) -> Result<()> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(m) => bail!(
            "{}: is {}, not a regular file: refusing to read it",
            path.display(),
            kind_of(m.file_type())
        ),
        Err(e) => {
            let dangling = e.kind() == std::io::ErrorKind::NotFound
                && std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink());
            if dangling {
                bail!(
                    "{}: no such file: it is a symbolic link to a path that does not exist",
                    path.display()
                )
            }
            Err(e).with_context(|| format!("cannot open {}", path.display()))
        }
    }
}

/// The identity of an output path that may not exist yet: its folder resolved through links
/// plus its file name.
fn resolved_name(p: &Path) -> Option<PathBuf> {
    let name = p.file_name()?;
    let dir = match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    Some(std::fs::canonicalize(dir).ok()?.join(name))
}

/// Whether two output paths would write the same file.
fn same_output(a: &Path, b: &Path) -> bool {
    same_file(a, b) || matches!((resolved_name(a), resolved_name(b)), (Some(x), Some(y)) if x == y)
}

/// Refuse outputs that are inputs or that collide with each other. `inputs` and `outputs` are
/// `(what, path)` pairs, `what` naming the argument in the message (e.g. `"--heatmap"`,
/// `"the package"`).
pub fn check_outputs(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> Result<()> {
    for (k, (what, out)) in outputs.iter().enumerate() {
        for (iwhat, input) in inputs {
            if same_file(input, out) {
                bail!(
                    "{what} {} is the same file as {iwhat} {}: refusing to overwrite an input",
                    out.display(),
                    input.display()
                );
            }
        }
        for (owhat, other) in &outputs[..k] {
            if same_output(other, out) {
                bail!(
                    "{owhat} {} and {what} {} are the same file: give each output its own name",
                    other.display(),
                    out.display()
                );
            }
        }
    }
    Ok(())
}

/// Refuse `-` as the name of an output that cannot go to stdout (a usage error).
pub fn reject_dash(what: &str, path: &Path) -> Result<()> {
    if path.as_os_str() == "-" {
        return Err(Usage(format!(
            "{what} -: this output cannot be written to stdout; give a file name (./- for a \
             file named \"-\")"
        ))
        .into());
    }
    Ok(())
}

/// Refuse an output whose name does not end in `.ext` (any case): the file is written in that
/// format whatever its name says (a usage error).
pub fn require_extension(what: &str, path: &Path, ext: &str) -> Result<()> {
    let ok = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case(ext));
    if !ok {
        return Err(Usage(format!(
            "{what} {}: the file is written as {}; give a name ending in .{ext}",
            path.display(),
            ext.to_ascii_uppercase()
        ))
        .into());
    }
    Ok(())
}

/// Whether `name` is `<prefix><digits>.<ext>` for one of `exts` (at least one digit): the
/// names of numbered frame files.
pub fn is_numbered(name: &str, prefix: &str, exts: &[&str]) -> bool {
    let Some(rest) = name.strip_prefix(prefix) else {
        return false;
    };
    let Some((digits, ext)) = rest.split_once('.') else {
        return false;
    };
    !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) && exts.contains(&ext)
}

/// Prepare the folder `dir` of a command writing numbered frame files (the module docs):
/// create it if missing; refuse when one of `others` (the command's inputs and other outputs)
/// is a file in it with one of our names (`ours`); when it already holds files named by
/// `ours`, refuse unless `force`, and with `force` delete them (only them). `option` names the
/// argument in messages, e.g. `"--out"`.
pub fn prepare_frame_dir(
    option: &str,
    dir: &Path,
    ours: impl Fn(&str) -> bool,
    force: bool,
    others: &[&Path],
) -> Result<()> {
    match std::fs::metadata(dir) {
        Ok(m) if !m.is_dir() => bail!(
            "{option} {}: is {}, not a folder",
            dir.display(),
            if m.is_file() {
                "a regular file"
            } else {
                kind_of(m.file_type())
            }
        ),
        Ok(_) => {}
        Err(_) => crate::create_dir_all(dir)?,
    }
    let canon = std::fs::canonicalize(dir)
        .with_context(|| format!("cannot resolve {option} {}", dir.display()))?;
    for other in others {
        let inside = resolved_name(other).is_some_and(|r| r.parent() == Some(canon.as_path()));
        let named = other
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(&ours);
        if inside && named {
            bail!(
                "{} is in {option} {} under a name this command writes: refusing to overwrite it",
                other.display(),
                dir.display()
            );
        }
    }
    let mut found: Vec<String> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list {option} {}", dir.display()))?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|n| ours(n))
        .collect();
    if found.is_empty() {
        return Ok(());
    }
    found.sort();
    if !force {
        bail!(
            "{option} {} already holds {} frame file(s) of an earlier run ({}{}): choose an \
             empty folder, remove them, or pass --force to delete them first",
            dir.display(),
            found.len(),
            found[0],
            if found.len() > 1 { ", ..." } else { "" }
        );
    }
    for n in &found {
        let p = dir.join(n);
        std::fs::remove_file(&p)
            .with_context(|| format!("--force: cannot remove {}", p.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbered_names() {
        let ext = ["npy", "raw"];
        assert!(is_numbered("density_000012.npy", "density_", &ext));
        assert!(is_numbered("density_1.raw", "density_", &ext));
        assert!(!is_numbered("density_.npy", "density_", &ext));
        assert!(!is_numbered("density_00a1.npy", "density_", &ext));
        assert!(!is_numbered("density_0001.png", "density_", &ext));
        assert!(!is_numbered("x_0001.npy", "density_", &ext));
    }

    #[test]
    fn outputs_against_inputs_and_each_other() {
        let dir = tempfile::tempdir().unwrap();
        let pkg = dir.path().join("p.cloudloop");
        std::fs::write(&pkg, b"x").unwrap();
        let other = dir.path().join("a.npy");
        let spelled = dir.path().join(".").join("p.cloudloop");
        let e = check_outputs(&[("the package", &pkg)], &[("--out", &spelled)]).unwrap_err();
        assert!(
            e.to_string().contains("refusing to overwrite an input"),
            "{e}"
        );
        #[cfg(unix)]
        {
            let hard = dir.path().join("hard");
            std::fs::hard_link(&pkg, &hard).unwrap();
            assert!(check_outputs(&[("the package", &pkg)], &[("--gif", &hard)]).is_err());
        }
        let twice = dir.path().join("sub/../a.npy");
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        let e = check_outputs(&[], &[("--distances", &other), ("--out", &twice)]).unwrap_err();
        assert!(e.to_string().contains("are the same file"), "{e}");
        assert!(check_outputs(
            &[("p", &pkg)],
            &[("a", &other), ("b", &dir.path().join("b"))]
        )
        .is_ok());
    }

    #[test]
    fn dash_extension_and_inputs() {
        let e = reject_dash("--distances", Path::new("-")).unwrap_err();
        assert_eq!(crate::report::exit_status(&e), crate::report::EXIT_USAGE);
        assert!(reject_dash("--distances", Path::new("./-")).is_ok());
        assert!(require_extension("--heatmap", Path::new("h.PNG"), "png").is_ok());
        let e = require_extension("--heatmap", Path::new("h.jpg"), "png").unwrap_err();
        assert!(e.to_string().contains("written as PNG"), "{e}");
        assert!(require_extension("--gif", Path::new("anim"), "gif").is_err());
        let dir = tempfile::tempdir().unwrap();
        let e = check_input_file(dir.path()).unwrap_err();
        assert!(e.to_string().contains("is a folder"), "{e}");
        let e = check_input_file(&dir.path().join("missing")).unwrap_err();
        assert!(crate::message(&e).contains("cannot open"), "{e}");
        #[cfg(unix)]
        {
            let l = dir.path().join("link");
            std::os::unix::fs::symlink(dir.path().join("gone"), &l).unwrap();
            let e = check_input_file(&l).unwrap_err();
            assert!(
                e.to_string()
                    .contains("no such file: it is a symbolic link"),
                "{e}"
            );
        }
    }

    #[test]
    fn frame_dirs_refuse_earlier_frames_unless_forced() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("frames");
        let ours = |n: &str| is_numbered(n, "frame_", &["png"]);
        prepare_frame_dir("--out", &out, ours, false, &[]).unwrap();
        assert!(out.is_dir());
        std::fs::write(out.join("frame_000003.png"), b"old").unwrap();
        std::fs::write(out.join("notes.txt"), b"keep").unwrap();
        let e = prepare_frame_dir("--out", &out, ours, false, &[]).unwrap_err();
        assert!(e.to_string().contains("--force"), "{e}");
        let pkg = out.join("frame_000001.png");
        std::fs::write(&pkg, b"input").unwrap();
        let e = prepare_frame_dir("--out", &out, ours, true, &[&pkg]).unwrap_err();
        assert!(e.to_string().contains("refusing to overwrite"), "{e}");
        assert!(pkg.exists());
        prepare_frame_dir("--out", &out, ours, true, &[]).unwrap();
        assert!(!out.join("frame_000003.png").exists());
        assert!(out.join("notes.txt").exists());
        let file = dir.path().join("file");
        std::fs::write(&file, b"x").unwrap();
        let e = prepare_frame_dir("--out", &file, ours, false, &[]).unwrap_err();
        assert!(e.to_string().contains("not a folder"), "{e}");
    }
}
