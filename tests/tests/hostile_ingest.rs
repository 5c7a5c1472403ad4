//! Hostile use, round two, at the ingest and format level (issue 16): double-precision VDB
//! grids, Fortran-order `.npy`, non-zero VDB backgrounds, densities that overflow f32 sums, a
//! union box beyond the machine's memory, special files named as frames, crafted channel
//! scales and distance matrices behind recomputed checksums, and `cloudloop-bench` on closed
//! or full stdout. Each runs the binaries as a user would.

#[allow(dead_code)]
#[path = "../../fuzz/src/lib.rs"]
mod harness;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use cloudloop_format::Package;
use cloudloop_tests::*;

const BAKE: &str = "cloudloop-bake";
const PLAY: &str = "cloudloop-play";

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// An .npy v1.0 file of little-endian f32 in Fortran order: shape (nz, ny, nx) as np.load
/// returns it, elements stored with the first axis (z) fastest.
fn npy_f32_fortran(dims: [usize; 3], data: &[f32]) -> Vec<u8> {
    let c = npy_f32(dims, data);
    let header_end = 10 + u16::from_le_bytes([c[8], c[9]]) as usize;
    let header = String::from_utf8(c[10..header_end].to_vec())
        .unwrap()
        .replace("'fortran_order': False", "'fortran_order': True ");
    let mut out = c[..10].to_vec();
    out.extend(header.as_bytes());
    let [nx, ny, nz] = dims;
    for x in 0..nx {
        for y in 0..ny {
            for z in 0..nz {
                out.extend(data[x + nx * (y + ny * z)].to_le_bytes());
            }
        }
    }
    out
}

const DIMS: [usize; 3] = [6, 5, 4];

/// Frame t: a blob that moves along x and is not symmetric in any axis.
fn frame(t: usize) -> Vec<f32> {
    let mut v = Vec::new();
    for z in 0..DIMS[2] {
        for y in 0..DIMS[1] {
            for x in 0..DIMS[0] {
                let d = (x as f32 - (t % 6) as f32).abs() + 0.7 * y as f32 + 0.3 * z as f32;
                v.push(0.05 + 1.0 / (1.0 + d));
            }
        }
    }
    v
}

fn write_frames(dir: &Path, n: usize, enc: impl Fn([usize; 3], &[f32]) -> Vec<u8>) {
    std::fs::create_dir_all(dir).unwrap();
    for t in 0..n {
        std::fs::write(dir.join(format!("f_{t:03}.npy")), enc(DIMS, &frame(t))).unwrap();
    }
}

fn bake(frames: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec![s(frames), "-o", s(out), "--interval", "2", "--quiet"];
    args.extend(extra);
    run_ok(BAKE, &args);
}

#[test]
fn fortran_order_npy_bakes_like_c_order() {
    let dir = tempdir();
    let (c, f) = (dir.path().join("c"), dir.path().join("f"));
    write_frames(&c, 12, npy_f32);
    write_frames(&f, 12, npy_f32_fortran);
    let (pc, pf) = (
        dir.path().join("c.cloudloop"),
        dir.path().join("f.cloudloop"),
    );
    bake(&c, &pc, &[]);
    bake(&f, &pf, &[]);
    let (a, b) = (Package::open(&pc).unwrap(), Package::open(&pf).unwrap());
    assert_eq!(a.meta().dims, b.meta().dims);
    assert_eq!(a.distances(), b.distances());
    let mut dec = cloudloop_format::Decoder::new().unwrap();
    let (mut x, mut y) = (vec![0u8; a.plane_len(0)], vec![0u8; b.plane_len(0)]);
    for fr in 0..12 {
        a.decode_plane(&mut dec, fr, 0, &mut x).unwrap();
        b.decode_plane(&mut dec, fr, 0, &mut y).unwrap();
        assert_eq!(x, y, "frame {fr}");
    }
}

