//! Issue 14 end to end: `--skylight N` bakes the skylight channel that every output path
//! carries, and `--extinction auto` (the default) makes a faint simulation visible.

use cloudloop_tests::{npy_f32, run_ok, sample, smooth_frame, tempdir};

fn inspect(pkg: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&run_ok(
        "cloudloop-play",
        &["inspect", pkg.to_str().unwrap(), "--json"],
    ))
    .unwrap()
}

#[test]
fn skylight_bakes_only_when_asked_and_reaches_the_outputs() {
    let dir = tempdir();
    let s = sample("mantaflow-steady");
    let (plain, sky) = (
        dir.path().join("p.cloudloop"),
        dir.path().join("s.cloudloop"),
    );
    run_ok(
        "cloudloop-bake",
        &[
            s.to_str().unwrap(),
            "-o",
            plain.to_str().unwrap(),
            "--quiet",
        ],
    );
    run_ok(
        "cloudloop-bake",
        &[
            s.to_str().unwrap(),
            "-o",
            sky.to_str().unwrap(),
            "--skylight",
            "4",
            "--quiet",
        ],
    );
    let names = |v: &serde_json::Value| -> Vec<String> {
        v["channels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["name"].as_str().unwrap().to_string())
            .collect()
    };
    let (ip, is) = (inspect(&plain), inspect(&sky));
    assert_eq!(names(&ip), ["density", "attenuation"]);
    assert_eq!(names(&is), ["density", "attenuation", "skylight"]);
    let opt = |v: &serde_json::Value, k: &str| {
        v["bake_options"]
            .as_array()
            .unwrap()
            .iter()
            .find(|o| o["key"] == k)
            .map(|o| o["value"].as_str().unwrap().to_string())
    };
    assert_eq!(opt(&is, "skylight").as_deref(), Some("4"));
    assert_eq!(opt(&ip, "skylight").as_deref(), Some("0"));
    run_ok("cloudloop-play", &["verify", sky.to_str().unwrap()]);
    // The exported plane is a visibility: 1 in empty space, darker inside the cloud.
    let x = dir.path().join("s.npy");
    run_ok(
        "cloudloop-play",
        &[
            "export",
            sky.to_str().unwrap(),
            "--frame",
            "30",
            "--channel",
            "skylight",
            "--out",
            x.to_str().unwrap(),
        ],
    );
    let f = npyz::NpyFile::new(std::fs::File::open(&x).unwrap()).unwrap();
    let v = f.into_vec::<f32>().unwrap();
    let (lo, hi) = v
        .iter()
        .fold((1f32, 0f32), |(l, h), &s| (l.min(s), h.max(s)));
    assert!(hi == 1.0 && lo < 0.5, "skylight spans {lo}..{hi}");
}

/// A faint simulation (densities around 4e-5, like a fine Mantaflow smoke) is lit with visible
/// shadows by default: auto picks a K about 1e4 times the one for the same shapes at density
/// about 1, prints it and records it in the package.
#[test]
fn extinction_auto_makes_a_faint_simulation_visible() {
    let dir = tempdir();
    let dims = [24, 20, 16];
    let mut ks = Vec::new();
    for (tag, scale) in [("faint", 4e-5f32), ("dense", 1.0)] {
        let frames = dir.path().join(tag);
        std::fs::create_dir(&frames).unwrap();
        for t in 0..14 {
            let f: Vec<f32> = smooth_frame(t, dims).iter().map(|v| v * scale).collect();
            std::fs::write(frames.join(format!("f_{t:03}.npy")), npy_f32(dims, &f)).unwrap();
        }
        let pkg = dir.path().join(format!("{tag}.cloudloop"));
        let text = run_ok(
            "cloudloop-bake",
            &[frames.to_str().unwrap(), "-o", pkg.to_str().unwrap()],
        );
        let line = text
            .lines()
            .find(|l| l.contains("extinction K"))
            .unwrap_or_else(|| panic!("no K printed:\n{text}"));
        assert!(line.contains("auto"), "{line}");
        let i = inspect(&pkg);
        let k = i["extinction"].as_f64().unwrap();
        assert!(line.contains(&format!("K {k}")), "{line} vs {k}");
        let rec = i["bake_options"]
            .as_array()
            .unwrap()
            .iter()
            .find(|o| o["key"] == "extinction")
            .unwrap()["value"]
            .clone();
        assert_eq!(rec, "auto");
        // Visible: the darkest attenuation of a frame is well below 1.
        let x = dir.path().join(format!("{tag}-att.npy"));
        run_ok(
            "cloudloop-play",
            &[
                "export",
                pkg.to_str().unwrap(),
                "--frame",
                "7",
                "--channel",
                "attenuation",
                "--out",
                x.to_str().unwrap(),
            ],
        );
        let f = npyz::NpyFile::new(std::fs::File::open(&x).unwrap()).unwrap();
        let l = f.into_vec::<f32>().unwrap();
        let darkest = l.iter().copied().fold(1f32, f32::min);
        assert!(darkest < 0.2, "{tag}: darkest L {darkest} with K {k}");
        ks.push(k);
    }
    let ratio = ks[0] / ks[1];
    assert!(
        (ratio / 25_000.0 - 1.0).abs() < 0.01,
        "K scales inversely with the density: {ks:?}"
    );
}
