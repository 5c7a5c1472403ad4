//! `cloudloop-play stream --format vdb|nvdb` on both shipped samples: the exported frames bake
//! again (our own ingest, vdb-rs) to the same densities within the 8-bit quantization step, in
//! the same world placement, and the reference tools read them (pyopenvdb checks every value of
//! a frame). The byte-level checks of the writers against the reference tools on synthetic
//! frames are in `vdbout/tests/reference_tools.rs`.

use std::path::Path;
use std::process::Command;

use cloudloop_format::Package;
use cloudloop_tests::*;

const FRAMES: usize = 14;

fn read_npy(path: &Path) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    npyz::NpyFile::new(&bytes[..])
        .unwrap()
        .into_vec::<f32>()
        .unwrap()
}

/// The exported grid's transform: the package's `index_to_world` for `q = p + origin`.
fn grid_index_to_world(m: &[[f64; 4]; 4], origin: [i32; 3]) -> [[f64; 4]; 4] {
    let mut a = *m;
    for (r, row) in a.iter_mut().enumerate().take(3) {
        row[3] = m[r][3] - (0..3).map(|c| m[r][c] * origin[c] as f64).sum::<f64>();
    }
    a
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn streamed_vdb_frames_bake_again_to_the_same_densities() {
    for sample_name in ["mantaflow-steady", "mantaflow-plume"] {
        let dir = tempdir();
        let pkg = dir.path().join("a.cloudloop");
        let src = sample(sample_name);
        run_ok("cloudloop-bake", &[s(&src), "-o", s(&pkg)]);
        let frames = FRAMES.to_string();
        for (format, out) in [("npy", "npy"), ("vdb", "vdb"), ("nvdb", "nvdb")] {
            let out = dir.path().join(out);
            run_ok(
                "cloudloop-play",
                &[
                    "stream",
                    s(&pkg),
                    "--frames",
                    &frames,
                    "--seed",
                    "5",
                    "--out",
                    s(&out),
                    "--format",
                    format,
                ],
            );
        }
        for l in 0..FRAMES {
            assert!(dir.path().join(format!("vdb/frame_{l:06}.vdb")).is_file());
            assert!(dir.path().join(format!("nvdb/frame_{l:06}.nvdb")).is_file());
        }
        // Bake the exported frames again.
        let again = dir.path().join("b.cloudloop");
        run_ok(
            "cloudloop-bake",
            &[
                s(&dir.path().join("vdb")),
                "-o",
                s(&again),
                "--grid",
                "density",
            ],
        );
        let a = Package::open(&pkg).unwrap();
        let b = Package::open(&again).unwrap();
        let (ma, mb) = (a.meta(), b.meta());
        assert_eq!(b.frames(), FRAMES);
        assert_eq!(ma.voxel_size, mb.voxel_size, "{sample_name}");
        // Same world placement: M_b · (q − o_b) = M_a · (q − o_a) for every index q.
        for ax in 0..3 {
            let wa = ma.index_to_world[ax][3] - ma.voxel_size[ax] * ma.index_origin[ax] as f64;
            let wb = mb.index_to_world[ax][3] - mb.voxel_size[ax] * mb.index_origin[ax] as f64;
            assert!(
                (wa - wb).abs() < 1e-9,
                "{sample_name}: axis {ax}: {wa} vs {wb}"
            );
        }
        let step = mb.channels[0].scale;
        let [nx, ny, nz] = a.dims();
        let [bx, by, bz] = b.dims();
        for l in 0..FRAMES {
            let orig = read_npy(&dir.path().join(format!("npy/density_{l:06}.npy")));
            let back_npy = dir.path().join(format!("back_{l}.npy"));
            run_ok(
                "cloudloop-play",
                &[
                    "export",
                    s(&again),
                    "--frame",
                    &l.to_string(),
                    "--channel",
                    "density",
                    "--out",
                    s(&back_npy),
                ],
            );
            let back = read_npy(&back_npy);
            let mut worst = 0.0f32;
            let mut nonzero = 0;
            for z in 0..nz {
                for y in 0..ny {
                    for x in 0..nx {
                        let v = orig[x + nx * (y + ny * z)];
                        nonzero += (v > 0.0) as usize;
                        // The same index q in the second package.
                        let p = [
                            x as i64 + (ma.index_origin[0] - mb.index_origin[0]) as i64,
                            y as i64 + (ma.index_origin[1] - mb.index_origin[1]) as i64,
                            z as i64 + (ma.index_origin[2] - mb.index_origin[2]) as i64,
                        ];
                        let inside = p.iter().all(|&c| c >= 0)
                            && (p[0] as usize) < bx
                            && (p[1] as usize) < by
                            && (p[2] as usize) < bz;
                        let w = if inside {
                            back[p[0] as usize + bx * (p[1] as usize + by * p[2] as usize)]
                        } else {
                            0.0
                        };
                        worst = worst.max((v - w).abs());
                    }
                }
            }
            assert!(
                nonzero > 100,
                "{sample_name} frame {l}: only {nonzero} voxels"
            );
            assert!(
                worst <= step * 1.0001,
                "{sample_name} frame {l}: differs by {worst} > one 8-bit step {step}"
            );
        }
        // The reference implementation reads a streamed frame, every value.
        let python = Path::new("/usr/bin/python3");
        let spec = format!(
            r#"{{"dims": [{nx}, {ny}, {nz}], "origin": {:?}, "density": "{}",
                "transmittance": "{}", "index_to_world": {:?}, "half": false}}"#,
            ma.index_origin,
            s(&dir.path().join("npy/density_000007.npy")),
            s(&dir.path().join("npy/attenuation_000007.npy")),
            grid_index_to_world(&ma.index_to_world, ma.index_origin),
        );
        let out = Command::new(python)
            .arg(root().join("vdbout/tools/check_vdb.py"))
            .arg(dir.path().join("vdb/frame_000007.vdb"))
            .arg(&spec)
            .output()
            .expect("/usr/bin/python3 (Debian python3-openvdb; .ci/run installs it)");
        assert!(
            out.status.success(),
            "{sample_name}: pyopenvdb check failed:\n{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        let v = Command::new("/usr/bin/nanovdb_validate")
            .arg("-v")
            .arg(dir.path().join("nvdb/frame_000007.nvdb"))
            .output()
            .expect("nanovdb_validate (Debian libnanovdb-tools; .ci/run installs it)");
        let text =
            String::from_utf8_lossy(&v.stdout).into_owned() + &String::from_utf8_lossy(&v.stderr);
        assert_eq!(text.matches(": passed").count(), 2, "{text}");
    }
}

