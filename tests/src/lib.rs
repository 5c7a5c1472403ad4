//! Helpers for the end-to-end tests: locate the workspace binaries, run them, share temp dirs.
//!
//! The binaries are built by `cargo build --workspace --bins` (the Makefile's `test` target does
//! this before `cargo test`); a test run without them fails with a message saying so.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// Path of a workspace binary in the same profile folder as this test executable.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    // target/<profile>/deps/<test-exe> -> target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/<profile>")
        .to_path_buf();
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} not built: run `cargo build --workspace --bins` first (make test does)",
        p.display()
    );
    p
}

/// Run a binary with arguments; returns its output (never panics on a non-zero exit).
pub fn run(name: &str, args: &[&str]) -> Output {
    Command::new(bin(name))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {name}: {e}"))
}

/// Run and require success, returning stdout.
pub fn run_ok(name: &str, args: &[&str]) -> String {
    let out = run(name, args);
    assert!(
        out.status.success(),
        "{name} {args:?} failed ({}):\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Run and require a clean failure: exit code 1, a message on stderr, and no panic.
pub fn run_err(name: &str, args: &[&str]) -> String {
    let out = run(name, args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{name} {args:?} should fail with exit 1; stderr:\n{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{name} panicked:\n{stderr}");
    assert!(stderr.contains("error"), "no error message:\n{stderr}");
    stderr
}

/// The environment variable that regenerates every golden file of the project (format's golden
/// package, the C header, the viewer's golden images) when set: `CLOUDLOOP_UPDATE_GOLDEN=1 cargo
/// test ...`.
pub const UPDATE_GOLDEN: &str = "CLOUDLOOP_UPDATE_GOLDEN";

/// Whether [`UPDATE_GOLDEN`] is set: a golden-file test writes what it produced first.
pub fn update_golden() -> bool {
    std::env::var_os(UPDATE_GOLDEN).is_some()
}

/// A sample folder shipped in `samples/`.
pub fn sample(name: &str) -> PathBuf {
    root().join("samples").join(name)
}

/// A fresh temporary directory.
/// Names in a folder, sorted (what a failed command left behind, for example).
pub fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().expect("tempdir")
}

/// An .npy v1.0 file of little-endian f32, C order, shape (nz, ny, nx), written by hand from the
/// NumPy format specification.
pub fn npy_f32(dims: [usize; 3], data: &[f32]) -> Vec<u8> {
    assert_eq!(data.len(), dims.iter().product::<usize>());
    let mut h = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}, {}), }}",
        dims[2], dims[1], dims[0]
    );
    while (10 + h.len() + 1) % 64 != 0 {
        h.push(' ');
    }
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((h.len() as u16).to_le_bytes());
    out.extend(h.as_bytes());
    for v in data {
        out.extend(v.to_le_bytes());
    }
    out
}

/// Voxel counts [nx, ny, nz] of the small smooth frames of [`write_smooth_frames`].
pub const SMOOTH_DIMS: [usize; 3] = [6, 5, 4];
/// How many frames [`write_smooth_frames`] writes.
pub const SMOOTH_FRAMES: usize = 16;

/// A smooth, positive density that repeats every 8 frames (so a loop has good leaps).
pub fn smooth_density(t: usize, x: usize, y: usize, z: usize) -> f32 {
    let phase = t as f32 * std::f32::consts::TAU / 8.0;
    0.3 + 0.2 * (0.9 * x as f32 + 0.4 * y as f32 + 0.3 * z as f32 + phase).sin()
}

/// Frame `t` of [`smooth_density`] over `dims`, x fastest.
pub fn smooth_frame(t: usize, dims: [usize; 3]) -> Vec<f32> {
    let mut v = Vec::with_capacity(dims.iter().product());
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                v.push(smooth_density(t, x, y, z));
            }
        }
    }
    v
}

/// The file name of smooth frame `t`: `frame_0001.npy` for t = 0.
pub fn smooth_frame_name(t: usize) -> String {
    format!("frame_{:04}.npy", t + 1)
}

/// Write the [`SMOOTH_FRAMES`] smooth npy frames of [`SMOOTH_DIMS`] voxels into `dir` (created).
pub fn write_smooth_frames(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    for t in 0..SMOOTH_FRAMES {
        std::fs::write(
            dir.join(smooth_frame_name(t)),
            npy_f32(SMOOTH_DIMS, &smooth_frame(t, SMOOTH_DIMS)),
        )
        .unwrap();
    }
}

/// Voxel counts of the frames of [`write_slow_frames`].
pub const SLOW_DIMS: [usize; 3] = [64, 64, 64];
/// How many frames [`write_slow_frames`] writes.
pub const SLOW_FRAMES: usize = 40;

/// Frames big enough that a bake takes a while (64³ × 40 raw little-endian f32, 40 MiB), named
/// `slow_000.raw`, ...: for tests that interrupt a running bake.
pub fn write_slow_frames(dir: &Path) {
    let [nx, ny, nz] = SLOW_DIMS;
    let mut bytes = Vec::with_capacity(nx * ny * nz * 4);
    for t in 0..SLOW_FRAMES {
        bytes.clear();
        let phase = t as f32 * std::f32::consts::TAU / 10.0;
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let v = 0.5 + 0.5 * (0.11 * x as f32 + 0.07 * y as f32 + phase).sin()
                        - 0.004 * z as f32;
                    bytes.extend(v.max(0.0).to_le_bytes());
                }
            }
        }
        std::fs::write(dir.join(format!("slow_{t:03}.raw")), &bytes).unwrap();
    }
}

/// Sends SIGBUS to `child` (a `program` that has `package` mapped) once it has had `settle` to
/// start, as a truncation of the mapped file under it would, and asserts the handler's clean
/// ending: exit status 1 and `program: error: PACKAGE: the package changed on disk ...` on
/// stderr, no panic. (`cloudloop-cli`'s own test makes a real fault; this one checks that the
/// binary installed the handler.) `child` must have its stderr piped and run for longer than
/// `settle`.
#[cfg(unix)]
pub fn assert_sigbus_is_a_clear_error(
    mut child: std::process::Child,
    program: &str,
    package: &Path,
    settle: std::time::Duration,
) {
    std::thread::sleep(settle);
    assert!(
        child.try_wait().unwrap().is_none(),
        "{program} ended before the signal"
    );
    // The shell's own `kill` (POSIX sh has it built in), so no procps is needed.
    let kill = Command::new("sh")
        .args(["-c", "kill -BUS \"$0\"", &child.id().to_string()])
        .status()
        .expect("cannot run sh");
    assert!(kill.success(), "kill -BUS: {kill}");
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > std::time::Duration::from_secs(60) {
            let _ = child.kill();
            panic!("{program} still runs 60 s after SIGBUS: no handler, and one of its libraries ignores the signal");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{program}: {}: {err}",
        out.status
    );
    let want = format!(
        "{program}: error: {}: the package changed on disk while in use",
        package.display()
    );
    assert!(err.contains(&want), "{program}: want {want:?} in {err:?}");
    assert!(!err.contains("panicked"), "{err}");
}
