//! The on-disk blocks of a `.cloudloop` file, defined once and used by both the writer and the
//! reader. Every multi-byte field is little-endian; records are read and written field by field
//! with checked slicing, so no alignment or endianness assumption is ever made about the map.
//!
//! See FORMAT.md at the repository root for the normative byte-level specification.

/// File magic, bytes 0..8.
pub const MAGIC: [u8; 8] = *b"CLDLOOP\x1a";
/// Major version written by this crate. A reader refuses any other major version.
pub const VERSION_MAJOR: u16 = 1;
/// Minor version written by this crate. A reader accepts any minor version of its major.
pub const VERSION_MINOR: u16 = 1;
/// Length of the fixed header written by this version (a newer minor may write a longer one).
pub const HEADER_LEN: usize = 64;
/// Length of one section-table entry.
pub const SECTION_ENTRY_LEN: usize = 32;
/// Length of one chunk-index record.
pub const CHUNK_RECORD_LEN: usize = 24;
/// Alignment of every section and every frame plane.
pub const ALIGN: u64 = 4096;

/// Four-byte section kinds.
pub mod kind {
    /// Metadata, postcard-encoded [`crate::Metadata`].
    pub const META: [u8; 4] = *b"META";
    /// Distance matrix D, n × n little-endian f64, row-major.
    pub const DIST: [u8; 4] = *b"DIST";
    /// Transition table, postcard-encoded [`crate::TransitionTable`].
    pub const TRAN: [u8; 4] = *b"TRAN";
    /// Per-frame summaries, postcard-encoded `Vec<`[`crate::FrameSummary`]`>` (optional).
    pub const SUMM: [u8; 4] = *b"SUMM";
    /// Chunk index: n × channels × chunks_per_plane records of [`super::ChunkRecord`].
    pub const FIDX: [u8; 4] = *b"FIDX";
    /// Frame data: every chunk's stored bytes, planes 4 KiB aligned. Covered by chunk checksums.
    pub const DATA: [u8; 4] = *b"DATA";
}

/// Section flag: the section's bytes are covered by per-chunk checksums, not by `crc`.
pub const SECTION_FLAG_CHUNKED: u32 = 1;

pub(crate) fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
pub(crate) fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}
pub(crate) fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

/// The fixed header at offset 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    pub version_major: u16,
    pub version_minor: u16,
    /// Header length in bytes (≥ [`HEADER_LEN`]); its last 4 bytes are `header_crc`.
    pub header_len: u32,
    /// Total file length.
    pub file_len: u64,
    /// Offset of the section table.
    pub table_offset: u64,
    /// Number of section-table entries.
    pub table_count: u32,
    /// Length of one entry (≥ [`SECTION_ENTRY_LEN`]).
    pub table_entry_len: u32,
    /// Reserved flags, 0.
    pub flags: u32,
    /// CRC-32 of the section table bytes.
    pub table_crc: u32,
    /// CRC-32 of every byte of the file not covered by another checksum (padding), in file order.
    pub gap_crc: u32,
}

impl Header {
    /// Bytes 0..HEADER_LEN, `header_crc` included (computed here).
    pub fn encode(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[0..8].copy_from_slice(&MAGIC);
        b[8..10].copy_from_slice(&self.version_major.to_le_bytes());
        b[10..12].copy_from_slice(&self.version_minor.to_le_bytes());
        b[12..16].copy_from_slice(&self.header_len.to_le_bytes());
        b[16..24].copy_from_slice(&self.file_len.to_le_bytes());
        b[24..32].copy_from_slice(&self.table_offset.to_le_bytes());
        b[32..36].copy_from_slice(&self.table_count.to_le_bytes());
        b[36..40].copy_from_slice(&self.table_entry_len.to_le_bytes());
        b[40..44].copy_from_slice(&self.flags.to_le_bytes());
        b[44..48].copy_from_slice(&self.table_crc.to_le_bytes());
        b[48..52].copy_from_slice(&self.gap_crc.to_le_bytes());
        // 52..60 reserved, zero.
        let crc = crc32fast::hash(&b[..HEADER_LEN - 4]);
        b[HEADER_LEN - 4..].copy_from_slice(&crc.to_le_bytes());
        b
    }

    /// Decode the known fields; `b` must hold at least [`HEADER_LEN`] bytes (checked by the caller).
    pub(crate) fn decode_fields(b: &[u8]) -> Header {
        Header {
            version_major: u16_at(b, 8),
            version_minor: u16_at(b, 10),
            header_len: u32_at(b, 12),
            file_len: u64_at(b, 16),
            table_offset: u64_at(b, 24),
            table_count: u32_at(b, 32),
            table_entry_len: u32_at(b, 36),
            flags: u32_at(b, 40),
            table_crc: u32_at(b, 44),
            gap_crc: u32_at(b, 48),
        }
    }
}

