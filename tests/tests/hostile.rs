//! Hostile input and faults for `cloudloop-bake` (issue 7).
//!
//! Every bad input gives one clean error (exit 1, no panic) naming the file and the reason, and
//! leaves nothing in the output folder; a failing bake never touches a previous package at the
//! output path; a bake killed (SIGKILL) at any moment leaves the previous package byte-identical
//! and no partial package under the output name, and the next bake removes its temporary file.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use cloudloop_format::Package;
use cloudloop_tests::*;

const BAKE: &str = "cloudloop-bake";
/// Small npy frames: [nx, ny, nz].
const DIMS: [usize; 3] = SMOOTH_DIMS;
const FRAMES: usize = SMOOTH_FRAMES;

/// Write `n` valid npy frames into `dir`; `edit(t, values)` may change frame t first.
fn write_npy_frames(dir: &Path, n: usize, mut edit: impl FnMut(usize, &mut Vec<f32>)) {
    for t in 0..n {
        let mut v = smooth_frame(t, DIMS);
        edit(t, &mut v);
        std::fs::write(dir.join(smooth_frame_name(t)), npy_f32(DIMS, &v)).unwrap();
    }
}

/// Index of voxel (x, y, z) in a DIMS frame.
fn idx(x: usize, y: usize, z: usize) -> usize {
    x + DIMS[0] * (y + DIMS[1] * z)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// Run a bake that must fail cleanly; the output folder must be left exactly as it was.
fn bake_fails(args: &[&str], out_dir: &Path) -> String {
    let before = out_dir.is_dir().then(|| listing(out_dir));
    let err = run_err(BAKE, args);
    assert_eq!(
        err.lines()
            .filter(|l| l.starts_with("cloudloop-bake: error: "))
            .count(),
        1,
        "one error message expected:\n{err}"
    );
    if let Some(before) = before {
        assert_eq!(
            listing(out_dir),
            before,
            "the failed bake left files in the output folder"
        );
    }
    err
}

/// A fresh output folder (separate from the inputs) and the package path in it.
fn out_in(dir: &tempfile::TempDir) -> PathBuf {
    dir.path().join("clouds.cloudloop")
}

/// Copies of the first `n` frames of the shipped steady Mantaflow sample.
fn copy_vdb_frames(dir: &Path, n: usize) -> Vec<PathBuf> {
    let src = sample("mantaflow-steady");
    (60..60 + n)
        .map(|i| {
            let name = format!("fluid_data_{i:04}.vdb");
            let to = dir.join(&name);
            std::fs::copy(src.join(&name), &to).unwrap();
            to
        })
        .collect()
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

// ---------------------------------------------------------------------------------------------
// VDB inputs
// ---------------------------------------------------------------------------------------------

#[test]
fn random_bytes_named_vdb() {
    let inputs = tempdir();
    let outs = tempdir();
    copy_vdb_frames(inputs.path(), 12);
    // Deterministic noise replacing frame 65.
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let noise: Vec<u8> = (0..50_000)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 32) as u8
        })
        .collect();
    std::fs::write(inputs.path().join("fluid_data_0065.vdb"), noise).unwrap();
    let out = out_in(&outs);
    let err = bake_fails(&[s(inputs.path()), "-o", s(&out)], outs.path());
    assert!(err.contains("fluid_data_0065.vdb"), "{err}");
    assert!(err.contains("OpenVDB"), "{err}");
}

#[test]
fn truncated_vdb() {
    let inputs = tempdir();
    let outs = tempdir();
    let frames = copy_vdb_frames(inputs.path(), 12);
    let bytes = std::fs::read(&frames[6]).unwrap();
    std::fs::write(&frames[6], &bytes[..bytes.len() / 2]).unwrap();
    let out = out_in(&outs);
    let err = bake_fails(&[s(inputs.path()), "-o", s(&out)], outs.path());
    assert!(err.contains("fluid_data_0066.vdb"), "{err}");
    assert!(err.contains("OpenVDB"), "{err}");
}

#[test]
fn missing_grid_lists_the_available_grids() {
    let outs = tempdir();
    let out = out_in(&outs);
    let src = sample("mantaflow-steady");
    let err = bake_fails(&[s(&src), "-o", s(&out), "--grid", "nosuch"], outs.path());
    assert!(err.contains("fluid_data_0060.vdb"), "{err}");
    assert!(err.contains("no grid named 'nosuch'"), "{err}");
    assert!(
        err.contains("density") && err.contains("velocity"),
        "lists the grids: {err}"
    );
}