#[test]
fn huge_densities_bake_with_finite_distances() {
    let dir = tempdir();
    let frames = dir.path().join("in");
    std::fs::create_dir_all(&frames).unwrap();
    for t in 0..12 {
        let mut v = frame(t);
        v[t] = 3e38;
        std::fs::write(frames.join(format!("f_{t:03}.npy")), npy_f32(DIMS, &v)).unwrap();
    }
    let out = dir.path().join("big.cloudloop");
    bake(&frames, &out, &[]);
    let p = Package::open(&out).unwrap();
    assert!(p.distances().iter().all(|d| d.is_finite() && *d >= 0.0));
    assert!(p.distance(0, 1) > 1e76);
    let v = run_ok(PLAY, &["verify", s(&out)]);
    assert!(v.contains("intact"), "{v}");
}

#[test]
fn double_grid_fixture_bakes_and_nonzero_background_is_refused() {
    let dir = tempdir();
    let data = root().join("bake/tests/data");
    let fixture = data.join("double_density.vdb");
    let frames = dir.path().join("in");
    std::fs::create_dir_all(&frames).unwrap();
    for t in 0..4 {
        let src = if t % 2 == 0 {
            fixture.clone()
        } else {
            data.join("double_density_b.vdb")
        };
        std::fs::copy(&src, frames.join(format!("d_{t:02}.vdb"))).unwrap();
    }
    let out = dir.path().join("d.cloudloop");
    run_ok(
        BAKE,
        &[s(&frames), "-o", s(&out), "--interval", "1", "--quiet"],
    );
    let p = Package::open(&out).unwrap();
    assert_eq!(p.meta().dims, [27, 8, 9]);
    assert_eq!(p.meta().index_origin, [-3, 0, 0]);
    // A background patched to 0.5 (the f64 after the root header's buffer count): refused.
    let mut b = std::fs::read(&fixture).unwrap();
    let mut header = 1u32.to_le_bytes().to_vec();
    header.extend(0f64.to_le_bytes());
    header.extend(1u32.to_le_bytes());
    header.extend(2u32.to_le_bytes());
    let at = b.windows(header.len()).position(|w| w == header).unwrap();
    b[at + 4..at + 12].copy_from_slice(&0.5f64.to_le_bytes());
    std::fs::write(frames.join("d_02.vdb"), b).unwrap();
    let e = run_err(BAKE, &[s(&frames), "-o", s(&out), "--interval", "1"]);
    assert!(
        e.contains("d_02.vdb") && e.contains("background value 0.5"),
        "{e}"
    );
    assert!(
        Package::open(&out).is_ok(),
        "the earlier package is untouched"
    );
}

#[test]
fn union_box_beyond_the_memory_limit_is_refused_up_front() {
    let dir = tempdir();
    let frames = dir.path().join("in");
    std::fs::create_dir_all(&frames).unwrap();
    let plume = sample("mantaflow-plume");
    let mut names: Vec<PathBuf> = std::fs::read_dir(&plume)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "vdb"))
        .collect();
    names.sort();
    for p in &names[..6] {
        std::fs::copy(p, frames.join(p.file_name().unwrap())).unwrap();
    }
    let out = dir.path().join("u.cloudloop");
    let output = Command::new(bin(BAKE))
        .args([s(&frames), "-o", s(&out), "--interval", "1"])
        .env("CLOUDLOOP_MEMORY_LIMIT", "64K")
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{e}");
    assert!(e.contains("the union of the frames' active boxes"), "{e}");
    assert!(e.contains("CLOUDLOOP_MEMORY_LIMIT is 65536 bytes"), "{e}");
    assert!(e.contains("stretches the box most"), "{e}");
    assert!(
        e.contains("--memory BYTES bakes it in bounded memory"),
        "{e}"
    );
    assert!(!out.exists());
    let output = Command::new(bin(BAKE))
        .args([s(&frames), "-o", s(&out), "--interval", "1"])
        .env("CLOUDLOOP_MEMORY_LIMIT", "lots")
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&output.stderr);
    assert!(
        e.contains("CLOUDLOOP_MEMORY_LIMIT=\"lots\" is not a byte count"),
        "{e}"
    );
}

