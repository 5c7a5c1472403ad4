//! cloudloop-ffi: the C ABI of the cloudloop player, for game engines.
//!
//! Builds `libcloudloop.so` and `libcloudloop.a`; `include/cloudloop.h` (generated from this
//! crate by cbindgen, committed, checked by `tests/header.rs`) is the contract. The entry points
//! are thin: they check pointers and sizes, call [`cloudloop_player::Player`] and
//! [`cloudloop_format::Package`], and turn every failure into an error code plus a thread-local
//! message (`cl_last_error`). Each one runs inside `error::guard`, which catches panics, so no
//! Rust unwind crosses the boundary.
//!
//! Code map: `error` (codes, last error, the guard), `package` (`cl_package_*`), `player`
//! (`cl_player_*`, `cl_frame`). The `unsafe` of this crate is the raw-pointer boundary itself:
//! the `unsafe extern "C"` entry points and the dereferences in `deref`, `deref_mut`,
//! `c_path` and the two slice constructions of `cl_player_next_f32`.

#![allow(non_camel_case_types)] // the C names are the contract (cl_package, cl_frame, ...)

use std::ffi::{c_char, CStr};
use std::path::PathBuf;

mod error;
mod package;
mod player;

pub use error::*;
pub use package::*;
pub use player::*;

/// Version of this ABI. Grows (1 → 2 → ...) when functions or struct fields are appended;
/// nothing is ever removed or reordered. Compare `cl_abi_version()` with the header's value.
pub const CL_ABI_VERSION: u32 = 2;

/// `ReadMode` of `cl_package_open_with` and `cl_player_options.read_mode`: memory-map the file
/// (the default): planes of raw packages are handed out zero-copy from the map.
pub const CL_READ_MAP: u32 = 0;
/// Read the whole file into memory: costs its size in RAM, immune to the file changing on disk.
pub const CL_READ_MEMORY: u32 = 1;
/// `cl_player_options.read_mode` only: play the package handle as it was opened.
pub const CL_READ_PACKAGE: u32 = 2;

/// The ABI version of the loaded library (`CL_ABI_VERSION` of the header it was built with).
#[no_mangle]
pub extern "C" fn cl_abi_version() -> u32 {
    CL_ABI_VERSION
}

/// The library version, e.g. "0.1.0" (a static string).
#[no_mangle]
pub extern "C" fn cl_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// The message of the last failing call on the calling thread: names the call, and the package
/// file where one is involved. "" before any failure; successful calls leave it unchanged.
/// The pointer stays valid until the next failing call on this thread; never NULL.
#[no_mangle]
pub extern "C" fn cl_last_error() -> *const c_char {
    error::last_error_ptr()
}

/// `&*p`, or [`CL_ERR_NULL`] naming `call` and `arg`.
///
/// # Safety
/// `p` is NULL or points to a live, properly aligned `T` that nothing mutates during `'a`.
unsafe fn deref<'a, T>(p: *const T, call: &str, arg: &str) -> Result<&'a T, Failure> {
    // SAFETY: the caller's contract; NULL is handled by as_ref.
    unsafe { p.as_ref() }.ok_or_else(|| Failure::null(call, arg))
}

/// `&mut *p`, or [`CL_ERR_NULL`] naming `call` and `arg`.
///
/// # Safety
/// `p` is NULL or points to a live, properly aligned `T` that nothing else accesses during `'a`.
unsafe fn deref_mut<'a, T>(p: *mut T, call: &str, arg: &str) -> Result<&'a mut T, Failure> {
    // SAFETY: the caller's contract; NULL is handled by as_mut.
    unsafe { p.as_mut() }.ok_or_else(|| Failure::null(call, arg))
}

/// A NUL-terminated C path (bytes as the OS takes them on Unix, UTF-8 elsewhere).
///
/// # Safety
/// `p` is NULL or points to a NUL-terminated string.
unsafe fn c_path(p: *const c_char, call: &str) -> Result<PathBuf, Failure> {
    if p.is_null() {
        return Err(Failure::null(call, "path"));
    }
    // SAFETY: non-NULL and NUL-terminated by the caller's contract.
    let bytes = unsafe { CStr::from_ptr(p) }.to_bytes();
    if bytes.is_empty() {
        return Err(Failure::new(
            CL_ERR_ARGUMENT,
            format!("{call}: path is empty"),
        ));
    }
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        Ok(PathBuf::from(std::ffi::OsStr::from_bytes(bytes)))
    }
    #[cfg(not(unix))]
    {
        std::str::from_utf8(bytes)
            .map(PathBuf::from)
            .map_err(|_| Failure::new(CL_ERR_ARGUMENT, format!("{call}: path is not UTF-8")))
    }
}
