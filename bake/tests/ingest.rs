//! Ingest integration tests: the real Mantaflow samples (checked against the per-frame numbers
//! pyopenvdb reported in their READMEs), hand-made OpenVDB / NumPy / raw files, input expansion
//! and the error paths.

use std::path::{Path, PathBuf};

use cloudloop_bake::ingest::{
    expand_inputs, load_sequence, source_hash, IngestError, IngestOptions, RawSpec, RawType,
    Sequence,
};

fn samples(set: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../samples")
        .join(set)
}

// ---------------------------------------------------------------------------------------------
// Real samples vs. README tables
// ---------------------------------------------------------------------------------------------

/// One row of a README per-frame table.
#[derive(Debug)]
struct Row {
    file: String,
    active: usize,
    lo: [i32; 3],
    hi: [i32; 3],
    min: f64,
    max: f64,
    sum: Option<f64>,
}

fn parse_triple(s: &str) -> [i32; 3] {
    let v: Vec<i32> = s
        .trim()
        .trim_start_matches('(')
        .trim_end_matches(')')
        .split(',')
        .map(|t| t.trim().parse().unwrap())
        .collect();
    [v[0], v[1], v[2]]
}

/// Rows `| fluid_data_NNNN.vdb | bytes | active | (x, y, z) -> (x, y, z) | min | max | [sum |]`.
fn readme_rows(set: &str) -> Vec<Row> {
    let text = std::fs::read_to_string(samples(set).join("README.md")).unwrap();
    text.lines()
        .filter(|l| l.starts_with("| fluid_data_"))
        .map(|l| {
            let c: Vec<&str> = l
                .split('|')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .collect();
            let (lo, hi) = c[3].split_once("->").unwrap();
            Row {
                file: c[0].to_owned(),
                active: c[2].parse().unwrap(),
                lo: parse_triple(lo),
                hi: parse_triple(hi),
                min: c[4].parse().unwrap(),
                max: c[5].parse().unwrap(),
                sum: c.get(6).map(|s| s.parse().unwrap()),
            }
        })
        .collect()
}

struct Stats {
    nonzero: usize,
    lo: [i32; 3],
    hi: [i32; 3],
    min: f64,
    max: f64,
    sum: f64,
}

/// Statistics of the nonzero voxels of a dense frame, in grid index coordinates.
fn stats(seq: &Sequence, frame: &[f32]) -> Stats {
    let [nx, ny, nz] = seq.dims;
    let mut s = Stats {
        nonzero: 0,
        lo: [i32::MAX; 3],
        hi: [i32::MIN; 3],
        min: f64::INFINITY,
        max: f64::NEG_INFINITY,
        sum: 0.0,
    };
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let v = frame[x + nx * (y + ny * z)] as f64;
                if v != 0.0 {
                    s.nonzero += 1;
                    let c = [x as i32, y as i32, z as i32];
                    for (a, &ca) in c.iter().enumerate() {
                        let g = seq.index_origin[a] + ca;
                        s.lo[a] = s.lo[a].min(g);
                        s.hi[a] = s.hi[a].max(g);
                    }
                    s.min = s.min.min(v);
                    s.max = s.max.max(v);
                    s.sum += v;
                }
            }
        }
    }
    s
}

fn rel_close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs()
}

/// Checks every frame of a sample against its README row, the union box against the union of
/// the README boxes, the voxel size, and the source hashes against the files.
fn check_sample(set: &str, expected_frames: usize, voxel: f64) -> Sequence {
    let rows = readme_rows(set);
    assert_eq!(rows.len(), expected_frames, "README table rows");
    let paths = expand_inputs(&[samples(set).to_string_lossy().into_owned()]).unwrap();
    let names: Vec<String> = paths
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    let readme_names: Vec<&str> = rows.iter().map(|r| r.file.as_str()).collect();
    assert_eq!(
        names, readme_names,
        "folder expansion: frames only, in natural order"
    );

    let seq = load_sequence(&paths, &IngestOptions::default()).unwrap();
    assert_eq!(seq.frames.len(), expected_frames);
    assert!(
        seq.voxel_size.iter().all(|&v| rel_close(v, voxel, 1e-6)),
        "voxel size {:?}, want {voxel}",
        seq.voxel_size
    );
    // Mantaflow writes a UniformScaleMap (no translation) and background 0.
    assert_eq!((seq.translation, seq.background), ([0.0; 3], 0.0));
    assert!(seq.warnings.is_empty(), "{:?}", seq.warnings);

    let mut lo = [i32::MAX; 3];
    let mut hi = [i32::MIN; 3];
    for r in &rows {
        for a in 0..3 {
            lo[a] = lo[a].min(r.lo[a]);
            hi[a] = hi[a].max(r.hi[a]);
        }
    }
    assert_eq!(seq.union_box, Some((lo, hi)));
    assert_eq!(seq.index_origin, lo);
    assert_eq!(seq.dims, [0, 1, 2].map(|a| (hi[a] - lo[a] + 1) as usize));

    for (i, (row, frame)) in rows.iter().zip(&seq.frames).enumerate() {
        assert_eq!(frame.len(), seq.dims.iter().product::<usize>());
        let s = stats(&seq, frame);
        assert_eq!(s.nonzero, row.active, "{}: active voxels", row.file);
        assert_eq!((s.lo, s.hi), (row.lo, row.hi), "{}: bbox", row.file);
        // The README prints 4 significant digits.
        assert!(
            rel_close(s.min, row.min, 1e-3),
            "{}: min {} vs {}",
            row.file,
            s.min,
            row.min
        );
        assert!(
            rel_close(s.max, row.max, 1e-3),
            "{}: max {} vs {}",
            row.file,
            s.max,
            row.max
        );
        if let Some(sum) = row.sum {
            assert!(
                rel_close(s.sum, sum, 1e-3),
                "{}: sum {} vs {}",
                row.file,
                s.sum,
                sum
            );
        }
        let bytes = std::fs::read(&paths[i]).unwrap();
        assert_eq!(seq.sources[i].name, row.file);
        assert_eq!(seq.sources[i].hash, source_hash(&bytes));
    }
    seq
}

/// Sum of squared differences over the union box (eq. 1 of the paper), in f64.
fn dist(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| {
            let d = x as f64 - y as f64;
            d * d
        })
        .sum()
}

/// mantaflow-steady: BLOSC, half precision, 60 frames of a 32x32x48 domain.
#[test]
fn mantaflow_steady_matches_readme() {
    let seq = check_sample("mantaflow-steady", 60, 0.125);
    // The README's stated union box and shape.
    assert_eq!(seq.union_box, Some(([1, 1, 1], [28, 30, 18])));
    assert_eq!(seq.dims, [28, 30, 18]);

    // The README's distance-matrix statistics: D_ij over the union box, which checks that the
    // frames are placed consistently in the union box, not only each on its own.
    let n = seq.frames.len();
    let mut d = vec![0.0f64; n * n];
    for i in 0..n {
        for j in i + 1..n {
            let v = dist(&seq.frames[i], &seq.frames[j]);
            d[i * n + j] = v;
            d[j * n + i] = v;
        }
    }
    let off: Vec<f64> = (0..n * n)
        .filter(|k| k / n != k % n)
        .map(|k| d[k])
        .collect();
    let mean = off.iter().sum::<f64>() / off.len() as f64;
    let adjacent = (0..n - 1).map(|i| d[i * n + i + 1]).sum::<f64>() / (n - 1) as f64;
    let min = off.iter().cloned().fold(f64::INFINITY, f64::min);
    let max = off.iter().cloned().fold(0.0, f64::max);
    assert!(rel_close(mean, 536.8900, 1e-5), "mean D {mean}");
    assert!(
        rel_close(adjacent, 67.8775, 1e-5),
        "mean adjacent D {adjacent}"
    );
    assert!(rel_close(min, 61.2690, 1e-5), "min D {min}");
    assert!(rel_close(max, 881.0552, 1e-5), "max D {max}");
    let loopable = (0..n)
        .filter(|&i| (0..n).any(|j| i.abs_diff(j) >= 10 && d[i * n + j] <= 2.0 * adjacent))
        .count();
    assert_eq!(loopable, 30, "README: 30 of 60 frames loopable");
}

