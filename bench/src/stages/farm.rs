//! The farm bake (`cloudloop-farm`, issue 15, part 3): every task of a plan run here one after
//! the other as child processes (each the fastest of 3 runs: tasks are idempotent), each task's
//! own times (`task --json`), the link, and the
//! one-shot bake of the same frames; the per-unit costs (per frame-voxel ingested, read back and
//! encoded, per pair-voxel of D, per frame-voxel linked) and, from them, the estimate of
//! ARCHITECTURE.md: 2000 frames of 512³ on 100 nodes.

use std::process::Command;

use anyhow::{bail, Context};

use crate::child;
use crate::report::{secs, Report};
use crate::synthetic;

use super::Ctx;

/// The sequence of the estimate: frames, side, nodes.
const EST: (f64, f64, f64) = (2000.0, 512.0, 100.0);

fn farm(bin: &std::path::Path, args: &[String]) -> anyhow::Result<child::ChildRun> {
    let run = child::run_measured(Command::new(bin).args(args))?;
    if !run.success {
        bail!(
            "cloudloop-farm {args:?} failed ({}): {}",
            run.exit,
            run.stderr
        );
    }
    Ok(run)
}

/// Repetitions of every task and of the link (tasks are idempotent); the fastest counts.
const REPS: usize = 3;

/// The fastest of [`REPS`] runs.
fn best(bin: &std::path::Path, args: &[String]) -> anyhow::Result<child::ChildRun> {
    let mut b = farm(bin, args)?;
    for _ in 1..REPS {
        let r = farm(bin, args)?;
        if r.wall < b.wall {
            b = r;
        }
    }
    Ok(b)
}