#[test]
fn crafted_scales_and_distances_behind_recomputed_checksums() {
    let dir = tempdir();
    let frames = dir.path().join("in");
    write_frames(&frames, 12, npy_f32);
    let pkg = dir.path().join("p.cloudloop");
    bake(&frames, &pkg, &[]);
    let bytes = std::fs::read(&pkg).unwrap();
    let p = Package::open(&pkg).unwrap();
    let find = |k: &[u8; 4]| *p.sections().iter().find(|s| s.kind == *k).unwrap();
    let (meta, dist) = (find(b"META"), find(b"DIST"));
    let n = p.frames();
    drop(p);
    // The attenuation scale (1/255 for 8 bits) set to 1e30.
    let body = &bytes[meta.offset as usize..(meta.offset + meta.length) as usize];
    let att = (1.0f32 / 255.0).to_le_bytes();
    let hits: Vec<usize> = (0..body.len() - 3)
        .filter(|&i| body[i..i + 4] == att)
        .collect();
    assert_eq!(hits.len(), 1);
    let mut b = bytes.clone();
    let at = meta.offset as usize + hits[0];
    b[at..at + 4].copy_from_slice(&1e30f32.to_le_bytes());
    let crafted = dir.path().join("scale.cloudloop");
    std::fs::write(&crafted, harness::fix_checksums(&b).unwrap()).unwrap();
    for cmd in ["inspect", "verify"] {
        let e = run_err(PLAY, &[cmd, s(&crafted)]);
        assert!(e.contains(&format!("META at byte {}", meta.offset)), "{e}");
        assert!(
            e.contains("attenuation is a transmittance in [0, 1]"),
            "{e}"
        );
    }
    // NaN in D[0][1] and D[1][0]: opens (inspect works), verify reports it, exit 1.
    let mut b = bytes.clone();
    for (i, j) in [(0, 1), (1, 0)] {
        let at = dist.offset as usize + (i * n + j) * 8;
        b[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
    }
    let crafted = dir.path().join("nan.cloudloop");
    std::fs::write(&crafted, harness::fix_checksums(&b).unwrap()).unwrap();
    run_ok(PLAY, &["inspect", s(&crafted)]);
    let out = run(PLAY, &["verify", s(&crafted)]);
    let t = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(t.contains("D[0][1] = NaN is not a finite number"), "{t}");
}

#[test]
fn special_files_as_frames_say_what_they_are() {
    let dir = tempdir();
    let frames = dir.path().join("in");
    write_frames(&frames, 12, npy_f32);
    let fifo = frames.join("f_005.npy");
    std::fs::remove_file(&fifo).unwrap();
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let out = dir.path().join("x.cloudloop");
    for input in [s(&frames).to_owned(), format!("{}/f_*.npy", s(&frames))] {
        let e = run_err(BAKE, &[&input, "-o", s(&out), "--interval", "2"]);
        assert!(e.contains("f_005.npy") && e.contains("FIFO"), "{e}");
        assert!(
            !e.contains("dangling") && !e.contains("no such file"),
            "{e}"
        );
    }
    let e = run_err(BAKE, &[s(&fifo), "-o", s(&out)]);
    assert!(e.contains("FIFO") && !e.contains("dangling"), "{e}");
}

/// The write end of a pipe whose reader has exited.
fn closed_pipe() -> std::process::ChildStdin {
    let mut reader = Command::new("true").stdin(Stdio::piped()).spawn().unwrap();
    let w = reader.stdin.take().unwrap();
    reader.wait().unwrap();
    w
}

#[test]
fn bench_output_to_a_closed_or_full_stdout_does_not_panic() {
    let out = Command::new(bin("cloudloop-bench"))
        .arg("--help")
        .stdout(closed_pipe())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    if let Ok(full) = std::fs::File::options().write(true).open("/dev/full") {
        let out = Command::new(bin("cloudloop-bench"))
            .arg("--help")
            .stdout(full)
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{e}");
        assert!(
            e.contains("cannot write to stdout") && !e.contains("panicked"),
            "{e}"
        );
    }
    let out = Command::new(bin("cloudloop-bench"))
        .arg("--bogus")
        .stdout(Stdio::null())
        .stderr(closed_pipe())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}