/// mantaflow-plume: ZIP (fog grids stored uncompressed), full float, 45 frames.
#[test]
fn mantaflow_plume_matches_readme() {
    let seq = check_sample("mantaflow-plume", 45, 0.125);
    assert_eq!(seq.union_box, Some(([1, 1, 1], [30, 30, 38])));
    // The README's vdb-rs check on fluid_data_0040.vdb: sum = 1999.905333.
    let i = seq
        .sources
        .iter()
        .position(|s| s.name == "fluid_data_0040.vdb")
        .unwrap();
    let sum: f64 = seq.frames[i].iter().map(|&v| v as f64).sum();
    assert!(rel_close(sum, 1999.905333, 1e-8), "sum {sum}");
}

/// mantaflow-cumulus: the steady scene at a finer resolution (53x53x80, voxel 0.075), BLOSC,
/// half precision, 60 frames.
#[test]
fn mantaflow_cumulus_matches_readme() {
    let seq = check_sample("mantaflow-cumulus", 60, 0.075);
    assert_eq!(
        seq.dims,
        [46, 51, 29],
        "the union box of the README's frame boxes"
    );
}

fn one(path: &Path, grid: &str) -> Result<Sequence, IngestError> {
    let opts = IngestOptions {
        grid: grid.to_owned(),
        ..IngestOptions::default()
    };
    load_sequence(&[path.to_path_buf()], &opts)
}

#[test]
fn real_files_wrong_or_missing_grids() {
    let p = samples("mantaflow-plume").join("fluid_data_0038.vdb");
    match one(&p, "velocity") {
        Err(e @ IngestError::NotFloatGrid { .. }) => {
            let m = e.to_string();
            assert!(
                m.contains("fluid_data_0038.vdb") && m.contains("Tree_vec3s_5_4_3"),
                "{m}"
            );
        }
        other => panic!("{other:?}"),
    }
    match one(&p, "smoke") {
        Err(e @ IngestError::MissingGrid { .. }) => {
            let m = e.to_string();
            assert!(
                m.contains("fluid_data_0038.vdb") && m.contains("'smoke'"),
                "{m}"
            );
            assert!(
                m.contains("density, flame, shadow, temperature, velocity"),
                "{m}"
            );
        }
        other => panic!("{other:?}"),
    }
    // shadow is -1 everywhere: refused, or clamped to an all-zero frame with warnings.
    match one(&p, "shadow") {
        Err(IngestError::Negative { voxel, value, .. }) => {
            assert_eq!((voxel, value), ([0, 0, 0], -1.0));
        }
        other => panic!("{other:?}"),
    }
    let opts = IngestOptions {
        grid: "shadow".to_owned(),
        clamp: true,
        ..IngestOptions::default()
    };
    let seq = load_sequence(std::slice::from_ref(&p), &opts).unwrap();
    assert_eq!(seq.dims, [32, 32, 48]);
    assert!(seq.frames[0].iter().all(|&v| v == 0.0));
    assert_eq!(seq.warnings.len(), 2, "{:?}", seq.warnings);
    assert!(seq.warnings[0].contains("clamped 49152 negative"));
    // flame is empty in every frame.
    let paths: Vec<PathBuf> = ["fluid_data_0038.vdb", "fluid_data_0039.vdb"]
        .iter()
        .map(|f| samples("mantaflow-plume").join(f))
        .collect();
    let opts = IngestOptions {
        grid: "flame".to_owned(),
        ..IngestOptions::default()
    };
    match load_sequence(&paths, &opts) {
        Err(e @ IngestError::AllEmpty { .. }) => assert!(e.to_string().contains("'flame'")),
        other => panic!("{other:?}"),
    }
}

/// Deterministic pseudo-random bytes (64-bit LCG, high bits).
fn noise(seed: u64, n: usize) -> Vec<u8> {
    let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (s >> 56) as u8
        })
        .collect()
}

