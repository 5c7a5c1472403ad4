//! Behaviour of the package writer and reader.

use cloudloop_format::testing::*;
use cloudloop_format::*;
use proptest::prelude::*;
use std::path::Path;

fn read_back(p: &Package) -> Vec<[Vec<u8>; 2]> {
    let mut dec = Decoder::new().unwrap();
    (0..p.frames())
        .map(|f| {
            [0, 1].map(|c| {
                let mut out = vec![0u8; p.plane_len(c)];
                p.decode_plane(&mut dec, f, c, &mut out).unwrap();
                out
            })
        })
        .collect()
}

fn codec_strategy() -> impl Strategy<Value = Codec> {
    prop_oneof![Just(Codec::Raw), Just(Codec::Zstd)]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn round_trip(
        dims in prop::array::uniform3(1u32..9),
        frames in 3u32..6,
        b0 in prop_oneof![Just(8u8), Just(16u8)],
        b1 in prop_oneof![Just(8u8), Just(16u8)],
        cs in 1u32..9,
        codec in codec_strategy(),
        seed in any::<u64>(),
    ) {
        let spec = TestSpec { dims, frames, bits: [b0, b1], chunk_slices: cs.min(dims[2]), codec, seed };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.cloudloop");
        let planes = write_test_package(&path, &spec).unwrap();
        let p = Package::open(&path).unwrap();
        prop_assert_eq!(p.meta(), &test_metadata(&spec));
        prop_assert_eq!(p.transitions(), &test_transitions(frames));
        prop_assert_eq!(read_back(&p), planes.clone());
        let n = frames as usize;
        for i in 0..n {
            for j in 0..n {
                prop_assert_eq!(p.distance(i, j), ((i as f64) - (j as f64)).powi(2));
            }
        }
        prop_assert_eq!(p.summaries().unwrap().len(), n);
        if codec == Codec::Raw {
            for (f, pl) in planes.iter().enumerate() {
                prop_assert_eq!(p.plane_bytes(f, 0).unwrap(), &pl[0][..]);
                prop_assert_eq!(p.plane_bytes(f, 1).unwrap(), &pl[1][..]);
            }
        }
        let rep = p.verify().unwrap();
        prop_assert!(rep.is_intact(), "{:?}", rep.damage);
        // Read mode gives the same result.
        let q = Package::open_with(&path, OpenOptions { mode: ReadMode::Read, ..Default::default() }).unwrap();
        prop_assert!(!q.is_mapped());
        prop_assert_eq!(read_back(&q), planes);
    }
}

#[test]
fn planes_are_aligned_for_zero_copy_upload() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("raw.cloudloop");
    let spec = TestSpec {
        codec: Codec::Raw,
        ..Default::default()
    };
    write_test_package(&path, &spec).unwrap();
    let p = Package::open(&path).unwrap();
    for f in 0..p.frames() {
        for c in 0..2 {
            assert_eq!(p.chunk(f, c, 0).record.offset % 4096, 0);
        }
    }
    for s in p.sections() {
        assert_eq!(s.offset % 4096, 0, "{}", s.kind_name());
    }
}

#[test]
fn writer_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (
        dir.path().join("a.cloudloop"),
        dir.path().join("b.cloudloop"),
    );
    write_test_package(&a, &TestSpec::default()).unwrap();
    write_test_package(&b, &TestSpec::default()).unwrap();
    assert_eq!(std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
}

fn dir_names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn unfinished_writer_leaves_previous_package_and_no_temp_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.cloudloop");
    std::fs::write(&path, b"previous package").unwrap();
    let spec = TestSpec::default();
    let meta = test_metadata(&spec);
    let mut w = PackageWriter::create(&path, &meta).unwrap();
    let planes = test_planes(&spec);
    let sv = 5 * 4;
    let enc: Vec<Vec<EncodedChunk>> = (0..2)
        .map(|c| {
            planes[0][c]
                .chunks(sv * 2)
                .map(|r| encode_chunk(r, Codec::Zstd, 1).unwrap())
                .collect()
        })
        .collect();
    w.append_frame(&[&enc[0], &enc[1]]).unwrap();
    assert_eq!(
        dir_names(dir.path()).len(),
        2,
        "temp file exists while writing"
    );
    // Finishing with too few frames is an error and leaves the old file alone.
    let err = w
        .finish(&[0.0; 16], &test_transitions(4), None)
        .unwrap_err();
    assert!(err.to_string().contains("1 of 4 frames"), "{err}");
    assert_eq!(dir_names(dir.path()), vec!["out.cloudloop".to_string()]);
    assert_eq!(std::fs::read(&path).unwrap(), b"previous package");
}

