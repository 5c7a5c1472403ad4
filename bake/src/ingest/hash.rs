//! Content hashes of source frames ([`SourceInfo::hash`](cloudloop_format::SourceInfo::hash)):
//! XXH3-64 (seed 0, the xxHash 0.8 specification) through the `xxhash-rust` crate, as 16
//! lowercase hex digits. The bake hashes the bytes it has read for decoding anyway; the
//! up-to-date check (`crate::incremental`) streams each file once through [`source_hash_file`].
//! Both give the same digest for the same bytes, so a package's recorded hashes can be compared
//! with the files on disk without decoding them.

use std::io::Read;
use std::path::Path;

use xxhash_rust::xxh3::{xxh3_64, Xxh3};

/// Name of the hash, recorded as the bake option `source_hash` (FORMAT.md, "Bake options").
/// Packages whose record lacks the key (1.0, and 1.1 packages of earlier bakes) hold FNV-1a-64
/// digests instead and are never compared hash by hash: their record differs, so they are out
/// of date.
pub const SOURCE_HASH: &str = "xxh3-64";

/// Read buffer of [`source_hash_file`]: large enough that a read costs far less than hashing it.
const STREAM_BUFFER: usize = 1 << 20;

/// The digest of `bytes`, as recorded in `SourceInfo::hash`.
pub fn source_hash(bytes: &[u8]) -> String {
    hex(xxh3_64(bytes))
}

/// The digest of the file at `path`, read once in 1 MiB pieces (never held whole).
pub fn source_hash_file(path: &Path) -> std::io::Result<String> {
    let mut file = std::fs::File::open(path)?;
    let mut h = Xxh3::new();
    let mut buf = vec![0u8; STREAM_BUFFER];
    loop {
        match file.read(&mut buf) {
            Ok(0) => break,
            Ok(k) => h.update(&buf[..k]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(hex(h.digest()))
}

fn hex(h: u64) -> String {
    format!("{h:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xxh3_vector_and_streaming_matches_one_shot() {
        // XXH3_64bits of the empty input, seed 0 (xxHash's reference test vector).
        assert_eq!(source_hash(b""), "2d06800538d394c2");
        let dir = tempfile::tempdir().unwrap();
        // Sizes around the stream buffer, so pieces split the input at every kind of boundary.
        for len in [
            0,
            1,
            240,
            STREAM_BUFFER - 1,
            STREAM_BUFFER,
            2 * STREAM_BUFFER + 17,
        ] {
            let bytes: Vec<u8> = (0..len).map(|i| (i * 31 % 251) as u8).collect();
            let p = dir.path().join(format!("f{len}"));
            std::fs::write(&p, &bytes).unwrap();
            assert_eq!(source_hash_file(&p).unwrap(), source_hash(&bytes), "{len}");
        }
        assert_ne!(source_hash(b"a"), source_hash(b"b"));
        assert!(source_hash_file(&dir.path().join("missing")).is_err());
    }
}
