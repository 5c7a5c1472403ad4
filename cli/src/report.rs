//! One error reporter for every binary.
//!
//! Exit codes: 0 success, 1 error, 2 usage error (clap's own usage errors exit 2 as well), and 0
//! when the error is a broken pipe (the reader of stdout went away, e.g. `| head`): nothing is
//! printed then. The message is `NAME: error: <error>: <cause>: ...`, each cause added unless
//! the text so far already contains it (the library errors embed their source's text, and every
//! one names the file it is about).

use std::fmt;
use std::io::ErrorKind;
use std::process::ExitCode;

/// Exit status of a failed run.
pub const EXIT_ERROR: u8 = 1;
/// Exit status of a usage error (a bad combination of arguments that clap cannot express).
pub const EXIT_USAGE: u8 = 2;

/// A usage error: reported like any error, but the binary exits with [`EXIT_USAGE`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Usage(pub String);

impl fmt::Display for Usage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Usage {}

/// Runs a binary's body and turns its result into the exit status, reporting an error as the
/// module docs say. `name` is the binary's name, e.g. `cloudloop-bake`.
///
/// It first installs the signal handling of [`crate::signals`] (SIGINT/SIGTERM/SIGHUP remove
/// unfinished outputs' temporary files, then end the process with the signal), and refuses a
/// `CLOUDLOOP_ISA` that names no instruction set or one this CPU lacks (a usage error), before
/// any kernel could meet it.
pub fn main(name: &str, run: impl FnOnce() -> anyhow::Result<ExitCode>) -> ExitCode {
    crate::signals::install();
    if let Err(e) = cloudloop_isa::from_env() {
        return report(name, &anyhow::Error::new(Usage(e.to_string())));
    }
    match run() {
        Ok(code) => code,
        Err(e) => report(name, &e),
    }
}

/// `--version` text of every binary: the version and the vector unit its kernels run
/// ([`cloudloop_isa`]: the best this CPU has, or what `CLOUDLOOP_ISA` forces), e.g.
/// `0.1.0 (vector unit avx512; this CPU has sse2 avx2 avx512)`.
pub fn long_version() -> &'static str {
    static TEXT: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    TEXT.get_or_init(|| {
        let have: Vec<&str> = cloudloop_isa::Isa::available()
            .iter()
            .map(|i| i.name())
            .collect();
        let unit = match cloudloop_isa::from_env() {
            Ok(isa) => isa.to_string(),
            Err(e) => format!("none: {e}"),
        };
        format!(
            "{} (vector unit {unit}; this CPU has {})",
            env!("CARGO_PKG_VERSION"),
            have.join(" ")
        )
    })
}

/// Reports `e` on stderr (unless it is a broken pipe) and returns the exit status for it.
pub fn report(name: &str, e: &anyhow::Error) -> ExitCode {
    if is_broken_pipe(e) {
        return ExitCode::SUCCESS;
    }
    // A closed stderr cannot be reported anywhere: print_stderr ignores that write error.
    crate::output::print_stderr(&format!("{name}: error: {}\n", message(e)));
    ExitCode::from(exit_status(e))
}

/// The exit status for an error: [`EXIT_USAGE`] for a [`Usage`] error, 0 for a broken pipe,
/// [`EXIT_ERROR`] otherwise.
pub fn exit_status(e: &anyhow::Error) -> u8 {
    if is_broken_pipe(e) {
        0
    } else if e.chain().any(|c| c.is::<Usage>()) {
        EXIT_USAGE
    } else {
        EXIT_ERROR
    }
}

/// Whether the error (or one of its causes) is an I/O error of kind `BrokenPipe`.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == ErrorKind::BrokenPipe)
    })
}

/// The error and its causes joined by `": "`, skipping causes whose text the message already
/// contains.
pub fn message(e: &anyhow::Error) -> String {
    let mut msg = String::new();
    for cause in e.chain() {
        let t = cause.to_string();
        if msg.is_empty() {
            msg = t;
        } else if !msg.contains(&t) {
            msg.push_str(": ");
            msg.push_str(&t);
        }
    }
    msg
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn message_joins_new_causes_only() {
        let io = std::io::Error::new(ErrorKind::NotFound, "no such file");
        let e = anyhow::Error::new(io).context("cannot open a.npy");
        assert_eq!(message(&e), "cannot open a.npy: no such file");
        let inner = anyhow::anyhow!("disk full");
        let e = inner.context("out.png: write failed: disk full");
        assert_eq!(message(&e), "out.png: write failed: disk full");
        assert_eq!(exit_status(&e), EXIT_ERROR);
    }

    #[test]
    fn usage_and_broken_pipe_statuses() {
        let e = anyhow::Error::new(Usage("--fps must be at least 1".into()));
        assert_eq!(exit_status(&e), EXIT_USAGE);
        assert_eq!(message(&e), "--fps must be at least 1");
        let r: anyhow::Result<()> = Err(std::io::Error::from(ErrorKind::BrokenPipe).into());
        let e = r.context("cannot write to stdout").unwrap_err();
        assert!(is_broken_pipe(&e));
        assert_eq!(exit_status(&e), 0);
        assert_eq!(report("t", &e), ExitCode::SUCCESS);
        let other = anyhow::Error::new(std::io::Error::from(ErrorKind::PermissionDenied));
        assert!(!is_broken_pipe(&other));
    }

    #[test]
    fn main_passes_the_body_status_through() {
        assert_eq!(main("t", || Ok(ExitCode::from(3))), ExitCode::from(3));
        assert_eq!(main("t", || anyhow::bail!("boom")), ExitCode::from(1));
    }
}