#[test]
fn writer_rejects_inconsistent_input() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.cloudloop");
    let spec = TestSpec::default();
    let mut meta = test_metadata(&spec);
    meta.sun_direction = [0.0, 0.0, 2.0];
    assert!(PackageWriter::create(&path, &meta).is_err());
    let meta = test_metadata(&spec);
    let mut w = PackageWriter::create(&path, &meta).unwrap();
    let bad = encode_chunk(&[0u8; 7], Codec::Raw, 0).unwrap();
    let err = w
        .append_frame(&[&[bad.clone(), bad.clone()], &[bad.clone(), bad]])
        .unwrap_err();
    assert!(err.to_string().contains("raw length 7"), "{err}");
    let missing = dir.path().join("no/such/dir/x.cloudloop");
    let err = PackageWriter::create(&missing, &meta).unwrap_err();
    assert!(
        err.to_string().contains("output folder does not exist"),
        "{err}"
    );
}

#[test]
fn unknown_major_version_is_refused_newer_minor_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("v.cloudloop");
    write_test_package(&path, &TestSpec::default()).unwrap();
    let orig = std::fs::read(&path).unwrap();
    let p = Package::open(&path).unwrap();
    let mut h = *p.header();
    drop(p);
    h.version_major = 2;
    let mut bytes = orig.clone();
    bytes[..64].copy_from_slice(&h.encode());
    let err = Package::from_bytes(bytes, "v2").unwrap_err();
    assert!(
        matches!(err, Error::UnsupportedVersion { major: 2, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("unsupported package version 2.1"));
    h.version_major = 1;
    h.version_minor = 7;
    let mut bytes = orig;
    bytes[..64].copy_from_slice(&h.encode());
    let p = Package::from_bytes(bytes, "v1.7").unwrap();
    assert_eq!(p.header().version_minor, 7);
    assert!(p.verify().unwrap().is_intact());
}

/// Every single-byte change and every truncation of a small package is detected by open or
/// verify, with an error and never a panic (exhaustive over all offsets).
#[test]
fn every_byte_change_and_truncation_is_detected() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("small.cloudloop");
    let spec = TestSpec {
        dims: [3, 2, 3],
        frames: 3,
        ..Default::default()
    };
    write_test_package(&path, &spec).unwrap();
    let orig = std::fs::read(&path).unwrap();
    assert!(Package::from_bytes(orig.clone(), "orig")
        .unwrap()
        .verify()
        .unwrap()
        .is_intact());
    let detected = |bytes: Vec<u8>| -> bool {
        match Package::from_bytes(bytes, "mutant") {
            Err(_) => true,
            Ok(p) => !p.verify().unwrap().is_intact(),
        }
    };
    for at in 0..orig.len() {
        for flip in [0x01u8, 0x80, 0xff] {
            let mut b = orig.clone();
            b[at] ^= flip;
            assert!(detected(b), "change {flip:#x} at byte {at} went unnoticed");
        }
    }
    for len in 0..orig.len() {
        assert!(
            Package::from_bytes(orig[..len].to_vec(), "cut").is_err(),
            "truncation to {len}"
        );
    }
    let mut longer = orig.clone();
    longer.push(0);
    assert!(Package::from_bytes(longer, "long").is_err());
}

