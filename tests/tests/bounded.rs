//! The bounded bake through the CLI (issue 15, part 1): `--memory` bounds the peak resident set
//! (as the process itself reports it, VmHWM, and as `/usr/bin/time` does where installed), a
//! budget too small is refused with the number, the spill cache goes with a SIGTERMed bake and
//! the one of a SIGKILLed bake with the next bake, and a full disk under `--tmp` is a clear
//! error that leaves nothing behind.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use cloudloop_tests::{bin, listing, run, run_err, run_ok, tempdir, write_slow_frames, SLOW_DIMS};

/// The process's own overhead beyond the budget (code, thread stacks, codec contexts, allocator
/// slack): 6-12 MiB measured, flat in n (BENCHMARKS.md); the bench's goal allows 16 MiB.
const OVERHEAD: u64 = 16 << 20;

fn raw_dims() -> String {
    format!("{},{},{}", SLOW_DIMS[0], SLOW_DIMS[1], SLOW_DIMS[2])
}

#[test]
fn memory_bounds_the_peak_resident_set_and_the_package_is_the_same() {
    let dir = tempdir();
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    write_slow_frames(&frames); // 40 frames of 64³ f32: 40 MiB
    let f = frames.display().to_string();
    let (a, b) = (
        dir.path().join("a.cloudloop"),
        dir.path().join("b.cloudloop"),
    );
    let (a_s, b_s) = (a.display().to_string(), b.display().to_string());
    run_ok(
        "cloudloop-bake",
        &[&f, "--raw-dims", &raw_dims(), "-o", &a_s, "-q"],
    );
    let budget: u64 = 12 << 20;
    let args = [
        &f,
        "--raw-dims",
        &raw_dims(),
        "-o",
        &b_s,
        "--memory",
        "12M",
        "--json",
    ];
    let json: serde_json::Value = serde_json::from_str(&run_ok("cloudloop-bake", &args)).unwrap();
    let m = &json["memory"];
    assert_eq!(m["budget_bytes"], budget);
    let peak = m["peak_rss_bytes"].as_u64().expect("VmHWM");
    assert!(
        peak <= budget + OVERHEAD,
        "peak RSS {peak} over the 12 MiB budget: {m}"
    );
    assert!(
        peak < 40 << 20,
        "the bounded bake held the whole input: {peak}"
    );
    assert!(m["block_frames"].as_u64().unwrap() < 10, "{m}");
    assert!(std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap());
    // The spill cache went with the bake.
    assert_eq!(
        listing(dir.path()),
        ["a.cloudloop", "b.cloudloop", "frames"]
    );

    // The same bound as /usr/bin/time measures it (GNU time, where installed).
    if Path::new("/usr/bin/time").exists() {
        let out = Command::new("/usr/bin/time")
            .args(["-f", "%M"])
            .arg(bin("cloudloop-bake"))
            .args(args)
            .output()
            .unwrap();
        assert!(out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        let kb: u64 = stderr.lines().last().unwrap().trim().parse().unwrap();
        assert!(kb * 1024 <= budget + OVERHEAD, "/usr/bin/time: {kb} KiB");
    } else {
        eprintln!("skipping the /usr/bin/time check: not installed");
    }
}

#[test]
fn a_budget_below_the_need_is_refused_with_the_number() {
    let dir = tempdir();
    write_slow_frames(dir.path());
    let out = dir.path().join("c.cloudloop").display().to_string();
    let f = dir.path().display().to_string();
    let e = run_err(
        "cloudloop-bake",
        &[&f, "--raw-dims", &raw_dims(), "-o", &out, "--memory", "2M"],
    );
    // 40 frames: 24·40² bytes of matrices, the 1 MiB spill buffer, for --extinction auto one
    // frame's f64 column depths (64² columns) with the depth file's 1 MiB buffer and 512 KiB
    // histogram (the other frames' depths wait on disk), two block frames and 3 for the
    // per-frame stage.
    let needed = 24 * 40 * 40 + (1 << 20) + 64 * 64 * 8 + (3 << 19) + 5 * (4 << 18);
    assert!(
        e.contains(&format!("--memory of 2097152 bytes (2.0 MiB) is below what this bake needs: at least {needed} bytes")),
        "{e}"
    );
    assert!(e.contains("40 frames of 64x64x64 voxels"), "{e}");
    assert_eq!(listing(dir.path()).len(), 40, "something left behind");
    let e = run(
        "cloudloop-bake",
        &[
            &f,
            "--raw-dims",
            &raw_dims(),
            "-o",
            &out,
            "--memory",
            "lots",
        ],
    );
    assert_eq!(e.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&e.stderr).contains("a byte count"));
}

