//! Borrowed chunk views and their checksummed, bounded decode.

use std::path::Path;

use crate::error::{Error, Result};
use crate::layout::{ChunkRecord, Codec};
use crate::meta::ChannelKind;

/// A borrowed view of one chunk's stored bytes.
#[derive(Debug, Clone, Copy)]
pub struct Chunk<'a> {
    pub(super) path: &'a Path,
    pub frame: usize,
    pub channel: usize,
    /// The channel's kind (density, attenuation, or one this version does not know).
    pub kind: ChannelKind,
    pub index: usize,
    /// Slice range `[z0, z1)` this chunk covers.
    pub z0: usize,
    pub z1: usize,
    pub record: ChunkRecord,
    /// The stored (possibly compressed) bytes, borrowed from the map.
    pub stored: &'a [u8],
}

/// A reusable zstd decompression context: keep one per thread so decoding allocates nothing.
pub struct Decoder {
    zstd: zstd::bulk::Decompressor<'static>,
}

impl std::fmt::Debug for Decoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Decoder")
    }
}

impl Decoder {
    pub fn new() -> std::io::Result<Decoder> {
        Ok(Decoder {
            zstd: zstd::bulk::Decompressor::new()?,
        })
    }
}

impl Chunk<'_> {
    /// "frame F density chunk K", for messages.
    pub fn describe(&self) -> String {
        format!(
            "frame {} {} chunk {}",
            self.frame,
            self.kind.name(),
            self.index
        )
    }

    /// Check the stored bytes against the index checksum.
    pub fn check(&self) -> Result<()> {
        if crc32fast::hash(self.stored) != self.record.crc {
            return Err(Error::Checksum {
                path: self.path.to_path_buf(),
                what: self.describe(),
                offset: self.record.offset,
                end: self.record.offset + self.record.stored_len as u64,
            });
        }
        Ok(())
    }

    /// The stored bytes when the chunk is raw (zero-copy; checksum not checked).
    pub fn raw_bytes(&self) -> Option<&[u8]> {
        (self.record.codec == Codec::Raw).then_some(self.stored)
    }

    /// Check and decode into `out`, which must be exactly `record.raw_len` bytes. Decompression
    /// never writes past `out`, and a chunk that decodes to any other length is an error.
    pub fn decode(&self, dec: &mut Decoder, out: &mut [u8]) -> Result<()> {
        if out.len() != self.record.raw_len as usize {
            return Err(Error::Invalid {
                path: self.path.to_path_buf(),
                reason: format!(
                    "{}: output buffer of {} bytes, chunk decodes to {}",
                    self.describe(),
                    out.len(),
                    self.record.raw_len
                ),
            });
        }
        self.check()?;
        match self.record.codec {
            Codec::Raw => {
                out.copy_from_slice(self.stored);
                Ok(())
            }
            Codec::Zstd => {
                let malformed = |reason: String| Error::Malformed {
                    path: self.path.to_path_buf(),
                    section: self.describe(),
                    offset: self.record.offset,
                    reason,
                };
                match dec.zstd.decompress_to_buffer(self.stored, out) {
                    Ok(n) if n == out.len() => Ok(()),
                    Ok(n) => Err(malformed(format!(
                        "decodes to {n} bytes, index says {}",
                        out.len()
                    ))),
                    Err(e) => Err(malformed(format!("zstd: {e}"))),
                }
            }
            Codec::Unknown(_) => Err(Error::UnsupportedCodec {
                path: self.path.to_path_buf(),
                what: self.describe(),
                codec: self.record.codec.name(),
            }),
        }
    }
}