#[test]
fn truncated_and_random_vdb_files_are_clean_errors() {
    let dir = tempfile::tempdir().unwrap();
    for (set, file) in [
        ("mantaflow-steady", "fluid_data_0060.vdb"), // BLOSC, half
        ("mantaflow-plume", "fluid_data_0016.vdb"),  // ZIP / uncompressed fog grids
    ] {
        let bytes = std::fs::read(samples(set).join(file)).unwrap();
        let n = bytes.len();
        let mut cuts: Vec<usize> = vec![0, 1, 7, 8, 12, 30, 61, 100, 300, 1000, n - 1, n - 2];
        cuts.extend((1..48).map(|k| k * n / 48));
        for cut in cuts {
            let p = dir.path().join(format!("cut_{cut}.vdb"));
            std::fs::write(&p, &bytes[..cut]).unwrap();
            match one(&p, "density") {
                Err(e @ IngestError::Vdb { .. }) => {
                    assert!(e.to_string().contains(&format!("cut_{cut}.vdb")), "{e}");
                }
                other => panic!("{set} cut at {cut}: {other:?}"),
            }
        }
        // A valid header (magic + version) followed by noise.
        for seed in 0..16 {
            let mut b = bytes[..12].to_vec();
            b.extend(noise(seed, 4096));
            let p = dir.path().join(format!("header_noise_{seed}.vdb"));
            std::fs::write(&p, &b).unwrap();
            assert!(matches!(one(&p, "density"), Err(IngestError::Vdb { .. })));
        }
    }
    for seed in 0..8 {
        let p = dir.path().join(format!("random_{seed}.vdb"));
        std::fs::write(&p, noise(100 + seed, 10_000)).unwrap();
        match one(&p, "density") {
            Err(e @ IngestError::Vdb { .. }) => {
                assert!(e.to_string().contains("not an OpenVDB file"), "{e}")
            }
            other => panic!("{other:?}"),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Hand-made OpenVDB files
// ---------------------------------------------------------------------------------------------

/// A minimal OpenVDB writer (file version 224, float 5-4-3 tree, uncompressed or with Blosc's
/// "stored uncompressed" blocks) for tests: voxels, 8^3 tiles (in Node4), 128^3 tiles (in Node5),
/// root tiles, optional metadata, UniformScale(Translate)Map.
mod vdbw {
    use std::collections::BTreeMap;

    pub struct Grid {
        pub name: String,
        pub type_name: String,
        pub voxel_size: f64,
        pub translation: Option<[f64; 3]>,
        pub background: f32,
        pub voxels: Vec<([i32; 3], f32)>,
        pub tiles8: Vec<([i32; 3], f32)>,
        pub tiles128: Vec<([i32; 3], f32)>,
        pub root_tiles: Vec<([i32; 3], f32, bool)>,
        pub meta_bbox: Option<([i32; 3], [i32; 3])>,
        pub meta_count: Option<i64>,
        /// Write value blocks as Blosc-flagged "stored" blocks (negative byte count + raw data).
        pub blosc_stored: bool,
        /// Corrupt: declare one value fewer in every leaf block (only with `blosc_stored`).
        pub short_leaf: bool,
    }

    impl Grid {
        pub fn float(name: &str) -> Grid {
            Grid {
                name: name.to_owned(),
                type_name: "Tree_float_5_4_3".to_owned(),
                voxel_size: 0.5,
                translation: None,
                background: 0.0,
                voxels: vec![],
                tiles8: vec![],
                tiles128: vec![],
                root_tiles: vec![],
                meta_bbox: None,
                meta_count: None,
                blosc_stored: false,
                short_leaf: false,
            }
        }
    }

    struct Leaf {
        mask: [u64; 8],
        vals: Vec<f32>,
    }
    struct N4 {
        child: [u64; 64],
        value: [u64; 64],
        vals: Vec<f32>,
        leaves: BTreeMap<u32, Leaf>,
    }
    struct N5 {
        child: Vec<u64>,
        value: Vec<u64>,
        vals: Vec<f32>,
        n4s: BTreeMap<u32, N4>,
    }

    fn set(bits: &mut [u64], i: u32) {
        bits[(i / 64) as usize] |= 1 << (i % 64);
    }
    /// Node origin of `c` for a node of `log2_extent`, and the child index of `c` in it.
    fn origin(c: [i32; 3], log2_extent: u32) -> [i32; 3] {
        c.map(|v| v.div_euclid(1 << log2_extent) << log2_extent)
    }
    fn offset(c: [i32; 3], node_origin: [i32; 3], child_log2: u32, log2_dim: u32) -> u32 {
        let l = [0, 1, 2].map(|a| ((c[a] - node_origin[a]) >> child_log2) as u32);
        (l[0] << (2 * log2_dim)) | (l[1] << log2_dim) | l[2]
    }

    fn n5_at(t: &mut BTreeMap<[i32; 3], N5>, c: [i32; 3]) -> &mut N5 {
        t.entry(origin(c, 12)).or_insert_with(|| N5 {
            child: vec![0; 512],
            value: vec![0; 512],
            vals: vec![0.0; 32768],
            n4s: BTreeMap::new(),
        })
    }
    fn n4_at(t: &mut BTreeMap<[i32; 3], N5>, c: [i32; 3]) -> &mut N4 {
        let o5 = origin(c, 12);
        let n5 = n5_at(t, c);
        let i = offset(c, o5, 7, 5);
        set(&mut n5.child, i);
        n5.n4s.entry(i).or_insert_with(|| N4 {
            child: [0; 64],
            value: [0; 64],
            vals: vec![0.0; 4096],
            leaves: BTreeMap::new(),
        })
    }

    fn string(out: &mut Vec<u8>, s: &str) {
        out.extend((s.len() as u32).to_le_bytes());
        out.extend(s.as_bytes());
    }
    fn values(out: &mut Vec<u8>, vals: &[f32], blosc: bool, short: bool) {
        out.push(6); // NoMaskAndAllVals
        let n = if short { vals.len() - 1 } else { vals.len() };
        if blosc {
            out.extend((-(n as i64) * 4).to_le_bytes());
        }
        for v in &vals[..n] {
            out.extend(v.to_le_bytes());
        }
    }
    fn words(out: &mut Vec<u8>, w: &[u64]) {
        for x in w {
            out.extend(x.to_le_bytes());
        }
    }
    fn meta_vec3i(out: &mut Vec<u8>, name: &str, v: [i32; 3]) {
        string(out, name);
        string(out, "vec3i");
        out.extend(12u32.to_le_bytes());
        for c in v {
            out.extend(c.to_le_bytes());
        }
    }

    fn grid_body(g: &Grid, out: &mut Vec<u8>, grid_pos: usize) -> (usize, usize) {
        let mut t: BTreeMap<[i32; 3], N5> = BTreeMap::new();
        for &(c, v) in &g.tiles128 {
            let o5 = origin(c, 12);
            let n5 = n5_at(&mut t, c);
            let i = offset(c, o5, 7, 5);
            set(&mut n5.value, i);
            n5.vals[i as usize] = v;
        }
        for &(c, v) in &g.tiles8 {
            let o4 = origin(c, 7);
            let n4 = n4_at(&mut t, c);
            let i = offset(c, o4, 3, 4);
            set(&mut n4.value, i);
            n4.vals[i as usize] = v;
        }
        for &(c, v) in &g.voxels {
            let o4 = origin(c, 7);
            let o3 = origin(c, 3);
            let n4 = n4_at(&mut t, c);
            let i = offset(c, o4, 3, 4);
            set(&mut n4.child, i);
            let leaf = n4.leaves.entry(i).or_insert_with(|| Leaf {
                mask: [0; 8],
                vals: vec![0.0; 512],
            });
            let j = offset(c, o3, 0, 3);
            set(&mut leaf.mask, j);
            leaf.vals[j as usize] = v;
        }

        assert_eq!(out.len(), grid_pos);
        out.extend((if g.blosc_stored { 0x4u32 } else { 0 }).to_le_bytes());
        let mut meta = Vec::new();
        let mut count = 0u32;
        if let Some((lo, hi)) = g.meta_bbox {
            meta_vec3i(&mut meta, "file_bbox_min", lo);
            meta_vec3i(&mut meta, "file_bbox_max", hi);
            count += 2;
        }
        if let Some(n) = g.meta_count {
            string(&mut meta, "file_voxel_count");
            string(&mut meta, "int64");
            meta.extend(8u32.to_le_bytes());
            meta.extend(n.to_le_bytes());
            count += 1;
        }
        string(&mut meta, "class");
        string(&mut meta, "string");
        string(&mut meta, "fog volume");
        count += 1;
        out.extend(count.to_le_bytes());
        out.extend(meta);

        let s = g.voxel_size;
        match g.translation {
            None => string(out, "UniformScaleMap"),
            Some(tr) => {
                string(out, "UniformScaleTranslateMap");
                for c in tr {
                    out.extend(c.to_le_bytes());
                }
            }
        }
        for v in [s, s, 1.0 / s, 1.0 / (s * s), 0.5 / s] {
            for _ in 0..3 {
                out.extend(v.to_le_bytes());
            }
        }

        out.extend(1u32.to_le_bytes());
        out.extend(g.background.to_le_bytes());
        out.extend((g.root_tiles.len() as u32).to_le_bytes());
        out.extend((t.len() as u32).to_le_bytes());
        for &(c, v, active) in &g.root_tiles {
            for x in c {
                out.extend(x.to_le_bytes());
            }
            out.extend(v.to_le_bytes());
            out.push(active as u8);
        }
        let blosc = g.blosc_stored;
        for (o, n5) in &t {
            for x in o {
                out.extend(x.to_le_bytes());
            }
            words(out, &n5.child);
            words(out, &n5.value);
            values(out, &n5.vals, blosc, false);
            for n4 in n5.n4s.values() {
                words(out, &n4.child);
                words(out, &n4.value);
                values(out, &n4.vals, blosc, false);
                for leaf in n4.leaves.values() {
                    words(out, &leaf.mask);
                }
            }
        }
        let block_pos = out.len();
        for n5 in t.values() {
            for n4 in n5.n4s.values() {
                for leaf in n4.leaves.values() {
                    words(out, &leaf.mask);
                    values(out, &leaf.vals, blosc, g.short_leaf);
                }
            }
        }
        (block_pos, out.len())
    }

    /// The bytes of a .vdb file holding `grids`.
    pub fn file(grids: &[Grid]) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend(0x5644_4220u64.to_le_bytes());
        out.extend(224u32.to_le_bytes());
        out.extend(10u32.to_le_bytes());
        out.extend(0u32.to_le_bytes());
        out.push(1);
        out.extend(b"00000000-0000-0000-0000-000000000000");
        out.extend(0u32.to_le_bytes());
        out.extend((grids.len() as u32).to_le_bytes());
        for g in grids {
            string(&mut out, &g.name);
            string(&mut out, &g.type_name);
            string(&mut out, "");
            let slots = out.len();
            out.extend([0u8; 24]);
            let grid_pos = out.len();
            let (block_pos, end_pos) = grid_body(g, &mut out, grid_pos);
            for (k, v) in [grid_pos, block_pos, end_pos].into_iter().enumerate() {
                out[slots + 8 * k..slots + 8 * k + 8].copy_from_slice(&(v as u64).to_le_bytes());
            }
        }
        out
    }
}

use vdbw::Grid;

fn write_vdb(dir: &Path, name: &str, grids: &[Grid]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, vdbw::file(grids)).unwrap();
    p
}

fn at(seq: &Sequence, frame: usize, c: [i32; 3]) -> f32 {
    let [nx, ny, _] = seq.dims;
    let l = [0, 1, 2].map(|a| (c[a] - seq.index_origin[a]) as usize);
    seq.frames[frame][l[0] + nx * (l[1] + ny * l[2])]
}

#[test]
fn vdb_frames_are_placed_in_the_union_box_across_root_nodes() {
    let dir = tempfile::tempdir().unwrap();
    let mut a = Grid::float("density");
    a.voxels = vec![([10, 10, 10], 1.0), ([11, 10, 10], 0.5)];
    let mut b = Grid::float("density");
    // Negative coordinates live in another root child (origin -4096).
    b.voxels = vec![([-5, 3, 100], 2.0)];
    let mut c = Grid::float("density"); // empty grid
    c.voxels = vec![];
    let paths = vec![
        write_vdb(dir.path(), "f_1.vdb", &[a]),
        write_vdb(dir.path(), "f_2.vdb", &[b]),
        write_vdb(dir.path(), "f_3.vdb", &[c]),
    ];
    let seq = load_sequence(&paths, &IngestOptions::default()).unwrap();
    assert_eq!(seq.union_box, Some(([-5, 3, 10], [11, 10, 100])));
    assert_eq!(seq.index_origin, [-5, 3, 10]);
    assert_eq!(seq.dims, [17, 8, 91]);
    assert_eq!(seq.voxel_size, [0.5; 3]);
    assert_eq!(at(&seq, 0, [10, 10, 10]), 1.0);
    assert_eq!(at(&seq, 0, [11, 10, 10]), 0.5);
    assert_eq!(at(&seq, 1, [-5, 3, 100]), 2.0);
    let total = |f: &Vec<f32>| f.iter().map(|&v| v as f64).sum::<f64>();
    assert_eq!(total(&seq.frames[0]), 1.5);
    assert_eq!(total(&seq.frames[1]), 2.0);
    assert!(seq.frames[2].iter().all(|&v| v == 0.0));
    assert_eq!(seq.warnings.len(), 1, "{:?}", seq.warnings);
    assert!(seq.warnings[0].contains("f_3.vdb") && seq.warnings[0].contains("empty"));
}

#[test]
fn vdb_tiles_fill_their_whole_extent() {
    let dir = tempfile::tempdir().unwrap();
    let mut g = Grid::float("density");
    g.tiles8 = vec![([16, 8, 0], 0.5)]; // one leaf-sized tile in a Node4: [16,24)x[8,16)x[0,8)
    g.tiles128 = vec![([128, 0, 0], 0.25)]; // one Node4-sized tile in a Node5: [128,256)x[0,128)^2
    g.voxels = vec![([3, 4, 5], 1.0)];
    g.meta_count = Some(512 + 128 * 128 * 128 + 1);
    g.meta_bbox = Some(([3, 0, 0], [255, 127, 127]));
    g.blosc_stored = true;
    let p = write_vdb(dir.path(), "tiles.vdb", &[g]);
    let seq = one(&p, "density").unwrap();
    assert!(seq.warnings.is_empty(), "{:?}", seq.warnings);
    assert_eq!(seq.union_box, Some(([3, 0, 0], [255, 127, 127])));
    let [nx, ny, nz] = seq.dims;
    let (mut n8, mut n128, mut n1) = (0usize, 0usize, 0usize);
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let c = [x as i32 + 3, y as i32, z as i32];
                let v = seq.frames[0][x + nx * (y + ny * z)];
                let in8 = (16..24).contains(&c[0]) && (8..16).contains(&c[1]) && c[2] < 8;
                let in128 = c[0] >= 128;
                let expected = if in8 {
                    0.5
                } else if in128 {
                    0.25
                } else if c == [3, 4, 5] {
                    1.0
                } else {
                    0.0
                };
                assert_eq!(v, expected, "voxel {c:?}");
                n8 += (v == 0.5) as usize;
                n128 += (v == 0.25) as usize;
                n1 += (v == 1.0) as usize;
            }
        }
    }
    assert_eq!((n8, n128, n1), (512, 128 * 128 * 128, 1));
}

