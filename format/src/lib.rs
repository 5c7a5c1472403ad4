//! cloudloop-format: the `.cloudloop` package.
//!
//! One file, little-endian, designed to be memory-mapped: a fixed header, a section table, and
//! 4 KiB-aligned sections (metadata, distance matrix D, transition table, per-frame summaries,
//! chunk index, frame data). Each frame has density and sun attenuation L (channels 0 and 1, plus
//! any channels a newer minor version appends), quantized and stored in chunks of z-slices, `raw`
//! (zero-copy from the map) or `zstd`. FORMAT.md at the repository root is the byte-level
//! specification; [`layout`] and [`meta`] are its code.
//!
//! * [`PackageWriter`]: streaming, deterministic, atomic (temp file + fsync + rename).
//! * [`Package`]: validated open (an opened package is playable), borrowed views, checksummed
//!   bounded decode, [`Package::verify`].
//! * [`playback`]: the playback contract, what a transition table means (the one description of
//!   the semantics shared by the bake, the player and inspect).
//!
//! This crate has no thread pool and no CLI dependency; the only `unsafe` is the documented
//! memory map in `reader/mmap.rs`.
#![deny(unsafe_code)]

pub mod atomic;
pub mod error;
pub mod grid;
pub mod inspect;
pub mod layout;
pub mod meta;
pub mod playback;
mod reader;
#[doc(hidden)]
pub mod testing;
pub mod validate;
mod writer;

pub use error::{Error, Result};
pub use inspect::{Inspection, TransitionsExport};
pub use layout::{ChunkRecord, Codec, Header, SectionEntry};
pub use meta::*;
pub use reader::{
    Chunk, Damage, Decoder, OpenOptions, Package, ReadMode, VerifyReport, RACY_COARSE, RACY_FINE,
};
pub use validate::Limits;
pub use writer::{encode_chunk, EncodedChunk, PackageWriter};
