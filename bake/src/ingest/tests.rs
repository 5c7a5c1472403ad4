//! Unit tests of ingest internals. Whole-sequence behaviour (real Mantaflow samples, hand-made
//! VDB/npy/raw files, input expansion) is tested in `bake/tests/ingest.rs`.

use super::*;

fn sample(set: &str, file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../samples")
        .join(set)
        .join(file)
}

#[test]
fn natural_sort_orders_digit_runs_numerically() {
    let mut v: Vec<PathBuf> = [
        "b/frame_10.npy",
        "a/frame_2.npy",
        "frame_1.npy",
        "c/frame_2.npy",
    ]
    .iter()
    .map(PathBuf::from)
    .collect();
    sort_natural(&mut v);
    let got: Vec<_> = v.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    assert_eq!(
        got,
        [
            "frame_1.npy",
            "a/frame_2.npy",
            "c/frame_2.npy",
            "b/frame_10.npy"
        ]
    );
}

#[test]
fn guarded_turns_panics_into_errors_on_any_thread() {
    let ok = guard::guarded("lib", || 7);
    assert_eq!(ok, Ok(7));
    let err = guard::guarded("lib", || -> u32 { panic!("boom {}", 42) }).unwrap_err();
    assert!(err.contains("lib panicked: boom 42"), "{err}");
    assert!(err.contains("tests.rs"), "location recorded: {err}");
    // Inside rayon worker threads too, and the quiet flag is restored afterwards.
    let errs: Vec<String> = (0..8)
        .into_par_iter()
        .map(|i| {
            guard::guarded("lib", || -> () {
                let v: Vec<u8> = Vec::new();
                let _ = v[i]; // index out of bounds
            })
            .unwrap_err()
        })
        .collect();
    assert!(
        errs.iter().all(|e| e.contains("index out of bounds")),
        "{errs:?}"
    );
    // Outside guarded, panics still propagate normally.
    let outside = std::panic::catch_unwind(|| guard::guarded("lib", || 1).map(|_| panic!("x")));
    assert!(outside.is_err());
}

#[test]
fn descriptors_of_a_real_file() {
    let bytes = std::fs::read(sample("mantaflow-steady", "fluid_data_0060.vdb")).unwrap();
    let grids = vdb::parse_descriptors(&bytes).unwrap();
    let mut names: Vec<_> = grids.iter().map(|g| g.name.as_str()).collect();
    names.sort();
    assert_eq!(
        names,
        ["density", "flame", "shadow", "temperature", "velocity"]
    );
    let d = grids.iter().find(|g| g.name == "density").unwrap();
    assert_eq!(d.type_name, "Tree_float_5_4_3_HalfFloat");
    assert!(d.half);
    // The README: density bbox (1, 3, 1) -> (26, 29, 17), 3506 active voxels.
    assert_eq!(d.file_bbox, Some(([1, 3, 1], [26, 29, 17])));
    assert_eq!(d.file_voxel_count, Some(3506));
    let v = grids.iter().find(|g| g.name == "velocity").unwrap();
    assert_eq!(v.type_name, "Tree_vec3s_5_4_3_HalfFloat");
    let root = vdb::parse_root(&bytes, d, vdb::ValueWidth::F32).unwrap();
    assert_eq!(root.transform.map, "UniformScaleMap");
    assert_eq!(root.transform.voxel_size, [0.125; 3]);
    assert_eq!(root.transform.translation, [0.0; 3]);
    assert_eq!(root.background, 0.0);
    assert!(root.active_tiles.is_empty());
    assert_eq!(root.children, 1);
}

/// The plume README: `shadow` is 32x32x48 voxels of -1 stored as active 8^3 tiles, which vdb-rs
/// reports as 96 items at `VdbLevel::Node3`. Our reader must expand them to every voxel.
#[test]
fn leaf_sized_tiles_of_a_real_grid_fill_their_extent() {
    let path = sample("mantaflow-plume", "fluid_data_0038.vdb");
    let bytes = std::fs::read(&path).unwrap();
    let mut reader = vdb_rs::VdbReader::new(std::io::Cursor::new(&bytes[..])).unwrap();
    let g = reader.read_grid::<f32>("shadow").unwrap();
    let items: Vec<_> = g.iter().collect();
    assert_eq!(items.len(), 96);
    assert!(items
        .iter()
        .all(|(_, v, l)| *l == vdb_rs::VdbLevel::Node3 && *v == -1.0));

    let f = vdb::read_scalar_grid(&path, &bytes, "shadow").unwrap();
    let o = f.own.unwrap();
    assert_eq!(o.min, [0, 0, 0]);
    assert_eq!(o.dims, [32, 32, 48]);
    assert_eq!(o.data.len(), 49152);
    assert!(o.data.iter().all(|&v| v == -1.0));
    assert!(f.warnings.is_empty(), "{:?}", f.warnings); // metadata count/bbox agree
}

#[test]
fn empty_real_grid_reads_as_none() {
    let path = sample("mantaflow-plume", "fluid_data_0016.vdb");
    let bytes = std::fs::read(&path).unwrap();
    let f = vdb::read_scalar_grid(&path, &bytes, "flame").unwrap();
    assert!(f.own.is_none());
    assert!(f.warnings.is_empty(), "{:?}", f.warnings);
}

#[test]
fn header_parser_rejects_garbage_without_panicking() {
    assert!(vdb::parse_descriptors(b"")
        .unwrap_err()
        .contains("not an OpenVDB file"));
    assert!(vdb::parse_descriptors(b"hello world, no vdb")
        .unwrap_err()
        .contains("magic"));
    let bytes = std::fs::read(sample("mantaflow-plume", "fluid_data_0016.vdb")).unwrap();
    // Every prefix cut inside the header/descriptor region is an error, never a panic.
    for len in 0..600 {
        assert!(
            vdb::parse_descriptors(&bytes[..len]).is_err(),
            "prefix {len}"
        );
    }
    // Wrong version.
    let mut v = bytes.clone();
    v[8..12].copy_from_slice(&300u32.to_le_bytes());
    assert!(vdb::parse_descriptors(&v)
        .unwrap_err()
        .contains("version 300"));
}

#[test]
fn validate_reports_voxel_and_clamps() {
    let p = Path::new("f.raw");
    let dims = [2, 3, 4];
    let mut w = Vec::new();
    let mut d = vec![0.5f32; 24];
    d[1 + 2 * (2 + 3 * 3)] = f32::NAN; // (1, 2, 3)
    match validate_values(p, &mut d, dims, [10, 20, 30], false, &mut w) {
        Err(IngestError::NonFinite { voxel, .. }) => assert_eq!(voxel, [11, 22, 33]),
        other => panic!("{other:?}"),
    }
    let mut d = vec![0.0f32; 24];
    d[2 * 3] = -0.25; // (0, 0, 1)
    d[2 * 3 + 1] = -0.5; // (1, 0, 1)
    match validate_values(p, &mut d.clone(), dims, [0; 3], false, &mut w) {
        Err(IngestError::Negative { voxel, value, .. }) => {
            assert_eq!(voxel, [0, 0, 1]);
            assert_eq!(value, -0.25);
        }
        other => panic!("{other:?}"),
    }
    validate_values(p, &mut d, dims, [0; 3], true, &mut w).unwrap();
    assert!(d.iter().all(|&v| v == 0.0));
    assert_eq!(w.len(), 2, "{w:?}"); // one clamp warning, one all-zero warning
    assert!(w[0].contains("clamped 2 negative") && w[0].contains("f.raw"));
    assert!(w[1].contains("all zero"));
}
