//! Faults around an open package (issue 7): replacement by rename while mapped, in-place
//! rewrites and truncation, `ReadMode::Read`, and many concurrent readers.
//! See "Faults and hazards" in FORMAT.md.

use cloudloop_format::testing::*;
use cloudloop_format::*;
use std::path::Path;

/// Every plane of `p`, decoded chunk by chunk (checksums checked).
fn read_back(p: &Package) -> Result<Vec<[Vec<u8>; 2]>> {
    let mut dec = Decoder::new().unwrap();
    (0..p.frames())
        .map(|f| {
            let mut planes = [Vec::new(), Vec::new()];
            for (c, plane) in planes.iter_mut().enumerate() {
                *plane = vec![0u8; p.plane_len(c)];
                p.decode_plane(&mut dec, f, c, plane)?;
            }
            Ok(planes)
        })
        .collect()
}

fn spec(seed: u64, frames: u32, codec: Codec) -> TestSpec {
    TestSpec {
        dims: [9, 7, 6],
        frames,
        bits: [8, 16],
        chunk_slices: 2,
        codec,
        seed,
    }
}

fn open(path: &Path, mode: ReadMode) -> Package {
    Package::open_with(
        path,
        OpenOptions {
            mode,
            ..Default::default()
        },
    )
    .unwrap()
}

#[test]
fn replaced_by_rename_while_open_keeps_reading_the_old_package() {
    for codec in [Codec::Raw, Codec::Zstd] {
        for mode in [ReadMode::Map, ReadMode::Read] {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("p.cloudloop");
            let old = write_test_package(&path, &spec(1, 5, codec)).unwrap();
            let old_bytes = std::fs::read(&path).unwrap();
            let p = open(&path, mode);
            assert_eq!(p.is_mapped(), mode == ReadMode::Map);
            // Half read before the replacement...
            let mut dec = Decoder::new().unwrap();
            let mut first = vec![0u8; p.plane_len(0)];
            p.decode_plane(&mut dec, 0, 0, &mut first).unwrap();
            assert_eq!(first, old[0][0]);

            // ...then a new bake renames a different package (other length, other frames) over
            // the path, as the writer always does.
            let new = write_test_package(&path, &spec(2, 7, codec)).unwrap();
            assert!(std::fs::read(&path).unwrap() != old_bytes);

            // The open package still reads the old one, completely and correctly.
            p.check_unchanged().unwrap();
            assert_eq!(p.frames(), 5);
            assert_eq!(read_back(&p).unwrap(), old, "{codec:?} {mode:?}");
            assert!(p.verify().unwrap().is_intact());
            // A fresh open sees the new one.
            let q = Package::open(&path).unwrap();
            assert_eq!(q.frames(), 7);
            assert_eq!(read_back(&q).unwrap(), new);
        }
    }
}

#[test]
fn in_place_rewrite_while_mapped_is_caught_by_the_stamp_and_chunk_checksums() {
    use std::io::{Seek, SeekFrom, Write};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.cloudloop");
    let planes = write_test_package(&path, &spec(3, 4, Codec::Raw)).unwrap();
    let mapped = open(&path, ReadMode::Map);
    let read = open(&path, ReadMode::Read);
    let victim = mapped.chunk(2, 1, 1);
    let (at, what) = (victim.record.offset, victim.describe());
    // Same length, different bytes, one clock tick later than the bake at least.
    std::thread::sleep(RACY_FINE);
    let mut f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    f.seek(SeekFrom::Start(at)).unwrap();
    let stored = mapped.chunk(2, 1, 1).stored.to_vec();
    f.write_all(&stored.iter().map(|b| !b).collect::<Vec<_>>())
        .unwrap();
    f.sync_all().unwrap();
    drop(f);
    // Not a length change, but the modification time moved: the one-fstat check says so.
    let err = mapped.check_unchanged().unwrap_err();
    assert!(matches!(err, Error::Changed { .. }), "{err}");
    assert!(
        err.to_string()
            .contains("rewritten in place: modification time"),
        "{err}"
    );
    read.check_unchanged().unwrap();
    // The map shows the new bytes; the checksum refuses them and names the chunk.
    let mut dec = Decoder::new().unwrap();
    let mut out = vec![0u8; mapped.chunk(2, 1, 1).record.raw_len as usize];
    let err = mapped
        .chunk(2, 1, 1)
        .decode(&mut dec, &mut out)
        .unwrap_err();
    assert!(matches!(err, Error::Checksum { .. }), "{err}");
    assert!(err.to_string().contains(&what), "{err}");
    // verify still runs on a rewritten file (only a length change would fault) and names it.
    let rep = mapped.verify().unwrap();
    assert_eq!(
        rep.damage
            .iter()
            .map(|d| d.what.clone())
            .collect::<Vec<_>>(),
        [what]
    );
    // Other chunks still decode; the in-memory copy is unaffected altogether.
    let mut plane = vec![0u8; mapped.plane_len(0)];
    mapped.decode_plane(&mut dec, 2, 0, &mut plane).unwrap();
    assert_eq!(plane, planes[2][0]);
    assert_eq!(read_back(&read).unwrap(), planes);
    assert!(read.verify().unwrap().is_intact());
}

