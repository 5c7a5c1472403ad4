//! The up-to-date check of `--if-changed` (`incremental::check`) and the folders a depfile lists
//! (`ingest::expanded_folders`), on small raw sequences baked through the library.

use std::path::{Path, PathBuf};

use cloudloop_bake::incremental::{check, touch, Freshness};
use cloudloop_bake::ingest::{expanded_folders, RawSpec, RawType};
use cloudloop_bake::pipeline::{bake, BakeOptions, Silent};

const SIDE: usize = 6;

fn raw_frame(t: usize, gain: f32) -> Vec<u8> {
    let a = std::f32::consts::TAU * t as f32 / 5.0;
    let c = [2.5 + 1.5 * a.cos(), 2.5 + 1.5 * a.sin(), 2.5];
    let mut out = Vec::with_capacity(SIDE.pow(3) * 4);
    for z in 0..SIDE {
        for y in 0..SIDE {
            for x in 0..SIDE {
                let d2: f32 = [x, y, z]
                    .iter()
                    .zip(c)
                    .map(|(&p, c)| (p as f32 - c).powi(2))
                    .sum();
                out.extend((gain * (-d2 / 2.0).exp()).to_le_bytes());
            }
        }
    }
    out
}

fn options() -> BakeOptions {
    let mut o = BakeOptions {
        raw: Some(RawSpec {
            dims: [SIDE; 3],
            ty: RawType::F32,
        }),
        ..BakeOptions::default()
    };
    o.transition.interval = 2;
    o
}

fn frames(dir: &Path, n: usize) -> Vec<PathBuf> {
    (0..n)
        .map(|t| {
            let p = dir.join(format!("f_{t:02}.raw"));
            std::fs::write(&p, raw_frame(t, 1.0)).unwrap();
            p
        })
        .collect()
}

fn stale(f: Freshness) -> String {
    match f {
        Freshness::Stale(why) => why,
        up => panic!("expected stale, got {up:?}"),
    }
}

#[test]
fn up_to_date_exactly_when_inputs_options_and_package_agree() {
    let dir = tempfile::tempdir().unwrap();
    let inputs = frames(dir.path(), 10);
    let out = dir.path().join("c.cloudloop");
    let opts = options();
    assert_eq!(stale(check(&out, &inputs, &opts)), "it does not exist yet");
    bake(&inputs, &out, &opts, &Silent).unwrap();
    let len = std::fs::metadata(&out).unwrap().len();
    let up = Freshness::UpToDate {
        frames: 10,
        package_bytes: len,
    };
    assert_eq!(check(&out, &inputs, &opts), up);

    // Options: each difference is named.
    let mut o = opts.clone();
    o.extinction = Some(2.0);
    assert_eq!(
        stale(check(&out, &inputs, &o)),
        "option extinction was auto, is now 2"
    );
    // A rewrite with the same bytes is no change; other bytes are.
    std::fs::write(&inputs[3], raw_frame(3, 1.0)).unwrap();
    assert_eq!(check(&out, &inputs, &opts), up);
    std::fs::write(&inputs[3], raw_frame(3, 0.9)).unwrap();
    assert_eq!(
        stale(check(&out, &inputs, &opts)),
        format!("{} changed", inputs[3].display())
    );
    std::fs::write(&inputs[3], raw_frame(3, 1.0)).unwrap();
    // Order and count.
    let mut swapped = inputs.clone();
    swapped.swap(0, 1);
    assert_eq!(
        stale(check(&out, &swapped, &opts)),
        format!("frame 0 was f_00.raw, is now {}", inputs[1].display())
    );
    assert_eq!(
        stale(check(&out, &inputs[..9], &opts)),
        "10 frames were baked, 9 are input now"
    );
    // An input that cannot be read: stale (the bake then reports it).
    let gone = dir.path().join("gone");
    std::fs::rename(&inputs[9], &gone).unwrap();
    let why = stale(check(&out, &inputs, &opts));
    assert!(why.contains("f_09.raw cannot be read"), "{why}");
    std::fs::rename(&gone, &inputs[9]).unwrap();
    assert_eq!(check(&out, &inputs, &opts), up);

    // A damaged package does not open: stale, whatever it records.
    let mut bytes = std::fs::read(&out).unwrap();
    bytes[20] ^= 1;
    std::fs::write(&out, &bytes).unwrap();
    let why = stale(check(&out, &inputs, &opts));
    assert!(
        why.starts_with("the existing package does not open ("),
        "{why}"
    );
}

#[test]
fn touch_changes_the_time_not_the_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("p");
    std::fs::write(&p, b"package").unwrap();
    let old = std::time::SystemTime::UNIX_EPOCH + std::time::Duration::from_secs(1_000_000);
    std::fs::File::options()
        .write(true)
        .open(&p)
        .unwrap()
        .set_modified(old)
        .unwrap();
    touch(&p).unwrap();
    let now = std::fs::metadata(&p).unwrap().modified().unwrap();
    assert!(now > old + std::time::Duration::from_secs(1_000_000));
    assert_eq!(std::fs::read(&p).unwrap(), b"package");
    let err = touch(&dir.path().join("missing")).unwrap_err().to_string();
    assert!(
        err.contains("missing") && err.contains("modification time"),
        "{err}"
    );
}

#[test]
fn expanded_folders_are_the_folders_an_expansion_lists() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for sub in ["sim/run1", "sim/run2", "sim/other", "flat"] {
        std::fs::create_dir_all(d.join(sub)).unwrap();
        std::fs::write(d.join(sub).join("f_1.npy"), b"").unwrap();
    }
    let s = |p: &str| d.join(p).display().to_string();
    assert_eq!(
        expanded_folders(&[s("sim/run*/f_*.npy")]),
        vec![d.join("sim"), d.join("sim/run1"), d.join("sim/run2")]
    );
    assert_eq!(
        expanded_folders(&[s("sim/*/f_1.npy"), s("flat/"), s("flat/f_1.npy")]),
        vec![
            d.join("flat"),
            d.join("sim"),
            d.join("sim/other"),
            d.join("sim/run1"),
            d.join("sim/run2"),
        ]
    );
    // Files and refused inputs list no folder.
    assert!(expanded_folders(&[s("flat/f_1.npy"), s("nowhere")]).is_empty());
}