/// Starts a bounded bake with `args` and waits until its spill cache in `tmp` holds 4 MiB;
/// returns the child and the cache's name.
fn spilling_bake(args: &[&str], tmp: &Path) -> (std::process::Child, String) {
    let child = Command::new(bin("cloudloop-bake"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let spill = format!(".c.cloudloop.spill.tmp-{}", child.id());
    let start = Instant::now();
    while std::fs::metadata(tmp.join(&spill)).map_or(0, |m| m.len()) < 4 << 20 {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no spill cache appeared"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    (child, spill)
}

#[test]
fn the_spill_cache_goes_on_sigterm_and_after_sigkill_with_the_next_bake() {
    let dir = tempdir();
    let frames = dir.path().join("frames");
    let tmp = dir.path().join("tmp");
    std::fs::create_dir(&frames).unwrap();
    std::fs::create_dir(&tmp).unwrap();
    write_slow_frames(&frames);
    let out = dir.path().join("c.cloudloop").display().to_string();
    let f = frames.display().to_string();
    let t = tmp.display().to_string();
    let args = [
        &f,
        "--raw-dims",
        &raw_dims(),
        "-o",
        &out,
        "--memory",
        "8M",
        "--tmp",
        &t,
        "-q",
    ];
    // SIGTERM: the signal cleanup removes it with the other live temporary files.
    let (mut child, _) = spilling_bake(&args, &tmp);
    let term = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    assert!(!child.wait().unwrap().success());
    assert_eq!(listing(&tmp), Vec::<String>::new());
    // SIGKILL: nothing can clean up; the next bake does.
    let (mut child, spill) = spilling_bake(&args, &tmp);
    child.kill().unwrap();
    child.wait().unwrap();
    // The column depths of --extinction auto lie beside the spill cache, a temporary file of
    // the same kind.
    let depths = spill.replace(".spill.tmp-", ".depths.tmp-");
    assert_eq!(listing(&tmp), [depths, spill]);
    run_ok("cloudloop-bake", &args);
    assert_eq!(listing(&tmp), Vec::<String>::new());
}

/// A tmpfs mounted for the test (root only), unmounted when dropped.
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Option<Tmpfs> {
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Tmpfs(at.to_path_buf()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_under_the_spill_cache_is_a_clear_error_and_leaves_nothing() {
    let dir = tempdir();
    let frames = dir.path().join("frames");
    let tmp = dir.path().join("small");
    std::fs::create_dir(&frames).unwrap();
    std::fs::create_dir(&tmp).unwrap();
    let Some(_fs) = Tmpfs::mount(&tmp, "4m") else {
        eprintln!("skipping: cannot mount a tmpfs here (not root?)");
        return;
    };
    write_slow_frames(&frames);
    let out = dir.path().join("c.cloudloop").display().to_string();
    let f = frames.display().to_string();
    let t = tmp.display().to_string();
    let e = run_err(
        "cloudloop-bake",
        &[
            &f,
            "--raw-dims",
            &raw_dims(),
            "-o",
            &out,
            "--memory",
            "16M",
            "--tmp",
            &t,
        ],
    );
    assert!(e.contains("cannot write the spill cache"), "{e}");
    assert!(e.contains("No space left on device"), "{e}");
    assert!(e.contains(&format!("{t}/.c.cloudloop.spill.tmp-")), "{e}");
    assert_eq!(listing(&tmp), Vec::<String>::new());
    assert!(!Path::new(&out).exists());
}