#[test]
fn vdb_root_tiles_background_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    // An active root tile (4096^3 voxels) is data vdb-rs would silently drop: refuse it.
    let mut g = Grid::float("density");
    g.voxels = vec![([1, 1, 1], 1.0)];
    g.root_tiles = vec![([4096, 0, 0], 1.0, true)];
    let p = write_vdb(dir.path(), "root_tile.vdb", &[g]);
    match one(&p, "density") {
        Err(e @ IngestError::TooLarge { .. }) => {
            assert!(
                e.to_string().contains("root_tile.vdb") && e.to_string().contains("8191x4096x4096"),
                "{e}"
            )
        }
        other => panic!("{other:?}"),
    }
    // Inactive root tiles are background: ignored. Metadata that disagrees with the data gives
    // warnings; the data wins.
    let mut g = Grid::float("density");
    g.voxels = vec![([1, 2, 3], 1.0)];
    g.root_tiles = vec![([4096, 0, 0], 1.0, false)];
    g.meta_bbox = Some(([0, 0, 0], [7, 7, 7]));
    g.meta_count = Some(5);
    let p = write_vdb(dir.path(), "meta.vdb", &[g]);
    let seq = one(&p, "density").unwrap();
    assert_eq!(seq.union_box, Some(([1, 2, 3], [1, 2, 3])));
    assert_eq!(seq.frames, vec![vec![1.0]]);
    assert_eq!(seq.warnings.len(), 2, "{:?}", seq.warnings);
    assert!(seq.warnings[0].contains("read 1 active voxels, file metadata says 5"));
    assert!(seq.warnings[1].contains("metadata says [0, 0, 0]..[7, 7, 7]"));
    assert_eq!(seq.background, 0.0);
}

#[test]
fn vdb_nonzero_or_nonfinite_background_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let frame = |name: &str, background: f32| {
        let mut g = Grid::float("density");
        g.voxels = vec![([0, 0, 0], 1.0)];
        g.background = background;
        write_vdb(dir.path(), name, &[g])
    };
    let a = frame("bg_a.vdb", 0.0);
    assert_eq!(one(&a, "density").unwrap().background, 0.0);
    // A non-zero background is the density of all space outside the active voxels, which no
    // bounded box holds: refused, in any frame, naming the file and the value.
    for bg in [0.25, -0.5, 1e-7] {
        let b = frame("bg_b.vdb", bg);
        match load_sequence(&[a.clone(), b.clone()], &IngestOptions::default()) {
            Err(e @ IngestError::NonZeroBackground { .. }) => {
                let m = e.to_string();
                assert!(
                    m.contains("bg_b.vdb") && m.contains(&format!("background value {bg}")),
                    "{m}"
                );
                assert!(m.contains("re-export the grid with background 0"), "{m}");
            }
            other => panic!("{other:?}"),
        }
    }
    // A non-finite background is a corrupt grid: refused, naming the file.
    let nan = frame("bg_nan.vdb", f32::NAN);
    match one(&nan, "density") {
        Err(e @ IngestError::Vdb { .. }) => {
            let m = e.to_string();
            assert!(
                m.contains("bg_nan.vdb") && m.contains("non-finite background"),
                "{m}"
            );
        }
        other => panic!("{other:?}"),
    }
}