impl Ctx {
    pub fn farm(&mut self, r: &mut Report) -> anyhow::Result<()> {
        let (n, side, tasks) = self.cfg.farm;
        r.section(&format!(
            "farm bake: {n} frames of {side}³ in {tasks} tasks per stage, run one at a time"
        ));
        let bin = child::sibling_binary("cloudloop-farm")?;
        let base = synthetic::frames(side, n.min(32))?;
        let dir = self.tmp.join(format!("farm-{side}"));
        let paths = synthetic::write_cycled(&dir, &base, n)?;
        drop(base);
        let one = self.tmp.join("farm-one.cloudloop");
        let linked = self.tmp.join("farm-linked.cloudloop");
        let work = self.tmp.join("farm-work");
        let raw = child::raw_args([side; 3]);
        let mut b = child::bake(&self.bins.bake, &paths, &one, &raw)?;
        for _ in 1..REPS {
            let r = child::bake(&self.bins.bake, &paths, &one, &raw)?;
            if r.wall < b.wall {
                b = r;
            }
        }

        let mut args: Vec<String> = vec!["plan".into()];
        args.extend(paths.iter().map(|p| p.display().to_string()));
        args.extend(raw.iter().cloned());
        args.extend([
            "-o".into(),
            linked.display().to_string(),
            "--tasks".into(),
            tasks.to_string(),
            "--work".into(),
            work.display().to_string(),
        ]);
        let plan = farm(&bin, &args)?;
        let w = work.display().to_string();
        let (mut s1_wall, mut s2_wall, mut max1, mut max2) = (0.0, 0.0, 0f64, 0f64);
        let (mut ingest, mut read, mut tile, mut encode) = (0.0, 0.0, 0.0, 0.0);
        let (mut pairs, mut frames_read) = (0u64, 0u64);
        for stage in [1u32, 2] {
            for i in 0..tasks.min(n) {
                let run = best(
                    &bin,
                    &[
                        "task".into(),
                        w.clone(),
                        "--stage".into(),
                        stage.to_string(),
                        "--index".into(),
                        i.to_string(),
                        "--json".into(),
                    ],
                )?;
                let j: serde_json::Value =
                    serde_json::from_str(run.stdout.trim()).context("task --json")?;
                let f = |k: &str| j[k].as_f64().unwrap_or(0.0);
                if stage == 1 {
                    s1_wall += run.wall;
                    max1 = max1.max(run.wall);
                    ingest += f("ingest_seconds");
                } else {
                    s2_wall += run.wall;
                    max2 = max2.max(run.wall);
                    read += f("read_seconds");
                    tile += f("tile_seconds");
                    encode += f("encode_seconds");
                    pairs += f("pairs") as u64;
                    frames_read += f("frames_read") as u64;
                }
            }
        }
        let link = best(&bin, &["link".into(), w.clone()])?;
        let same = std::fs::read(&one)? == std::fs::read(&linked)?;
        let _ = std::fs::remove_dir_all(&work);
        let _ = std::fs::remove_file(&one);
        let _ = std::fs::remove_file(&linked);
        for p in &paths {
            let _ = std::fs::remove_file(p);
        }

        let v = (side * side * side) as f64;
        let nf = n as f64;
        let farm_total = plan.wall + s1_wall + s2_wall + link.wall;
        r.row(
            "one-shot cloudloop-bake wall (best of 3, as every task)",
            secs(b.wall),
        );
        r.row("plan (hashes every input)", secs(plan.wall));
        r.row(
            "stage 1: sum of task walls (slowest task)",
            format!("{} ({})", secs(s1_wall), secs(max1)),
        );
        r.row(
            "stage 2: sum of task walls (slowest task)",
            format!("{} ({})", secs(s2_wall), secs(max2)),
        );
        r.row("link wall", secs(link.wall));
        r.row(
            "farm total (serial) / one-shot bake",
            format!("{:.2}x", farm_total / b.wall),
        );
        // Per-unit costs on this machine (all its cores per task).
        let c_ingest = ingest / (nf * v);
        let c_pair = tile / (pairs.max(1) as f64 * v);
        let c_encode = encode / (nf * v);
        let c_link = link.wall / (nf * v);
        // Stage-2 read-back, per frame-voxel read (its block, and each tile's one or two).
        let c_read = read / (frames_read.max(1) as f64 * v);
        r.row(
            "ingest per frame-voxel (read, validate, write f32)",
            format!("{:.2} ns", c_ingest * 1e9),
        );
        r.row(
            "D per pair-voxel (eq. 1 tiles)",
            format!("{:.3} ns", c_pair * 1e9),
        );
        r.row(
            "encode per frame-voxel (eq. 3, quantize, compress)",
            format!("{:.2} ns", c_encode * 1e9),
        );
        r.row(
            "stage-2 read-back per frame-voxel read (local disk, page cache)",
            format!("{:.2} ns", c_read * 1e9),
        );
        r.row("link per frame-voxel", format!("{:.2} ns", c_link * 1e9));

        let (en, es, nodes) = EST;
        let ev = es * es * es;
        let per_task_frames = (en / nodes).ceil();
        let t1 = per_task_frames * ev * c_ingest;
        let t2_tiles = en * (en - 1.0) / 2.0 / nodes * ev * c_pair;
        let t2_encode = per_task_frames * ev * c_encode;
        // A stage-2 task reads its block and, per tile, two blocks: (B + 1) / 2 tiles of B =
        // nodes blocks, so about (B + 2) blocks of en / B frames.
        let t2_read = (nodes + 2.0) * per_task_frames * ev * c_read;
        let t_link = en * ev * c_link;
        r.row(
            &format!("estimate {en} x {es}³ on {nodes} nodes: stage 1"),
            secs(t1),
        );
        r.row(
            "  stage 2 (tiles + encode + read-back)",
            format!(
                "{} ({} + {} + {})",
                secs(t2_tiles + t2_encode + t2_read),
                secs(t2_tiles),
                secs(t2_encode),
                secs(t2_read)
            ),
        );
        r.row("  link (one node)", secs(t_link));
        r.row(
            "  total",
            secs(t1 + t2_tiles + t2_encode + t2_read + t_link),
        );
        r.goal(
            "farm bake: the linked package is byte-identical to the one-shot bake",
            if same {
                "identical".into()
            } else {
                "differs".into()
            },
            "identical",
            same,
        );
        Ok(())
    }
}