#[test]
fn non_float_grid_is_refused() {
    let outs = tempdir();
    let out = out_in(&outs);
    let src = sample("mantaflow-steady");
    let err = bake_fails(&[s(&src), "-o", s(&out), "--grid", "velocity"], outs.path());
    assert!(err.contains("fluid_data_0060.vdb"), "{err}");
    assert!(
        err.contains("'velocity'") && err.contains("Tree_vec3s"),
        "{err}"
    );
    assert!(err.contains("scalar float grid"), "{err}");
}

/// Double the voxel size recorded in the density grid's `UniformScaleMap` of a Mantaflow file
/// (the scale and voxel-size vectors that follow the map name).
fn double_density_voxel_size(bytes: &mut [u8]) {
    let desc = find(bytes, b"\x07\x00\x00\x00density").expect("density grid descriptor");
    let map = b"\x0f\x00\x00\x00UniformScaleMap";
    let at = desc + find(&bytes[desc..], map).expect("density transform") + map.len();
    for k in 0..6 {
        let o = at + 8 * k;
        let v = f64::from_le_bytes(bytes[o..o + 8].try_into().unwrap());
        assert!(v > 0.0 && v.is_finite(), "unexpected transform value {v}");
        bytes[o..o + 8].copy_from_slice(&(2.0 * v).to_le_bytes());
    }
}

#[test]
fn mixed_transforms_are_refused() {
    let inputs = tempdir();
    let outs = tempdir();
    let frames = copy_vdb_frames(inputs.path(), 12);
    let mut bytes = std::fs::read(&frames[4]).unwrap();
    double_density_voxel_size(&mut bytes);
    std::fs::write(&frames[4], bytes).unwrap();
    let out = out_in(&outs);
    let err = bake_fails(&[s(inputs.path()), "-o", s(&out)], outs.path());
    assert!(err.contains("fluid_data_0064.vdb"), "{err}");
    assert!(
        err.contains("fluid_data_0060.vdb"),
        "names the first frame: {err}"
    );
    assert!(err.contains("transform"), "{err}");
    assert!(
        err.contains("0.25") && err.contains("0.125"),
        "shows both voxel sizes: {err}"
    );
}

// ---------------------------------------------------------------------------------------------
// NumPy inputs
// ---------------------------------------------------------------------------------------------

#[test]
fn valid_npy_frames_bake() {
    let inputs = tempdir();
    let outs = tempdir();
    write_npy_frames(inputs.path(), FRAMES, |_, _| {});
    let out = out_in(&outs);
    let json = run_ok(BAKE, &[s(inputs.path()), "-o", s(&out), "--json"]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["frames"], FRAMES);
    assert_eq!(v["dims"], serde_json::json!(DIMS));
    assert_eq!(listing(outs.path()), ["clouds.cloudloop"]);
    let p = Package::open(&out).unwrap();
    assert!(p.verify().unwrap().is_intact());
}

#[test]
fn nan_in_npy() {
    let inputs = tempdir();
    let outs = tempdir();
    write_npy_frames(inputs.path(), FRAMES, |t, v| {
        if t == 6 {
            v[idx(2, 1, 3)] = f32::NAN;
        }
    });
    let out = out_in(&outs);
    let err = bake_fails(&[s(inputs.path()), "-o", s(&out)], outs.path());
    assert!(err.contains("frame_0007.npy"), "{err}");
    assert!(err.contains("non-finite value NaN"), "{err}");
    assert!(
        err.contains("[2, 1, 3]"),
        "names the voxel (x, y, z): {err}"
    );
}

#[test]
fn infinity_in_npy() {
    let inputs = tempdir();
    let outs = tempdir();
    write_npy_frames(inputs.path(), FRAMES, |t, v| {
        if t == 11 {
            v[idx(5, 4, 0)] = f32::NEG_INFINITY;
        }
    });
    let out = out_in(&outs);
    let err = bake_fails(&[s(inputs.path()), "-o", s(&out)], outs.path());
    assert!(err.contains("frame_0012.npy"), "{err}");
    assert!(err.contains("non-finite value -inf"), "{err}");
    assert!(err.contains("[5, 4, 0]"), "{err}");
}

