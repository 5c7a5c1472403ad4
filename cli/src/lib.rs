//! cloudloop-cli: what the cloudloop binaries (`cloudloop-bake`, `cloudloop-play`,
//! `cloudloop-synth`) share, so each idea has one home:
//!
//! * [`report`]: one error reporter: `NAME: error: <message and its causes>` on stderr, exit 1;
//!   usage errors exit 2; a closed stdout (broken pipe) exits 0 quietly.
//! * [`parse`]: argument parsers for vectors (`0.4,-0.3,0.8`) and sizes (`256x256`).
//! * [`paths`]: checks of input and output paths before any work: inputs must be regular
//!   files, no output may be an input or another output, `-`, extensions, frame folders.
//! * [`signals`]: SIGINT/SIGTERM/SIGHUP remove unfinished outputs' temporary files, then
//!   re-raise (exit status 128 + n).
//! * [`sigbus`]: a package truncated while mapped (SIGBUS) ends the command with a clear error
//!   and exit 1. This crate's one `unsafe` module (the signal handler).
//! * [`note!`] and [`output::print_stdout`]: text output that never panics (closed stdout:
//!   dropped quietly; full stdout: an error; failing stderr: ignored).
//! * [`output`]: every output file is written atomically through
//!   [`cloudloop_format::atomic::AtomicFile`] (temporary file beside the target, fsync, rename;
//!   an error leaves no partial file), with error messages naming the file. On top of it:
//!   [`npy`] (`.npy` arrays through npyz), [`image`] (PNG through `png`, animated GIF through
//!   `gif`), JSON and line traces ([`output::OutputFile`]).
//!
//! A library crate only; the player library depends on it only under its `cli` feature.
#![deny(unsafe_code)]
#![deny(clippy::print_stdout, clippy::print_stderr)]

pub mod image;
pub mod npy;
pub mod output;
pub mod parse;
pub mod paths;
pub mod report;
pub mod sigbus;
pub mod signals;

/// `eprintln!` that never panics: formats its arguments plus a newline and writes them to
/// stderr through [`output::print_stderr`], ignoring a closed or full stderr. The binaries use
/// it (and [`output::print_stdout`]) for all their text; they deny `clippy::print_stdout` and
/// `clippy::print_stderr` so `println!`/`eprintln!` cannot creep back.
#[macro_export]
macro_rules! note {
    ($($arg:tt)*) => {
        $crate::output::print_stderr(&format!("{}\n", format_args!($($arg)*)))
    };
}

pub use output::{create_dir_all, write_file, write_json_pretty, OutputFile};
pub use parse::{parse_size, parse_vec3};
pub use report::{long_version, main, message, Usage};
