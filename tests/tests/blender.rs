//! Blender (3.4, Debian `blender`) loads a frame written by `stream --format vdb` as a volume
//! object and renders it with Cycles (`vdbout/tools/blender_render.py`). Optional: where
//! `blender` is not installed the test prints why and passes. `.ci/run` installs it (215 MB,
//! about 1.5 minutes measured), so CI runs it.

use std::path::Path;
use std::process::Command;

use cloudloop_tests::*;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn blender_loads_and_renders_an_exported_frame() {
    let blender = ["/usr/bin/blender", "/usr/local/bin/blender"]
        .into_iter()
        .map(Path::new)
        .find(|p| p.exists());
    let Some(blender) = blender else {
        eprintln!("skipped: blender is not installed (Debian package `blender`, 3.4)");
        return;
    };
    let dir = tempdir();
    let pkg = dir.path().join("a.cloudloop");
    run_ok(
        "cloudloop-bake",
        &[s(&sample("mantaflow-steady")), "-o", s(&pkg)],
    );
    let out = dir.path().join("vdb");
    run_ok(
        "cloudloop-play",
        &[
            "stream",
            s(&pkg),
            "--frames",
            "3",
            "--out",
            s(&out),
            "--format",
            "vdb",
        ],
    );
    let png = dir.path().join("render.png");
    let res = Command::new(blender)
        .args(["-b", "--factory-startup", "--python"])
        .arg(root().join("vdbout/tools/blender_render.py"))
        .arg("--")
        .arg(out.join("frame_000002.vdb"))
        .arg(&png)
        .args(["4", "160"])
        .output()
        .expect("run blender");
    let text =
        String::from_utf8_lossy(&res.stdout).into_owned() + &String::from_utf8_lossy(&res.stderr);
    assert!(res.status.success(), "blender failed:\n{text}");
    assert!(
        text.contains("grids: ['density', 'sun_transmittance']"),
        "{text}"
    );
    // Blender's box (centres of the stored 8³ leaves, in world units) lies within the
    // package's leaf-aligned world box and is at least half as large: the transform arrived.
    let bbox = text
        .lines()
        .find_map(|l| l.strip_prefix("world bbox: "))
        .unwrap_or_else(|| panic!("no bbox in\n{text}"));
    let nums: Vec<f64> = bbox
        .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-'))
        .filter(|t| !t.is_empty())
        .map(|t| t.parse().unwrap())
        .collect();
    assert_eq!(nums.len(), 6, "{bbox}");
    let p = cloudloop_format::Package::open(&pkg).unwrap();
    let m = p.meta();
    for a in 0..3 {
        let (o, n, vs) = (m.index_origin[a], m.dims[a] as i32, m.voxel_size[a]);
        let t = m.index_to_world[a][3] - vs * o as f64;
        let lo = vs * (o.div_euclid(8) * 8) as f64 + t - vs;
        let hi = vs * ((o + n - 1).div_euclid(8) * 8 + 8) as f64 + t + vs;
        assert!(
            lo <= nums[a] && nums[a + 3] <= hi && nums[a + 3] - nums[a] >= 0.5 * vs * n as f64,
            "axis {a}: Blender {bbox} vs the package box [{lo}, {hi}]"
        );
    }
    let frac: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("cloud pixels: "))
        .unwrap_or_else(|| panic!("no pixel count in\n{text}"))
        .trim()
        .parse()
        .unwrap();
    assert!(frac > 0.02, "the cloud covers only {frac} of the render");
    assert!(png.is_file());
}
