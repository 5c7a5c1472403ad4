//! `cloudloop-play loop`: the seamless loop on the command line and in the library agree; the
//! trace is exactly one period, valid across the wrap; impossible lengths name the nearest.
#![cfg(feature = "cli")]

mod common;

use std::path::Path;
use std::process::{Command, Output};
use std::sync::Arc;

use cloudloop_format::Package;
use cloudloop_player::{find_loop, FrameSpec, Player, PlayerOptions};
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

fn spec(v: &serde_json::Value) -> FrameSpec {
    FrameSpec {
        frame: v["frame"].as_u64().unwrap(),
        a: v["a"].as_u64().unwrap() as u32,
        b: v["b"].as_u64().map(|b| b as u32),
        w: v["w"].as_f64().unwrap() as f32,
    }
}

#[test]
fn loop_json_trace_and_frames_agree_with_the_library() {
    let dir = tempfile::tempdir().unwrap();
    let pkg = dir.path().join("p.cloudloop");
    let o = Opts::default(); // 30 frames, m = 3, component 6..=29
    common::write(&pkg, &o);
    let (trace, out) = (dir.path().join("t.jsonl"), dir.path().join("out"));
    let len = 24u64;
    let r = play(&[
        "loop",
        s(&pkg),
        "--length",
        "24",
        "--json",
        "--trace",
        s(&trace),
        "--out",
        s(&out),
        "--format",
        "raw",
        "--threads",
        "2",
    ]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let j: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let p = Arc::new(Package::open(&pkg).unwrap());
    let lp = find_loop(&p, len, 0).unwrap();
    assert_eq!(j["requested"], 24);
    assert_eq!(j["length"], 24);
    assert_eq!(j["max_cost"].as_f64().unwrap(), lp.max_cost());
    assert_eq!(j["total_cost"].as_f64().unwrap(), lp.total_cost());
    assert_eq!(j["real_frames"].as_f64().unwrap(), lp.real_frames());
    let leaps = j["leaps"].as_array().unwrap();
    assert!(!leaps.is_empty());
    assert_eq!(leaps.len(), lp.leaps().len());
    for (a, b) in leaps.iter().zip(lp.leaps()) {
        assert_eq!(a["frame"], b.frame);
        assert_eq!(a["from"], b.from);
        assert_eq!(a["to"], b.to);
        assert_eq!(a["cost"].as_f64().unwrap(), b.cost);
        assert_ne!(b.from, b.to);
    }
    let max = lp.leaps().iter().map(|l| l.cost).fold(0.0, f64::max);
    assert_eq!(max, lp.max_cost());
    // Exactly L lines; the trace repeated is the schedule's next period.
    let lines: Vec<FrameSpec> = std::fs::read_to_string(&trace)
        .unwrap()
        .lines()
        .map(|l| spec(&serde_json::from_str(l).unwrap()))
        .collect();
    assert_eq!(lines.len(), len as usize);
    let two: Vec<FrameSpec> = lp.schedule().take(2 * len as usize).collect();
    for (l, sp) in two.iter().enumerate() {
        let t = lines[l % len as usize];
        assert_eq!((t.a, t.b, t.w), (sp.a, sp.b, sp.w), "frame {l}");
        assert_eq!(sp.frame, l as u64);
    }
    let real = lines.iter().filter(|x| x.b.is_none()).count() as f64 / len as f64;
    assert_eq!(real, lp.real_frames());
    // Every leap is a kept choice of the package's table, and the crossfade before it spans
    // frames (frame - m, frame) modulo the loop: also across the wrap.
    let m = p.meta().interval as u64;
    for lf in lp.leaps() {
        assert!(p.transitions().rows[lf.from as usize]
            .targets
            .contains(&lf.to));
        for k in 1..m {
            let at = ((lf.frame + len - k) % len) as usize;
            assert_eq!(
                lines[at].b,
                Some(lf.to - k as u32),
                "crossfade before leap at {}",
                lf.frame
            );
            assert_eq!(lines[at].a, lf.from - k as u32);
        }
    }
    // The files are the library player's frames of the loop.
    let mut player =
        Player::with_schedule(p.clone(), lp.schedule(), PlayerOptions::default()).unwrap();
    for l in 0..len {
        let f = player.next_frame().unwrap();
        let d = std::fs::read(out.join(format!("density_{l:06}.raw"))).unwrap();
        let a = std::fs::read(out.join(format!("attenuation_{l:06}.raw"))).unwrap();
        assert_eq!(d, f.density, "density of frame {l}");
        assert_eq!(a, f.attenuation, "attenuation of frame {l}");
    }
    assert!(!out.join(format!("density_{len:06}.raw")).exists());
    // Text mode names the package and the length.
    let r = play(&["loop", s(&pkg), "--length", "24"]);
    assert!(r.status.success());
    let t = text(&r.stdout);
    assert!(t.contains("loop of 24 frames (requested 24)"), "{t}");
}

#[test]
fn impossible_lengths_exit_1_naming_the_nearest() {
    let dir = tempfile::tempdir().unwrap();
    let pkg = dir.path().join("p.cloudloop");
    common::write(&pkg, &Opts::default());
    let r = play(&["loop", s(&pkg), "--length", "25"]);
    assert_eq!(r.status.code(), Some(1));
    let e = text(&r.stderr);
    assert!(e.starts_with("cloudloop-play: error: "), "{e}");
    assert!(e.contains(s(&pkg)), "{e}");
    assert!(e.contains("multiples of m = 3"), "{e}");
    assert!(e.contains("nearest achievable length"), "{e}");
    // With a tolerance the best length in range is taken.
    let r = play(&[
        "loop",
        s(&pkg),
        "--length",
        "25",
        "--tolerance",
        "2",
        "--json",
    ]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let j: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let got = j["length"].as_u64().unwrap();
    assert!((23..=27).contains(&got) && got.is_multiple_of(3), "{j}");
    assert_eq!(j["requested"], 25);
    // The trace may not overwrite the package; usage errors exit 2.
    let r = play(&["loop", s(&pkg), "--length", "24", "--trace", s(&pkg)]);
    assert_eq!(r.status.code(), Some(1));
    assert!(text(&r.stderr).contains("is the same file as the package"));
    assert!(Package::open(&pkg).is_ok());
    let r = play(&["loop", s(&pkg)]);
    assert_eq!(r.status.code(), Some(2));
    let r = play(&[
        "loop",
        s(&dir.path().join("missing.cloudloop")),
        "--length",
        "3",
    ]);
    assert_eq!(r.status.code(), Some(1));
    assert!(text(&r.stderr).contains("missing.cloudloop"));
}
