//! End to end: bake the shipped Mantaflow samples, inspect, verify, stream.

use cloudloop_tests::*;
use std::path::Path;

fn bake(sample: &str, out: &Path, extra: &[&str]) -> serde_json::Value {
    let s = sample_path(sample);
    let mut args = vec![s.as_str(), "-o", out.to_str().unwrap(), "--json"];
    args.extend_from_slice(extra);
    let stdout = run_ok("cloudloop-bake", &args);
    serde_json::from_str(&stdout).expect("bake --json prints JSON")
}

fn sample_path(name: &str) -> String {
    sample(name).to_string_lossy().into_owned()
}

#[test]
fn steady_sample_bakes_inspects_verifies_and_streams_forever() {
    let dir = tempdir();
    let pkg = dir.path().join("steady.cloudloop");
    let summary = bake("mantaflow-steady", &pkg, &[]);
    assert_eq!(summary["frames"], 60);
    assert_eq!(summary["dims"], serde_json::json!([28, 30, 18]));
    assert_eq!(summary["index_origin"], serde_json::json!([1, 1, 1]));
    assert!(
        summary["reachable_frames"].as_u64().unwrap() >= 54,
        "{summary}"
    );
    assert!(summary["compression_ratio"].as_f64().unwrap() > 1.0);
    for stage in [
        "ingest",
        "distances",
        "transitions",
        "attenuation+encode",
        "write",
    ] {
        assert!(
            summary["stages"]
                .as_array()
                .unwrap()
                .iter()
                .any(|s| s["stage"] == stage),
            "stage {stage} timed"
        );
    }

    let p = pkg.to_str().unwrap();
    let inspect: serde_json::Value =
        serde_json::from_str(&run_ok("cloudloop-play", &["inspect", p, "--json"])).unwrap();
    for key in [
        "frames",
        "dims",
        "axis_order",
        "index_origin",
        "voxel_size",
        "sun_direction",
        "extinction",
        "interval",
        "sources",
        "index_to_world",
        "background",
        "bake_options",
    ] {
        assert!(inspect.get(key).is_some(), "inspect --json lacks {key}");
    }
    assert_eq!(inspect["format_version"], "1.1");
    assert_eq!(inspect["axis_order"], "zyx");
    // index -> world: voxel size on the diagonal, voxel size x index origin + the VDB translation
    // (0 in these samples) in the last column.
    let t = &inspect["index_to_world"];
    for a in 0..3 {
        let vs = inspect["voxel_size"][a].as_f64().unwrap();
        let o = inspect["index_origin"][a].as_f64().unwrap();
        assert_eq!(t[a][a].as_f64().unwrap(), vs);
        assert!((t[a][3].as_f64().unwrap() - vs * o).abs() < 1e-12, "{t}");
    }
    let options = inspect["bake_options"].as_array().unwrap();
    assert!(
        options
            .iter()
            .any(|o| o["key"] == "interval" && o["value"] == "5"),
        "{options:?}"
    );
    assert_eq!(inspect["sources"].as_array().unwrap().len(), 60);
    assert_eq!(inspect["sources"][0]["name"], "fluid_data_0060.vdb");
    assert_eq!(inspect["interval"], 5);

    let verify = run_ok("cloudloop-play", &["verify", p]);
    assert!(verify.contains("intact"), "{verify}");

    // 10 000 frames visit at least 90 % of the source frames and follow eq. 2.
    let trace = dir.path().join("trace.jsonl");
    run_ok(
        "cloudloop-play",
        &[
            "stream",
            p,
            "--frames",
            "10000",
            "--seed",
            "3",
            "--trace",
            trace.to_str().unwrap(),
        ],
    );
    let text = std::fs::read_to_string(&trace).unwrap();
    let mut seen = [false; 60];
    let mut lines = 0;
    for (l, line) in text.lines().enumerate() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(v["frame"], l as u64);
        let a = v["a"].as_u64().unwrap() as usize;
        assert!(a < 60);
        seen[a] = true;
        if let Some(b) = v["b"].as_u64() {
            assert!(b < 60);
            seen[b as usize] = true;
            let w = v["w"].as_f64().unwrap();
            assert!(w > 0.0 && w < 1.0, "blend weight {w} at frame {l}");
        } else {
            assert_eq!(v["w"], 1.0);
        }
        lines += 1;
    }
    assert_eq!(lines, 10_000);
    let visited = seen.iter().filter(|&&s| s).count();
    assert!(visited >= 54, "visited {visited} of 60 source frames");
}

