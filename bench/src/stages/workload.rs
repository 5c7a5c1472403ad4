//! The synthetic workload: simulated in memory, and later written to disk for the bake.

use crate::limits::time;
use crate::report::{mib, secs, Report};
use crate::synthetic;

use super::Ctx;

impl Ctx {
    pub fn workload(&mut self, r: &mut Report) -> anyhow::Result<()> {
        r.section("workload");
        let (n, side) = (self.cfg.frames, self.cfg.side);
        let (t, frames) = time(|| synthetic::frames(side, n));
        let frames = frames?;
        let n_vox = (frames.len() * self.voxels()) as f64;
        let nonzero = frames
            .iter()
            .map(|f| f.iter().filter(|&&v| v > 0.0).count())
            .sum::<usize>() as f64;
        let max = frames
            .iter()
            .flat_map(|f| f.iter())
            .fold(0f32, |a, &b| a.max(b));
        r.row(
            "synthetic sequence",
            format!(
                "{n} frames x {side}^3, {} as f32, simulated in {}",
                mib(n_vox * 4.0),
                secs(t)
            ),
        );
        r.row(
            "  solver",
            synthetic::describe(&synthetic::options(side, n)),
        );
        r.row(
            "  content",
            format!(
                "{:.0}% of voxels non-zero, max density {max:.2}",
                100.0 * nonzero / n_vox
            ),
        );
        self.frames = frames;
        // The other cube side the attenuation is compared on, simulated once to disk: the
        // scaling sweep reuses it.
        let cfg = self.cfg.clone();
        for &s in &cfg.march_sides {
            if s == side {
                continue;
            }
            let want = if s == cfg.scale_side {
                cfg.scale_counts.iter().copied().max().unwrap_or(6).max(6)
            } else {
                6
            };
            let dir = self.tmp.join(format!("seq-{s}"));
            let (t, res) = time(|| synthetic::write_sequence(&dir, s, want, 5));
            let (paths, kept) = res?;
            r.row(
                &format!("  {s}^3 sequence (attenuation, scaling)"),
                format!("{want} frames simulated to .raw files in {}", secs(t)),
            );
            if let Some(f) = kept {
                self.extra_frames.push((s, f));
            }
            self.seqs.push((s, paths));
        }
        Ok(())
    }

    pub fn write_workload(&mut self, r: &mut Report) -> anyhow::Result<()> {
        r.section("bake end to end: release cloudloop-bake as a child process, --json");
        let dir = self.tmp.join("workload");
        let (t, paths) = time(|| synthetic::write_raw(&dir, &self.frames));
        self.workload = paths?;
        r.row(
            "input frames written",
            format!(
                "{} .raw f32 files, {} in {}",
                self.workload.len(),
                mib((self.workload.len() * self.voxels() * 4) as f64),
                secs(t)
            ),
        );
        self.frames = Vec::new();
        Ok(())
    }
}
