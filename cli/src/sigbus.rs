//! SIGBUS from a memory-mapped package: a clear error and exit status 1, not a silent crash.
//!
//! A package truncated by another process while it is mapped raises SIGBUS when a page past the
//! new end is touched. The readers check the file before every frame
//! ([`cloudloop_format::Package::check_unchanged`], which catches the common case), but a
//! truncation between that check and the read cannot be prevented with a map
//! (`cloudloop_format::ReadMode::Read` avoids the map altogether). [`install`] turns that
//! signal into the same "changed on disk" error the check gives. `cloudloop-play` and
//! `cloudloop-view` install it for the package they open.
//!
//! The handler cannot return (the faulting access would run again), so it writes a message
//! prepared beforehand with write(2) and ends the process with _exit(2), the only calls it
//! makes, both async-signal-safe. No temporary file needs removing here: the commands that map
//! a package write their outputs through [`cloudloop_format::atomic`], whose temporary files
//! the next run of any command removes.
#![allow(unsafe_code)]

use std::path::Path;
use std::sync::OnceLock;

/// The message the handler writes, set once by [`install`].
static MESSAGE: OnceLock<Vec<u8>> = OnceLock::new();

/// The message of a SIGBUS on `package` for the program `program` (one line, newline-ended).
pub fn message(program: &str, package: &Path) -> String {
    format!(
        "{program}: error: {}: the package changed on disk while in use (truncated while \
         mapped: SIGBUS); reopen it\n",
        package.display()
    )
}

#[cfg(unix)]
extern "C" fn on_sigbus(_: libc::c_int) {
    if let Some(m) = MESSAGE.get() {
        // SAFETY: `m` is a live, immutable buffer (a `OnceLock` is never reset); write(2) is
        // async-signal-safe.
        unsafe { libc::write(2, m.as_ptr().cast(), m.len()) };
    }
    // SAFETY: _exit(2) is async-signal-safe and does not return.
    unsafe { libc::_exit(1) }
}

/// Installs the handler for the process (Unix; elsewhere nothing): a SIGBUS then prints
/// [`message`] for `package` on stderr and exits with status 1. Once per process: a second call
/// keeps the first message. A failure to install is ignored (the command still runs, and a
/// SIGBUS then kills it as before).
pub fn install(program: &str, package: &Path) {
    let _ = MESSAGE.set(message(program, package).into_bytes());
    #[cfg(unix)]
    // SAFETY: a zeroed sigaction with a plain handler and an empty mask is valid; the handler
    // only performs async-signal-safe calls.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_sigbus as *const () as usize;
        libc::sigemptyset(&mut sa.sa_mask);
        libc::sigaction(libc::SIGBUS, &sa, std::ptr::null_mut());
    }
}