#[test]
fn verify_names_the_damaged_frame() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.cloudloop");
    write_test_package(&path, &TestSpec::default()).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    let p = Package::from_bytes(bytes.clone(), "d").unwrap();
    let rec = p.chunk(2, 1, 1).record;
    bytes[rec.offset as usize] ^= 0x10;
    let p = Package::from_bytes(bytes, "d").unwrap();
    let rep = p.verify().unwrap();
    assert_eq!(rep.damage.len(), 1);
    assert_eq!(rep.damage[0].what, "frame 2 attenuation chunk 1");
    let mut dec = Decoder::new().unwrap();
    let mut out = vec![0u8; rec.raw_len as usize];
    let err = p.chunk(2, 1, 1).decode(&mut dec, &mut out).unwrap_err();
    assert!(
        err.to_string().contains("frame 2 attenuation chunk 1"),
        "{err}"
    );
    assert!(p
        .chunk(2, 1, 0)
        .decode(
            &mut dec,
            &mut vec![0u8; p.chunk(2, 1, 0).record.raw_len as usize]
        )
        .is_ok());
}

#[test]
fn missing_and_foreign_files_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.cloudloop");
    let err = Package::open(&missing).unwrap_err().to_string();
    assert!(
        err.contains("missing.cloudloop") && err.contains("cannot open"),
        "{err}"
    );
    let foreign = dir.path().join("foreign.cloudloop");
    std::fs::write(&foreign, b"PK\x03\x04 this is a zip file, not a package").unwrap();
    let err = Package::open(&foreign).unwrap_err().to_string();
    assert!(
        err.contains("foreign.cloudloop") && err.contains("bad magic"),
        "{err}"
    );
    let empty = dir.path().join("empty.cloudloop");
    std::fs::write(&empty, b"").unwrap();
    assert!(Package::open(&empty)
        .unwrap_err()
        .to_string()
        .contains("too short"));
}

#[test]
fn truncation_while_mapped_is_reported_by_check_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.cloudloop");
    write_test_package(&path, &TestSpec::default()).unwrap();
    let p = Package::open(&path).unwrap();
    assert!(p.is_mapped());
    p.check_unchanged().unwrap();
    let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    f.set_len(4096).unwrap();
    let err = p.check_unchanged().unwrap_err();
    assert!(matches!(err, Error::Changed { .. }), "{err}");
    assert!(p.verify().is_err());
}

/// The committed golden package still opens, verifies, and inspects to the committed dump.
/// Regenerate both with `CLOUDLOOP_UPDATE_GOLDEN=1 cargo test -p cloudloop-format golden`.
#[test]
fn golden_package() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let pkg = dir.join("tiny.cloudloop");
    let dump = dir.join("tiny.inspect.txt");
    let spec = TestSpec {
        dims: [4, 3, 5],
        frames: 3,
        bits: [8, 16],
        chunk_slices: 2,
        codec: Codec::Zstd,
        seed: 42,
    };
    // Regenerated deliberately for format 1.1 (index_to_world, background, bake options); the
    // 1.0 file it replaced is kept as tiny-1.0.cloudloop (`format_1_0_package_still_reads`).
    if std::env::var_os("CLOUDLOOP_UPDATE_GOLDEN").is_some() {
        write_test_package(&pkg, &spec).unwrap();
        let p = Package::open(&pkg).unwrap();
        std::fs::write(&dump, Inspection::of(&p).to_text()).unwrap();
    }
    let p = Package::open(&pkg).expect("golden package opens");
    assert!(p.verify().unwrap().is_intact());
    assert_eq!(
        Inspection::of(&p).to_text(),
        std::fs::read_to_string(&dump).unwrap()
    );
    // The writer still produces exactly the committed bytes.
    let tmp = tempfile::tempdir().unwrap();
    let again = tmp.path().join("again.cloudloop");
    let planes = write_test_package(&again, &spec).unwrap();
    assert_eq!(
        std::fs::read(&again).unwrap(),
        std::fs::read(&pkg).unwrap(),
        "format drifted: bump the version or regenerate"
    );
    assert_eq!(read_back(&p), planes);
}