/// The committed OpenVDB double-precision fixture (see tests/data/make_double_grid.cpp).
fn double_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/double_density.vdb")
}

#[test]
fn vdb_double_grid_fixture() {
    let p = double_fixture();
    let seq = one(&p, "density").unwrap();
    // Voxels [-3, 9) x [2, 8) x [5, 9), the 8^3 tile at (16, 0, 0); the inactive root tile at
    // (8192, 0, 0) (value 7) is ignored.
    assert_eq!(seq.union_box, Some(([-3, 0, 0], [23, 7, 8])));
    assert_eq!(seq.dims, [27, 8, 9]);
    assert_eq!(seq.voxel_size, [0.25; 3]);
    assert_eq!(seq.translation, [0.5, -1.0, 2.0]);
    assert_eq!(seq.background, 0.0);
    assert!(seq.warnings.is_empty(), "{:?}", seq.warnings);
    let mut active = 0;
    for z in 0..9 {
        for y in 0..8 {
            for x in -3..24 {
                let (lx, ly, lz) = (x + 3, y - 2, z - 5);
                let expect =
                    if (0..12).contains(&lx) && (0..6).contains(&ly) && (0..4).contains(&lz) {
                        // The f64 value converted to f32 (not computed in f32).
                        (0.001f64 * f64::from(1 + lx + 12 * ly + 72 * lz)) as f32
                    } else if x >= 16 && z < 8 {
                        0.5
                    } else {
                        0.0
                    };
                active += usize::from(expect != 0.0);
                assert_eq!(at(&seq, 0, [x, y, z]), expect, "voxel {:?}", [x, y, z]);
            }
        }
    }
    assert_eq!(active, 12 * 6 * 4 + 512);
}

#[test]
fn vdb_double_grid_parse_errors_and_f32_range() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(double_fixture()).unwrap();
    // Every truncation is a clean error naming the file.
    for cut in (0..bytes.len()).step_by(97) {
        let p = dir.path().join("cut.vdb");
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let e = one(&p, "density").unwrap_err().to_string();
        assert!(e.contains("cut.vdb"), "{cut}: {e}");
    }
    // The inactive root tile's value, 7.0 as f64, patched to 1e300: it is parsed (8 bytes wide)
    // but inactive, so ignored. Patched as the background, it is beyond the f32 range.
    let seven = 7.0f64.to_le_bytes();
    let at7 = bytes.windows(8).position(|w| w == seven).unwrap();
    let mut big = bytes.clone();
    big[at7..at7 + 8].copy_from_slice(&1e300f64.to_le_bytes());
    let p = dir.path().join("big_tile.vdb");
    std::fs::write(&p, &big).unwrap();
    assert_eq!(one(&p, "density").unwrap().dims, [27, 8, 9]);
    // Made active (the flag byte after the value), it is data beyond the f32 range.
    big[at7 + 8] = 1;
    std::fs::write(&p, &big).unwrap();
    let e = one(&p, "density").unwrap_err().to_string();
    assert!(
        e.contains("big_tile.vdb") && e.contains("root tile value 1e300 is beyond the f32 range"),
        "{e}"
    );
    // The root header: buffer count 1 (u32), background 0 (f64), 1 tile, 2 children (u32).
    let mut header = 1u32.to_le_bytes().to_vec();
    header.extend(0f64.to_le_bytes());
    header.extend(1u32.to_le_bytes());
    header.extend(2u32.to_le_bytes());
    let hb = bytes
        .windows(header.len())
        .position(|w| w == header)
        .unwrap();
    let mut bg = bytes.clone();
    bg[hb + 4..hb + 12].copy_from_slice(&1e300f64.to_le_bytes());
    let p = dir.path().join("big_bg.vdb");
    std::fs::write(&p, &bg).unwrap();
    let e = one(&p, "density").unwrap_err().to_string();
    assert!(
        e.contains("big_bg.vdb") && e.contains("background value 1e300 is beyond the f32 range"),
        "{e}"
    );
    bg[hb + 4..hb + 12].copy_from_slice(&0.5f64.to_le_bytes());
    std::fs::write(&p, &bg).unwrap();
    let e = one(&p, "density").unwrap_err().to_string();
    assert!(e.contains("background value 0.5"), "{e}");
}

#[test]
fn vdb_corrupt_block_lengths_are_refused_before_vdb_rs_allocates() {
    // A flipped bit in a Blosc block length of the committed fixture made vdb-rs ask for
    // 549755813904 bytes, and the failed allocation aborted the process. Every block length
    // field of the fixture, found by the walk's own error for the whole range of flips, now
    // ends in a clean error naming the file (or, for bits that only change data, a result).
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(double_fixture()).unwrap();
    let mut refused = 0;
    for pos in (0..bytes.len()).step_by(61).chain([9993]) {
        for bit in [0x80u8, 0x04] {
            let mut b = bytes.clone();
            b[pos] ^= bit;
            let p = dir.path().join("flip.vdb");
            std::fs::write(&p, &b).unwrap();
            if let Err(e) = one(&p, "density") {
                let m = e.to_string();
                assert!(m.contains("flip.vdb"), "{pos}: {m}");
                refused += usize::from(m.contains("corrupt block length"));
            }
        }
    }
    assert!(refused > 0);
    let mut b = bytes.clone();
    b[9993] ^= 0x80;
    let p = dir.path().join("abort.vdb");
    std::fs::write(&p, &b).unwrap();
    let e = one(&p, "density").unwrap_err().to_string();
    assert!(e.contains("corrupt block length"), "{e}");
}

#[test]
fn vdb_union_box_beyond_memory_is_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    // 12 frames of one voxel each, the last far away: a 601^3 union box.
    let mut paths = Vec::new();
    for i in 0..12 {
        let mut g = Grid::float("density");
        let c = if i == 11 { 600 } else { 0 };
        g.voxels = vec![([c, c, c], 1.0)];
        paths.push(write_vdb(dir.path(), &format!("f_{i:02}.vdb"), &[g]));
    }
    let opts = IngestOptions {
        memory_limit: Some(1 << 30),
        ..IngestOptions::default()
    };
    match load_sequence(&paths, &opts) {
        Err(e @ IngestError::UnionTooLarge(_)) => {
            let m = e.to_string();
            assert!(m.contains("[0, 0, 0]..[600, 600, 600]"), "{m}");
            assert!(m.contains("601x601x601 voxels, 12 frames"), "{m}");
            assert!(m.contains("f_11.vdb stretches the box most"), "{m}");
            assert!(m.contains("without it the box is 1 voxels"), "{m}");
            let needed =
                601u64.pow(3) * (12 * 4 + cloudloop_bake::ingest::BAKE_WORKING_BYTES_PER_VOXEL);
            assert!(m.contains(&format!("needs about {needed} bytes")), "{m}");
            assert!(m.contains("the memory limit is 1073741824 bytes"), "{m}");
        }
        other => panic!("{other:?}"),
    }
    // Within the limit the same sequence loads.
    let opts = IngestOptions {
        memory_limit: Some(u64::MAX),
        ..IngestOptions::default()
    };
    let small: Vec<PathBuf> = paths[..11].to_vec();
    assert_eq!(load_sequence(&small, &opts).unwrap().dims, [1, 1, 1]);
}

