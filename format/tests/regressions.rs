//! Fuzzing regressions and a deterministic slice of the fuzz harness.
//!
//! Minimized inputs that crash or hang the `package` fuzz target (`cargo fuzz tmin`) go in
//! `format/tests/regressions/`; each must then open with a clean error or open cleanly, and
//! survive the whole harness. No fuzzing run has found one yet, so the folder does not exist and
//! `committed_regressions_fail_cleanly` checks nothing until the first one is committed; the seed
//! corpus (`fuzz/corpus-seed/`, including a format 1.0 file) and the deterministic mutations
//! below run always. The harness is the fuzz target's own code
//! (`fuzz/src/lib.rs`, included here), so these tests check exactly what the fuzzer checks.

#[allow(dead_code)]
#[path = "../../fuzz/src/lib.rs"]
mod harness;

use cloudloop_format::{OpenOptions, Package, ReadMode};
use harness::{exercise, fix_checksums, Outcome};
use std::path::{Path, PathBuf};

fn files_in(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = match std::fs::read_dir(dir) {
        Ok(rd) => rd
            .map(|e| e.unwrap().path())
            .filter(|p| p.is_file())
            .collect(),
        Err(_) => Vec::new(),
    };
    v.sort();
    v
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn seeds() -> Vec<(PathBuf, Vec<u8>)> {
    let v: Vec<_> = files_in(&root().join("../fuzz/corpus-seed"))
        .into_iter()
        .map(|p| {
            let b = std::fs::read(&p).unwrap();
            (p, b)
        })
        .collect();
    assert!(v.len() >= 3, "fuzz/corpus-seed is missing");
    v
}

#[test]
fn committed_regressions_fail_cleanly() {
    for path in files_in(&root().join("tests/regressions")) {
        let bytes = std::fs::read(&path).unwrap();
        let report = exercise(&bytes);
        eprintln!("{}: {report:?}", path.display());
        // The same bytes through the file-backed open, both modes: no panic, and an error
        // names the file.
        for mode in [ReadMode::Map, ReadMode::Read] {
            let opts = OpenOptions {
                mode,
                ..Default::default()
            };
            match Package::open_with(&path, opts) {
                Ok(p) => {
                    let _ = p.verify().unwrap();
                }
                Err(e) => {
                    let msg = e.to_string();
                    assert!(msg.starts_with(&*path.to_string_lossy()), "{msg}");
                }
            }
        }
    }
}

#[test]
fn seed_corpus_is_valid_and_checksum_fixing_is_exact() {
    for (path, bytes) in seeds() {
        let r = exercise(&bytes);
        assert_eq!(
            r.as_given,
            Outcome::Opened {
                decoded: true,
                damaged_chunks: 0,
                intact: true
            },
            "{}",
            path.display()
        );
        // On a valid package the fixer recomputes exactly the stored checksums.
        assert_eq!(fix_checksums(&bytes).as_deref(), Some(&bytes[..]));
        assert_eq!(r.checksums_fixed, None);
    }
}

#[test]
fn checksum_fixing_reaches_the_validators_behind_the_checksums() {
    for (path, bytes) in seeds() {
        let name = path.display();
        let p = Package::from_bytes(bytes.clone(), "seed").unwrap();
        let meta = p
            .sections()
            .iter()
            .find(|s| s.kind == *b"META")
            .copied()
            .unwrap();
        // The first byte of META is the postcard varint of the frame count: 0 frames.
        let mut b = bytes.clone();
        b[meta.offset as usize] = 0;
        let r = exercise(&b);
        match &r.as_given {
            Outcome::Refused(m) => assert!(m.contains("section META") && m.contains("checksum")),
            o => panic!("{name}: {o:?}"),
        }
        match &r.checksums_fixed {
            Some(Outcome::Refused(m)) => assert!(m.contains("zero frames"), "{name}: {m}"),
            o => panic!("{name}: {o:?}"),
        }
        // A flipped byte inside a chunk: as given, the package opens and verify names exactly
        // that chunk; with its checksum fixed, a raw chunk is intact again and a zstd chunk
        // fails to decode cleanly or decodes to other bytes.
        let rec = p.records()[1];
        let mut b = bytes.clone();
        b[rec.offset as usize] ^= 0x40;
        let r = exercise(&b);
        assert_eq!(
            r.as_given,
            Outcome::Opened {
                decoded: true,
                damaged_chunks: 1,
                intact: false
            },
            "{name}"
        );
        match (rec.codec, &r.checksums_fixed) {
            (
                cloudloop_format::Codec::Raw,
                Some(Outcome::Opened {
                    damaged_chunks: 0,
                    intact: true,
                    ..
                }),
            ) => {}
            (cloudloop_format::Codec::Zstd, Some(Outcome::Opened { .. })) => {}
            (c, o) => panic!("{name}: {c:?} {o:?}"),
        }
    }
}

/// Deterministic mutations of every seed: all truncations on a coarse grid and near the header,
/// and byte changes at the start of every section and chunk and across the header, each run
/// through the harness as given and with checksums fixed.
#[test]
fn deterministic_mutations_never_panic() {
    let mut opened = 0;
    let mut refused = 0;
    let mut count = |r: &harness::Report| {
        for o in std::iter::once(&r.as_given).chain(r.checksums_fixed.as_ref()) {
            match o {
                Outcome::Opened { .. } => opened += 1,
                Outcome::Refused(_) => refused += 1,
            }
        }
    };
    for (_, bytes) in seeds() {
        let len = bytes.len();
        for cut in (0..128).chain((0..len).step_by(len / 97 + 1)) {
            count(&exercise(&bytes[..cut.min(len)]));
        }
        let p = Package::from_bytes(bytes.clone(), "seed").unwrap();
        let mut places: Vec<usize> = (0..96).collect();
        places.extend(p.sections().iter().flat_map(|s| {
            let o = s.offset as usize;
            [o, o + 1, o + 2, o + 7, o + s.length as usize / 2]
        }));
        places.extend(p.records().iter().map(|r| r.offset as usize));
        let t = p.header().table_offset as usize;
        places.extend(t..t + 32 * p.sections().len());
        for at in places.into_iter().filter(|&a| a < len) {
            for v in [0x00, 0x01, 0x7f, 0x80, 0xff] {
                let mut b = bytes.clone();
                if b[at] == v {
                    continue;
                }
                b[at] = v;
                count(&exercise(&b));
            }
        }
    }
    // Both paths were exercised: fixed checksums let many mutations open.
    assert!(
        opened > 100 && refused > 100,
        "{opened} opened, {refused} refused"
    );
}
