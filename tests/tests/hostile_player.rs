//! Hostile packages and faults for `cloudloop-play` (issue 7).
//!
//! Contract: `cloudloop-play verify PKG` exits 0 only when intact, else 1 listing the damaged places;
//! `cloudloop-play stream PKG --frames N --seed S [--stdout]`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use cloudloop_format::Package;
use cloudloop_tests::*;

const PLAY: &str = "cloudloop-play";

/// Bake a small package (16 smooth npy frames, period 8) at `dir/name`, raw chunks so that
/// every byte of a chunk maps to one voxel.
fn bake_small(dir: &Path, name: &str, codec: &str) -> PathBuf {
    let frames = dir.join(format!("{name}-frames"));
    write_smooth_frames(&frames);
    let out = dir.join(name);
    run_ok(
        "cloudloop-bake",
        &[
            frames.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--codec",
            codec,
            "--interval",
            "2",
            "--quiet",
        ],
    );
    out
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn flip(path: &Path, at: u64) {
    let mut b = std::fs::read(path).unwrap();
    b[at as usize] ^= 0x5a;
    std::fs::write(path, b).unwrap();
}

/// Waits up to 60 s for `child` to exit (killing it and failing with `what` otherwise); its
/// exit status and stderr.
/// `cloudloop-play stream PKG --frames FRAMES --seed SEED --stdout` in the background, stdout
/// discarded, stderr piped (for [`wait_stderr`]).
fn spawn_stream(pkg: &Path, frames: u64, seed: u64) -> std::process::Child {
    Command::new(bin(PLAY))
        .args(["stream", pkg.to_str().unwrap(), "--frames"])
        .arg(frames.to_string())
        .arg("--seed")
        .arg(seed.to_string())
        .arg("--stdout")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn wait_stderr(mut child: std::process::Child, what: &str) -> (std::process::ExitStatus, String) {
    let start = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("stream {what} within 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    (status, err)
}

#[test]
fn verify_intact_package_exits_0() {
    let dir = tempdir();
    for codec in ["raw", "zstd"] {
        let pkg = bake_small(dir.path(), &format!("{codec}.cloudloop"), codec);
        let out = run(PLAY, &["verify", pkg.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(0), "{}", text(&out));
        assert!(text(&out).contains("intact"), "{}", text(&out));
    }
}

#[test]
fn verify_lists_every_damaged_place_and_exits_1() {
    let dir = tempdir();
    let pkg = bake_small(dir.path(), "p.cloudloop", "raw");
    let p = Package::open(&pkg).unwrap();
    let a = p.chunk(3, 0, 0);
    let b = p.chunk(9, 1, p.chunks_per_plane() - 1);
    let (a_at, a_what) = (a.record.offset, a.describe());
    let (b_at, b_what) = (b.record.offset + 1, b.describe());
    // A padding byte: just before the second frame's first (aligned, raw) plane.
    let pad_at = p.chunk(1, 0, 0).record.offset - 1;
    drop(p);
    for at in [a_at, b_at, pad_at] {
        flip(&pkg, at);
    }
    let out = run(PLAY, &["verify", pkg.to_str().unwrap()]);
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(!t.contains("panicked"), "{t}");
    assert!(t.contains(&a_what), "lists {a_what}: {t}");
    assert!(t.contains(&b_what), "lists {b_what}: {t}");
    assert!(t.contains("padding"), "lists the padding: {t}");
}

#[test]
fn verify_refuses_unopenable_files_cleanly() {
    let dir = tempdir();
    let pkg = bake_small(dir.path(), "p.cloudloop", "zstd");
    let bytes = std::fs::read(&pkg).unwrap();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("empty.cloudloop", vec![], "too short"),
        (
            "random.cloudloop",
            (0..5000u32).map(|i| (i * 7919 % 251) as u8).collect(),
            "bad magic",
        ),
        (
            "truncated.cloudloop",
            bytes[..bytes.len() / 2].to_vec(),
            "truncated",
        ),
        (
            "header.cloudloop",
            {
                let mut b = bytes.clone();
                b[20] ^= 1;
                b
            },
            "header",
        ),
    ];
    for (name, content, reason) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, content).unwrap();
        let err = run_err(PLAY, &["verify", p.to_str().unwrap()]);
        assert!(err.contains(name), "{err}");
        assert!(err.contains(reason), "{name}: {err}");
    }
    let missing = dir.path().join("missing.cloudloop");
    let err = run_err(PLAY, &["verify", missing.to_str().unwrap()]);
    assert!(err.contains("missing.cloudloop"), "{err}");
    let err = run_err(PLAY, &["verify", dir.path().to_str().unwrap()]);
    assert!(err.contains("not a regular file"), "{err}");
}

#[test]
fn stream_over_a_damaged_chunk_fails_cleanly_or_plays_on() {
    let dir = tempdir();
    let pkg = bake_small(dir.path(), "p.cloudloop", "zstd");
    let p = Package::open(&pkg).unwrap();
    let c = p.chunk(5, 0, 0);
    let (at, what) = (c.record.offset, c.describe());
    drop(p);
    flip(&pkg, at);
    let out = run(
        PLAY,
        &[
            "stream",
            pkg.to_str().unwrap(),
            "--frames",
            "400",
            "--seed",
            "2",
        ],
    );
    let t = text(&out);
    assert!(!t.contains("panicked"), "{t}");
    match out.status.code() {
        Some(0) => {}
        Some(1) => assert!(
            t.contains("error") && t.contains(&what),
            "names the damaged chunk {what}: {t}"
        ),
        other => panic!("stream exited with {other:?} (killed by a signal?): {t}"),
    }
}

/// Replacing the package by a new bake while it streams is harmless (the old inode stays
/// mapped); truncating it in place must give a clean "changed on disk" error, never SIGBUS.
#[test]
fn stream_survives_replacement_and_reports_truncation() {
    let dir = tempdir();
    let pkg = bake_small(dir.path(), "p.cloudloop", "raw");
    let spawn = || spawn_stream(&pkg, 2_000_000, 5);

    let mut child = spawn();
    std::thread::sleep(Duration::from_millis(300));
    let again = bake_small(dir.path(), "q.cloudloop", "zstd");
    std::fs::rename(&again, &pkg).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let _ = child.kill();
    let out = child.wait_with_output().unwrap();
    let t = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!t.contains("panicked") && !t.contains("error"), "{t}");

    let child = spawn();
    std::thread::sleep(Duration::from_millis(300));
    std::fs::OpenOptions::new()
        .write(true)
        .open(&pkg)
        .unwrap()
        .set_len(8192)
        .unwrap();
    let (status, err) = wait_stderr(child, "neither finished nor noticed the truncation");
    // Either it had already finished (exit 0), or it noticed the truncation (exit 1); a signal
    // (SIGBUS) means it touched a page past the new end of the file.
    match status.code() {
        Some(0) => {}
        Some(1) => assert!(err.contains("changed on disk"), "{err}"),
        other => panic!("stream ended with {other:?} ({status}): {err}"),
    }
}