#[test]
fn an_unknown_vdb_codec_is_a_usage_error() {
    let out = run(
        "cloudloop-play",
        &[
            "stream",
            "x.cloudloop",
            "--frames",
            "1",
            "--vdb-codec",
            "lz4",
        ],
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("lz4"));
}

#[test]
fn a_frame_file_never_overwrites_the_input_package() {
    let dir = tempdir();
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    // The package itself sits where frame 0 would be written.
    let pkg = out.join("frame_000000.vdb");
    run_ok(
        "cloudloop-bake",
        &[s(&sample("mantaflow-steady")), "-o", s(&pkg)],
    );
    let before = std::fs::read(&pkg).unwrap();
    let err = run_err(
        "cloudloop-play",
        &[
            "stream",
            s(&pkg),
            "--frames",
            "2",
            "--out",
            s(&out),
            "--format",
            "vdb",
        ],
    );
    // Refused before any work by the frame-folder check (the package has one of our names).
    assert!(
        err.contains("frame_000000.vdb") && err.contains("refusing to overwrite"),
        "{err}"
    );
    assert_eq!(std::fs::read(&pkg).unwrap(), before);
}

/// `loop --out --format vdb|nvdb` (issue 11): one file per frame of the period, exactly L of
/// them, and the reference tools read them: pyopenvdb checks every value of a loop frame against
/// the same loop's npy export, nanovdb_validate passes both grids of every NanoVDB frame.
#[test]
fn loop_frames_export_as_vdb_and_nanovdb() {
    let dir = tempdir();
    let pkg = dir.path().join("a.cloudloop");
    run_ok(
        "cloudloop-bake",
        &[s(&sample("mantaflow-steady")), "-o", s(&pkg), "-q"],
    );
    const L: usize = 60;
    for format in ["npy", "vdb", "nvdb"] {
        let out = dir.path().join(format);
        run_ok(
            "cloudloop-play",
            &[
                "loop",
                s(&pkg),
                "--length",
                &L.to_string(),
                "--out",
                s(&out),
                "--format",
                format,
            ],
        );
        let files = std::fs::read_dir(&out).unwrap().count();
        let per_frame = if format == "npy" { 2 } else { 1 };
        assert_eq!(files, L * per_frame, "{format}: one period of {L} frames");
    }
    let a = Package::open(&pkg).unwrap();
    let ma = a.meta();
    let [nx, ny, nz] = a.dims();
    for l in [0, 29, L - 1] {
        let spec = format!(
            r#"{{"dims": [{nx}, {ny}, {nz}], "origin": {:?}, "density": "{}",
                "transmittance": "{}", "index_to_world": {:?}, "half": false}}"#,
            ma.index_origin,
            s(&dir.path().join(format!("npy/density_{l:06}.npy"))),
            s(&dir.path().join(format!("npy/attenuation_{l:06}.npy"))),
            grid_index_to_world(&ma.index_to_world, ma.index_origin),
        );
        let out = Command::new("/usr/bin/python3")
            .arg(root().join("vdbout/tools/check_vdb.py"))
            .arg(dir.path().join(format!("vdb/frame_{l:06}.vdb")))
            .arg(&spec)
            .output()
            .expect("/usr/bin/python3 (Debian python3-openvdb; .ci/run installs it)");
        assert!(
            out.status.success(),
            "loop frame {l}: pyopenvdb check failed:\n{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    for l in 0..L {
        let v = Command::new("/usr/bin/nanovdb_validate")
            .arg("-v")
            .arg(dir.path().join(format!("nvdb/frame_{l:06}.nvdb")))
            .output()
            .expect("nanovdb_validate (Debian libnanovdb-tools; .ci/run installs it)");
        let text =
            String::from_utf8_lossy(&v.stdout).into_owned() + &String::from_utf8_lossy(&v.stderr);
        assert_eq!(
            text.matches(": passed").count(),
            2,
            "loop frame {l}: {text}"
        );
    }
}