/// One section-table entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SectionEntry {
    pub kind: [u8; 4],
    pub flags: u32,
    pub offset: u64,
    pub length: u64,
    /// CRC-32 of the section bytes (0 and unused when `flags & SECTION_FLAG_CHUNKED`).
    pub crc: u32,
}

impl SectionEntry {
    pub fn encode(&self) -> [u8; SECTION_ENTRY_LEN] {
        let mut b = [0u8; SECTION_ENTRY_LEN];
        b[0..4].copy_from_slice(&self.kind);
        b[4..8].copy_from_slice(&self.flags.to_le_bytes());
        b[8..16].copy_from_slice(&self.offset.to_le_bytes());
        b[16..24].copy_from_slice(&self.length.to_le_bytes());
        b[24..28].copy_from_slice(&self.crc.to_le_bytes());
        b
    }
    pub(crate) fn decode(b: &[u8]) -> SectionEntry {
        SectionEntry {
            kind: b[0..4].try_into().expect("4 bytes"),
            flags: u32_at(b, 4),
            offset: u64_at(b, 8),
            length: u64_at(b, 16),
            crc: u32_at(b, 24),
        }
    }
    /// The kind as text (non-ASCII bytes escaped), for messages.
    pub fn kind_name(&self) -> String {
        kind_name(self.kind)
    }
}

/// A section kind as text (non-ASCII bytes escaped).
pub fn kind_name(kind: [u8; 4]) -> String {
    kind.iter()
        .flat_map(|&c| std::ascii::escape_default(c))
        .map(char::from)
        .collect()
}

/// How a chunk's bytes are stored. Unknown values read from a file are kept as
/// [`Codec::Unknown`] and reported when that chunk is decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Codec {
    /// Stored as is: can be borrowed from the map without a copy.
    Raw,
    /// A single zstd frame.
    Zstd,
    /// A codec this version does not know.
    Unknown(u8),
}

impl Codec {
    pub fn to_byte(self) -> u8 {
        match self {
            Codec::Raw => 0,
            Codec::Zstd => 1,
            Codec::Unknown(b) => b,
        }
    }
    pub fn from_byte(b: u8) -> Codec {
        match b {
            0 => Codec::Raw,
            1 => Codec::Zstd,
            other => Codec::Unknown(other),
        }
    }
    pub fn name(self) -> String {
        match self {
            Codec::Raw => "raw".into(),
            Codec::Zstd => "zstd".into(),
            Codec::Unknown(b) => format!("unknown({b})"),
        }
    }
}

/// One chunk-index record: where a chunk's stored bytes are and how to decode them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkRecord {
    /// Absolute file offset of the stored bytes.
    pub offset: u64,
    /// Stored (possibly compressed) length.
    pub stored_len: u32,
    /// Decoded length: slices × `dims[0]` × `dims[1]` × bytes per voxel.
    pub raw_len: u32,
    /// CRC-32 of the stored bytes.
    pub crc: u32,
    pub codec: Codec,
}

impl ChunkRecord {
    pub fn encode(&self) -> [u8; CHUNK_RECORD_LEN] {
        let mut b = [0u8; CHUNK_RECORD_LEN];
        b[0..8].copy_from_slice(&self.offset.to_le_bytes());
        b[8..12].copy_from_slice(&self.stored_len.to_le_bytes());
        b[12..16].copy_from_slice(&self.raw_len.to_le_bytes());
        b[16..20].copy_from_slice(&self.crc.to_le_bytes());
        b[20] = self.codec.to_byte();
        b
    }
    pub(crate) fn decode(b: &[u8]) -> ChunkRecord {
        ChunkRecord {
            offset: u64_at(b, 0),
            stored_len: u32_at(b, 8),
            raw_len: u32_at(b, 12),
            crc: u32_at(b, 16),
            codec: Codec::from_byte(b[20]),
        }
    }
    /// Reserved bytes 21..24 must be zero.
    pub(crate) fn reserved_ok(b: &[u8]) -> bool {
        b[21..24] == [0, 0, 0]
    }
}

/// Round `x` up to a multiple of [`ALIGN`] (None on overflow).
pub fn align_up(x: u64) -> Option<u64> {
    x.checked_add(ALIGN - 1).map(|v| v / ALIGN * ALIGN)
}