/// The committed golden package with a skylight channel (issue 14): code 128, ancillary, after
/// density and attenuation; it opens, verifies, inspects to the committed dump (channel
/// `skylight`) and reads back, and the writer still produces exactly its bytes. Regenerate with
/// `CLOUDLOOP_UPDATE_GOLDEN=1 cargo test -p cloudloop-format golden`.
#[test]
fn golden_package_with_skylight() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let pkg = dir.join("tiny-skylight.cloudloop");
    let dump = dir.join("tiny-skylight.inspect.txt");
    let spec = TestSpec {
        dims: [4, 3, 5],
        frames: 3,
        bits: [8, 16],
        chunk_slices: 2,
        codec: Codec::Zstd,
        seed: 42,
    };
    if std::env::var_os("CLOUDLOOP_UPDATE_GOLDEN").is_some() {
        write_test_package_skylight(&pkg, &spec).unwrap();
        let p = Package::open(&pkg).unwrap();
        std::fs::write(&dump, Inspection::of(&p).to_text()).unwrap();
    }
    let p = Package::open(&pkg).expect("golden skylight package opens");
    assert!(p.verify().unwrap().is_intact());
    let text = Inspection::of(&p).to_text();
    assert!(text.contains("skylight"), "{text}");
    assert_eq!(text, std::fs::read_to_string(&dump).unwrap());
    assert_eq!(p.meta().channel_index(ChannelKind::Skylight), Some(2));
    let tmp = tempfile::tempdir().unwrap();
    let again = tmp.path().join("again.cloudloop");
    let (planes, sky) = write_test_package_skylight(&again, &spec).unwrap();
    assert_eq!(
        std::fs::read(&again).unwrap(),
        std::fs::read(&pkg).unwrap(),
        "format drifted: bump the version or regenerate"
    );
    assert_eq!(read_back(&p), planes);
    let mut dec = Decoder::new().unwrap();
    for (f, want) in sky.iter().enumerate() {
        let mut got = vec![0u8; p.plane_len(2)];
        p.decode_plane(&mut dec, f, 2, &mut got).unwrap();
        assert_eq!(&got, want, "frame {f} skylight");
    }
    // At most one skylight channel, and it is a transmittance: a scale reaching above 1 is
    // refused like the attenuation's.
    let mut meta = test_metadata_skylight(&spec);
    meta.channels.push(meta.channels[2]);
    let e = PackageWriter::create(tmp.path().join("two.cloudloop"), &meta)
        .unwrap_err()
        .to_string();
    assert!(e.contains("channel 3: a second skylight channel"), "{e}");
    meta.channels.pop();
    meta.channels[2].scale = 2.0 / 255.0;
    let e = PackageWriter::create(tmp.path().join("big.cloudloop"), &meta)
        .unwrap_err()
        .to_string();
    assert!(e.contains("skylight is a transmittance in [0, 1]"), "{e}");
}

/// A package whose checksums are intact but whose transition table breaks the playback contract
/// for its interval is refused at open, naming the file, the section and the row: an opened
/// package is playable.
#[test]
fn open_refuses_an_unplayable_table() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.cloudloop");
    let spec = TestSpec {
        frames: 6,
        ..Default::default()
    };
    write_test_package(&path, &spec).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    let p = Package::from_bytes(bytes.clone(), "ok").unwrap();
    // Rewrite META with interval 2 (the table is built for interval 1) and fix the checksums
    // that cover it: the section's, the section table's, the header's.
    let (k, sec) = p
        .sections()
        .iter()
        .enumerate()
        .find(|(_, s)| s.kind == *b"META")
        .map(|(k, s)| (k, *s))
        .unwrap();
    let mut meta = p.meta().clone();
    meta.interval = 2;
    let enc = postcard::to_stdvec(&meta).unwrap();
    assert_eq!(enc.len() as u64, sec.length);
    bytes[sec.offset as usize..][..enc.len()].copy_from_slice(&enc);
    let mut entry = sec;
    entry.crc = crc32fast::hash(&enc);
    let h = *p.header();
    let at = h.table_offset as usize + k * h.table_entry_len as usize;
    bytes[at..at + 32].copy_from_slice(&entry.encode());
    let table_len = (h.table_count * h.table_entry_len) as usize;
    let mut h2 = h;
    h2.table_crc = crc32fast::hash(&bytes[h.table_offset as usize..][..table_len]);
    bytes[..64].copy_from_slice(&h2.encode());
    std::fs::write(&path, &bytes).unwrap();
    let e = Package::open(&path).unwrap_err().to_string();
    assert!(
        e.starts_with(&*path.to_string_lossy())
            && e.contains("TRAN")
            && e.contains("row 4, target 4"),
        "{e}"
    );
}

