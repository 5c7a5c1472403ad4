//! `link`: every task output checked first (a missing or stale one is named before any work),
//! then D assembled from the tiles, the transitions built on it, and the package written by the
//! format's writer (atomic) from the encoded frames: the bytes of a one-shot bake.

use std::path::Path;

use cloudloop_bake::ingest::Sequence;
use cloudloop_bake::pipeline::{check_options, metadata, FrameEncoder};
use cloudloop_bake::transition;
use cloudloop_format::{EncodedChunk, PackageWriter};

use crate::artifact;
use crate::plan::{tiles, Plan};
use crate::task::{decode_frames, globals};
use crate::FarmError;

/// What `link` made.
#[derive(Debug, Clone)]
pub struct Linked {
    pub frames: usize,
    pub package_bytes: u64,
    pub warnings: Vec<String>,
}

/// Every output of stage 2 (tiles, encoded blocks), by its header and length: the problem of
/// each, all named (a damaged payload is found when it is read).
fn check_outputs(dir: &Path, plan: &Plan, hash: u64) -> Result<(), FarmError> {
    let nb = plan.blocks.len();
    let mut problems: Vec<String> = Vec::new();
    let mut check = |path: &Path, what: String| {
        if let Err(e) = artifact::check(path, hash, &what) {
            problems.push(e.to_string());
        }
    };
    for (t, (i, j)) in tiles(nb).into_iter().enumerate() {
        check(
            &Plan::tile_path(dir, i, j),
            format!("stage 2 task {}, tile {i}-{j}", t % nb),
        );
    }
    for k in 0..nb {
        check(&Plan::frames_path(dir, k), format!("stage 2 task {k}"));
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(FarmError::Incomplete(problems.join("\n")))
    }
}

/// Links the package of the plan in `dir` at the plan's output.
pub fn link(dir: &Path) -> Result<Linked, FarmError> {
    let (plan, hash) = Plan::read(dir)?;
    let opts = plan.options()?;
    let out = plan.output.as_path();
    let sun = check_options(&opts, out)?;
    let g = globals(dir, &plan, hash)?;
    check_outputs(dir, &plan, hash)?;
    let n = plan.inputs.len();
    let nb = plan.blocks.len();

    let mut d = vec![0.0f64; n * n];
    for (i, j) in tiles(nb) {
        let [r0, r1] = plan.blocks[i];
        let [c0, c1] = plan.blocks[j];
        let path = Plan::tile_path(dir, i, j);
        let bytes = artifact::read(&path, hash, &format!("tile {i}-{j}"))?;
        let nc = c1 - c0;
        if bytes.len() != (r1 - r0) * nc * 8 {
            return Err(FarmError::Plan(format!(
                "{}: {} bytes, the tile needs {}",
                path.display(),
                bytes.len(),
                (r1 - r0) * nc * 8
            )));
        }
        for (k, b) in bytes.chunks_exact(8).enumerate() {
            let (gi, gj) = (r0 + k / nc, c0 + k % nc);
            if gi < gj {
                let v = f64::from_le_bytes(b.try_into().expect("8 bytes"));
                d[gi * n + gj] = v;
                d[gj * n + gi] = v;
            }
        }
    }
    let model = transition::build_transitions(&d, n, &opts.transition)?;
    let mut warnings = g.warnings.clone();
    warnings.extend(model.warnings.iter().cloned());

    let seq = Sequence {
        dims: g.dims,
        index_origin: [0; 3],
        voxel_size: [1.0; 3],
        translation: [0.0; 3],
        background: 0.0,
        frames: Vec::new(),
        sources: g.sources.clone(),
        warnings: Vec::new(),
        union_box: None,
    };
    let enc = FrameEncoder::new(&opts, g.dims, sun, g.max_density(), g.extinction, out);
    let meta = metadata(&opts, &seq, n, sun, &model.params, &enc);
    drop(enc);
    let mut writer = PackageWriter::create(out, &meta)?;
    for (k, &[a, b]) in plan.blocks.iter().enumerate() {
        let path = Plan::frames_path(dir, k);
        let bytes = artifact::read(&path, hash, &format!("stage 2 task {k}"))?;
        let frames = decode_frames(&bytes, b - a).ok_or_else(|| {
            FarmError::Plan(format!(
                "{}: not {} encoded frames; run stage 2 task {k} again",
                path.display(),
                b - a
            ))
        })?;
        for planes in &frames {
            let refs: Vec<&[EncodedChunk]> = planes.iter().map(|p| p.as_slice()).collect();
            writer.append_frame(&refs)?;
        }
    }
    writer.finish(&d, &model.table, Some(&g.summaries))?;
    Ok(Linked {
        frames: n,
        package_bytes: std::fs::metadata(out).map_or(0, |m| m.len()),
        warnings,
    })
}
