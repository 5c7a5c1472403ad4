//! Issue 14's skylight channel: the error/time table that picks the default N (sky visibility
//! with N = 4, 8, 16, 32 directions against a 256-direction reference, and the end-to-end bake
//! time of each against `--skylight 0`, all in this run), and the error of the player's linear
//! blend of S against re-lighting the crossfaded density (eq. 2) over real crossfades.
//! `cloudloop-bench --only skylight` runs this section alone.

use std::path::{Path, PathBuf};

use anyhow::Context;
use cloudloop_bake::extinction::auto_extinction;
use cloudloop_bake::ingest::{expand_inputs, load_sequence, IngestOptions};
use cloudloop_bake::pipeline::{normalise_sun, DEFAULT_SKYLIGHT, DEFAULT_SUN};
use cloudloop_bake::skylight::{sky_directions, sky_visibility, SkyScratch};
use cloudloop_format::Package;
use cloudloop_player::Schedule;

use crate::child;
use crate::report::{secs, Report};

use super::Ctx;

/// Directions of the reference the table compares with.
const REFERENCE_N: usize = 256;
/// The N of the table.
const TABLE_N: [usize; 4] = [4, 8, 16, 32];
/// Bakes per setting (the fastest counts: the machine is shared and noisy).
const REPEATS: usize = 3;

impl Ctx {
    pub fn skylight(&mut self, r: &mut Report, dirs: &[PathBuf]) -> anyhow::Result<()> {
        r.section(&format!(
            "skylight (issue 14): S with N directions vs {REFERENCE_N}, bake time vs --skylight 0"
        ));
        if dirs.is_empty() {
            r.row("skylight", "skipped: samples/ not found");
            return Ok(());
        }
        for dir in dirs {
            self.skylight_sample(r, dir)?;
        }
        Ok(())
    }

