//! ffi/examples/play.c, built with the system C compiler against libcloudloop.a, plays the
//! baked sample and prints exactly what the Rust player produces for the same seed; once
//! normally and once under AddressSanitizer + LeakSanitizer, which must report nothing.

mod common;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use cloudloop_player::{Player, PlayerOptions};

const FRAMES: u64 = 200;
const SEED: u64 = 7;

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf29ce484222325u64;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

/// What play.c must print, from the Rust player.
fn expected(pkg: &Path, f32_mode: bool) -> String {
    let mut p = Player::open_with(
        pkg,
        PlayerOptions {
            seed: SEED,
            ..Default::default()
        },
    )
    .expect("open");
    let m = p.package().meta().clone();
    let mut s = format!(
        "package frames {} dims {} {} {} bits {} interval {}\n",
        m.frames, m.dims[0], m.dims[1], m.dims[2], m.channels[0].bits, m.interval
    );
    let mut d = vec![0f32; p.package().voxels()];
    let mut a = d.clone();
    let mut sky = d.clone();
    let mut crossfades = 0;
    for l in 0..FRAMES {
        let f = p.next_frame().expect("frame");
        crossfades += f.spec.is_crossfade() as u32;
        if f32_mode {
            f.density_f32(&mut d).unwrap();
            f.attenuation_f32(&mut a).unwrap();
            let sum = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>();
            // C's %.9e and Rust's {:.9e} differ only in the exponent's form: normalise below.
            write!(
                s,
                "frame {l} density_sum {:.9e} attenuation_sum {:.9e}",
                sum(&d),
                sum(&a)
            )
            .unwrap();
            if f.skylight_f32(&mut sky).unwrap() {
                write!(s, " skylight_sum {:.9e}", sum(&sky)).unwrap();
            }
            s.push('\n');
        } else {
            write!(
                s,
                "frame {} a {} b {} w {:.6} density {:016x} attenuation {:016x}",
                f.spec.frame,
                f.spec.a,
                f.spec.b.map_or(-1, |b| b as i64),
                f.spec.w,
                fnv1a(f.density),
                fnv1a(f.attenuation)
            )
            .unwrap();
            if let Some(plane) = f.skylight {
                write!(s, " skylight {:016x}", fnv1a(plane)).unwrap();
            }
            s.push('\n');
        }
    }
    assert!(
        crossfades > 0,
        "{FRAMES} frames of seed {SEED} have no crossfade: pick another"
    );
    s
}

/// C's `%e` writes e+01 where Rust writes e1: rewrite C's exponents in Rust's form.
fn rust_exponents(c: &str) -> String {
    c.split(' ')
        .map(|w| match w.split_once('e') {
            Some((m, e)) if m.contains('.') && (e.starts_with('+') || e.starts_with('-')) => {
                let n: i32 = e.parse().expect("exponent");
                format!("{m}e{n}")
            }
            _ => w.to_owned(),
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// Build libcloudloop.a (the test harness builds only the rlib) and return its path.
fn static_lib() -> PathBuf {
    let mut args = vec!["build", "-p", "cloudloop-ffi", "--lib"];
    if !cfg!(debug_assertions) {
        args.push("--release"); // `cargo test --release`: the library beside this binary
    }
    let status = Command::new(env!("CARGO"))
        .args(&args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .expect("run cargo build -p cloudloop-ffi");
    assert!(status.success(), "cargo build -p cloudloop-ffi failed");
    // This test binary is TARGET/debug/deps/c_example-HASH; the library is TARGET/debug/.
    let exe = std::env::current_exe().expect("current exe");
    let lib = exe
        .parent()
        .and_then(Path::parent)
        .expect("target folder")
        .join("libcloudloop.a");
    assert!(lib.is_file(), "{} was not built", lib.display());
    lib
}

fn compile(out: &Path, extra: &[&str]) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let lib = static_lib();
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let output = Command::new(&cc)
        .args([
            "-std=c11",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-O1",
            "-g",
        ])
        .args(extra)
        .arg("-I")
        .arg(dir.join("include"))
        .arg(dir.join("examples/play.c"))
        .arg(&lib)
        .args([
            "-lpthread",
            "-ldl",
            "-lm",
            "-lgcc_s",
            "-lrt",
            "-lutil",
            "-lc",
        ])
        .arg("-o")
        .arg(out)
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run the C compiler `{cc}`: {e} (install build-essential)")
        });
    assert!(
        output.status.success(),
        "{cc} failed on play.c:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
}

fn run(exe: &Path, args: &[&str], env: &[(&str, &str)]) -> (bool, String, String) {
    let out = Command::new(exe)
        .args(args)
        .envs(env.iter().copied())
        .output()
        .expect("run play");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn check_plays_like_rust(exe: &Path, env: &[(&str, &str)]) {
    let p = common::packages();
    let (frames, seed) = (FRAMES.to_string(), SEED.to_string());
    for pkg in [&p.zstd, &p.raw, &p.bits16, &p.skylight] {
        let path = pkg.to_str().unwrap();
        let (ok, out, err) = run(exe, &[path, &frames, &seed], env);
        assert!(ok, "play failed on {path}: {err}");
        assert_eq!(out, expected(pkg, false), "cl_player_next on {path}");
        assert!(!err.contains("Sanitizer"), "{err}");
        let (ok, out, err) = run(exe, &[path, &frames, &seed, "--f32"], env);
        assert!(ok, "play --f32 failed on {path}: {err}");
        let out: String = out.lines().map(|l| rust_exponents(l) + "\n").collect();
        assert_eq!(out, expected(pkg, true), "cl_player_next_f32 on {path}");
        assert!(!err.contains("Sanitizer"), "{err}");
    }
    let (ok, out, err) = run(exe, &["/nonexistent/clouds.cloudloop", "3"], env);
    assert!(!ok && out.is_empty(), "{out}");
    assert!(
        err.contains("cannot open: /nonexistent/clouds.cloudloop: cannot open package"),
        "{err}"
    );
    assert!(!err.contains("Sanitizer"), "{err}");
}

#[test]
fn play_c_matches_the_rust_player() {
    let dir = tempfile::tempdir().unwrap();
    let exe = dir.path().join("play");
    compile(&exe, &[]);
    check_plays_like_rust(&exe, &[]);
}

#[test]
fn play_c_is_clean_under_address_and_leak_sanitizer() {
    let dir = tempfile::tempdir().unwrap();
    let exe = dir.path().join("play-asan");
    compile(&exe, &["-fsanitize=address", "-fno-omit-frame-pointer"]);
    check_plays_like_rust(
        &exe,
        &[(
            "ASAN_OPTIONS",
            "detect_leaks=1:abort_on_error=0:exitcode=86",
        )],
    );
}
