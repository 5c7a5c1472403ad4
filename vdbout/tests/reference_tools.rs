//! Files written by this crate, read back by the reference implementation: `pyopenvdb`
//! (Debian `python3-openvdb`), `vdb_print` (`libopenvdb-tools`), `nanovdb_validate`,
//! `nanovdb_print` and `nanovdb_convert` (`libnanovdb-tools`). `.ci/run` installs them; a
//! missing tool fails the test with the package to install.
//!
//! Every value is checked: `tools/check_vdb.py` compares each grid of a `.vdb` with the dense
//! frame, and a `.nvdb` is converted back to `.vdb` by `nanovdb_convert` and checked the same way.

use std::path::{Path, PathBuf};
use std::process::Command;

use cloudloop_vdbout::{write_nvdb, write_vdb, Frame, VdbCodec, VdbOptions};

struct Case {
    name: &'static str,
    dims: [usize; 3],
    origin: [i32; 3],
    /// Row-major `world = A · (i, j, k, 1)` of the grid index (`p + origin`).
    index_to_world: [[f64; 4]; 4],
    /// Density at package voxel (x, y, z); ≤ 0 is inactive.
    density: fn(usize, usize, usize) -> f32,
}

fn cases() -> Vec<Case> {
    vec![
        Case {
            name: "sphere",
            dims: [40, 30, 20],
            origin: [-5, 3, 100],
            index_to_world: st([0.5; 3], [1.0, 0.0, -2.0]),
            density: |x, y, z| {
                let r2 = ((x as f32 - 20.0).powi(2)
                    + (y as f32 - 15.0).powi(2)
                    + (z as f32 - 10.0).powi(2))
                    / 81.0;
                (1.0 - r2).max(0.0)
            },
        },
        Case {
            // Spans two upper nodes in x and z (boundaries at x = -4096, z = 4096) with a
            // non-uniform scale: checks root order and the ScaleTranslateMap.
            name: "straddle",
            dims: [21, 9, 13],
            origin: [-4106, -4, 4090],
            index_to_world: st([0.25, 0.5, 2.0], [-3.0, 7.5, 0.125]),
            density: |x, y, z| {
                if (x * 7 + y * 3 + z * 5) % 4 == 0 {
                    0.0
                } else {
                    ((x + 2 * y + 3 * z) % 17) as f32 / 16.0 + 1e-3
                }
            },
        },
        Case {
            // Fully active leaves, aligned: no inactive voxel in any leaf.
            name: "full",
            dims: [16, 8, 8],
            origin: [0, 0, 0],
            index_to_world: st([1.0; 3], [0.0; 3]),
            density: |x, y, z| 0.25 + (x + y + z) as f32 * 0.01,
        },
        Case {
            name: "empty",
            dims: [8, 8, 8],
            origin: [3, 3, 3],
            index_to_world: st([1.0; 3], [0.0; 3]),
            density: |_, _, _| 0.0,
        },
        Case {
            // A rotated, sheared grid: OpenVDB's AffineMap, NanoVDB's general matrix.
            name: "affine",
            dims: [12, 10, 9],
            origin: [2, -7, 30],
            index_to_world: [
                [0.0, -0.5, 0.1, 4.0],
                [0.5, 0.0, 0.0, -1.0],
                [0.0, 0.2, 0.75, 2.5],
                [0.0, 0.0, 0.0, 1.0],
            ],
            density: |x, y, z| ((x * y + z) % 5) as f32 * 0.2,
        },
    ]
}

fn tool(name: &str, package: &str) -> PathBuf {
    let p = Path::new("/usr/bin").join(name);
    assert!(
        p.exists(),
        "{} is missing: install the Debian package {package} (.ci/run does)",
        p.display()
    );
    p
}

fn run(cmd: &mut Command) -> String {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "{cmd:?} failed ({}):\n{text}",
        out.status
    );
    text
}

fn write_f32(path: &Path, v: &[f32]) {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(path, bytes).unwrap();
}

