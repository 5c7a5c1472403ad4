//! Hostile use of the command lines, round two (issue 16): closed and full stdout/stderr,
//! special files as outputs, outputs that are inputs, huge sizes and thread counts, signals,
//! and the questionable cases settled in the issue.
//!
//! Special files (FIFOs, device nodes, links) are made inside temporary folders; no test
//! writes to /dev (only /dev/full as a standard stream, which is what the issue asks for).

use std::fs::File;
use std::os::unix::fs::FileTypeExt;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use cloudloop_format::Package;
use cloudloop_tests::*;

const BAKE: &str = "cloudloop-bake";
const PLAY: &str = "cloudloop-play";
const SYNTH: &str = "cloudloop-synth";
const DIMS: [usize; 3] = SMOOTH_DIMS;
const FRAMES: usize = SMOOTH_FRAMES;

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

fn text(o: &Output) -> String {
    format!(
        "status {}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A small package at `dir/p.cloudloop` (frames in `dir/frames`).
fn package(dir: &Path) -> PathBuf {
    let frames = dir.join("frames");
    write_smooth_frames(&frames);
    let pkg = dir.join("p.cloudloop");
    run_ok(
        BAKE,
        &[s(&frames), "-o", s(&pkg), "--interval", "2", "--quiet"],
    );
    pkg
}

/// The write end of a pipe whose reading end is already closed: stdin of a `true` process
/// that has exited.
fn closed_pipe() -> ChildStdin {
    let mut reader = Command::new("true")
        .stdin(Stdio::piped())
        .spawn()
        .expect("spawn true");
    let w = reader.stdin.take().unwrap();
    reader.wait().unwrap();
    w
}

fn dev_full() -> Option<File> {
    File::options().write(true).open("/dev/full").ok()
}

fn mkfifo(p: &Path) {
    let ok = Command::new("mkfifo").arg(p).status().unwrap().success();
    assert!(ok, "mkfifo {}", p.display());
}

/// A character device node (1, 3: the null device) inside a temporary folder, as root can.
fn mknod_null(p: &Path) -> bool {
    Command::new("mknod")
        .arg(p)
        .args(["c", "1", "3"])
        .status()
        .map(|st| st.success())
        .unwrap_or(false)
}

/// Wait for a child at most `limit`; kill it (and fail) if it takes longer.
fn wait_limited(mut child: Child, limit: Duration, what: &str) -> Output {
    let t = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}

fn run_in(dir: &Path, name: &str, args: &[&str]) -> Output {
    Command::new(bin(name))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

/// Run (for at most a minute), requiring exit status `code`, no panic, and an error message
/// containing `needle`.
fn fails_with(name: &str, args: &[&str], code: i32, needle: &str) -> String {
    let child = Command::new(bin(name))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = wait_limited(child, Duration::from_secs(60), name);
    let t = text(&out);
    assert_eq!(out.status.code(), Some(code), "{name} {args:?}: {t}");
    assert!(!t.contains("panicked"), "{t}");
    assert!(
        t.contains(needle),
        "{name} {args:?}: expected {needle:?} in {t}"
    );
    t
}

/// One command of the closed/full stream matrix.
struct Case {
    name: &'static str,
    args: Vec<String>,
    /// Its exit status with working streams.
    status: i32,
    /// Whether it writes to stdout (so a full stdout is an error).
    stdout: bool,
    /// A file it must leave behind (its real work), removed before each run.
    product: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy)]
enum Fault {
    StdoutClosed,
    StdoutFull,
    StderrClosed,
    StderrFull,
}

fn run_case(c: &Case, fault: Fault) -> Option<(ExitStatus, Vec<u8>)> {
    let mut cmd = Command::new(bin(c.name));
    cmd.args(&c.args).stdin(Stdio::null());
    match fault {
        Fault::StdoutClosed => {
            cmd.stdout(closed_pipe()).stderr(Stdio::piped());
        }
        Fault::StdoutFull => {
            cmd.stdout(dev_full()?).stderr(Stdio::piped());
        }
        Fault::StderrClosed => {
            cmd.stderr(closed_pipe()).stdout(Stdio::null());
        }
        Fault::StderrFull => {
            cmd.stderr(dev_full()?).stdout(Stdio::null());
        }
    }
    let out = wait_limited(cmd.spawn().unwrap(), Duration::from_secs(60), c.name);
    Some((out.status, out.stderr))
}

#[test]
fn closed_or_full_stdout_and_stderr_never_panic() {
    let dir = tempdir();
    let pkg = package(dir.path());
    let damaged = dir.path().join("damaged.cloudloop");
    std::fs::copy(&pkg, &damaged).unwrap();
    {
        let p = Package::open(&damaged).unwrap();
        let at = p.chunk(3, 0, 0).record.offset;
        drop(p);
        let mut b = std::fs::read(&damaged).unwrap();
        b[at as usize] ^= 0x5a;
        std::fs::write(&damaged, b).unwrap();
    }
    let frames = dir.path().join("frames");
    let d = |n: &str| dir.path().join(n);
    let v = |a: &[&str]| a.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let (p, f) = (s(&pkg).to_owned(), s(&frames).to_owned());
    let case = |name, args: Vec<String>, status, stdout, product: Option<PathBuf>| Case {
        name,
        args,
        status,
        stdout,
        product,
    };
    let baked = d("b.cloudloop");
    let baked_json = d("bj.cloudloop");
    let trace = d("t.jsonl");
    let npy = d("dist.npy");
    let synth_out = d("synth");
    let render_out = d("render");
    let cases = vec![
        case(
            BAKE,
            v(&[&f, "-o", s(&baked), "--interval", "2"]),
            0,
            true,
            Some(baked.clone()),
        ),
        case(
            BAKE,
            v(&[&f, "-o", s(&baked_json), "--interval", "2", "--json"]),
            0,
            true,
            Some(baked_json.clone()),
        ),
        case(PLAY, v(&["inspect", &p]), 0, true, None),
        case(PLAY, v(&["inspect", &p, "--json"]), 0, true, None),
        case(PLAY, v(&["verify", &p]), 0, true, None),
        case(PLAY, v(&["verify", s(&damaged)]), 1, true, None),
        case(
            PLAY,
            v(&["export", &p, "--transitions", "-"]),
            0,
            true,
            None,
        ),
        case(
            PLAY,
            v(&["export", &p, "--distances", s(&npy)]),
            0,
            false,
            Some(npy.clone()),
        ),
        case(
            PLAY,
            v(&["stream", &p, "--frames", "40", "--stdout"]),
            0,
            true,
            None,
        ),
        case(
            PLAY,
            v(&["stream", &p, "--frames", "5", "--trace", s(&trace)]),
            0,
            false,
            Some(trace.clone()),
        ),
        case(
            PLAY,
            v(&[
                "render",
                &p,
                "--frames",
                "2",
                "--size",
                "16x12",
                "--out",
                s(&render_out),
                "--force",
            ]),
            0,
            false,
            Some(render_out.join("frame_000001.png")),
        ),
        case(
            SYNTH,
            v(&[
                "--size",
                "12",
                "--frames",
                "2",
                "--warmup",
                "1",
                "--out",
                s(&synth_out),
                "--force",
            ]),
            0,
            false,
            Some(synth_out.join("frame_0001.npy")),
        ),
    ];
    let mut runs = 0;
    for c in &cases {
        for fault in [
            Fault::StdoutClosed,
            Fault::StdoutFull,
            Fault::StderrClosed,
            Fault::StderrFull,
        ] {
            if let Some(pr) = &c.product {
                let _ = std::fs::remove_file(pr);
            }
            let Some((status, stderr)) = run_case(c, fault) else {
                continue; // no /dev/full on this system
            };
            runs += 1;
            let err = String::from_utf8_lossy(&stderr);
            let what = format!("{} {:?} with {fault:?}: {status}\n{err}", c.name, c.args);
            assert!(!err.contains("panicked"), "{what}");
            assert!(status.code().is_some(), "killed by a signal: {what}");
            let expected = match fault {
                Fault::StdoutFull if c.stdout => 1,
                _ => c.status,
            };
            assert_eq!(status.code(), Some(expected), "{what}");
            if matches!(fault, Fault::StdoutFull) && c.stdout {
                assert!(err.contains("cannot write"), "{what}");
            }
            if let Some(pr) = &c.product {
                assert!(pr.is_file(), "{} not written: {what}", pr.display());
            }
        }
    }
    assert!(runs >= cases.len() * 2);
    // The bakes under a closed stdout wrote a valid package.
    assert!(Package::open(&baked).unwrap().verify().unwrap().is_intact());
}

#[test]
fn a_bake_warning_on_a_failing_stderr_does_not_stop_it() {
    let dir = tempdir();
    let frames = dir.path().join("frames");
    write_smooth_frames(&frames);
    // A negative density, clamped with a warning.
    let first = frames.join("frame_0001.npy");
    let mut v = vec![0.3f32; DIMS.iter().product()];
    v[0] = -0.5;
    std::fs::write(&first, npy_f32(DIMS, &v)).unwrap();
    let out = dir.path().join("w.cloudloop");
    let plain = run(
        BAKE,
        &[s(&frames), "-o", s(&out), "--interval", "2", "--clamp"],
    );
    assert!(text(&plain).contains("warning"), "{}", text(&plain));
    std::fs::remove_file(&out).unwrap();
    for stderr in [
        Some(Stdio::from(closed_pipe())),
        dev_full().map(Stdio::from),
    ]
    .into_iter()
    .flatten()
    {
        let st = Command::new(bin(BAKE))
            .args([s(&frames), "-o", s(&out), "--interval", "2", "--clamp"])
            .stdout(Stdio::null())
            .stderr(stderr)
            .status()
            .unwrap();
        assert_eq!(st.code(), Some(0));
        assert!(Package::open(&out).unwrap().verify().unwrap().is_intact());
        std::fs::remove_file(&out).unwrap();
    }
}

#[test]
fn special_files_as_outputs_are_refused() {
    let dir = tempdir();
    let pkg = package(dir.path());
    let frames = dir.path().join("frames");
    let fifo = dir.path().join("fifo");
    mkfifo(&fifo);
    let node = dir.path().join("null-node");
    let have_node = mknod_null(&node);
    let link_to_fifo = dir.path().join("to-fifo");
    std::os::unix::fs::symlink(&fifo, &link_to_fifo).unwrap();
    let mut specials = vec![(fifo.clone(), "FIFO"), (link_to_fifo.clone(), "FIFO")];
    if have_node {
        specials.push((node.clone(), "character device"));
    }
    let p = s(&pkg);
    for (sp, what) in &specials {
        let t = s(sp);
        let cmds: Vec<(&str, Vec<&str>)> = vec![
            (BAKE, vec![s(&frames), "-o", t, "--interval", "2"]),
            (PLAY, vec!["stream", p, "--frames", "2", "--trace", t]),
            (PLAY, vec!["stream", p, "--frames", "2", "--out", t]),
            (PLAY, vec!["export", p, "--distances", t]),
            (PLAY, vec!["export", p, "--transitions", t]),
            (PLAY, vec!["export", p, "--frame", "1", "--out", t]),
            (
                PLAY,
                vec!["render", p, "--frames", "1", "--size", "8x8", "--out", t],
            ),
            (
                SYNTH,
                vec!["--size", "12", "--frames", "2", "--warmup", "1", "--out", t],
            ),
        ];
        for (name, args) in cmds {
            let child = Command::new(bin(name))
                .args(&args)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            let out = wait_limited(child, Duration::from_secs(30), name);
            let t = text(&out);
            assert_eq!(out.status.code(), Some(1), "{name} {args:?}: {t}");
            assert!(t.contains(what), "{name} {args:?}: {t}");
            let ft = std::fs::symlink_metadata(sp).unwrap().file_type();
            assert!(
                ft.is_fifo() || ft.is_char_device() || ft.is_symlink(),
                "{} was replaced",
                sp.display()
            );
        }
    }
    // Image outputs with a proper extension, as FIFOs.
    for (opt, name) in [("--heatmap", "h.png"), ("--gif", "a.gif")] {
        let f = dir.path().join(name);
        mkfifo(&f);
        let args: Vec<&str> = if opt == "--heatmap" {
            vec!["export", p, opt, s(&f)]
        } else {
            let o = dir.path().join("r");
            let o: &'static str = Box::leak(o.to_str().unwrap().to_owned().into_boxed_str());
            vec![
                "render",
                p,
                "--frames",
                "1",
                "--size",
                "8x8",
                "--out",
                o,
                opt,
                s(&f),
            ]
        };
        fails_with(PLAY, &args, 1, "FIFO");
        assert!(std::fs::symlink_metadata(&f).unwrap().file_type().is_fifo());
    }
    // The documented symlink policy: a link to a regular file is replaced, not followed.
    let victim = dir.path().join("victim.json");
    std::fs::write(&victim, b"precious").unwrap();
    let link = dir.path().join("link.json");
    std::os::unix::fs::symlink(&victim, &link).unwrap();
    run_ok(PLAY, &["export", p, "--transitions", s(&link)]);
    assert_eq!(std::fs::read(&victim).unwrap(), b"precious");
    assert!(std::fs::symlink_metadata(&link).unwrap().is_file());
}

#[test]
fn outputs_that_are_inputs_are_refused_before_any_work() {
    let dir = tempdir();
    let pkg = package(dir.path());
    let before = std::fs::read(&pkg).unwrap();
    let frames = dir.path().join("frames");
    let frame3 = frames.join("frame_0003.npy");
    let frame3_bytes = std::fs::read(&frame3).unwrap();
    let glob = format!("{}/frame_*.npy", s(&frames));
    fails_with(
        BAKE,
        &[&glob, "-o", s(&frame3)],
        1,
        "refusing to overwrite an input",
    );
    let hard = dir.path().join("hard.cloudloop");
    std::fs::hard_link(&frame3, &hard).unwrap();
    fails_with(BAKE, &[s(&frames), "-o", s(&hard)], 1, "same file");
    assert_eq!(std::fs::read(&frame3).unwrap(), frame3_bytes);

    let p = s(&pkg);
    let spelled = format!("{}/./p.cloudloop", s(dir.path()));
    let pkg_gif = dir.path().join("p.gif");
    std::fs::hard_link(&pkg, &pkg_gif).unwrap();
    let render_dir = dir.path().join("r");
    let cases: Vec<Vec<&str>> = vec![
        vec!["export", p, "--distances", p],
        vec!["export", p, "--frame", "3", "--out", &spelled],
        vec!["stream", p, "--frames", "3", "--trace", p],
        vec![
            "render",
            p,
            "--frames",
            "1",
            "--size",
            "8x8",
            "--out",
            s(&render_dir),
            "--gif",
            s(&pkg_gif),
        ],
    ];
    for args in &cases {
        let out = run(PLAY, args);
        let t = text(&out);
        assert_ne!(out.status.code(), Some(0), "{args:?}: {t}");
        assert!(!t.contains("panicked"), "{t}");
        assert_eq!(
            std::fs::read(&pkg).unwrap(),
            before,
            "{args:?} changed the package"
        );
    }
    for args in &cases {
        fails_with(PLAY, args, 1, "refusing to overwrite an input");
    }
    // Two outputs of one export naming one file.
    let x = dir.path().join("x.npy");
    fails_with(
        PLAY,
        &[
            "export",
            p,
            "--distances",
            s(&x),
            "--frame",
            "1",
            "--out",
            s(&x),
        ],
        1,
        "are the same file",
    );
    let x2 = format!("{}/sub/../x.npy", s(dir.path()));
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    fails_with(
        PLAY,
        &["export", p, "--distances", s(&x), "--transitions", &x2],
        1,
        "are the same file",
    );
    assert!(!x.exists(), "nothing written");
    // The package inside a stream --out folder under a frame name.
    let sd = dir.path().join("sd");
    std::fs::create_dir(&sd).unwrap();
    let inside = sd.join("density_000001.npy");
    std::fs::copy(&pkg, &inside).unwrap();
    fails_with(
        PLAY,
        &[
            "stream",
            s(&inside),
            "--frames",
            "3",
            "--out",
            s(&sd),
            "--force",
        ],
        1,
        "refusing to overwrite",
    );
    assert!(inside.exists());
}

#[test]
fn sizes_and_thread_counts_are_checked_before_allocation() {
    let dir = tempdir();
    let pkg = package(dir.path());
    let p = s(&pkg);
    let out = dir.path().join("r");
    for size in [
        "100000x100000",
        "4294967295x4294967295",
        "18446744073709551615x2",
        "0x5",
    ] {
        let t = Instant::now();
        fails_with(
            PLAY,
            &[
                "render",
                p,
                "--frames",
                "1",
                "--size",
                size,
                "--out",
                s(&out),
            ],
            2,
            "16384",
        );
        assert!(t.elapsed() < Duration::from_secs(10));
    }
    assert!(!out.exists(), "nothing created for a refused size");
    let t = Instant::now();
    fails_with(
        PLAY,
        &["stream", p, "--frames", "3", "--threads", "100000"],
        2,
        "at most 256",
    );
    assert!(t.elapsed() < Duration::from_secs(10));
    run_ok(PLAY, &["stream", p, "--frames", "3", "--threads", "256"]);
}

/// Send `sig` (a name for kill(1)) to `pid`.
fn kill(sig: &str, pid: u32) {
    let ok = Command::new("kill")
        .args(["-s", sig, &pid.to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill -s {sig} {pid}");
}

#[test]
fn signals_remove_the_temporary_file_and_reraise() {
    let frames = tempdir();
    write_slow_frames(frames.path());
    let outs = tempdir();
    let out = outs.path().join("clouds.cloudloop");
    // A previous package at the output path must survive the interruptions.
    let small = tempdir();
    write_smooth_frames(small.path());
    run_ok(
        BAKE,
        &[s(small.path()), "-o", s(&out), "--interval", "2", "--quiet"],
    );
    let previous = std::fs::read(&out).unwrap();
    let mut hit = 0;
    for (sig, n) in [("INT", 2), ("TERM", 15), ("HUP", 1)] {
        let mut child = Command::new(bin(BAKE))
            .args([
                s(frames.path()),
                "-o",
                s(&out),
                "--raw-dims",
                "64,64,64",
                "--quiet",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let temp = outs
            .path()
            .join(format!(".clouds.cloudloop.tmp-{}", child.id()));
        // Wait for the package writer's temporary file to hold data (the output check's probe
        // file, created and removed at the start, stays empty).
        let has_data = || std::fs::metadata(&temp).is_ok_and(|m| m.len() > 0);
        let t = Instant::now();
        while !has_data() && child.try_wait().unwrap().is_none() {
            assert!(
                t.elapsed() < Duration::from_secs(120),
                "no temporary file appeared"
            );
            std::thread::sleep(Duration::from_micros(200));
        }
        let writing = has_data();
        kill(sig, child.id());
        let status = child.wait().unwrap();
        if status.success() {
            // Finished before the signal could land: nothing to check for this signal.
            assert!(!temp.exists());
            continue;
        }
        hit += writing as usize;
        assert_eq!(status.signal(), Some(n), "SIG{sig}: {status}");
        assert!(!temp.exists(), "SIG{sig} left {}", temp.display());
        assert_eq!(listing(outs.path()), ["clouds.cloudloop"], "SIG{sig}");
        // The package at the output path is the previous one, or (a signal that came during
        // the final rename waits for it) the complete new one: never a partial file.
        let now = Package::open(&out).unwrap();
        assert!(now.verify().unwrap().is_intact(), "SIG{sig}");
        assert!(
            std::fs::read(&out).unwrap() == previous || now.frames() == 40,
            "SIG{sig}: unexpected package"
        );
    }
    assert!(
        hit >= 2,
        "only {hit} signals arrived while the package was being written"
    );

    // A stream writing its trace: SIGTERM removes the trace's temporary file.
    let pkg_dir = tempdir();
    let pkg = package(pkg_dir.path());
    let trace = outs.path().join("t.jsonl");
    let mut child = Command::new(bin(PLAY))
        .args([
            "stream",
            s(&pkg),
            "--frames",
            "100000000",
            "--trace",
            s(&trace),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let temp = outs.path().join(format!(".t.jsonl.tmp-{}", child.id()));
    let t = Instant::now();
    while !temp.exists() {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "no trace temporary file"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    kill("TERM", child.id());
    let status = child.wait().unwrap();
    assert_eq!(status.signal(), Some(15), "{status}");
    assert!(!temp.exists() && !trace.exists());
}

#[test]
fn bake_options_are_range_checked() {
    let dir = tempdir();
    let frames = dir.path().join("frames");
    write_smooth_frames(&frames);
    let out = dir.path().join("o.cloudloop");
    let (f, o) = (s(&frames), s(&out));
    // --sun of any finite nonzero length, normalised in f64.
    for sun in ["1e30,0,1e30", "1e-30,0,1e-30", "3e38,0,3e38"] {
        run_ok(
            BAKE,
            &[f, "-o", o, "--interval", "2", "--quiet", "--sun", sun],
        );
        let d = Package::open(&out).unwrap().meta().sun_direction;
        let h = std::f32::consts::FRAC_1_SQRT_2;
        assert!(
            (d[0] - h).abs() < 1e-5 && d[1] == 0.0 && (d[2] - h).abs() < 1e-5,
            "{sun}: {d:?}"
        );
    }
    std::fs::remove_file(&out).unwrap();
    fails_with(
        BAKE,
        &[f, "-o", o, "--sun", "0,0,0"],
        2,
        "finite and nonzero",
    );
    fails_with(BAKE, &[f, "-o", o, "--level", "99"], 2, "zstd levels are");
    fails_with(
        BAKE,
        &[f, "-o", o, "--level", "-1000000"],
        2,
        "zstd levels are",
    );
    fails_with(
        BAKE,
        &[f, "-o", o, "--interval", "18446744073709551615"],
        2,
        "--interval",
    );
    fails_with(BAKE, &[f, "-o", o, "--interval", "0"], 2, "between 1 and");
    fails_with(
        BAKE,
        &[f, "-o", o, "--raw-dims", "6,5,4"],
        2,
        "for .raw inputs only",
    );
    fails_with(BAKE, &[f, "-o", o, "--raw-dims", "0,8,8"], 2, "at least 1");
    fails_with(BAKE, &[f, "-o", "-"], 2, "cannot be written to stdout");
    assert!(!out.exists());
    // A FIFO or a device named as an input frame says what it is (and does not block).
    let fifo = dir.path().join("pipe.npy");
    mkfifo(&fifo);
    let child = Command::new(bin(BAKE))
        .args([s(&fifo), "-o", o])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let r = wait_limited(child, Duration::from_secs(20), "bake of a FIFO");
    assert_eq!(r.status.code(), Some(1));
    assert!(text(&r).contains("FIFO"), "{}", text(&r));
    // ... also inside an input folder or matched by a glob (not "a dangling symlink").
    let sub = dir.path().join("with-fifo");
    write_smooth_frames(&sub);
    mkfifo(&sub.join("frame_0020.npy"));
    let pattern = format!("{}/frame_*.npy", s(&sub));
    for input in [s(&sub), pattern.as_str()] {
        let t = fails_with(BAKE, &[input, "-o", o], 1, "frame_0020.npy: is a FIFO");
        assert!(!t.contains("dangling"), "{t}");
    }
    let node = dir.path().join("zero.npy");
    if mknod_null(&node) {
        fails_with(BAKE, &[s(&node), "-o", o], 1, "character device");
        fails_with(PLAY, &["inspect", s(&node)], 1, "character device");
    }
}

#[test]
fn synth_bounds_and_usage_errors() {
    let dir = tempdir();
    let out = dir.path().join("s");
    let t = Instant::now();
    fails_with(
        SYNTH,
        &["--warmup", "4294967295", "--out", s(&out)],
        2,
        "at most",
    );
    assert!(t.elapsed() < Duration::from_secs(10));
    fails_with(SYNTH, &["--size", "2", "--out", s(&out)], 2, "too small");
    // An earlier, longer run's frames are refused, then cleared with --force.
    let a = ["--size", "12", "--warmup", "1", "--quiet", "--out", s(&out)];
    run_ok(SYNTH, &[&a[..], &["--frames", "4"]].concat());
    std::fs::write(out.join("notes.txt"), b"mine").unwrap();
    fails_with(SYNTH, &[&a[..], &["--frames", "2"]].concat(), 1, "--force");
    run_ok(SYNTH, &[&a[..], &["--frames", "2", "--force"]].concat());
    assert_eq!(
        listing(&out),
        ["frame_0000.npy", "frame_0001.npy", "notes.txt"]
    );
}

#[test]
fn player_inputs_and_outputs_settled() {
    let dir = tempdir();
    let pkg = package(dir.path());
    let p = s(&pkg);
    // inspect/verify/stream of a FIFO: refused at once, saying what it is.
    let fifo = dir.path().join("pkg-fifo");
    mkfifo(&fifo);
    for sub in ["inspect", "verify", "stream", "export", "render"] {
        let mut args = vec![sub, s(&fifo)];
        match sub {
            "stream" => args.extend(["--frames", "1"]),
            "export" => args.extend(["--transitions", "t.json"]),
            "render" => args.extend(["--frames", "1", "--out", "r"]),
            _ => {}
        }
        let child = Command::new(bin(PLAY))
            .args(&args)
            .current_dir(dir.path())
            .stderr(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let r = wait_limited(child, Duration::from_secs(20), sub);
        assert_eq!(r.status.code(), Some(1), "{sub}: {}", text(&r));
        assert!(text(&r).contains("FIFO"), "{sub}: {}", text(&r));
    }
    // --eye far away: the message says so, not "eye equals target".
    let r = dir.path().join("r");
    let t = fails_with(
        PLAY,
        &[
            "render",
            p,
            "--frames",
            "1",
            "--size",
            "8x8",
            "--out",
            s(&r),
            "--eye",
            "1e30,0,0",
        ],
        1,
        "too far",
    );
    assert!(!t.contains("equals target"), "{t}");
    fails_with(
        PLAY,
        &[
            "render",
            p,
            "--frames",
            "1",
            "--size",
            "8x8",
            "--out",
            s(&r),
            "--eye",
            "0,0,0",
            "--target",
            "0,0,0",
        ],
        1,
        "eye equals target",
    );
    // export --transitions - writes JSON to stdout and no file named "-".
    let out = run_in(dir.path(), PLAY, &["export", p, "--transitions", "-"]);
    assert!(out.status.success(), "{}", text(&out));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["frames"], FRAMES as u64);
    assert!(!dir.path().join("-").exists());
    for opt in ["--distances", "--heatmap"] {
        fails_with(
            PLAY,
            &["export", p, opt, "-"],
            2,
            "cannot be written to stdout",
        );
    }
    fails_with(
        PLAY,
        &["export", p, "--heatmap", s(&dir.path().join("h.jpg"))],
        2,
        "written as PNG",
    );
    assert!(!dir.path().join("h.jpg").exists());
    // render --frames 0 --gif, and a --gif not named .gif.
    let gif = dir.path().join("a.gif");
    fails_with(
        PLAY,
        &[
            "render",
            p,
            "--frames",
            "0",
            "--out",
            s(&r),
            "--gif",
            s(&gif),
        ],
        2,
        "--frames",
    );
    assert!(!gif.exists());
    fails_with(
        PLAY,
        &[
            "render",
            p,
            "--frames",
            "1",
            "--out",
            s(&r),
            "--gif",
            s(&dir.path().join("a.png")),
        ],
        2,
        "written as GIF",
    );
    // stream --out into a folder holding an earlier, longer run.
    let sd = dir.path().join("sd");
    run_ok(PLAY, &["stream", p, "--frames", "5", "--out", s(&sd)]);
    std::fs::write(sd.join("keep.txt"), b"mine").unwrap();
    fails_with(
        PLAY,
        &["stream", p, "--frames", "2", "--out", s(&sd)],
        1,
        "--force",
    );
    run_ok(
        PLAY,
        &["stream", p, "--frames", "2", "--out", s(&sd), "--force"],
    );
    assert_eq!(
        listing(&sd),
        [
            "attenuation_000000.npy",
            "attenuation_000001.npy",
            "density_000000.npy",
            "density_000001.npy",
            "keep.txt"
        ]
    );
    // render --out likewise.
    let rd = dir.path().join("rd");
    let ra = ["render", p, "--size", "8x8", "--out", s(&rd)];
    run_ok(PLAY, &[&ra[..], &["--frames", "3"]].concat());
    fails_with(PLAY, &[&ra[..], &["--frames", "1"]].concat(), 1, "--force");
    run_ok(PLAY, &[&ra[..], &["--frames", "1", "--force"]].concat());
    assert_eq!(listing(&rd), ["frame_000000.png"]);
}

#[test]
fn long_output_names_fit_their_temporary_names() {
    let dir = tempdir();
    let pkg = package(dir.path());
    for len in [250usize, 254, 255] {
        let name = format!("{}.json", "n".repeat(len - 5));
        assert_eq!(name.len(), len);
        let out = dir.path().join(&name);
        run_ok(PLAY, &["export", s(&pkg), "--transitions", s(&out)]);
        assert!(out.is_file());
        let baked = dir
            .path()
            .join(format!("{}.cloudloop", "b".repeat(len - 10)));
        run_ok(
            BAKE,
            &[
                s(&dir.path().join("frames")),
                "-o",
                s(&baked),
                "--interval",
                "2",
                "--quiet",
            ],
        );
        assert!(Package::open(&baked).is_ok());
    }
}
