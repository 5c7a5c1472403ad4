//! The bake as a build step: `cloudloop-bake --if-changed` on inputs that did not change (open
//! the package, compare names, options and version, stream every input once through XXH3-64)
//! against the bake it replaces. Both run as the release binary in a child process, in this run,
//! on the same workload; the inputs were just written, so both read them from the page cache.

use std::process::Command;

use anyhow::{bail, Context};

use crate::child;
use crate::report::{secs, Report};

use super::Ctx;

/// Up-to-date checks timed; the median is reported.
const CHECKS: usize = 5;

impl Ctx {
    pub fn build_step(&mut self, r: &mut Report) -> anyhow::Result<()> {
        r.section("build step: cloudloop-bake --if-changed on unchanged inputs vs the bake");
        let out = self.tmp.join("workload-step.cloudloop");
        let depfile = self.tmp.join("workload-step.cloudloop.d");
        let mut args = child::raw_args(self.dims());
        args.extend([
            "--if-changed".to_string(),
            "--depfile".to_string(),
            depfile.display().to_string(),
        ]);
        let b = child::bake(&self.bins.bake, &self.workload, &out, &args)?;
        r.row(
            "bake (--if-changed, no package yet)",
            format!(
                "wall {} (bake total {})",
                secs(b.wall),
                secs(b.total_seconds)
            ),
        );
        let mut walls = Vec::with_capacity(CHECKS);
        for _ in 0..CHECKS {
            let run = child::run_measured(
                Command::new(&self.bins.bake)
                    .args(&self.workload)
                    .arg("-o")
                    .arg(&out)
                    .arg("--json")
                    .args(&args),
            )?;
            if !run.success {
                bail!(
                    "the --if-changed run failed ({}): {}",
                    run.exit,
                    run.stderr.trim()
                );
            }
            let v: serde_json::Value =
                serde_json::from_str(&run.stdout).context("parsing the --if-changed --json")?;
            if v.get("up_to_date").and_then(|u| u.as_bool()) != Some(true) {
                bail!(
                    "--if-changed re-baked unchanged inputs: {}",
                    run.stderr.trim()
                );
            }
            walls.push(run.wall);
        }
        walls.sort_by(f64::total_cmp);
        let check = walls[CHECKS / 2];
        let ratio = check / b.wall;
        r.goal(
            &format!("up-to-date check (median of {CHECKS}, wall)"),
            format!(
                "{} = {:.1}% of the bake (range {} .. {})",
                secs(check),
                100.0 * ratio,
                secs(walls[0]),
                secs(walls[CHECKS - 1])
            ),
            "<= 10% of a bake",
            ratio <= 0.10,
        );
        let bytes = b.f32_input_bytes as f64;
        r.row(
            "  input hashed per check",
            format!(
                "{:.0} MiB at {:.1} GB/s (streaming f32 sum, all threads: {:.1} GB/s)",
                bytes / (1024.0 * 1024.0),
                bytes / check / 1e9,
                self.lim.bw.read_all
            ),
        );
        Ok(())
    }
}