/// A diagonal grid transform: `world = scale ⊙ q + t`.
fn st(scale: [f64; 3], t: [f64; 3]) -> [[f64; 4]; 4] {
    let mut m = [[0.0; 4]; 4];
    for a in 0..3 {
        m[a][a] = scale[a];
        m[a][3] = t[a];
    }
    m[3][3] = 1.0;
    m
}

fn checker() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/check_vdb.py")
}

#[test]
fn reference_tools_read_every_grid_and_value() {
    let python = tool("python3", "python3");
    let vdb_print = tool("vdb_print", "libopenvdb-tools");
    let validate = tool("nanovdb_validate", "libnanovdb-tools");
    let nano_print = tool("nanovdb_print", "libnanovdb-tools");
    let convert = tool("nanovdb_convert", "libnanovdb-tools");
    let probe = Command::new(&python)
        .args(["-c", "import pyopenvdb"])
        .output();
    assert!(
        probe.map(|o| o.status.success()).unwrap_or(false),
        "/usr/bin/python3 cannot import pyopenvdb: install the Debian package python3-openvdb"
    );
    let dir = tempfile::tempdir().unwrap();
    for (ci, case) in cases().into_iter().enumerate() {
        let [nx, ny, nz] = case.dims;
        let n = nx * ny * nz;
        let mut density = vec![0.0f32; n];
        let mut trans = vec![0.0f32; n];
        // Every other case carries the third grid, sky_visibility.
        let with_sky = ci % 2 == 0;
        let mut sky = vec![0.0f32; n];
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let i = x + nx * (y + ny * z);
                    density[i] = (case.density)(x, y, z);
                    trans[i] = 0.2 + 0.8 * ((x * 31 + y * 17 + z * 7) % 101) as f32 / 100.0;
                    sky[i] = 0.1 + 0.9 * ((x * 7 + y * 29 + z * 13) % 97) as f32 / 96.0;
                }
            }
        }
        // The package's index_to_world maps p = q - origin: shift the grid's by the origin.
        let a = case.index_to_world;
        let mut m = a;
        for (r, row) in m.iter_mut().enumerate().take(3) {
            row[3] = a[r][3] + (0..3).map(|c| a[r][c] * case.origin[c] as f64).sum::<f64>();
        }
        let frame = Frame {
            dims: case.dims,
            index_origin: case.origin,
            index_to_world: m,
            density: &density,
            transmittance: &trans,
            sky_visibility: with_sky.then_some(&sky[..]),
        };
        let grids: &[&str] = if with_sky {
            &["density", "sun_transmittance", "sky_visibility"]
        } else {
            &["density", "sun_transmittance"]
        };
        let d = dir.path().join(format!("{}_density.f32", case.name));
        let t = dir.path().join(format!("{}_trans.f32", case.name));
        let s = dir.path().join(format!("{}_sky.f32", case.name));
        write_f32(&d, &density);
        write_f32(&t, &trans);
        write_f32(&s, &sky);
        let sky_spec = if with_sky {
            format!(r#", "sky": "{}""#, s.display())
        } else {
            String::new()
        };
        let active = density.iter().filter(|&&v| v > 0.0).count();
        let mut bbox: Option<([i32; 3], [i32; 3])> = None;
        for (i, _) in density.iter().enumerate().filter(|(_, &v)| v > 0.0) {
            let q = [
                (i % nx) as i32 + case.origin[0],
                (i / nx % ny) as i32 + case.origin[1],
                (i / (nx * ny)) as i32 + case.origin[2],
            ];
            let (lo, hi) = bbox.get_or_insert((q, q));
            for a in 0..3 {
                lo[a] = lo[a].min(q[a]);
                hi[a] = hi[a].max(q[a]);
            }
        }
        let spec = |half: bool| {
            format!(
                r#"{{"dims": {:?}, "origin": {:?}, "density": "{}", "transmittance": "{}"{},
                    "index_to_world": {:?}, "half": {}}}"#,
                case.dims,
                case.origin,
                d.display(),
                t.display(),
                sky_spec,
                case.index_to_world,
                if half { "true" } else { "false" }
            )
        };
        for (tag, opts) in [
            ("zip", VdbOptions::default()),
            (
                "none",
                VdbOptions {
                    half: false,
                    codec: VdbCodec::None,
                },
            ),
            (
                "half",
                VdbOptions {
                    half: true,
                    codec: VdbCodec::Zip,
                },
            ),
            (
                "half_none",
                VdbOptions {
                    half: true,
                    codec: VdbCodec::None,
                },
            ),
        ] {
            let path = dir.path().join(format!("{}_{tag}.vdb", case.name));
            let w = write_vdb(&path, &frame, opts).unwrap();
            assert_eq!(w.active_voxels, active as u64);
            let out = run(Command::new(&python)
                .arg(checker())
                .arg(&path)
                .arg(spec(opts.half)));
            assert!(out.starts_with("ok: "), "{out}");
            let listing = run(Command::new(&vdb_print).arg("-l").arg(&path));
            for grid in grids {
                assert!(listing.contains(&format!("Name: {grid}")), "{listing}");
            }
            let counts: Vec<usize> = field(&listing, "Number of active voxels:")
                .iter()
                .map(|v| v.replace(',', "").parse().unwrap())
                .collect();
            assert_eq!(counts, vec![active; grids.len()], "{listing}");
            if let Some((lo, hi)) = bbox {
                let want = format!("{lo:?} -> {hi:?}");
                let boxes = field(&listing, "Bounding box of active voxels:");
                assert_eq!(boxes, vec![want; grids.len()], "{listing}");
            }
            let a = case.index_to_world;
            let uniform =
                (0..3).all(|r| (0..3).all(|c| a[r][c] == if r == c { a[0][0] } else { 0.0 }));
            if uniform {
                let vs = field(&listing, "voxel size:");
                let want = a[0][0].to_string();
                assert_eq!(vs, vec![want; grids.len()], "{listing}");
            }
        }

        let nvdb = dir.path().join(format!("{}.nvdb", case.name));
        write_nvdb(&nvdb, &frame).unwrap();
        let v = run(Command::new(&validate).arg("-v").arg(&nvdb));
        assert_eq!(v.matches(": passed").count(), grids.len(), "{v}");
        assert!(!v.contains("failed"), "{v}");
        let p = run(Command::new(&nano_print).arg(&nvdb));
        let rows: Vec<&str> = p.lines().filter(|l| l.contains(" float ")).collect();
        assert_eq!(rows.len(), grids.len(), "{p}");
        for (row, grid) in rows.iter().zip(grids) {
            let cols: Vec<&str> = row.split_whitespace().collect();
            assert_eq!(cols[1], *grid, "{p}");
            assert!(cols.contains(&"FOG") && cols.contains(&"32.4.2"), "{p}");
            assert!(cols.contains(&active.to_string().as_str()), "{p}");
        }
        // Values: back to OpenVDB through NanoVDB's own converter, then checked voxel by voxel.
        let back = dir.path().join(format!("{}_from_nvdb.vdb", case.name));
        run(Command::new(&convert).arg(&nvdb).arg(&back));
        // nanovdb_convert of OpenVDB 10.0.1 drops the transpose of NanoVDB's 3x3 matrix
        // (`mat.transpose();` discards its result; fixed upstream in 11334b5e, OpenVDB 12.0.1),
        // so its OpenVDB grid has our linear part transposed. NanoVDB's own `Map::applyMap`
        // (what GPU readers use) reads the matrix as written; the transform of the `.vdb`
        // written directly is checked above.
        let a = case.index_to_world;
        let mut converted = a;
        for (r, row) in converted.iter_mut().enumerate().take(3) {
            for (c, v) in row.iter_mut().enumerate().take(3) {
                *v = a[c][r];
            }
        }
        let back_spec = spec(false).replace(&format!("{a:?}"), &format!("{converted:?}"));
        let out = run(Command::new(&python)
            .arg(checker())
            .arg(&back)
            .arg(back_spec));
        assert!(out.starts_with("ok: "), "{out}");
    }
}

/// The trimmed text after `label` on every line of `text` that contains it.
fn field(text: &str, label: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| l.split_once(label).map(|(_, v)| v.trim().to_owned()))
        .collect()
}
