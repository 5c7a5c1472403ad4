//! Write the seed corpus `fuzz/corpus-seed/`: small valid packages covering both codecs, both bit
//! depths and multi-chunk planes. Deterministic: rerunning rewrites identical files.
//!
//! cargo run --manifest-path fuzz/Cargo.toml --example seeds
//!
//! `corpus-seed/v1.0-tiny.cloudloop` is not written here: it is a copy of the committed format 1.0
//! file `format/tests/golden/tiny-1.0.cloudloop`, so the fuzzer also reaches the 1.0 decoding path.
//!
//! Every package is at least ~7 pages (header, sections and raw planes are 4 KiB aligned), so
//! three seeds keep the corpus near 100 KB (3 frames each: fewer have no playable table). `write_test_package`'s noisy planes do not compress
//! at these sizes (the writer then stores chunks raw), so the zstd seeds are written with the
//! same metadata and transitions but smooth planes, which makes every chunk a real zstd frame.

use std::path::{Path, PathBuf};

use cloudloop_format::testing::{test_metadata, test_transitions, write_test_package, TestSpec};
use cloudloop_format::{encode_chunk, Codec, FrameSummary, Package, PackageWriter};

/// A package like `write_test_package`'s whose planes are smooth ramps, so zstd shrinks them.
fn write_smooth(path: &Path, spec: &TestSpec) -> cloudloop_format::Result<()> {
    let meta = test_metadata(spec);
    let [nx, ny, nz] = spec.dims.map(|d| d as usize);
    let mut w = PackageWriter::create(path, &meta)?;
    for f in 0..spec.frames as usize {
        let planes: Vec<Vec<_>> = (0..2)
            .map(|c| {
                let bpv = meta.channels[c].bytes_per_voxel();
                let mut raw = Vec::with_capacity(nx * ny * nz * bpv);
                for z in 0..nz {
                    for y in 0..ny {
                        for x in 0..nx {
                            let q = (x + 2 * y + 3 * z + 5 * f + 7 * c) as u16;
                            raw.extend_from_slice(&q.to_le_bytes()[..bpv]);
                        }
                    }
                }
                raw.chunks(nx * ny * bpv * spec.chunk_slices as usize)
                    .map(|r| encode_chunk(r, Codec::Zstd, 19).expect("zstd"))
                    .collect()
            })
            .collect();
        w.append_frame(&[&planes[0], &planes[1]])?;
    }
    let n = spec.frames as usize;
    let d: Vec<f64> = (0..n * n)
        .map(|k| ((k / n) as f64 - (k % n) as f64).abs())
        .collect();
    let summaries: Vec<FrameSummary> = (0..n)
        .map(|i| FrameSummary {
            min: 0.0,
            max: 1.0 + i as f32,
            mean: 0.5,
        })
        .collect();
    w.finish(&d, &test_transitions(spec.frames), Some(&summaries))?;
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus-seed");
    std::fs::create_dir_all(&dir)?;
    let spec = |dims, frames, bits, chunk_slices, codec| TestSpec {
        dims,
        frames,
        bits,
        chunk_slices,
        codec,
        seed: 7,
    };
    let mut written: Vec<PathBuf> = Vec::new();
    for (name, s) in [
        ("zstd-8bit", spec([16, 12, 6], 3, [8, 8], 2, Codec::Zstd)),
        ("zstd-16bit", spec([12, 10, 5], 3, [16, 16], 2, Codec::Zstd)),
    ] {
        let path = dir.join(format!("{name}.cloudloop"));
        write_smooth(&path, &s)?;
        written.push(path);
    }
    let path = dir.join("raw-16-8bit.cloudloop");
    write_test_package(&path, &spec([5, 4, 3], 3, [16, 8], 2, Codec::Raw))?;
    written.push(path);
    for path in written {
        let pkg = Package::open(&path)?;
        assert!(
            pkg.verify()?.is_intact(),
            "{} is not intact",
            path.display()
        );
        let zstd = pkg
            .records()
            .iter()
            .filter(|r| r.codec == Codec::Zstd)
            .count();
        println!(
            "{}: {} bytes, {} of {} chunks zstd",
            path.display(),
            pkg.file_len(),
            zstd,
            pkg.records().len()
        );
    }
    Ok(())
}