/// Every chunk of `p`, through `check_chunk`.
fn check_all(p: &Package) -> Result<()> {
    for f in 0..p.frames() {
        for c in 0..2 {
            for k in 0..p.chunks_per_plane() {
                p.check_chunk(f, c, k)?;
            }
        }
    }
    Ok(())
}

/// Issue 15: a raw chunk's CRC-32 is computed once per open package, once the file's
/// timestamps are old enough that a further write must change them; before that, every time.
#[test]
fn raw_chunk_checks_are_remembered_once_the_file_has_settled() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.cloudloop");
    write_test_package(&path, &spec(5, 3, Codec::Raw)).unwrap();
    let chunks = (3 * 2 * Package::open(&path).unwrap().chunks_per_plane()) as u64;

    // An mtime in the future (a clock step, or a file from a machine ahead of this one): never
    // settled while it lasts, so every call hashes and nothing is remembered.
    let file = std::fs::File::options().write(true).open(&path).unwrap();
    file.set_modified(std::time::SystemTime::now() + std::time::Duration::from_secs(3600))
        .unwrap();
    drop(file);
    let p = open(&path, ReadMode::Map);
    check_all(&p).unwrap();
    check_all(&p).unwrap();
    assert_eq!(p.chunk_checks_computed(), 2 * chunks);
    assert!(!p.is_chunk_checked(0, 0, 0));

    // Settled (its ctime, set just now, is RACY_FINE in the past): hashed once, then remembered.
    std::thread::sleep(RACY_FINE + std::time::Duration::from_millis(20));
    let file = std::fs::File::options().write(true).open(&path).unwrap();
    file.set_modified(std::time::SystemTime::now() - std::time::Duration::from_secs(60))
        .unwrap();
    drop(file);
    std::thread::sleep(RACY_FINE + std::time::Duration::from_millis(20));
    let p = open(&path, ReadMode::Map);
    check_all(&p).unwrap();
    assert_eq!(p.chunk_checks_computed(), chunks);
    assert!(p.is_chunk_checked(2, 1, p.chunks_per_plane() - 1));
    check_all(&p).unwrap();
    assert_eq!(
        p.chunk_checks_computed(),
        chunks,
        "second pass hashes nothing"
    );
    p.check_unchanged().unwrap();

    // Bytes in memory cannot change: remembered at once.
    let r = open(&path, ReadMode::Read);
    check_all(&r).unwrap();
    check_all(&r).unwrap();
    assert_eq!(r.chunk_checks_computed(), chunks);
}