/// A format 1.0 package (the golden file before the 1.1 step, kept byte for byte) still opens,
/// verifies and reads back; the 1.1 fields get their documented 1.0 values.
#[test]
fn format_1_0_package_still_reads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let pkg = dir.join("tiny-1.0.cloudloop");
    let dump = dir.join("tiny-1.0.inspect.txt");
    let p = Package::open(&pkg).expect("1.0 package opens");
    if std::env::var_os("CLOUDLOOP_UPDATE_GOLDEN").is_some() {
        std::fs::write(&dump, Inspection::of(&p).to_text()).unwrap();
    }
    assert_eq!((p.header().version_major, p.header().version_minor), (1, 0));
    assert!(p.verify().unwrap().is_intact());
    let m = p.meta();
    assert_eq!(
        m.index_to_world,
        index_to_world(m.index_origin, m.voxel_size, [0.0; 3])
    );
    assert_eq!(m.background, 0.0);
    assert!(m.bake_options.is_empty());
    assert_eq!(
        Inspection::of(&p).to_text(),
        std::fs::read_to_string(&dump).unwrap()
    );
    let spec = TestSpec {
        dims: [4, 3, 5],
        frames: 3,
        bits: [8, 16],
        chunk_slices: 2,
        codec: Codec::Zstd,
        seed: 42,
    };
    assert_eq!(read_back(&p), test_planes(&spec));
}

/// The channel rule: an appended channel of an unknown *ancillary* kind is read, indexed,
/// verified and listed; one of an unknown *required* kind is refused with a message naming it.
#[test]
fn appended_channels_follow_the_channel_rule() {
    let dir = tempfile::tempdir().unwrap();
    let spec = TestSpec::default();
    let mut meta = test_metadata(&spec);
    meta.channels.push(ChannelInfo {
        kind: ChannelKind::Unknown(200),
        bits: 8,
        scale: 0.5,
    });
    let path = dir.path().join("skylight.cloudloop");
    let mut w = PackageWriter::create(&path, &meta).unwrap();
    let slice = (spec.dims[0] * spec.dims[1]) as usize;
    for p in test_planes(&spec) {
        let extra = vec![9u8; p[0].len()];
        let planes: Vec<Vec<EncodedChunk>> = [&p[0], &p[1], &extra]
            .iter()
            .zip(&meta.channels)
            .map(|(raw, c)| {
                raw.chunks(slice * c.bytes_per_voxel() * spec.chunk_slices as usize)
                    .map(|r| encode_chunk(r, Codec::Zstd, 3).unwrap())
                    .collect()
            })
            .collect();
        w.append_frame(&[&planes[0], &planes[1], &planes[2]])
            .unwrap();
    }
    let n = spec.frames as usize;
    w.finish(&vec![0.0; n * n], &test_transitions(spec.frames), None)
        .unwrap();
    let p = Package::open(&path).unwrap();
    assert!(p.verify().unwrap().is_intact());
    assert_eq!(p.meta().channel_index(ChannelKind::Density), Some(0));
    assert_eq!(p.meta().channel_index(ChannelKind::Unknown(200)), Some(2));
    assert_eq!(p.chunk(1, 2, 0).describe(), "frame 1 unknown(200) chunk 0");
    let text = Inspection::of(&p).to_text();
    assert!(text.contains("unknown(200)"), "{text}");
    // A required kind this reader does not know: refused, naming the channel and kind.
    meta.channels[2].kind = ChannelKind::Unknown(5);
    let e = PackageWriter::create(dir.path().join("new.cloudloop"), &meta)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("channel 2 has kind 5") && e.contains("required"),
        "{e}"
    );
    // Density and attenuation come first.
    meta.channels.swap(0, 1);
    meta.channels.truncate(2);
    let e = PackageWriter::create(dir.path().join("new.cloudloop"), &meta)
        .unwrap_err()
        .to_string();
    assert!(e.contains("density, attenuation first"), "{e}");
}
