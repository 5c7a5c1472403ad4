//! The bake end to end: the release `cloudloop-bake` as a child process on the workload and on
//! the shipped samples, then `cloudloop-play verify` on its packages.

use std::path::Path;
use std::process::Command;

use anyhow::bail;

use crate::child::{self, BakeRun};
use crate::report::{mib, secs, Report};

use super::Ctx;

impl Ctx {
    fn bake_row(&self, r: &mut Report, label: &str, b: &BakeRun, goal: bool) {
        let st: Vec<String> = b
            .stages
            .iter()
            .map(|(n, s)| format!("{n} {}", secs(*s)))
            .collect();
        r.row(
            label,
            format!(
                "total {} (wall {}): {}",
                secs(b.total_seconds),
                secs(b.wall),
                st.join(", ")
            ),
        );
        r.row(
            "  package",
            format!(
                "{} = {:.3} of the f32 input ({}); {} leaps kept, {} of {} frames reachable",
                mib(b.package_bytes as f64),
                b.package_bytes as f64 / b.f32_input_bytes as f64,
                mib(b.f32_input_bytes as f64),
                b.transitions_kept,
                b.reachable_frames,
                b.frames
            ),
        );
        match b.max_rss {
            Some(rss) => {
                let x = rss as f64 / b.f32_input_bytes as f64;
                let m = format!("{} = {x:.2}x the f32 input", mib(rss as f64));
                if goal {
                    r.goal("  peak memory (child max RSS)", m, "<= ~2x input", x <= 2.0);
                } else {
                    r.row("  peak memory (child max RSS)", m);
                }
            }
            None => r.row("  peak memory", "unknown on this OS"),
        }
    }

    pub fn bake(&mut self, r: &mut Report) -> anyhow::Result<()> {
        let args = child::raw_args(self.dims());
        let zstd = self.tmp.join("workload-zstd.cloudloop");
        let b = child::bake(&self.bins.bake, &self.workload, &zstd, &args)?;
        self.bake_row(r, "workload, zstd (default options)", &b, true);
        let raw = self.tmp.join("workload-raw.cloudloop");
        let mut a2 = args.clone();
        a2.extend(["--codec".to_string(), "raw".to_string()]);
        let b2 = child::bake(&self.bins.bake, &self.workload, &raw, &a2)?;
        self.bake_row(r, "workload, --codec raw", &b2, true);
        for p in [&zstd, &raw] {
            let run = child::run_measured(Command::new(&self.bins.play).arg("verify").arg(p))?;
            if !run.success {
                bail!(
                    "cloudloop-play verify {} failed: {}{}",
                    p.display(),
                    run.stdout.trim(),
                    run.stderr.trim()
                );
            }
        }
        r.row("cloudloop-play verify (both packages)", "intact");
        self.pkg_zstd = Some(zstd);
        self.pkg_raw = Some(raw);
        Ok(())
    }

    pub fn bake_samples(&mut self, r: &mut Report, dir: &Path) -> anyhow::Result<()> {
        for name in ["mantaflow-steady", "mantaflow-plume"] {
            let input = dir.join(name);
            if !input.is_dir() {
                r.row(name, "missing, skipped");
                continue;
            }
            let out = self.tmp.join(format!("{name}.cloudloop"));
            let b = child::bake(&self.bins.bake, std::slice::from_ref(&input), &out, &[])?;
            self.bake_row(
                r,
                &format!(
                    "samples/{name} (VDB, {} x {}x{}x{})",
                    b.frames, b.dims[0], b.dims[1], b.dims[2]
                ),
                &b,
                false,
            );
            if name == "mantaflow-steady" {
                self.pkg_steady = Some(out);
            }
        }
        Ok(())
    }
}
