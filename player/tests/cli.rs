//! The `cloudloop-play` binary: stream (trace, npy/raw files, stdout, closed pipe), export,
//! inspect, verify, and its error conventions.
#![cfg(feature = "cli")]

mod common;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use cloudloop_format::{Codec, Package};
use cloudloop_player::{Player, PlayerOptions, Schedule};
use common::Opts;

const BIN: &str = env!("CARGO_BIN_EXE_cloudloop-play");

fn play(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .output()
        .expect("run cloudloop-play")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "status {:?}\nstdout {}\nstderr {}",
        o.status,
        text(&o.stdout),
        text(&o.stderr)
    );
}

fn npy_f32(p: &Path) -> (Vec<u64>, Vec<f32>) {
    let f = npyz::NpyFile::new(std::fs::File::open(p).unwrap()).unwrap();
    let shape = f.shape().to_vec();
    (shape, f.into_vec::<f32>().unwrap())
}

fn package(dir: &Path, name: &str, o: &Opts) -> PathBuf {
    let p = dir.join(name);
    common::write(&p, o);
    p
}

fn trace(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn trace_matches_the_library_schedule() {
    let dir = tempfile::tempdir().unwrap();
    let pkg = package(dir.path(), "t.cloudloop", &Opts::default());
    let t1 = dir.path().join("t1.jsonl");
    let o = play(&[
        "stream",
        s(&pkg),
        "--frames",
        "500",
        "--seed",
        "3",
        "--start",
        "2",
        "--trace",
        s(&t1),
    ]);
    ok(&o);
    let err = text(&o.stderr);
    assert!(
        err.contains("500 frames") && err.contains("fps") && err.contains("crossfades"),
        "{err}"
    );
    let lines = trace(&t1);
    assert_eq!(lines.len(), 500);
    let mut sched = Schedule::for_package(&Package::open(&pkg).unwrap(), 3, 2).unwrap();
    let mut fades = 0;
    for v in &lines {
        let e = sched.next_spec();
        assert_eq!(v["frame"].as_u64(), Some(e.frame));
        assert_eq!(v["a"].as_u64(), Some(e.a as u64));
        match e.b {
            None => assert!(v["b"].is_null()),
            Some(b) => {
                fades += 1;
                assert_eq!(v["b"].as_u64(), Some(b as u64))
            }
        }
        assert!((v["w"].as_f64().unwrap() - e.w as f64).abs() < 1e-6);
    }
    assert!(err.contains(&format!("{fades} crossfades")), "{err}");
    // Same seed: same trace; other seed: another.
    let t2 = dir.path().join("t2.jsonl");
    ok(&play(&[
        "stream",
        s(&pkg),
        "--frames",
        "500",
        "--seed",
        "3",
        "--start",
        "2",
        "--trace",
        s(&t2),
    ]));
    assert_eq!(std::fs::read(&t1).unwrap(), std::fs::read(&t2).unwrap());
    ok(&play(&[
        "stream",
        s(&pkg),
        "--frames",
        "500",
        "--seed",
        "4",
        "--start",
        "2",
        "--trace",
        s(&t2),
    ]));
    assert_ne!(std::fs::read(&t1).unwrap(), std::fs::read(&t2).unwrap());
}

#[test]
fn streamed_frames_are_blends_of_exported_frames() {
    let dir = tempfile::tempdir().unwrap();
    for bits in [[8u8, 8u8], [16, 16]] {
        let pkg = package(
            dir.path(),
            &format!("b{}.cloudloop", bits[0]),
            &Opts {
                bits,
                ..Opts::default()
            },
        );
        let meta = Package::open(&pkg).unwrap().meta().clone();
        let dims = [6u64, 12, 16];
        let mut streamed = Vec::new();
        for blend in ["linear", "exact"] {
            let out = dir.path().join(format!("out_{blend}_{}", bits[0]));
            let tr = dir.path().join(format!("tr_{blend}.jsonl"));
            ok(&play(&[
                "stream",
                s(&pkg),
                "--frames",
                "30",
                "--seed",
                "1",
                "--blend",
                blend,
                "--out",
                s(&out),
                "--format",
                "npy",
                "--trace",
                s(&tr),
            ]));
            streamed.push((blend, out, trace(&tr)));
        }
        let lines = &streamed[0].2;
        let fade = lines
            .iter()
            .find(|v| !v["b"].is_null())
            .expect("a crossfade in 30 frames");
        let plain = lines.iter().find(|v| v["b"].is_null()).unwrap();
        let l = fade["frame"].as_u64().unwrap();
        let (a, b, w) = (
            fade["a"].as_u64().unwrap(),
            fade["b"].as_u64().unwrap(),
            fade["w"].as_f64().unwrap(),
        );
        let export = |f: u64, ch: &str| {
            let p = dir.path().join(format!("x_{}_{f}_{ch}.npy", bits[0]));
            ok(&play(&[
                "export",
                s(&pkg),
                "--frame",
                &f.to_string(),
                "--channel",
                ch,
                "--out",
                s(&p),
            ]));
            let (shape, v) = npy_f32(&p);
            assert_eq!(shape, dims);
            v
        };
        let (da, db) = (export(a, "density"), export(b, "density"));
        let (la, lb) = (export(a, "attenuation"), export(b, "attenuation"));
        let step_d = meta.channels[0].scale as f64;
        let step_l = meta.channels[1].scale as f64;
        let mut exact_vs_linear = 0f64;
        for (blend, out, _) in &streamed {
            let (shape, d) = npy_f32(&out.join(format!("density_{l:06}.npy")));
            assert_eq!(shape, dims);
            let (_, att) = npy_f32(&out.join(format!("attenuation_{l:06}.npy")));
            for v in 0..d.len() {
                let want = w * da[v] as f64 + (1.0 - w) * db[v] as f64;
                assert!(
                    (d[v] as f64 - want).abs() <= step_d,
                    "{blend} density voxel {v}: {} vs {want}",
                    d[v]
                );
                let (xa, xb) = (la[v] as f64, lb[v] as f64);
                let want = if *blend == "linear" {
                    w * xa + (1.0 - w) * xb
                } else {
                    xa.powf(w) * xb.powf(1.0 - w)
                };
                assert!(
                    (att[v] as f64 - want).abs() <= step_l,
                    "{blend} attenuation voxel {v}: {} vs {want}",
                    att[v]
                );
                if *blend == "exact" {
                    exact_vs_linear = exact_vs_linear.max((w * xa + (1.0 - w) * xb - want).abs());
                }
            }
        }
        assert!(
            exact_vs_linear > 3.0 * step_l,
            "the two modes differ measurably ({exact_vs_linear})"
        );
        // A plain frame is the exported source frame exactly.
        let (pl, pa) = (
            plain["frame"].as_u64().unwrap(),
            plain["a"].as_u64().unwrap(),
        );
        let (_, d) = npy_f32(&streamed[1].1.join(format!("density_{pl:06}.npy")));
        assert_eq!(d, export(pa, "density"));
    }
}

#[test]
fn raw_files_and_stdout_carry_the_quantized_frames() {
    let dir = tempfile::tempdir().unwrap();
    let pkg = package(
        dir.path(),
        "r.cloudloop",
        &Opts {
            bits: [8, 16],
            ..Opts::default()
        },
    );
    let out = dir.path().join("raw");
    ok(&play(&[
        "stream",
        s(&pkg),
        "--frames",
        "20",
        "--seed",
        "2",
        "--blend",
        "exact",
        "--out",
        s(&out),
        "--format",
        "raw",
    ]));
    let o = play(&[
        "stream",
        s(&pkg),
        "--frames",
        "20",
        "--seed",
        "2",
        "--blend",
        "exact",
        "--stdout",
    ]);
    ok(&o);
    let opts = PlayerOptions {
        seed: 2,
        blend: cloudloop_player::BlendMode::Exact,
        ..PlayerOptions::default()
    };
    let mut p = Player::open_with(&pkg, opts).unwrap();
    let mut expect_stdout = Vec::new();
    for l in 0..20 {
        let f = p.next_frame().unwrap();
        assert_eq!(
            std::fs::read(out.join(format!("density_{l:06}.raw"))).unwrap(),
            f.density
        );
        assert_eq!(
            std::fs::read(out.join(format!("attenuation_{l:06}.raw"))).unwrap(),
            f.attenuation
        );
        expect_stdout.extend_from_slice(f.density);
        expect_stdout.extend_from_slice(f.attenuation);
    }
    assert_eq!(o.stdout.len(), 20 * (16 * 12 * 6) * 3);
    assert!(
        o.stdout == expect_stdout,
        "stdout bytes differ from the library's frames"
    );
}

#[test]
fn a_closed_stdout_pipe_ends_the_stream_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let pkg = package(
        dir.path(),
        "pipe.cloudloop",
        &Opts {
            dims: [64, 64, 16],
            chunk_slices: 4,
            codec: Codec::Raw,
            ..Opts::default()
        },
    );
    let mut child = Command::new(BIN)
        .args(["stream", s(&pkg), "--frames", "100000", "--stdout"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let mut buf = vec![0u8; 8192];
    stdout.read_exact(&mut buf).unwrap();
    drop(stdout);
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "still running after the pipe closed"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(status.success(), "{status:?}: {err}");
    assert!(!err.contains("panic") && !err.contains("error"), "{err}");
    assert!(err.contains("stdout closed"), "{err}");
}

#[test]
fn verify_reports_intact_and_damaged_places() {
    let dir = tempfile::tempdir().unwrap();
    let pkg = package(dir.path(), "v.cloudloop", &Opts::default());
    let o = play(&["verify", s(&pkg)]);
    ok(&o);
    let out = text(&o.stdout);
    let p = Package::open(&pkg).unwrap();
    let chunks = p.records().len();
    let want = format!(
        "intact, 5 sections, {chunks} chunks, {} bytes checked",
        p.file_len()
    );
    assert_eq!(out.trim(), format!("{}: {want}", pkg.display()));
    // A damaged chunk: listed with its frame/channel/chunk, exit 1.
    let bytes = std::fs::read(&pkg).unwrap();
    let mut damaged = bytes.clone();
    damaged[p.chunk(7, 0, 1).record.offset as usize + 2] ^= 1;
    damaged[p.chunk(21, 1, 0).record.offset as usize] ^= 0x80;
    let bad = dir.path().join("bad.cloudloop");
    std::fs::write(&bad, &damaged).unwrap();
    let o = play(&["verify", s(&bad)]);
    assert_eq!(o.status.code(), Some(1));
    let out = text(&o.stdout);
    assert!(
        out.contains("frame 7 density chunk 1") && out.contains("frame 21 attenuation chunk 0"),
        "{out}"
    );
    let err = text(&o.stderr);
    assert!(
        err.starts_with("cloudloop-play: error:") && err.contains("2 damaged place"),
        "{err}"
    );
    // A damaged metadata section: the open names it.
    let meta = p.sections().iter().find(|s| s.kind == *b"META").unwrap();
    let mut damaged = bytes.clone();
    damaged[meta.offset as usize + 1] ^= 1;
    std::fs::write(&bad, &damaged).unwrap();
    let o = play(&["verify", s(&bad)]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(
        err.contains("section META") && err.contains("bad.cloudloop"),
        "{err}"
    );
    assert!(!err.contains("panic"));
    // Truncated.
    std::fs::write(&bad, &bytes[..bytes.len() / 3]).unwrap();
    let o = play(&["verify", s(&bad)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("truncated"), "{}", text(&o.stderr));
}

#[test]
fn inspect_prints_text_and_json() {
    let dir = tempfile::tempdir().unwrap();
    let pkg = package(dir.path(), "i.cloudloop", &Opts::default());
    let o = play(&["inspect", s(&pkg), "--json"]);
    ok(&o);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in [
        "frames",
        "dims",
        "axis_order",
        "index_origin",
        "voxel_size",
        "sun_direction",
        "extinction",
        "interval",
        "sources",
    ] {
        assert!(v.get(k).is_some(), "missing key {k}");
    }
    assert_eq!(v["frames"], 30);
    assert_eq!(v["interval"], 3);
    assert_eq!(v["dims"], serde_json::json!([16, 12, 6]));
    assert_eq!(v["axis_order"], "zyx");
    assert_eq!(v["sources"].as_array().unwrap().len(), 30);
    let o = play(&["inspect", s(&pkg)]);
    ok(&o);
    let t = text(&o.stdout);
    assert!(
        t.contains("frames          30") && t.contains("interval m      3"),
        "{t}"
    );
}

#[test]
fn export_distances_transitions_and_heatmap() {
    let dir = tempfile::tempdir().unwrap();
    let pkg = package(dir.path(), "e.cloudloop", &Opts::default());
    let (d, t, h) = (
        dir.path().join("d.npy"),
        dir.path().join("t.json"),
        dir.path().join("h.png"),
    );
    ok(&play(&[
        "export",
        s(&pkg),
        "--distances",
        s(&d),
        "--transitions",
        s(&t),
        "--heatmap",
        s(&h),
    ]));
    let p = Package::open(&pkg).unwrap();
    let f = npyz::NpyFile::new(std::fs::File::open(&d).unwrap()).unwrap();
    assert_eq!(f.shape(), &[30, 30]);
    assert_eq!(f.into_vec::<f64>().unwrap(), p.distances());
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&t).unwrap()).unwrap();
    assert_eq!(j["interval"], 3);
    assert_eq!(j["reachable_frames"], p.transitions().reachable_frames);
    let rows = j["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 30);
    for (i, r) in rows.iter().enumerate() {
        let want = &p.transitions().rows[i];
        let targets: Vec<u32> = r["targets"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap() as u32)
            .collect();
        assert_eq!(targets, want.targets);
        let probs: Vec<f64> = r["probs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(probs.len(), want.probs.len());
        assert_eq!(
            j["in_component"][i].as_bool(),
            Some(p.transitions().in_component[i])
        );
    }
    let dec = png::Decoder::new(std::fs::File::open(&h).unwrap());
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (270, 270)); // 30 frames x 9 px
                                                       // A kept leap of a component row is red.
    let (i, row) = p
        .transitions()
        .rows
        .iter()
        .enumerate()
        .find(|(i, r)| {
            p.transitions().in_component[*i] && r.targets.iter().any(|&j| j as usize != *i)
        })
        .unwrap();
    let j = *row.targets.iter().find(|&&j| j as usize != i).unwrap() as usize;
    let px = ((i * 9 + 4) * 270 + j * 9 + 4) * 3;
    assert_eq!(&buf[px..px + 3], &[255, 40, 40]);
}

#[test]
fn errors_name_the_file_and_usage_errors_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.cloudloop");
    let o = play(&["stream", s(&missing), "--frames", "3"]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(
        err.starts_with("cloudloop-play: error:") && err.contains("missing.cloudloop"),
        "{err}"
    );
    let pkg = package(dir.path(), "x.cloudloop", &Opts::default());
    let o = play(&[
        "export",
        s(&pkg),
        "--frame",
        "99",
        "--out",
        s(&dir.path().join("f.npy")),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(
        err.contains("frame 99") && err.contains("x.cloudloop"),
        "{err}"
    );
    let not_pkg = dir.path().join("not.cloudloop");
    std::fs::write(&not_pkg, b"hello, this is not a package").unwrap();
    let o = play(&["inspect", s(&not_pkg)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o.stderr).contains("not.cloudloop"),
        "{}",
        text(&o.stderr)
    );
    let o = play(&["stream", s(&pkg), "--frames", "3", "--start", "30"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("start frame 30"));
    for bad in [
        vec!["stream", s(&pkg)],
        vec!["stream", s(&pkg), "--frames", "3", "--blend", "cubic"],
        vec!["export", s(&pkg)],
        vec!["export", s(&pkg), "--frame", "1"],
        vec!["frobnicate"],
    ] {
        let o = play(&bad);
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {}", text(&o.stderr));
    }
}

/// Issue 14 on the command line: a package with a skylight channel streams `skylight_%06d.npy`
/// (and `.raw`) beside the other planes, the blend of the exported source frames; `export
/// --channel skylight` writes the source plane, and is refused, naming the file, for a package
/// without the channel; inspect lists the channel.
#[test]
fn skylight_frames_stream_and_export() {
    let dir = tempfile::tempdir().unwrap();
    let o = Opts::default();
    let table = common::table(o.frames, o.interval, o.lo, o.hi, o.seed);
    let pkg = dir.path().join("sky.cloudloop");
    let info = cloudloop_format::ChannelInfo {
        kind: cloudloop_format::ChannelKind::Skylight,
        bits: 8,
        scale: 1.0 / 255.0,
    };
    common::write_channels(&pkg, &o, table, Some(info));
    let out = dir.path().join("out");
    let tr = dir.path().join("tr.jsonl");
    ok(&play(&[
        "stream",
        s(&pkg),
        "--frames",
        "30",
        "--seed",
        "1",
        "--out",
        s(&out),
        "--format",
        "npy",
        "--trace",
        s(&tr),
    ]));
    let lines = trace(&tr);
    let export = |f: u64| {
        let p = dir.path().join(format!("x_{f}.npy"));
        ok(&play(&[
            "export",
            s(&pkg),
            "--frame",
            &f.to_string(),
            "--channel",
            "skylight",
            "--out",
            s(&p),
        ]));
        npy_f32(&p).1
    };
    let mut fades = 0;
    for v in &lines {
        let l = v["frame"].as_u64().unwrap();
        let (shape, sky) = npy_f32(&out.join(format!("skylight_{l:06}.npy")));
        assert_eq!(shape, [6, 12, 16]);
        let a = export(v["a"].as_u64().unwrap());
        let want: Vec<f64> = match v["b"].as_u64() {
            Some(b) => {
                fades += 1;
                let (b, w) = (export(b), v["w"].as_f64().unwrap());
                a.iter()
                    .zip(&b)
                    .map(|(&x, &y)| w * x as f64 + (1.0 - w) * y as f64)
                    .collect()
            }
            None => a.iter().map(|&x| x as f64).collect(),
        };
        for (k, (&g, &w)) in sky.iter().zip(&want).enumerate() {
            assert!(
                (g as f64 - w).abs() <= info.scale as f64,
                "frame {l} voxel {k}: {g} vs {w}"
            );
        }
    }
    assert!(fades > 0, "no crossfade in 30 frames");
    let raw = dir.path().join("raw");
    ok(&play(&[
        "stream",
        s(&pkg),
        "--frames",
        "2",
        "--out",
        s(&raw),
        "--format",
        "raw",
    ]));
    assert_eq!(
        std::fs::read(raw.join("skylight_000001.raw"))
            .unwrap()
            .len(),
        6 * 12 * 16
    );
    let o2 = play(&["inspect", s(&pkg)]);
    ok(&o2);
    assert!(
        text(&o2.stdout).contains("skylight"),
        "{}",
        text(&o2.stdout)
    );
    // A package without the channel: a clear error naming the file.
    let plain = package(dir.path(), "plain.cloudloop", &Opts::default());
    let e = play(&[
        "export",
        s(&plain),
        "--frame",
        "1",
        "--channel",
        "skylight",
        "--out",
        s(&dir.path().join("none.npy")),
    ]);
    assert_eq!(e.status.code(), Some(1));
    let msg = text(&e.stderr);
    assert!(
        msg.contains("plain.cloudloop") && msg.contains("no skylight channel"),
        "{msg}"
    );
    assert!(!dir.path().join("none.npy").exists());
}