#[test]
fn negative_density_is_refused_unless_clamped() {
    let inputs = tempdir();
    let outs = tempdir();
    write_npy_frames(inputs.path(), FRAMES, |t, v| {
        if t == 8 {
            v[idx(1, 2, 0)] = -0.5;
            v[idx(3, 3, 3)] = -0.25;
        }
    });
    let out = out_in(&outs);
    let err = bake_fails(&[s(inputs.path()), "-o", s(&out)], outs.path());
    assert!(err.contains("frame_0009.npy"), "{err}");
    assert!(err.contains("negative density -0.5"), "{err}");
    assert!(err.contains("[1, 2, 0]"), "{err}");
    assert!(err.contains("clamp"), "suggests clamping: {err}");

    let out = Command::new(bin(BAKE))
        .args([s(inputs.path()), "-o", s(&out), "--clamp", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let warnings = v["warnings"].as_array().unwrap();
    assert!(
        warnings.iter().any(|w| {
            let w = w.as_str().unwrap();
            w.contains("frame_0009.npy") && w.contains("clamped 2 negative")
        }),
        "{warnings:?}"
    );
    let p = Package::open(outs.path().join("clouds.cloudloop")).unwrap();
    assert_eq!(p.frames(), FRAMES);
    assert!(p.verify().unwrap().is_intact());
    // Frame 8's summary is of the clamped data: min 0, not negative.
    assert_eq!(p.summaries().unwrap()[8].min, 0.0);
}

#[test]
fn mismatched_dimensions() {
    let inputs = tempdir();
    let outs = tempdir();
    write_npy_frames(inputs.path(), FRAMES, |_, _| {});
    let other = [6, 5, 3];
    std::fs::write(
        inputs.path().join(smooth_frame_name(4)),
        npy_f32(other, &smooth_frame(4, other)),
    )
    .unwrap();
    let out = out_in(&outs);
    let err = bake_fails(&[s(inputs.path()), "-o", s(&out)], outs.path());
    assert!(err.contains("frame_0005.npy"), "{err}");
    assert!(
        err.contains("frame_0001.npy"),
        "names the first frame: {err}"
    );
    assert!(
        err.contains("[6, 5, 3]") && err.contains("[6, 5, 4]"),
        "{err}"
    );
}

#[test]
fn too_few_frames_for_the_interval() {
    let inputs = tempdir();
    let outs = tempdir();
    write_npy_frames(inputs.path(), 12, |_, _| {});
    let out = out_in(&outs);
    let err = bake_fails(
        &[s(inputs.path()), "-o", s(&out), "--interval", "10"],
        outs.path(),
    );
    assert!(err.contains("only 12 frame(s)"), "{err}");
    assert!(err.contains("at least 22"), "{err}");
    assert!(err.contains("frame_0001.npy"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// Unreadable and missing inputs
// ---------------------------------------------------------------------------------------------

/// Explicit frame list of a folder written by `write_npy_frames`.
fn frame_args(dir: &Path, n: usize) -> Vec<String> {
    (0..n)
        .map(|t| {
            dir.join(smooth_frame_name(t))
                .to_string_lossy()
                .into_owned()
        })
        .collect()
}

fn bake_list_fails(frames: &[String], out: &Path) -> String {
    let mut args: Vec<&str> = frames.iter().map(String::as_str).collect();
    args.extend(["-o", s(out)]);
    bake_fails(&args, out.parent().unwrap())
}

#[test]
fn dangling_symlink_frame() {
    // We run as root, so chmod 000 does not make a file unreadable: a dangling symlink does.
    let inputs = tempdir();
    let outs = tempdir();
    write_npy_frames(inputs.path(), FRAMES, |_, _| {});
    let victim = inputs.path().join(smooth_frame_name(2));
    std::fs::remove_file(&victim).unwrap();
    std::os::unix::fs::symlink(inputs.path().join("gone.npy"), &victim).unwrap();
    let err = bake_list_fails(&frame_args(inputs.path(), FRAMES), &out_in(&outs));
    assert!(err.contains("frame_0003.npy"), "{err}");
    assert!(err.contains("no such file"), "{err}");
}

#[test]
fn folder_named_like_a_frame() {
    let inputs = tempdir();
    let outs = tempdir();
    write_npy_frames(inputs.path(), FRAMES, |_, _| {});
    let victim = inputs.path().join(smooth_frame_name(0));
    std::fs::remove_file(&victim).unwrap();
    std::fs::create_dir(&victim).unwrap();
    let err = bake_list_fails(&frame_args(inputs.path(), FRAMES), &out_in(&outs));
    assert!(err.contains("frame_0001.npy"), "{err}");
    assert!(err.contains("no .vdb, .npy or .raw files"), "{err}");
}

/// A frame inside an input *folder* that cannot be read must not silently vanish from the
/// sequence: a dangling symlink named like a frame is an error naming it.
#[test]
fn unreadable_frame_inside_a_folder_is_an_error() {
    let inputs = tempdir();
    let outs = tempdir();
    write_npy_frames(inputs.path(), FRAMES, |_, _| {});
    let victim = inputs.path().join(smooth_frame_name(5));
    std::fs::remove_file(&victim).unwrap();
    std::os::unix::fs::symlink(inputs.path().join("gone.npy"), &victim).unwrap();
    let out = out_in(&outs);
    let err = bake_fails(&[s(inputs.path()), "-o", s(&out)], outs.path());
    assert!(err.contains("frame_0006.npy"), "{err}");
}

#[test]
fn missing_frame_file() {
    let inputs = tempdir();
    let outs = tempdir();
    write_npy_frames(inputs.path(), FRAMES, |_, _| {});
    let mut frames = frame_args(inputs.path(), FRAMES);
    frames[7] = inputs
        .path()
        .join("frame_0008_missing.npy")
        .to_string_lossy()
        .into_owned();
    let err = bake_list_fails(&frames, &out_in(&outs));
    assert!(err.contains("frame_0008_missing.npy"), "{err}");
    assert!(err.contains("no such file or folder"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// Unusable outputs
// ---------------------------------------------------------------------------------------------

fn npy_inputs() -> tempfile::TempDir {
    let inputs = tempdir();
    write_npy_frames(inputs.path(), FRAMES, |_, _| {});
    inputs
}

#[test]
fn output_folder_does_not_exist() {
    let inputs = npy_inputs();
    let outs = tempdir();
    let out = outs.path().join("nope").join("clouds.cloudloop");
    let err = bake_fails(&[s(inputs.path()), "-o", s(&out)], outs.path());
    assert!(err.contains(s(&out)), "{err}");
    assert!(err.contains("output folder does not exist"), "{err}");
    assert!(!outs.path().join("nope").exists());
}

#[test]
fn output_folder_is_a_regular_file() {
    // As root, permissions do not stop writes; a parent that is a file does.
    let inputs = npy_inputs();
    let outs = tempdir();
    let file = outs.path().join("somefile");
    std::fs::write(&file, b"not a folder").unwrap();
    let out = file.join("x.cloudloop");
    let err = bake_fails(&[s(inputs.path()), "-o", s(&out)], outs.path());
    assert!(err.contains(s(&out)), "{err}");
    assert!(err.contains("is not a folder"), "{err}");
    assert_eq!(std::fs::read(&file).unwrap(), b"not a folder");
}

#[test]
fn output_is_an_existing_folder() {
    let inputs = npy_inputs();
    let outs = tempdir();
    let out = outs.path().join("clouds.cloudloop");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("keep.txt"), b"mine").unwrap();
    let err = bake_fails(&[s(inputs.path()), "-o", s(&out)], outs.path());
    assert!(
        err.contains(s(&out)) && err.contains("is a folder"),
        "{err}"
    );
    assert_eq!(listing(&out), ["keep.txt"]);
}

#[test]
fn output_folder_refuses_new_files() {
    // sysfs refuses to create regular files, even for root (EACCES, or EROFS when read-only).
    let sys = Path::new("/sys");
    if !sys.is_dir() || std::fs::File::create(sys.join("cloudloop-probe")).is_ok() {
        eprintln!("skipped: no /sys that refuses new files on this machine");
        return;
    }
    let inputs = npy_inputs();
    let out = sys.join("clouds.cloudloop");
    let t = Instant::now();
    let err = bake_fails(&[s(inputs.path()), "-o", s(&out)], sys);
    assert!(
        err.contains("/sys/.clouds.cloudloop.tmp-"),
        "names the file: {err}"
    );
    assert!(err.contains("cannot create"), "{err}");
    assert!(!out.exists());
    // Refused up front, not after the whole bake.
    assert!(t.elapsed() < Duration::from_secs(10));
}

// ---------------------------------------------------------------------------------------------
// Nothing lost
// ---------------------------------------------------------------------------------------------

#[test]
fn a_failing_bake_leaves_the_previous_package_untouched() {
    let good = npy_inputs();
    let outs = tempdir();
    let out = out_in(&outs);
    run_ok(BAKE, &[s(good.path()), "-o", s(&out), "--quiet"]);
    let before = std::fs::read(&out).unwrap();
    let bad = tempdir();
    write_npy_frames(bad.path(), FRAMES, |t, v| {
        if t == FRAMES - 1 {
            v[0] = f32::NAN;
        }
    });
    bake_fails(&[s(bad.path()), "-o", s(&out)], outs.path());
    assert_eq!(std::fs::read(&out).unwrap(), before);
    assert_eq!(listing(outs.path()), ["clouds.cloudloop"]);
}

fn temp_files(dir: &Path, name: &str) -> Vec<String> {
    let prefix = format!(".{name}.tmp-");
    listing(dir)
        .into_iter()
        .filter(|n| n.starts_with(&prefix))
        .collect()
}

#[test]
fn sigkill_at_any_moment_leaves_the_previous_package_intact() {
    let small = npy_inputs();
    let slow = tempdir();
    write_slow_frames(slow.path());
    let outs = tempdir();
    let out = out_in(&outs);
    let slow_args = |out: &Path| -> Vec<String> {
        [
            s(slow.path()),
            "-o",
            s(out),
            "--raw-dims",
            "64,64,64",
            "--quiet",
        ]
        .map(str::to_owned)
        .to_vec()
    };

    // The slow package, baked to completion elsewhere: its duration and its bytes.
    let refs = tempdir();
    let reference = refs.path().join("slow.cloudloop");
    let t = Instant::now();
    run_ok(
        BAKE,
        &slow_args(&reference)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    let full = t.elapsed();
    let reference = std::fs::read(&reference).unwrap();

    run_ok(BAKE, &[s(small.path()), "-o", s(&out), "--quiet"]);
    let mut previous = std::fs::read(&out).unwrap();

    // Kills at fixed fractions of a full bake, and kills timed from the moment the temporary
    // package appears (the writing stage, where a kill matters most).
    let mut plan: Vec<(bool, Duration)> = [0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 3.0]
        .iter()
        .map(|&f| (false, Duration::from_millis(20).max(full.mul_f64(f))))
        .collect();
    plan.extend([0, 5, 30, 100].map(|ms| (true, Duration::from_millis(ms))));
    let mut killed_while_writing = 0;
    let mut completed = 0;
    for (i, &(after_temp, delay)) in plan.iter().enumerate() {
        let mut child = Command::new(bin(BAKE))
            .args(slow_args(&out))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let start = Instant::now();
        if after_temp {
            // Wait (at most a full bake's time, twice) for the writer's temporary file.
            let temp = format!(".clouds.cloudloop.tmp-{}", child.id());
            while !outs.path().join(&temp).exists()
                && start.elapsed() < 2 * full + Duration::from_secs(5)
                && child.try_wait().unwrap().is_none()
            {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
        std::thread::sleep(delay);
        let temp = format!(".clouds.cloudloop.tmp-{}", child.id());
        let _ = child.kill(); // SIGKILL; a no-op if it already finished
        let status = child.wait().unwrap();
        let now = std::fs::read(&out).unwrap();
        if status.success() {
            // It finished before the kill: the new package replaced the old one, whole.
            assert!(now == reference, "run {i}: completed package differs");
            completed += 1;
        } else {
            assert!(
                now == previous,
                "run {i} (killed after {delay:?}, after_temp {after_temp}): the package at the \
                 output path changed"
            );
            if outs.path().join(&temp).exists() {
                killed_while_writing += 1;
            }
        }
        let p = Package::open(&out)
            .unwrap_or_else(|e| panic!("run {i}: package at the output path: {e}"));
        assert!(p.verify().unwrap().is_intact(), "run {i}");
        // Only the package and temporary files of killed writers are in the folder.
        for name in listing(outs.path()) {
            assert!(
                name == "clouds.cloudloop" || name.starts_with(".clouds.cloudloop.tmp-"),
                "run {i}: unexpected {name}"
            );
        }
        previous = now;
    }
    eprintln!(
        "full bake {full:?}; {} kills: {killed_while_writing} while writing, {completed} completed",
        plan.len()
    );
    assert!(
        killed_while_writing >= 3,
        "only {killed_while_writing} kills hit the writing stage ({completed} runs completed)"
    );
    assert!(!temp_files(outs.path(), "clouds.cloudloop").is_empty());

    // The next bake completes and removes the temporary files of the killed writers.
    run_ok(
        BAKE,
        &slow_args(&out)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(std::fs::read(&out).unwrap() == reference);
    assert_eq!(listing(outs.path()), ["clouds.cloudloop"]);
}
