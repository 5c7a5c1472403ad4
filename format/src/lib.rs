//! cloudloop-format: the `.cloudloop` package.
//!
//! One file, little-endian, designed to be memory-mapped: a fixed header, a section table, and
//! 4 KiB-aligned sections (metadata, distance matrix D, transition table, per-frame summaries,
//! chunk index, frame data). Each frame has two channels, density and sun attenuation L, quantized
//! and stored in chunks of z-slices, `raw` (zero-copy from the map) or `zstd`.
//! FORMAT.md at the repository root is the byte-level specification; [`layout`] is its code.
//!
//! * [`PackageWriter`]: streaming, deterministic, atomic (temp file + fsync + rename).
//! * [`Package`]: validated open, borrowed views, checksummed bounded decode, [`Package::verify`].
//!
//! This crate has no thread pool and no CLI dependency; the only `unsafe` is the documented
//! memory map in `reader/mmap.rs`.
#![deny(unsafe_code)]

pub mod error;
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
pub use inspect::Inspection;
pub use layout::{ChunkRecord, Codec, Header, SectionEntry};
pub use meta::*;
pub use reader::{Chunk, Damage, Decoder, OpenOptions, Package, ReadMode, VerifyReport};
pub use validate::Limits;
pub use writer::{encode_chunk, EncodedChunk, PackageWriter};
