//! The bounded bake (`--memory`): peak RSS against the frame count at a fixed budget (flat),
//! and a sequence far larger than its budget, its wall time as a ratio to the in-memory bake
//! of the same sequence (when that fits the machine) — issue 15, part 1.

use cloudloop_bake::ingest::machine_memory;

use crate::child;
use crate::report::{mib, Report};
use crate::synthetic;

use super::Ctx;

/// Frames simulated per sequence; longer sequences cycle through them.
const BASE_FRAMES: usize = 32;

impl Ctx {
    pub fn bounded(&mut self, r: &mut Report) -> anyhow::Result<()> {
        let cfg = self.cfg.clone();
        let (side, budget) = (cfg.bounded_side, cfg.bounded_budget);
        r.section(&format!(
            "bounded bake: peak RSS vs n at {side}³ under --memory {}",
            mib(budget as f64)
        ));
        r.note(format!(
            "{:>5} {:>10} {:>10} {:>8} {:>7} {:>12} {:>9}",
            "n", "input", "max RSS", "/budget", "block", "spill read", "wall"
        ));
        let base = synthetic::frames(side, BASE_FRAMES)?;
        let max_n = *cfg.bounded_counts.iter().max().unwrap_or(&64);
        let dir = self.tmp.join(format!("bounded-{side}"));
        let paths = synthetic::write_cycled(&dir, &base, max_n)?;
        let mut worst: f64 = 0.0;
        for &n in &cfg.bounded_counts {
            let out = self.tmp.join("bounded.cloudloop");
            let mut extra = child::raw_args([side; 3]);
            extra.extend(["--memory".into(), budget.to_string()]);
            let b = child::bake(&self.bins.bake, &paths[..n], &out, &extra)?;
            let _ = std::fs::remove_file(&out);
            let rss = b.max_rss.unwrap_or(0) as f64;
            worst = worst.max(rss - budget as f64);
            r.note(format!(
                "{:>5} {:>10} {:>10} {:>7.2}x {:>7} {:>12} {:>8.1}s",
                n,
                mib(b.f32_input_bytes as f64),
                mib(rss),
                rss / budget as f64,
                b.memory_u64("block_frames"),
                mib(b.memory_u64("spill_bytes_read") as f64),
                b.wall
            ));
        }
        r.goal(
            "bounded bake: peak RSS ≤ budget + 16 MiB at every n",
            format!("max RSS - budget = {}", mib(worst)),
            "≤ 16 MiB",
            worst <= (16 << 20) as f64,
        );
        drop(base);
        for p in &paths {
            let _ = std::fs::remove_file(p);
        }

        // A sequence larger than its budget, against the in-memory bake of the same frames.
        let (n, side, budget) = cfg.bounded_big;
        let input = (n * side.pow(3) * 4) as u64;
        r.section(&format!(
            "bounded bake: {n} frames of {side}³ ({}) under --memory {}",
            mib(input as f64),
            mib(budget as f64)
        ));
        let base = synthetic::frames(side, BASE_FRAMES)?;
        let dir = self.tmp.join(format!("bounded-big-{side}"));
        let paths = synthetic::write_cycled(&dir, &base, n)?;
        drop(base);
        let out = self.tmp.join("bounded-big.cloudloop");
        let mut extra = child::raw_args([side; 3]);
        extra.extend(["--memory".into(), budget.to_string()]);
        let b = child::bake(&self.bins.bake, &paths, &out, &extra)?;
        let rss = b.max_rss.unwrap_or(0) as f64;
        r.row(
            "bounded: wall, max RSS, block frames, spill read",
            format!(
                "{:.1} s, {} ({:.3}x the input), {} frames, {}",
                b.wall,
                mib(rss),
                rss / input as f64,
                b.memory_u64("block_frames"),
                mib(b.memory_u64("spill_bytes_read") as f64)
            ),
        );
        r.row(
            "bounded: stage seconds (ingest+spill, distances, att+encode)",
            format!(
                "{:.1}, {:.1}, {:.1}",
                b.stage("ingest"),
                b.stage("distances"),
                b.stage("attenuation+encode")
            ),
        );
        let available = machine_memory().ok().flatten().map_or(0, |m| m.0);
        if (input as f64) * 1.6 < available as f64 {
            let mem_out = self.tmp.join("bounded-mem.cloudloop");
            let m = child::bake(
                &self.bins.bake,
                &paths,
                &mem_out,
                &child::raw_args([side; 3]),
            )?;
            let same = std::fs::read(&out)? == std::fs::read(&mem_out)?;
            let _ = std::fs::remove_file(&mem_out);
            r.row(
                "in memory: wall, max RSS",
                format!("{:.1} s, {}", m.wall, mib(m.max_rss.unwrap_or(0) as f64)),
            );
            r.row(
                "bounded / in-memory wall time (same sequence, one run)",
                format!("{:.2}x; packages identical: {same}", b.wall / m.wall),
            );
        } else {
            r.note(format!(
                "in-memory comparison skipped: the input ({}) does not fit 1/1.6 of the \
                 available memory ({})",
                mib(input as f64),
                mib(available as f64)
            ));
        }
        let _ = std::fs::remove_file(&out);
        for p in &paths {
            let _ = std::fs::remove_file(p);
        }
        Ok(())
    }
}