#[test]
fn bake_is_deterministic_and_options_are_recorded() {
    let dir = tempdir();
    let a = dir.path().join("a.cloudloop");
    let b = dir.path().join("b.cloudloop");
    let opts = [
        "--interval",
        "4",
        "--sun",
        "0,0,1",
        "--extinction",
        "0.8",
        "--bits",
        "16",
        "--codec",
        "raw",
    ];
    bake("mantaflow-steady", &a, &opts);
    bake("mantaflow-steady", &b, &opts);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let inspect: serde_json::Value = serde_json::from_str(&run_ok(
        "cloudloop-play",
        &["inspect", a.to_str().unwrap(), "--json"],
    ))
    .unwrap();
    assert_eq!(inspect["interval"], 4);
    assert_eq!(inspect["sun_direction"], serde_json::json!([0.0, 0.0, 1.0]));
    assert!((inspect["extinction"].as_f64().unwrap() - 0.8).abs() < 1e-6);
    assert_eq!(inspect["channels"][0]["bits"], 16);
}

/// `--attenuation-bits 16` with 8-bit density: the attenuation alone is 16-bit, the package
/// verifies, plays, and its attenuation is finer than the 8-bit bake's (what the renderer's
/// multiple-scattering octaves need).
#[test]
fn attenuation_bits_are_set_per_channel() {
    let dir = tempdir();
    let (a8, a16) = (
        dir.path().join("a8.cloudloop"),
        dir.path().join("a16.cloudloop"),
    );
    bake("mantaflow-steady", &a8, &[]);
    bake("mantaflow-steady", &a16, &["--attenuation-bits", "16"]);
    let inspect: serde_json::Value = serde_json::from_str(&run_ok(
        "cloudloop-play",
        &["inspect", a16.to_str().unwrap(), "--json"],
    ))
    .unwrap();
    assert_eq!(inspect["channels"][0]["bits"], 8);
    assert_eq!(inspect["channels"][1]["bits"], 16);
    run_ok("cloudloop-play", &["verify", a16.to_str().unwrap()]);
    let (p8, p16) = (
        cloudloop_format::Package::open(&a8).unwrap(),
        cloudloop_format::Package::open(&a16).unwrap(),
    );
    let nv = p8.voxels();
    let l8 = cloudloop_player::player::source_plane_f32(&p8, 3, 1).unwrap();
    let l16 = cloudloop_player::player::source_plane_f32(&p16, 3, 1).unwrap();
    // Same L up to 8-bit rounding; the 16-bit plane has values between the 8-bit codes.
    assert!(l8
        .iter()
        .zip(&l16)
        .all(|(a, b)| (a - b).abs() <= 0.5 / 255.0 + 1e-6));
    let between = l16
        .iter()
        .filter(|&&v| ((v * 255.0) - (v * 255.0).round()).abs() > 0.05)
        .count();
    assert!(
        between > nv / 20,
        "{between} of {nv} values between 8-bit codes"
    );
}

#[test]
fn growing_plume_bakes_with_a_loopability_warning() {
    let dir = tempdir();
    let pkg = dir.path().join("plume.cloudloop");
    let summary = bake("mantaflow-plume", &pkg, &[]);
    assert_eq!(summary["frames"], 45);
    let warnings = summary["warnings"].as_array().unwrap();
    assert!(
        warnings
            .iter()
            .any(|w| w.as_str().unwrap().contains("loopable")),
        "{warnings:?}"
    );
    // Still playable forever: no dead ends.
    run_ok(
        "cloudloop-play",
        &[
            "stream",
            pkg.to_str().unwrap(),
            "--frames",
            "2000",
            "--seed",
            "1",
        ],
    );
}