    fn skylight_sample(&mut self, r: &mut Report, dir: &Path) -> anyhow::Result<()> {
        let name = dir.file_name().map_or_else(
            || dir.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        let files = expand_inputs(&[dir.display().to_string()])?;
        let seq = load_sequence(&files, &IngestOptions::default())
            .with_context(|| format!("loading {}", dir.display()))?;
        let dims = seq.dims;
        let n = seq.frames.len();
        let k = sample_extinction(&seq.frames, dims)?;
        r.row(
            &name,
            format!(
                "{n} frames x {}x{}x{}, K = {k} (--extinction auto), error over frames 0, n/2, n-1",
                dims[0], dims[1], dims[2]
            ),
        );
        // Discretisation error of N directions against the 256-direction reference (both the
        // production sweep, so the direction count is the only difference).
        let frames = [0, n / 2, n - 1];
        let mut scratch = SkyScratch::new();
        let voxels = seq.frames[0].len();
        let reference: Vec<Vec<f32>> = frames
            .iter()
            .map(|&f| {
                let mut s = vec![0f32; voxels];
                let dirs = sky_directions(REFERENCE_N);
                sky_visibility(&seq.frames[f], dims, &dirs, k, &mut s, &mut scratch);
                s
            })
            .collect();
        // Bake times, fastest of REPEATS, --skylight 0 first.
        let out = self.tmp.join(format!("sky-{name}.cloudloop"));
        let bake = |sky: usize| -> anyhow::Result<f64> {
            let mut best = f64::INFINITY;
            for _ in 0..REPEATS {
                let args = vec!["--skylight".to_string(), sky.to_string()];
                let b = child::bake(&self.bins.bake, &[dir.to_path_buf()], &out, &args)?;
                best = best.min(b.total_seconds);
            }
            Ok(best)
        };
        let t0 = bake(0)?;
        r.row(
            "  --skylight 0 (no channel)",
            format!("bake {} (fastest of {REPEATS})", secs(t0)),
        );
        let mut s = vec![0f32; voxels];
        for nd in TABLE_N {
            let dirs = sky_directions(nd);
            let (mut max, mut sum, mut cloud_sum, mut cloud_n) = (0f32, 0f64, 0f64, 0usize);
            for (&f, rf) in frames.iter().zip(&reference) {
                sky_visibility(&seq.frames[f], dims, &dirs, k, &mut s, &mut scratch);
                for ((&a, &b), &d) in s.iter().zip(rf).zip(&seq.frames[f]) {
                    let e = (a - b).abs();
                    max = max.max(e);
                    sum += f64::from(e);
                    if d > 0.0 {
                        cloud_sum += f64::from(e);
                        cloud_n += 1;
                    }
                }
            }
            let t = bake(nd)?;
            r.row(
                &format!("  N = {nd:>2}{}", if nd as u32 == DEFAULT_SKYLIGHT { " (default)" } else { "" }),
                format!(
                    "max |S - S_{REFERENCE_N}| {max:.4}, mean {:.4} (density > 0: {:.4}); bake {} = {:.2}x --skylight 0",
                    sum / (frames.len() * voxels) as f64,
                    cloud_sum / cloud_n.max(1) as f64,
                    secs(t),
                    t / t0
                ),
            );
        }
        self.skylight_blend(r, &seq.frames, dims, &out, dir)
    }

    /// The linear blend of S in crossfades against S of the crossfaded density (eq. 2), over the
    /// first crossfades of the seeded walk of a package baked from `dir`.
    fn skylight_blend(
        &self,
        r: &mut Report,
        frames: &[Vec<f32>],
        dims: [usize; 3],
        out: &Path,
        dir: &Path,
    ) -> anyhow::Result<()> {
        let nd = (DEFAULT_SKYLIGHT as usize).max(8);
        child::bake(&self.bins.bake, &[dir.to_path_buf()], out, &[])?;
        let pkg = Package::open(out)?;
        let mut sched = Schedule::for_package(&pkg, 7, 0)?;
        let dirs = sky_directions(nd);
        let k = sample_extinction(frames, dims)?;
        let voxels = frames[0].len();
        let mut scratch = SkyScratch::new();
        let (mut sa, mut sb, mut sm, mut blended) = (
            vec![0f32; voxels],
            vec![0f32; voxels],
            vec![0f32; voxels],
            vec![0f32; voxels],
        );
        let (mut fades, mut steps) = (0usize, 0usize);
        let (mut lin_max, mut lin_sum, mut geo_max, mut geo_sum) = (0f32, 0f64, 0f32, 0f64);
        while fades < 12 && steps < 5000 {
            steps += 1;
            let spec = sched.next_spec();
            let Some(b) = spec.b else { continue };
            fades += 1;
            let (fa, fb, w) = (&frames[spec.a as usize], &frames[b as usize], spec.w);
            for ((m, &x), &y) in blended.iter_mut().zip(fa).zip(fb) {
                *m = cloudloop_player::blend::crossfade(w, x, y);
            }
            sky_visibility(fa, dims, &dirs, k, &mut sa, &mut scratch);
            sky_visibility(fb, dims, &dirs, k, &mut sb, &mut scratch);
            sky_visibility(&blended, dims, &dirs, k, &mut sm, &mut scratch);
            for ((&a, &b), &truth) in sa.iter().zip(&sb).zip(&sm) {
                let lin = (w * a + (1.0 - w) * b - truth).abs();
                let geo = (a.powf(w) * b.powf(1.0 - w) - truth).abs();
                lin_max = lin_max.max(lin);
                lin_sum += f64::from(lin);
                geo_max = geo_max.max(geo);
                geo_sum += f64::from(geo);
            }
        }
        let cells = (fades * voxels).max(1) as f64;
        r.row(
            &format!("  crossfade blend of S, N = {nd}, {fades} crossfades (seed 7)"),
            format!(
                "linear w·S_a+(1-w)·S_b vs S(eq. 2 density): max {lin_max:.4}, mean {:.5}; \
                 geometric S_a^w·S_b^(1-w): max {geo_max:.4}, mean {:.5}",
                lin_sum / cells,
                geo_sum / cells
            ),
        );
        Ok(())
    }
}

/// The K a default bake of these frames uses (`--extinction auto`, the default sun).
fn sample_extinction(frames: &[Vec<f32>], dims: [usize; 3]) -> anyhow::Result<f32> {
    Ok(auto_extinction(frames, dims, normalise_sun(DEFAULT_SUN)?))
}
