//! Error codes, the thread-local last error, and the guard every entry point runs in.

use std::cell::RefCell;
use std::ffi::{c_char, c_int, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

use cloudloop_format::Error as FormatError;
use cloudloop_player::PlayerError;

/// Success.
pub const CL_OK: c_int = 0;
/// A required pointer argument is NULL.
pub const CL_ERR_NULL: c_int = 1;
/// A buffer or a `struct_size` does not have the size the call needs.
pub const CL_ERR_SIZE: c_int = 2;
/// An argument has a value the call does not accept (an unknown enum value, an empty path).
pub const CL_ERR_ARGUMENT: c_int = 3;
/// The operating system refused an operation (open, read, map, stat, start a thread).
pub const CL_ERR_IO: c_int = 4;
/// The file is not a package this library can read (malformed, unsupported version or codec,
/// over the reader's limits).
pub const CL_ERR_INVALID_PACKAGE: c_int = 5;
/// Stored bytes fail their checksum: the package was damaged after the bake.
pub const CL_ERR_DAMAGED: c_int = 6;
/// The package file changed on disk (truncated or rewritten) while in use: reopen it.
pub const CL_ERR_CHANGED: c_int = 7;
/// The package cannot be played, or the player's frame producer stopped.
pub const CL_ERR_PLAYBACK: c_int = 8;
/// An internal error (a Rust panic caught at the boundary). Please report it.
pub const CL_ERR_INTERNAL: c_int = 9;

/// A failed call: its code and the message `cl_last_error` returns.
#[derive(Debug)]
pub(crate) struct Failure {
    pub(crate) code: c_int,
    pub(crate) message: String,
}

impl Failure {
    pub(crate) fn new(code: c_int, message: impl Into<String>) -> Failure {
        Failure {
            code,
            message: message.into(),
        }
    }
    pub(crate) fn null(call: &str, arg: &str) -> Failure {
        Failure::new(CL_ERR_NULL, format!("{call}: {arg} is NULL"))
    }
}

fn format_code(e: &FormatError) -> c_int {
    match e {
        FormatError::Io { .. } => CL_ERR_IO,
        FormatError::Checksum { .. } => CL_ERR_DAMAGED,
        FormatError::Changed { .. } => CL_ERR_CHANGED,
        _ => CL_ERR_INVALID_PACKAGE,
    }
}

impl From<FormatError> for Failure {
    fn from(e: FormatError) -> Failure {
        Failure::new(format_code(&e), e.to_string())
    }
}

impl From<PlayerError> for Failure {
    fn from(e: PlayerError) -> Failure {
        let code = match &e {
            PlayerError::Format(f) => format_code(f),
            PlayerError::Resource { .. } => CL_ERR_IO,
            PlayerError::BufferSize { .. } => CL_ERR_SIZE,
            _ => CL_ERR_PLAYBACK,
        };
        Failure::new(code, e.to_string())
    }
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_last_error(message: &str) {
    // Interior NULs cannot occur in our messages except through a path; replace them.
    let c = CString::new(message.replace('\0', "\\0")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// The message of the last failing call on this thread ("" when none failed yet). Valid until
/// the next failing call on this thread.
pub(crate) fn last_error_ptr() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_owned()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic payload".to_owned()
    }
}

/// Run the body of entry point `call`: a panic becomes [`CL_ERR_INTERNAL`], a failure its code;
/// both set the thread's last error. No unwind ever crosses the C boundary.
pub(crate) fn guard(call: &str, body: impl FnOnce() -> Result<(), Failure>) -> c_int {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => CL_OK,
        Ok(Err(f)) => {
            set_last_error(&f.message);
            f.code
        }
        Err(payload) => {
            set_last_error(&format!(
                "{call}: internal error (a bug in cloudloop, please report it): {}",
                panic_message(&*payload)
            ));
            CL_ERR_INTERNAL
        }
    }
}

/// [`guard`] for entry points that return a value instead of a code: `fallback` on failure
/// or panic (the last error says why).
pub(crate) fn guard_value<T: Copy>(
    call: &str,
    fallback: T,
    body: impl FnOnce() -> Result<T, Failure>,
) -> T {
    let mut out = fallback;
    guard(call, || {
        out = body()?;
        Ok(())
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::ffi::CStr;

    fn last() -> String {
        // SAFETY: last_error_ptr points at the thread's NUL-terminated message.
        unsafe { CStr::from_ptr(last_error_ptr()) }
            .to_string_lossy()
            .into_owned()
    }

    #[test]
    fn a_panic_becomes_an_internal_error_with_its_message() {
        let code = guard("cl_test", || panic!("boom {}", 42));
        assert_eq!(code, CL_ERR_INTERNAL);
        assert!(last().contains("cl_test: internal error"), "{}", last());
        assert!(last().contains("boom 42"), "{}", last());
        assert_eq!(guard_value("cl_test_value", 7u32, || panic!("x")), 7);
        assert!(last().starts_with("cl_test_value"), "{}", last());
    }

    #[test]
    fn failures_set_the_thread_local_message_and_success_keeps_it() {
        assert_eq!(
            guard("t", || Err(Failure::null("cl_x", "out"))),
            CL_ERR_NULL
        );
        assert_eq!(last(), "cl_x: out is NULL");
        assert_eq!(guard("t", || Ok(())), CL_OK);
        assert_eq!(last(), "cl_x: out is NULL");
        let other = std::thread::spawn(last).join().unwrap();
        assert_eq!(other, "", "the message is per thread");
    }
}