/// A remembered check does not hide a rewrite: the mtime catches it; a writer that sets the
/// mtime back moves the ctime, which makes the package forget its checks, so the rewritten
/// chunk fails when next checked; a damaged chunk is never remembered. A status change alone
/// (here a rename of the open file) is no error.
#[test]
fn remembered_checks_do_not_hide_an_in_place_rewrite() {
    use std::io::{Seek, SeekFrom, Write};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.cloudloop");
    write_test_package(&path, &spec(6, 3, Codec::Raw)).unwrap();
    std::thread::sleep(RACY_FINE + std::time::Duration::from_millis(20));
    let p = open(&path, ReadMode::Map);
    check_all(&p).unwrap();
    assert!(p.is_chunk_checked(1, 0, 0));

    // Renamed while open: the ctime moves, nothing is wrong, the checks are redone once.
    let moved = dir.path().join("moved.cloudloop");
    std::fs::rename(&path, &moved).unwrap();
    p.check_unchanged().unwrap();
    assert!(!p.is_chunk_checked(1, 0, 0));
    std::thread::sleep(RACY_FINE + std::time::Duration::from_millis(20));
    check_all(&p).unwrap();
    assert!(p.is_chunk_checked(1, 0, 0));
    let mtime = std::fs::metadata(&moved).unwrap().modified().unwrap();

    let at = p.chunk(1, 0, 0).record.offset;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open(&moved)
        .unwrap();
    f.seek(SeekFrom::Start(at)).unwrap();
    f.write_all(&[!p.chunk(1, 0, 0).stored[0]]).unwrap();
    f.sync_all().unwrap();
    // With the mtime moved, the next check says so.
    let err = p.check_unchanged().unwrap_err().to_string();
    assert!(
        err.contains("changed on disk") && err.contains("modification time"),
        "{err}"
    );
    assert!(err.contains("p.cloudloop"), "{err}");
    // Put the modification time back, as a careful tool might: only the ctime moves then.
    f.set_modified(mtime).unwrap();
    drop(f);
    assert_eq!(
        std::fs::metadata(&moved).unwrap().modified().unwrap(),
        mtime
    );
    p.check_unchanged().unwrap();
    assert!(
        !p.is_chunk_checked(1, 0, 0),
        "the remembered checks are forgotten"
    );
    for _ in 0..2 {
        let err = p.check_chunk(1, 0, 0).unwrap_err();
        assert!(matches!(err, Error::Checksum { .. }), "{err}");
        assert!(!p.is_chunk_checked(1, 0, 0));
    }
    p.check_chunk(1, 0, 1).unwrap();
}

#[test]
fn truncation_is_harmless_to_read_mode_and_reported_for_map_mode() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.cloudloop");
    let planes = write_test_package(&path, &spec(4, 4, Codec::Zstd)).unwrap();
    let mapped = open(&path, ReadMode::Map);
    let read = open(&path, ReadMode::Read);
    let len = mapped.file_len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(len / 3)
        .unwrap();
    // Map mode: the one-fstat check says so before any page past the end is touched (touching
    // one would raise SIGBUS), and verify refuses to run.
    let err = mapped.check_unchanged().unwrap_err();
    assert!(matches!(err, Error::Changed { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("p.cloudloop") && msg.contains("reopen"),
        "{msg}"
    );
    assert!(matches!(mapped.verify(), Err(Error::Changed { .. })));
    // Read mode holds its own copy: it neither notices nor cares.
    read.check_unchanged().unwrap();
    assert_eq!(read_back(&read).unwrap(), planes);
    assert!(read.verify().unwrap().is_intact());
    // Reopening the truncated file is a clean error.
    let err = Package::open(&path).unwrap_err();
    assert!(err.to_string().contains("truncated"), "{err}");
}

#[test]
fn many_concurrent_readers() {
    const THREADS: usize = 8;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.cloudloop");
    let planes = write_test_package(&path, &spec(5, 12, Codec::Zstd)).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    // Each thread opens the package itself (alternating map and read modes), verifies it, and
    // decodes every frame; at the same time all threads share one more open package.
    let shared = Package::open(&path).unwrap();
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..THREADS)
            .map(|t| {
                let (path, planes, shared) = (&path, &planes, &shared);
                s.spawn(move || {
                    let mode = if t % 2 == 0 {
                        ReadMode::Map
                    } else {
                        ReadMode::Read
                    };
                    for round in 0..3 {
                        let own = open(path, mode);
                        let rep = own.verify().unwrap();
                        assert!(
                            rep.is_intact(),
                            "thread {t} round {round}: {:?}",
                            rep.damage
                        );
                        assert_eq!(rep.chunks_checked, own.records().len());
                        assert_eq!(&read_back(&own).unwrap(), planes, "thread {t}");
                        // Frames of the shared package in a thread-specific order.
                        let mut dec = Decoder::new().unwrap();
                        for k in 0..shared.frames() {
                            let f = (k * 5 + t) % shared.frames();
                            for (c, want) in planes[f].iter().enumerate() {
                                let mut out = vec![0u8; shared.plane_len(c)];
                                shared.decode_plane(&mut dec, f, c, &mut out).unwrap();
                                assert_eq!(&out, want, "thread {t} frame {f} channel {c}");
                            }
                        }
                    }
                })
            })
            .collect();
        for h in handles {
            h.join().expect("reader thread panicked");
        }
    });
    assert!(shared.verify().unwrap().is_intact());
    // Readers never write.
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
}
