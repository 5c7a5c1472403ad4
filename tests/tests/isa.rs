//! The run-time vector unit (`cloudloop-isa`, `CLOUDLOOP_ISA`): every path this CPU has bakes
//! the same package bytes and plays the same frames, and a bad or unavailable path is a clear
//! usage error. (The kernels' own per-ISA bit tests are in `cloudloop-bake` and
//! `cloudloop-player`; this is the end-to-end check that nothing on the way differs.)

use std::path::Path;
use std::process::{Command, Output};

use cloudloop_isa::Isa;
use cloudloop_tests::{bin, sample, tempdir};

fn with_isa(name: &str, isa: &str, args: &[&str]) -> Output {
    Command::new(bin(name))
        .env("CLOUDLOOP_ISA", isa)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {name}: {e}"))
}

fn ok(name: &str, isa: &str, args: &[&str]) -> Vec<u8> {
    let out = with_isa(name, isa, args);
    assert!(
        out.status.success(),
        "{isa}: {name} {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// Every file under `dir`, sorted by name, with its bytes.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .expect("read_dir")
        .map(|e| {
            let e = e.expect("entry");
            let bytes = std::fs::read(e.path()).expect("read");
            (e.file_name().to_string_lossy().into_owned(), bytes)
        })
        .collect();
    v.sort();
    v
}

/// What one path produced: package bytes, quantized stream, f32 frame files.
type Played = (Vec<u8>, Vec<u8>, Vec<(String, Vec<u8>)>);

#[test]
fn every_isa_bakes_and_plays_the_same_bytes() {
    let dir = tempdir();
    let input = sample("mantaflow-steady");
    let input = input.to_str().expect("utf-8 path");
    let isas = Isa::available();
    assert!(isas.contains(&Isa::Baseline));
    // (package name, bake options): 8-bit zstd with an oblique sun (dominant z), 16-bit raw with
    // a sun along x (the strided sweep).
    let variants: [(&str, &[&str]); 2] = [
        ("a", &["--sun", "0.4,-0.3,0.85", "--extinction", "1.5"]),
        (
            "b",
            &["--sun", "-0.9,0.2,0.3", "--bits", "16", "--codec", "raw"],
        ),
    ];
    for (name, opts) in variants {
        let mut want: Option<Played> = None;
        for isa in &isas {
            let pkg = dir.path().join(format!("{name}-{isa}.cloudloop"));
            let pkg_s = pkg.to_str().expect("utf-8");
            let mut args = vec![input, "-o", pkg_s, "--quiet"];
            args.extend_from_slice(opts);
            ok("cloudloop-bake", isa.name(), &args);
            let bytes = std::fs::read(&pkg).expect("package");
            // Quantized frames (eq. 2 + eq. 5 crossfades) and dequantized f32 frames (eq. 6).
            let q = ok(
                "cloudloop-play",
                isa.name(),
                &[
                    "stream", pkg_s, "--frames", "40", "--seed", "3", "--blend", "exact",
                    "--stdout",
                ],
            );
            let out = dir.path().join(format!("{name}-{isa}-frames"));
            let out_s = out.to_str().expect("utf-8");
            ok(
                "cloudloop-play",
                isa.name(),
                &[
                    "stream", pkg_s, "--frames", "24", "--seed", "5", "--out", out_s,
                ],
            );
            let got = (bytes, q, files(&out));
            assert!(
                !got.1.is_empty() && got.2.len() == 48,
                "{isa}: frames missing"
            );
            match &want {
                None => want = Some(got),
                Some(w) => {
                    assert!(w.0 == got.0, "{name}: {isa} baked other package bytes");
                    assert!(
                        w.1 == got.1,
                        "{name}: {isa} streamed other quantized frames"
                    );
                    assert!(w.2 == got.2, "{name}: {isa} streamed other f32 frames");
                }
            }
        }
    }
}

#[test]
fn a_bad_or_missing_vector_unit_is_a_usage_error() {
    let dir = tempdir();
    let out = dir.path().join("x.cloudloop");
    let input = sample("mantaflow-steady");
    let args = [
        input.to_str().expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
    ];
    let mut bad = vec![("avx3", "is not an instruction set".to_string())];
    for isa in Isa::ALL.iter().filter(|i| !i.is_available()) {
        bad.push((isa.name(), format!("this CPU has no {isa}")));
    }
    for (value, want) in bad {
        let r = with_isa("cloudloop-bake", value, &args);
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{value}: {stderr}");
        assert!(
            stderr.contains("cloudloop-bake: error: CLOUDLOOP_ISA=") && stderr.contains(&want),
            "{value}: {stderr}"
        );
        assert!(
            !stderr.contains("panicked") && !out.exists(),
            "{value}: {stderr}"
        );
    }
    let v = String::from_utf8(ok("cloudloop-play", "", &["--version"])).expect("utf-8");
    assert!(v.contains(&format!("vector unit {}", Isa::best())), "{v}");
}
