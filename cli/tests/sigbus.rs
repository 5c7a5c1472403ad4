//! `cloudloop_cli::sigbus`: a real SIGBUS (a mapped package truncated under the reader, then
//! touched past its new end) ends the process with the prepared message and exit status 1.
//!
//! The fault runs in a child: this test binary re-runs itself with `CLOUDLOOP_SIGBUS_CHILD` set,
//! and only that child touches the truncated map.
#![cfg(unix)]

use std::path::Path;
use std::process::Command;

use cloudloop_format::layout::Codec;
use cloudloop_format::testing::{write_test_package, TestSpec};
use cloudloop_format::Package;

const CHILD: &str = "CLOUDLOOP_SIGBUS_CHILD";

#[test]
fn a_truncated_map_is_a_clear_error_and_exit_1() {
    if let Some(path) = std::env::var_os(CHILD) {
        touch_past_the_end(Path::new(&path));
    }
    let dir = tempfile::tempdir().unwrap();
    let pkg = dir.path().join("p.cloudloop");
    let spec = TestSpec {
        dims: [64, 64, 32],
        frames: 4,
        codec: Codec::Raw,
        ..TestSpec::default()
    };
    write_test_package(&pkg, &spec).unwrap();
    let out = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "a_truncated_map_is_a_clear_error_and_exit_1",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env(CHILD, &pkg)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{}: {err}", out.status);
    assert!(
        err.contains(&cloudloop_cli::sigbus::message("test-program", &pkg)),
        "{err}"
    );
}

/// Maps `path`, installs the handler, truncates the file to one page and reads the last frame
/// (which must fault: the handler then exits 1; a panic exits 101).
fn touch_past_the_end(path: &Path) -> ! {
    let package = Package::open(path).unwrap();
    let frames = package.meta().frames as usize;
    cloudloop_cli::sigbus::install("test-program", path);
    std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .unwrap()
        .set_len(4096)
        .unwrap();
    let plane = package.plane_bytes(frames - 1, 0).expect("a raw plane");
    let sum: u64 = plane.iter().map(|&b| u64::from(b)).sum();
    panic!("read {sum} from past the end without a fault");
}
