//! The bounded bake (`staged`): byte-identical to the in-memory bake for every block size, on
//! raw and VDB sequences and on the f64 distance path; the spill cache removed on success, on
//! error and (for killed bakes) on the next bake.

use std::path::{Path, PathBuf};

use cloudloop_bake::ingest::{expand_inputs, RawSpec, RawType};
use cloudloop_bake::pipeline::{bake, bake_in_memory, BakeOptions, Silent};
use cloudloop_bake::staged::{
    bake_bounded, matrix_bytes, scan_bytes, spill::SCRATCH_BYTES, Budget,
};

const DIMS: [usize; 3] = [16, 12, 10];
const FRAME: u64 = 4 * 16 * 12 * 10;

fn raw_frame(t: usize) -> Vec<f32> {
    let a = std::f32::consts::TAU * t as f32 / 7.0;
    let mut v = Vec::new();
    for z in 0..DIMS[2] {
        for y in 0..DIMS[1] {
            for x in 0..DIMS[0] {
                let s = (0.4 * x as f32 + a).sin() * (0.3 * y as f32 - 0.5 * a).cos();
                v.push((0.5 + 0.4 * s - 0.02 * z as f32).max(0.0));
            }
        }
    }
    v
}

fn write_frames(dir: &Path, frames: &[Vec<f32>]) -> Vec<PathBuf> {
    frames
        .iter()
        .enumerate()
        .map(|(t, f)| {
            let p = dir.join(format!("f_{t:02}.raw"));
            let bytes: Vec<u8> = f.iter().flat_map(|v| v.to_le_bytes()).collect();
            std::fs::write(&p, bytes).unwrap();
            p
        })
        .collect()
}

fn options() -> BakeOptions {
    let mut o = BakeOptions {
        raw: Some(RawSpec {
            dims: DIMS,
            ty: RawType::F32,
        }),
        ..BakeOptions::default()
    };
    o.transition.interval = 2;
    o
}

fn budget(bytes: u64, tmp: &Path) -> Budget {
    Budget {
        bytes,
        what: "--memory".into(),
        tmp: Some(tmp.to_path_buf()),
    }
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Bakes `inputs` in memory and bounded with room for `rooms` frames each; all equal.
fn assert_identical(
    inputs: &[PathBuf],
    opts: &BakeOptions,
    frame: u64,
    rooms: &[u64],
) -> Vec<usize> {
    let dir = tempfile::tempdir().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let reference = dir.path().join("mem.cloudloop");
    let mem = bake_in_memory(inputs, &reference, opts, &Silent).unwrap();
    let want = std::fs::read(&reference).unwrap();
    let fixed = matrix_bytes(inputs.len())
        + SCRATCH_BYTES as u64
        + scan_bytes(inputs.len(), mem.dims, opts);
    let mut blocks = Vec::new();
    for &room in rooms {
        let out = dir.path().join("bounded.cloudloop");
        let s = bake_bounded(
            inputs,
            &out,
            opts,
            &budget(fixed + room * frame, tmp.path()),
            &Silent,
        )
        .unwrap();
        let m = s.memory.expect("a bounded bake reports its memory");
        blocks.push(m.block_frames);
        assert!(
            std::fs::read(&out).unwrap() == want,
            "room for {room} frames (blocks of {}): package differs from the in-memory bake",
            m.block_frames
        );
        assert_eq!(
            names(tmp.path()),
            Vec::<String>::new(),
            "spill cache left behind"
        );
    }
    // The budgets really gave different block sizes.
    assert!(blocks.windows(2).all(|w| w[0] < w[1]), "{blocks:?}");
    blocks
}

#[test]
fn bounded_raw_bakes_equal_the_in_memory_bake_for_every_block_size() {
    let dir = tempfile::tempdir().unwrap();
    let frames: Vec<Vec<f32>> = (0..40).map(raw_frame).collect();
    let inputs = write_frames(dir.path(), &frames);
    // 5 frames of room: one frame per block (the per-frame stage takes 3); 10: 3; 90: all 40.
    let blocks = assert_identical(&inputs, &options(), FRAME, &[5, 10, 29, 90]);
    assert_eq!(blocks, [1, 3, 13, 40]);
}

#[test]
fn bounded_bakes_of_huge_values_take_the_same_f64_path() {
    let dir = tempfile::tempdir().unwrap();
    let mut frames: Vec<Vec<f32>> = (0..12).map(raw_frame).collect();
    frames[5][100] = 3e30;
    let inputs = write_frames(dir.path(), &frames);
    assert_eq!(
        assert_identical(&inputs, &options(), FRAME, &[5, 8, 40]),
        [1, 2, 12]
    );
}

#[test]
fn bounded_vdb_bakes_equal_the_in_memory_bake() {
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("../samples/mantaflow-plume");
    let inputs = expand_inputs(&[sample.display().to_string()]).unwrap();
    let opts = BakeOptions::default();
    // The union box of the plume sample: 30 x 30 x 38 voxels; its largest file takes about
    // 4 frames, so the smallest budget has room for 6.
    let blocks = assert_identical(&inputs, &opts, 4 * 30 * 30 * 38, &[6, 11, 100]);
    assert_eq!(blocks, [1, 4, 45]);
}

#[test]
fn the_spill_cache_goes_on_error_and_after_a_killed_bake() {
    let dir = tempfile::tempdir().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let mut frames: Vec<Vec<f32>> = (0..12).map(raw_frame).collect();
    frames[9][3] = f32::NAN;
    let inputs = write_frames(dir.path(), &frames);
    let out = dir.path().join("c.cloudloop");
    let big = budget(1 << 30, tmp.path());
    let e = bake_bounded(&inputs, &out, &options(), &big, &Silent).unwrap_err();
    assert!(e.to_string().contains("f_09.raw"), "{e}");
    assert_eq!(names(tmp.path()), Vec::<String>::new());
    assert!(!out.exists());

    // A cache of a bake that was killed (its pid is gone) is removed by the next bake; one of
    // a live process (this one's parent) is left alone.
    frames[9][3] = 0.5;
    let inputs = write_frames(dir.path(), &frames);
    let dead = format!(
        ".c.cloudloop.spill.tmp-{}",
        cloudloop_format::testing::dead_pid()
    );
    let live = format!(
        ".c.cloudloop.spill.tmp-{}",
        std::os::unix::process::parent_id()
    );
    std::fs::write(tmp.path().join(&dead), b"old frames").unwrap();
    // The column depths of --extinction auto are such a temporary file too.
    let dead_depths = format!(
        ".c.cloudloop.depths.tmp-{}",
        cloudloop_format::testing::dead_pid()
    );
    std::fs::write(tmp.path().join(&dead_depths), b"old depths").unwrap();
    std::fs::write(tmp.path().join(&live), b"running").unwrap();
    bake_bounded(&inputs, &out, &options(), &big, &Silent).unwrap();
    assert_eq!(names(tmp.path()), vec![live]);
    assert!(out.exists());
}

#[test]
fn without_a_budget_small_inputs_bake_in_memory_and_tmp_chooses_the_bounded_bake() {
    let dir = tempfile::tempdir().unwrap();
    let frames: Vec<Vec<f32>> = (0..8).map(raw_frame).collect();
    let inputs = write_frames(dir.path(), &frames);
    let out = dir.path().join("c.cloudloop");
    let s = bake(&inputs, &out, &options(), &Silent).unwrap();
    assert!(s.memory.is_none());
    let mut opts = options();
    opts.resources.tmp = Some(dir.path().to_path_buf());
    let s = bake(&inputs, &out, &opts, &Silent).unwrap();
    assert!(s.memory.is_some());
}
