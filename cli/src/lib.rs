//! cloudloop-cli: what the cloudloop binaries (`cloudloop-bake`, `cloudloop-play`,
//! `cloudloop-synth`) share, so each idea has one home:
//!
//! * [`report`]: one error reporter: `NAME: error: <message and its causes>` on stderr, exit 1;
//!   usage errors exit 2; a closed stdout (broken pipe) exits 0 quietly.
//! * [`parse`]: argument parsers for vectors (`0.4,-0.3,0.8`) and sizes (`256x256`).
//! * [`output`]: every output file is written atomically through
//!   [`cloudloop_format::atomic::AtomicFile`] (temporary file beside the target, fsync, rename;
//!   an error leaves no partial file), with error messages naming the file. On top of it:
//!   [`npy`] (`.npy` arrays through npyz), [`image`] (PNG through `png`, animated GIF through
//!   `gif`), JSON and line traces ([`output::OutputFile`]).
//!
//! A library crate only; the player library depends on it only under its `cli` feature.
#![forbid(unsafe_code)]

pub mod image;
pub mod npy;
pub mod output;
pub mod parse;
pub mod report;

pub use output::{create_dir_all, write_file, write_json_pretty, OutputFile};
pub use parse::{parse_size, parse_vec3};
pub use report::{main, message, Usage};
