//! Value ranges (issue 16): channel scales are checked at open (a crafted attenuation scale of
//! 1e30 would decode L up to 2.5e32), the distance matrix's invariants in `verify` (NaN in D
//! passes every checksum once they are recomputed), and a bad metadata field is reported at the
//! META section's offset, not "at byte 0". Tampered packages get their checksums recomputed by
//! the fuzz harness's fixer, so the checks behind the checksums are what is tested.

#[allow(dead_code)]
#[path = "../../fuzz/src/lib.rs"]
mod harness;

use cloudloop_format::testing::{write_test_package, TestSpec};
use cloudloop_format::{Package, SectionEntry};

fn package() -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.cloudloop");
    write_test_package(&p, &TestSpec::default()).unwrap();
    std::fs::read(&p).unwrap()
}

fn section(bytes: &[u8], kind: &[u8; 4]) -> SectionEntry {
    let p = Package::from_bytes(bytes.to_vec(), "t").unwrap();
    p.sections()
        .iter()
        .find(|s| s.kind == *kind)
        .copied()
        .unwrap()
}

/// Replaces the only occurrence of `from` inside section `kind` with `to` and fixes checksums.
fn tamper(bytes: &[u8], kind: &[u8; 4], from: &[u8], to: &[u8]) -> Vec<u8> {
    let s = section(bytes, kind);
    let body = &bytes[s.offset as usize..(s.offset + s.length) as usize];
    let hits: Vec<usize> = body
        .windows(from.len())
        .enumerate()
        .filter(|(_, w)| *w == from)
        .map(|(i, _)| i)
        .collect();
    assert_eq!(hits.len(), 1, "{from:?} in {kind:?}");
    let mut b = bytes.to_vec();
    let at = s.offset as usize + hits[0];
    b[at..at + to.len()].copy_from_slice(to);
    harness::fix_checksums(&b).unwrap()
}

#[test]
fn channel_scales_are_checked_at_open() {
    let bytes = package();
    let meta = section(&bytes, b"META");
    let att = (1.0f32 / 255.0).to_le_bytes();
    let den = 0.01f32.to_le_bytes();
    let cases: [(&[u8; 4], [u8; 4], &str); 6] = [
        (
            &att,
            1e30f32.to_le_bytes(),
            "attenuation is a transmittance in [0, 1]",
        ),
        (
            &att,
            (1.01f32 / 255.0).to_le_bytes(),
            "attenuation is a transmittance",
        ),
        (
            &att,
            f32::NAN.to_le_bytes(),
            "is not a positive finite number",
        ),
        (&den, 1e37f32.to_le_bytes(), "overflows f32"),
        (
            &den,
            (-1.0f32).to_le_bytes(),
            "is not a positive finite number",
        ),
        (&den, 0f32.to_le_bytes(), "is not a positive finite number"),
    ];
    for (from, to, want) in cases {
        let b = tamper(&bytes, b"META", from, &to);
        let e = Package::from_bytes(b, "crafted").unwrap_err().to_string();
        assert!(e.contains(want), "{e}");
        // The META section's offset, not byte 0.
        assert!(e.contains(&format!("META at byte {}", meta.offset)), "{e}");
        assert!(meta.offset > 0);
    }
    // Within the epsilon (f32 rounding of 1/qmax) and a large but finite density are fine.
    let b = tamper(&bytes, b"META", &den, &1e36f32.to_le_bytes());
    Package::from_bytes(b, "ok").unwrap();
}

#[test]
fn verify_checks_the_distance_matrix() {
    let bytes = package();
    let p = Package::from_bytes(bytes.clone(), "t").unwrap();
    assert!(p.verify().unwrap().is_intact());
    let n = p.frames();
    let dist = section(&bytes, b"DIST");
    let d01 = p.distance(0, 1);
    assert!(d01 > 0.0);
    let at = |i: usize, j: usize| dist.offset as usize + (i * n + j) * 8;
    let set = |i: usize, j: usize, v: f64, both: bool| {
        let mut b = bytes.clone();
        b[at(i, j)..at(i, j) + 8].copy_from_slice(&v.to_le_bytes());
        if both {
            b[at(j, i)..at(j, i) + 8].copy_from_slice(&v.to_le_bytes());
        }
        harness::fix_checksums(&b).unwrap()
    };
    let cases = [
        (
            set(0, 1, f64::NAN, true),
            (0, 1),
            "D[0][1] = NaN is not a finite number",
        ),
        (set(0, 1, f64::INFINITY, true), (0, 1), "D[0][1] = inf"),
        (
            set(1, 2, -1.0, true),
            (1, 2),
            "D[1][2] = -1 is not a finite number >= 0",
        ),
        (
            set(2, 2, 0.5, false),
            (2, 2),
            "diagonal D[2][2] = 0.5 is not 0",
        ),
        (set(0, 1, d01 * 2.0, false), (0, 1), "not symmetric"),
    ];
    for (b, (i, j), want) in cases {
        // Opening is O(size of the sections), not O(n²): these open fine...
        let p = Package::from_bytes(b, "crafted").unwrap();
        // ...and verify names the entry and its bytes.
        let r = p.verify().unwrap();
        assert_eq!(r.damage.len(), 1, "{want}: {:?}", r.damage);
        let d = &r.damage[0];
        assert!(d.what == "section DIST" && d.reason.contains(want), "{d:?}");
        assert_eq!(d.offset as usize, at(i, j), "{d:?}");
    }
}