#[test]
fn vdb_validation_names_file_and_voxel() {
    let dir = tempfile::tempdir().unwrap();
    let mut g = Grid::float("density");
    g.voxels = vec![([1, 1, 1], 0.5), ([-3, 4, 5], f32::NAN)];
    let p = write_vdb(dir.path(), "nan.vdb", &[g]);
    match one(&p, "density") {
        Err(e @ IngestError::NonFinite { .. }) => {
            let m = e.to_string();
            assert!(m.contains("nan.vdb") && m.contains("[-3, 4, 5]"), "{m}");
        }
        other => panic!("{other:?}"),
    }
    let mut g = Grid::float("density");
    g.voxels = vec![([1, 1, 1], 0.5), ([2, 0, 7], -0.125)];
    let p = write_vdb(dir.path(), "neg.vdb", &[g]);
    match one(&p, "density") {
        Err(IngestError::Negative { voxel, value, path }) => {
            assert_eq!((voxel, value), ([2, 0, 7], -0.125));
            assert_eq!(path, p);
        }
        other => panic!("{other:?}"),
    }
    let opts = IngestOptions {
        clamp: true,
        ..IngestOptions::default()
    };
    let seq = load_sequence(std::slice::from_ref(&p), &opts).unwrap();
    assert_eq!(at(&seq, 0, [2, 0, 7]), 0.0);
    assert_eq!(at(&seq, 0, [1, 1, 1]), 0.5);
    assert_eq!(seq.warnings.len(), 1);
    assert!(seq.warnings[0].contains("neg.vdb") && seq.warnings[0].contains("clamped 1"));
}

#[test]
fn vdb_transforms_must_agree() {
    let dir = tempfile::tempdir().unwrap();
    let mut a = Grid::float("density");
    a.voxels = vec![([0, 0, 0], 1.0)];
    let mut b = Grid::float("density");
    b.voxels = vec![([0, 0, 0], 1.0)];
    b.voxel_size = 0.25;
    let mut c = Grid::float("density");
    c.voxels = vec![([0, 0, 0], 1.0)];
    c.translation = Some([1.0, 0.0, 0.0]);
    let pa = write_vdb(dir.path(), "a.vdb", &[a]);
    let pb = write_vdb(dir.path(), "b.vdb", &[b]);
    let pc = write_vdb(dir.path(), "c.vdb", &[c]);
    for other in [&pb, &pc] {
        match load_sequence(&[pa.clone(), other.clone()], &IngestOptions::default()) {
            Err(e @ IngestError::TransformMismatch { .. }) => {
                let m = e.to_string();
                assert!(
                    m.contains("a.vdb") && m.contains(&*other.to_string_lossy()),
                    "{m}"
                );
            }
            r => panic!("{r:?}"),
        }
    }
    // A translated transform on its own is fine, and its translation is kept.
    let seq = one(&pc, "density").unwrap();
    assert_eq!(seq.voxel_size, [0.5; 3]);
    assert_eq!(seq.translation, [1.0, 0.0, 0.0]);
    assert_eq!(one(&pa, "density").unwrap().translation, [0.0; 3]);
}

#[test]
fn vdb_rs_panics_become_errors() {
    let dir = tempfile::tempdir().unwrap();
    // A leaf block declaring 511 stored values instead of 512 would trip an assert_eq! in
    // vdb-rs; the block walk refuses it first, naming the block.
    let mut g = Grid::float("density");
    g.voxels = vec![([0, 0, 0], 1.0)];
    g.blosc_stored = true;
    g.short_leaf = true;
    let p = write_vdb(dir.path(), "short.vdb", &[g]);
    match one(&p, "density") {
        Err(e @ IngestError::Vdb { .. }) => {
            let m = e.to_string();
            assert!(
                m.contains("short.vdb")
                    && m.contains("leaf 0 data: corrupt block length")
                    && m.contains("2044 stored bytes, the node needs 2048"),
                "{m}"
            );
        }
        other => panic!("{other:?}"),
    }
    // A non-float grid type is refused before vdb-rs reads it.
    let mut g = Grid::float("density");
    g.type_name = "Tree_int32_5_4_3".to_owned();
    let p = write_vdb(dir.path(), "int.vdb", &[g]);
    assert!(matches!(
        one(&p, "density"),
        Err(IngestError::NotFloatGrid { .. })
    ));
}

// ---------------------------------------------------------------------------------------------
// NumPy and raw
// ---------------------------------------------------------------------------------------------

/// An .npy v1.0 file written by hand from the format specification.
fn npy_bytes(descr: &str, fortran: bool, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let shape_s = match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut h = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape_s}, }}",
        if fortran { "True" } else { "False" }
    );
    while (10 + h.len() + 1) % 64 != 0 {
        h.push(' ');
    }
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((h.len() as u16).to_le_bytes());
    out.extend(h.as_bytes());
    out.extend(data);
    out
}

/// Test volume: v(x, y, z) = x + 10 y + 100 z, nx = 4, ny = 3, nz = 2, stored x fastest.
fn ramp() -> Vec<f32> {
    let mut v = Vec::new();
    for z in 0..2 {
        for y in 0..3 {
            for x in 0..4 {
                v.push((x + 10 * y + 100 * z) as f32);
            }
        }
    }
    v
}

fn load_files(
    dir: &Path,
    files: &[(&str, Vec<u8>)],
    opts: &IngestOptions,
) -> Result<Sequence, IngestError> {
    let paths: Vec<PathBuf> = files
        .iter()
        .map(|(n, b)| {
            let p = dir.join(n);
            std::fs::write(&p, b).unwrap();
            p
        })
        .collect();
    load_sequence(&paths, opts)
}

#[test]
fn npy_c_and_fortran_order_and_dtypes() {
    let dir = tempfile::tempdir().unwrap();
    let v = ramp();
    let le32: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    let be32: Vec<u8> = v.iter().flat_map(|x| x.to_be_bytes()).collect();
    let f64s: Vec<u8> = v.iter().flat_map(|&x| (x as f64).to_le_bytes()).collect();
    let f16s: Vec<u8> = v
        .iter()
        .flat_map(|&x| half::f16::from_f32(x).to_le_bytes())
        .collect();
    // As np.load returns it, arr[z][y][x] has shape (nz, ny, nx) = (2, 3, 4) in either order.
    // C order stores x fastest (our layout); Fortran order stores the first axis (z) fastest:
    // these are the bytes of np.save(np.asfortranarray(arr)).
    let fortran = |item: usize, bytes: &[u8]| -> Vec<u8> {
        let mut out = Vec::new();
        for x in 0..4 {
            for y in 0..3 {
                for z in 0..2 {
                    let i = (x + 4 * (y + 3 * z)) * item;
                    out.extend_from_slice(&bytes[i..i + item]);
                }
            }
        }
        out
    };
    let files = [
        ("a_0.npy", npy_bytes("<f4", false, &[2, 3, 4], &le32)),
        (
            "a_1.npy",
            npy_bytes("<f4", true, &[2, 3, 4], &fortran(4, &le32)),
        ),
        ("a_2.npy", npy_bytes(">f4", false, &[2, 3, 4], &be32)),
        (
            "a_3.npy",
            npy_bytes("<f8", true, &[2, 3, 4], &fortran(8, &f64s)),
        ),
        ("a_4.npy", npy_bytes("<f2", false, &[2, 3, 4], &f16s)),
    ];
    let seq = load_files(dir.path(), &files, &IngestOptions::default()).unwrap();
    assert_eq!(seq.dims, [4, 3, 2]);
    assert_eq!(seq.index_origin, [0; 3]);
    assert_eq!(seq.voxel_size, [1.0; 3]);
    assert_eq!(seq.translation, [0.0; 3]);
    assert_eq!(seq.background, 0.0);
    assert_eq!(seq.union_box, None);
    for f in &seq.frames {
        assert_eq!(f, &v);
    }
    // arr[z=1][y=2][x=3] = 3 + 20 + 100.
    assert_eq!(seq.frames[0][3 + 4 * (2 + 3)], 123.0);
    // A voxel off the diagonal pins the axis order: C shape (2, 3, 4) is nz=2, ny=3, nx=4.
    assert_eq!(seq.frames[0][1], 1.0); // x = 1
    assert_eq!(seq.frames[0][4], 10.0); // y = 1
    assert_eq!(seq.frames[0][12], 100.0); // z = 1

    let u8s: Vec<u8> = (0..24).map(|i| (i * 10) as u8).collect();
    let seq = load_files(
        dir.path(),
        &[("b.npy", npy_bytes("|u1", false, &[2, 3, 4], &u8s))],
        &IngestOptions::default(),
    )
    .unwrap();
    for (i, &x) in seq.frames[0].iter().enumerate() {
        assert_eq!(x, (i * 10) as f32 / 255.0);
    }
}