/// A SIGBUS (what touching a page of a package truncated under its map raises) ends the stream
/// with the "changed on disk" error naming the package and exit 1, not a crash.
#[cfg(unix)]
#[test]
fn stream_turns_sigbus_into_a_clear_error() {
    let dir = tempdir();
    let pkg = bake_small(dir.path(), "p.cloudloop", "raw");
    let child = spawn_stream(&pkg, 200_000_000, 0);
    assert_sigbus_is_a_clear_error(child, PLAY, &pkg, Duration::from_millis(400));
}

/// Issue 15: the player checks a raw chunk's CRC once, so an in-place rewrite of the same
/// length after the checks were remembered must still stop the stream with a clean "changed on
/// disk" error naming the file (the modification time moved), exit 1, never a panic.
#[test]
fn stream_reports_an_in_place_rewrite_after_its_checks_were_remembered() {
    use std::io::{Seek, SeekFrom, Write};
    let dir = tempdir();
    let pkg = bake_small(dir.path(), "p.cloudloop", "raw");
    let at = Package::open(&pkg).unwrap().chunk(3, 1, 0).record.offset;
    std::thread::sleep(cloudloop_format::RACY_FINE);
    let child = spawn_stream(&pkg, 20_000_000, 4);
    std::thread::sleep(Duration::from_millis(400));
    let mut f = std::fs::OpenOptions::new().write(true).open(&pkg).unwrap();
    f.seek(SeekFrom::Start(at)).unwrap();
    f.write_all(&[0x5a; 16]).unwrap();
    drop(f);
    let (status, err) = wait_stderr(child, "did not notice the rewrite");
    assert_eq!(status.code(), Some(1), "{status}: {err}");
    assert!(
        err.contains("changed on disk")
            && err.contains("rewritten in place")
            && err.contains("p.cloudloop")
            && !err.contains("panicked"),
        "{err}"
    );
}