#[test]
fn npy_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let le32: Vec<u8> = ramp().iter().flat_map(|x| x.to_le_bytes()).collect();
    let d = IngestOptions::default();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "huge.npy",
            {
                let mut b = npy_bytes("<f4", true, &[4294967296, 4294967296, 4294967296], &[]);
                b.extend([0u8; 16]);
                b
            },
            "more elements than fit in 64 bits",
        ),
        ("flat.npy", npy_bytes("<f4", false, &[24], &le32), "3-D"),
        (
            "int.npy",
            npy_bytes("<i4", false, &[2, 3, 4], &le32),
            "dtype '<i4'",
        ),
        (
            "short.npy",
            npy_bytes("<f4", false, &[2, 3, 5], &le32),
            "needs 120",
        ),
        ("junk.npy", b"not numpy at all".to_vec(), "not a .npy file"),
        (
            "hdr.npy",
            b"\x93NUMPY\x01\x00\xff\xff{".to_vec(),
            "does not fit",
        ),
    ];
    for (name, bytes, needle) in cases {
        match load_files(dir.path(), &[(name, bytes)], &d) {
            Err(e @ IngestError::Npy { .. }) => {
                let m = e.to_string();
                assert!(m.contains(name) && m.contains(needle), "{m}");
            }
            other => panic!("{name}: {other:?}"),
        }
    }
    match load_files(
        dir.path(),
        &[("zero.npy", npy_bytes("<f4", false, &[2, 0, 4], &[]))],
        &d,
    ) {
        Err(e @ IngestError::EmptyVolume { .. }) => assert!(e.to_string().contains("zero.npy")),
        other => panic!("{other:?}"),
    }
    // Non-finite voxel with its (x, y, z).
    let mut v = ramp();
    v[2 + 4 * (1 + 3)] = f32::INFINITY; // (2, 1, 1): x + nx * (y + ny * z)
    let b: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    match load_files(
        dir.path(),
        &[("inf.npy", npy_bytes("<f4", false, &[2, 3, 4], &b))],
        &d,
    ) {
        Err(IngestError::NonFinite { voxel, value, .. }) => {
            assert_eq!((voxel, value), ([2, 1, 1], f32::INFINITY))
        }
        other => panic!("{other:?}"),
    }
    // Dims must agree across frames.
    let files = [
        ("m_1.npy", npy_bytes("<f4", false, &[2, 3, 4], &le32)),
        ("m_2.npy", npy_bytes("<f4", false, &[2, 4, 3], &le32)),
    ];
    match load_files(dir.path(), &files, &d) {
        Err(e @ IngestError::DimsMismatch { .. }) => {
            let m = e.to_string();
            assert!(
                m.contains("m_2.npy") && m.contains("[3, 4, 2]") && m.contains("m_1.npy"),
                "{m}"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn raw_frames() {
    let dir = tempfile::tempdir().unwrap();
    let v = ramp();
    let spec = |ty| IngestOptions {
        raw: Some(RawSpec {
            dims: [4, 3, 2],
            ty,
        }),
        ..IngestOptions::default()
    };
    let f32s: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    let f16s: Vec<u8> = v
        .iter()
        .flat_map(|&x| half::f16::from_f32(x).to_le_bytes())
        .collect();
    let seq = load_files(dir.path(), &[("r.raw", f32s.clone())], &spec(RawType::F32)).unwrap();
    assert_eq!((seq.dims, &seq.frames[0]), ([4, 3, 2], &v));
    let seq = load_files(dir.path(), &[("h.raw", f16s)], &spec(RawType::F16)).unwrap();
    assert_eq!(&seq.frames[0], &v);
    let u8s: Vec<u8> = (0..24).map(|i| 255 - i as u8).collect();
    let seq = load_files(dir.path(), &[("u.raw", u8s)], &spec(RawType::U8)).unwrap();
    assert_eq!(seq.frames[0][0], 1.0);
    assert_eq!(seq.frames[0][23], 232.0 / 255.0);
    match load_files(
        dir.path(),
        &[("bad.raw", f32s[..95].to_vec())],
        &spec(RawType::F32),
    ) {
        Err(e @ IngestError::RawSize { .. }) => {
            let m = e.to_string();
            assert!(
                m.contains("bad.raw") && m.contains("95 bytes") && m.contains("need 96"),
                "{m}"
            );
        }
        other => panic!("{other:?}"),
    }
    match load_files(dir.path(), &[("r.raw", f32s)], &IngestOptions::default()) {
        Err(e @ IngestError::RawSpecMissing { .. }) => assert!(e.to_string().contains("r.raw")),
        other => panic!("{other:?}"),
    }
}

// ---------------------------------------------------------------------------------------------
// Sequence-level checks and input expansion
// ---------------------------------------------------------------------------------------------

#[test]
fn sequence_level_errors() {
    let dir = tempfile::tempdir().unwrap();
    let le32: Vec<u8> = ramp().iter().flat_map(|x| x.to_le_bytes()).collect();
    let d = IngestOptions::default();
    assert!(matches!(load_sequence(&[], &d), Err(IngestError::Empty)));
    let vdb = samples("mantaflow-plume").join("fluid_data_0016.vdb");
    let npy = dir.path().join("x.npy");
    std::fs::write(&npy, npy_bytes("<f4", false, &[2, 3, 4], &le32)).unwrap();
    match load_sequence(&[vdb.clone(), npy.clone()], &d) {
        Err(e @ IngestError::MixedKinds { .. }) => {
            let m = e.to_string();
            assert!(
                m.contains("fluid_data_0016.vdb") && m.contains("x.npy"),
                "{m}"
            );
        }
        other => panic!("{other:?}"),
    }
    let txt = dir.path().join("notes.txt");
    std::fs::write(&txt, "hi").unwrap();
    assert!(matches!(
        load_sequence(&[txt], &d),
        Err(IngestError::UnknownKind { .. })
    ));
    let opts = IngestOptions {
        min_frames: 10,
        ..IngestOptions::default()
    };
    match load_sequence(&[npy.clone(), npy.clone(), npy.clone()], &opts) {
        Err(e @ IngestError::TooFewFrames { .. }) => {
            let m = e.to_string();
            assert!(
                m.contains("only 3 frame") && m.contains("at least 10") && m.contains("2m + 2"),
                "{m}"
            );
        }
        other => panic!("{other:?}"),
    }
    // All-zero frames warn; missing files are Io errors naming the file; the first error in
    // frame order wins even though files load in parallel.
    let zeros = vec![0u8; 96];
    let seq = load_files(
        dir.path(),
        &[("z.npy", npy_bytes("<f4", false, &[2, 3, 4], &zeros))],
        &d,
    )
    .unwrap();
    assert_eq!(seq.warnings.len(), 1);
    assert!(seq.warnings[0].contains("z.npy") && seq.warnings[0].contains("all zero"));
    let mut bad = ramp();
    bad[0] = -1.0;
    let bad: Vec<u8> = bad.iter().flat_map(|x| x.to_le_bytes()).collect();
    let mut paths = Vec::new();
    for i in 0..12 {
        let p = dir.path().join(format!("s_{i}.npy"));
        let body = if i == 5 || i == 9 { &bad } else { &le32 };
        std::fs::write(&p, npy_bytes("<f4", false, &[2, 3, 4], body)).unwrap();
        paths.push(p);
    }
    paths.insert(11, dir.path().join("missing.npy"));
    match load_sequence(&paths, &d) {
        Err(IngestError::Negative { path, .. }) => assert!(path.ends_with("s_5.npy")),
        other => panic!("{other:?}"),
    }
    match load_sequence(&paths[10..], &d) {
        Err(e @ IngestError::Io { .. }) => assert!(e.to_string().contains("missing.npy")),
        other => panic!("{other:?}"),
    }
}

fn touch(dir: &Path, names: &[&str]) {
    for n in names {
        std::fs::write(dir.join(n), b"x").unwrap();
    }
}

fn names(paths: &[PathBuf]) -> Vec<String> {
    paths
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect()
}

#[test]
fn expand_folders_globs_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    touch(
        d,
        &[
            "frame_10.npy",
            "frame_2.npy",
            "frame_1.npy",
            "README.md",
            "preview.png",
            "FRAME_3.NPY",
        ],
    );
    let s = |p: &Path| p.to_string_lossy().into_owned();
    // A folder with a frame-like name is an error naming it, never a silently missing frame.
    std::fs::create_dir(d.join("sub.npy")).unwrap();
    let err = expand_inputs(&[s(d)]).unwrap_err().to_string();
    assert!(
        err.contains("sub.npy") && err.contains("is a folder"),
        "{err}"
    );
    std::fs::remove_dir(d.join("sub.npy")).unwrap();

    let got = expand_inputs(&[s(d)]).unwrap();
    assert_eq!(
        names(&got),
        ["frame_1.npy", "frame_2.npy", "FRAME_3.NPY", "frame_10.npy"]
    );

    let got = expand_inputs(&[s(&d.join("frame_*.npy"))]).unwrap();
    assert_eq!(names(&got), ["frame_1.npy", "frame_2.npy", "frame_10.npy"]);

    // Files, folders and globs combined: natural order, duplicates removed (also when spelled
    // differently).
    let dotted = format!("{}/./frame_2.npy", s(d));
    let got = expand_inputs(&[
        s(&d.join("frame_10.npy")),
        s(d),
        dotted,
        s(&d.join("frame_?.npy")),
    ])
    .unwrap();
    assert_eq!(
        names(&got),
        ["frame_1.npy", "frame_2.npy", "FRAME_3.NPY", "frame_10.npy"]
    );

    // Errors name the input.
    let expect_no_inputs =
        |input: String, needle: &str| match expand_inputs(std::slice::from_ref(&input)) {
            Err(e @ IngestError::NoInputs { .. }) => {
                let m = e.to_string();
                assert!(m.contains(&input) && m.contains(needle), "{m}");
            }
            other => panic!("{input}: {other:?}"),
        };
    expect_no_inputs(s(&d.join("nope.vdb")), "no such file or folder");
    let empty = d.join("empty");
    std::fs::create_dir(&empty).unwrap();
    expect_no_inputs(s(&empty), "no .vdb, .npy or .raw");
    let docs = d.join("docs");
    std::fs::create_dir(&docs).unwrap();
    touch(&docs, &["README.md", "a.png"]);
    expect_no_inputs(s(&docs), "no .vdb, .npy or .raw");
    expect_no_inputs(s(&d.join("*.vdb")), "matched no files");
    expect_no_inputs(s(&d.join("*.md")), "none of them");
    expect_no_inputs(s(&d.join("[.npy")), "invalid glob");
    assert!(matches!(expand_inputs(&[]), Err(IngestError::Empty)));
}

/// Creates a FIFO and a character device node (/dev/zero's numbers, 1:5) in `dir`: tests run
/// as root and never point at /dev itself.
fn special_files(dir: &Path) -> (PathBuf, PathBuf) {
    let fifo = dir.join("pipe_0001.npy");
    let dev = dir.join("zero_0001.npy");
    for (args, what) in [
        (
            vec!["mkfifo".to_owned(), fifo.display().to_string()],
            "mkfifo",
        ),
        (
            vec![
                "mknod".to_owned(),
                dev.display().to_string(),
                "c".into(),
                "1".into(),
                "5".into(),
            ],
            "mknod",
        ),
    ] {
        let ok = std::process::Command::new(&args[0])
            .args(&args[1..])
            .status()
            .unwrap_or_else(|e| panic!("{what}: {e}"))
            .success();
        assert!(ok, "{what} failed");
    }
    (fifo, dev)
}

#[test]
fn special_files_and_empty_raw_dims_get_true_messages() {
    let dir = tempfile::tempdir().unwrap();
    let (fifo, dev) = special_files(dir.path());
    // Named directly, in a folder or by a glob: each says what it is (no "dangling symlink",
    // no "no such file"), and nothing is opened (a FIFO would block, a device never end).
    for input in [
        fifo.display().to_string(),
        dev.display().to_string(),
        dir.path().display().to_string(),
        format!("{}/*.npy", dir.path().display()),
    ] {
        let e = expand_inputs(std::slice::from_ref(&input))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("is a FIFO (named pipe), not a regular file")
                || e.contains("is a character device, not a regular file"),
            "{input}: {e}"
        );
        assert!(
            !e.contains("dangling") && !e.contains("no such file"),
            "{e}"
        );
    }
    // Library users who skip expand_inputs get the same from load_sequence.
    for (p, what) in [(&fifo, "a FIFO (named pipe)"), (&dev, "a character device")] {
        let e = load_sequence(std::slice::from_ref(p), &IngestOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains(&*p.to_string_lossy()) && e.contains(what), "{e}");
    }
    // A dangling link is still called one.
    let link = dir.path().join("gone_0001.npy");
    std::os::unix::fs::symlink(dir.path().join("nothing.npy"), &link).unwrap();
    let e = load_sequence(&[link], &IngestOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("dangling symlink"), "{e}");
    // A raw spec with a zero dimension says so, not "needs 0 bytes".
    let raw = dir.path().join("f.raw");
    std::fs::write(&raw, [0u8; 256]).unwrap();
    let opts = IngestOptions {
        raw: Some(RawSpec {
            dims: [0, 8, 8],
            ty: RawType::F32,
        }),
        ..IngestOptions::default()
    };
    match load_sequence(&[raw], &opts) {
        Err(e @ IngestError::EmptyVolume { .. }) => {
            let m = e.to_string();
            assert!(m.contains("f.raw") && m.contains("[0, 8, 8]"), "{m}");
            assert!(
                m.contains("zero-length axis") && !m.contains("0 bytes"),
                "{m}"
            );
        }
        other => panic!("{other:?}"),
    }
}
