//! The sections of the table, in the order they run.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use cloudloop_bake::{attenuation, distance, pipeline};
use cloudloop_format::{ChannelInfo, ChannelKind};
use cloudloop_player::blend::{self, ExactTable};
use cloudloop_player::{BlendMode, Player, PlayerOptions};

use crate::child::{self, BakeRun};
use crate::limits::{self, best_of, best_of_pair, time, Bandwidth, Peak, PeakKernel};
use crate::report::{mib, secs, Report};
use crate::synthetic;
use crate::Config;

const GIB: f64 = 1024.0 * 1024.0 * 1024.0;
/// Memory budget for the "largest sequence that bakes" estimate.
const BUDGET_BYTES: f64 = 24.0 * GIB;

#[derive(Debug, Clone)]
pub struct Bins {
    pub bake: PathBuf,
    pub play: PathBuf,
}

#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub peak_compiled: Peak,
    pub bw: Bandwidth,
}

pub fn limits(r: &mut Report, cfg: &Config) -> Limits {
    r.section("machine limits (measured in this run)");
    let kc = PeakKernel::compiled();
    let peak_compiled = limits::measure_peak(kc, 0.15);
    let line = |p: &Peak| {
        format!(
            "{:>6.1} GFLOP/s 1 thread, {:>6.1} GFLOP/s {} threads",
            p.single, p.all, p.threads
        )
    };
    r.row(
        &format!("peak, compiled ISA: {}", kc.describe()),
        line(&peak_compiled),
    );
    r.row(
        "peak, best ISA of this CPU",
        "not measured: the build cannot run it without unsafe dispatch (see BENCHMARKS.md)",
    );
    r.note(
        "  (12 independent register-resident chains c = c*m + a per thread; 2 flops per mul+add or FMA)",
    );
    let bw = limits::measure_bandwidth(cfg.bandwidth_bytes);
    r.row(
        &format!("memcpy {}", mib(bw.bytes as f64)),
        format!(
            "{:>6.1} GB/s 1 thread, {:>6.1} GB/s all threads (bytes copied; traffic is 2x)",
            bw.copy_single, bw.copy_all
        ),
    );
    r.row(
        &format!("streaming f32 sum {}", mib(bw.bytes as f64)),
        format!(
            "{:>6.1} GB/s 1 thread, {:>6.1} GB/s all threads (bytes read)",
            bw.read_single, bw.read_all
        ),
    );
    Limits { peak_compiled, bw }
}

/// State carried between sections.
#[derive(Debug)]
pub struct Ctx {
    cfg: Config,
    bins: Bins,
    tmp: PathBuf,
    lim: Limits,
    /// Synthetic sequences already on disk: (side, paths).
    seqs: Vec<(usize, Vec<PathBuf>)>,
    /// Frame 5 of other sides' sequences, for the attenuation section.
    extra_frames: Vec<(usize, Vec<f32>)>,
    /// The workload in memory (dropped once written to disk).
    frames: Vec<Vec<f32>>,
    workload: Vec<PathBuf>,
    pkg_zstd: Option<PathBuf>,
    pkg_raw: Option<PathBuf>,
    pkg_steady: Option<PathBuf>,
    /// Measured eq. 1 throughput (flops/s) of the production kernel.
    distance_rate: f64,
}

impl Ctx {
    pub fn new(cfg: &Config, bins: Bins, tmp: PathBuf, lim: Limits) -> Ctx {
        Ctx {
            seqs: Vec::new(),
            extra_frames: Vec::new(),
            cfg: cfg.clone(),
            bins,
            tmp,
            lim,
            frames: Vec::new(),
            workload: Vec::new(),
            pkg_zstd: None,
            pkg_raw: None,
            pkg_steady: None,
            distance_rate: 0.0,
        }
    }

    fn dims(&self) -> [usize; 3] {
        [self.cfg.side; 3]
    }

    fn voxels(&self) -> usize {
        self.cfg.side.pow(3)
    }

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

    pub fn distances(&mut self, r: &mut Report) {
        let (n, nv) = (self.frames.len(), self.voxels());
        r.section(&format!(
            "distances D_ij (eq. 1): {n} frames x {}^3",
            self.cfg.side
        ));
        let refs: Vec<&[f32]> = self.frames.iter().map(|f| f.as_slice()).collect();
        let flops = distance::distance_flops(n, nv);
        let (mut fast, mut naive) = (Vec::new(), Vec::new());
        let (tf, tn) = best_of_pair(
            self.cfg.distance_reps,
            || fast = distance::distance_matrix(black_box(&refs)),
            || naive = distance::distance_matrix_naive(black_box(&refs)),
        );
        let (gf, gn) = (flops / tf / 1e9, flops / tn / 1e9);
        self.distance_rate = flops / tf;
        r.row(
            "flops counted (distance_flops: 3 per pair-voxel)",
            format!("{:.2} GFLOP", flops / 1e9),
        );
        r.row(
            "distance_matrix (blocked f32 lanes, rayon)",
            format!(
                "{:>9}  {gf:>6.2} GFLOP/s  (best of {})",
                secs(tf),
                self.cfg.distance_reps
            ),
        );
        r.row(
            "distance_matrix_naive (f64 double loop, 1 thread)",
            format!("{:>9}  {gn:>6.2} GFLOP/s", secs(tn)),
        );
        let max_rel = fast
            .iter()
            .zip(&naive)
            .filter(|(_, &b)| b > 0.0)
            .map(|(&a, &b)| ((a - b) / b).abs())
            .fold(0f64, f64::max);
        r.row(
            "max relative difference fast vs naive",
            format!("{max_rel:.2e}"),
        );
        let x = tn / tf;
        r.goal(
            "speed-up over naive",
            format!("{x:.1}x"),
            ">= 10x",
            x >= 10.0,
        );
        let pc = self.lim.peak_compiled;
        let pct = 100.0 * gf / pc.all;
        r.goal(
            "share of the compiled-ISA peak, all threads",
            format!(
                "{pct:.0}% of {:.1} GFLOP/s ({})",
                pc.all,
                pc.kernel.describe()
            ),
            ">= 30%",
            pct >= 30.0,
        );
        if let Ok(pool) = rayon::ThreadPoolBuilder::new().num_threads(1).build() {
            let t1 = best_of(1, Duration::ZERO, || {
                black_box(pool.install(|| distance::distance_matrix(black_box(&refs))));
            });
            let g1 = flops / t1 / 1e9;
            r.row(
                "distance_matrix on 1 thread",
                format!(
                    "{:>9}  {g1:>6.2} GFLOP/s = {:.0}% of the 1-thread peak {:.1}; {:.1}x naive",
                    secs(t1),
                    100.0 * g1 / pc.single,
                    pc.single,
                    tn / t1
                ),
            );
        }
        r.note(
            "  ceiling: eq. 1 is sub + mul + add per pair-voxel; with FMA (sub + fma) or with 2 add + 2 mul\n  \
             pipes (AMD Zen) the add side saturates first, so at most 75% of the a*b+c peak is reachable",
        );
    }

    pub fn attenuation(&mut self, r: &mut Report) {
        let sun = pipeline::DEFAULT_SUN;
        let k = pipeline::DEFAULT_EXTINCTION;
        for &side in &self.cfg.march_sides.clone() {
            let dims = [side; 3];
            let nv = side.pow(3);
            r.section(&format!(
                "attenuation (eq. 3): one {side}^3 frame, sun {sun:?}, K {k}"
            ));
            let frame = if side == self.cfg.side && self.frames.len() > 5 {
                self.frames[5].clone()
            } else if let Some((_, f)) = self.extra_frames.iter().find(|(s, _)| *s == side) {
                f.clone()
            } else {
                match synthetic::frames(side, 6) {
                    Ok(mut f) => f.swap_remove(5),
                    Err(e) => {
                        r.row("frame", format!("could not simulate: {e:#}"));
                        continue;
                    }
                }
            };
            let mut tau = vec![0f32; nv];
            let mut l = vec![0f32; nv];
            let t_od = best_of(5, Duration::from_millis(400), || {
                attenuation::optical_depth(black_box(&frame), dims, sun, k, &mut tau)
            });
            let t_att = best_of(5, Duration::from_millis(400), || {
                attenuation::attenuation(black_box(&frame), dims, sun, k, &mut l)
            });
            let mut tau_m = vec![0f32; nv];
            let (t_m, ()) =
                time(|| attenuation::optical_depth_raymarch(&frame, dims, sun, k, 0.5, &mut tau_m));
            let (mut max_dl, mut sum_dl) = (0f64, 0f64);
            for (&a, &b) in tau.iter().zip(&tau_m) {
                let d = ((-a).exp() - (-b).exp()).abs() as f64;
                max_dl = max_dl.max(d);
                sum_dl += d;
            }
            let (hs, hp) = limits::memcpy_seconds(nv * 4, Duration::from_millis(200));
            let (cs, cp) = limits::memcpy_cold_seconds(nv * 4, Duration::from_millis(200));
            let mc = cs.min(cp);
            let ns = |t: f64| t * 1e9 / nv as f64;
            r.row(
                "optical_depth (O(N) sheared sweep, rayon)",
                format!("{:>9}  {:.2} ns/voxel", secs(t_od), ns(t_od)),
            );
            r.row(
                "attenuation = optical_depth + exp",
                format!("{:>9}  {:.2} ns/voxel", secs(t_att), ns(t_att)),
            );
            r.row(
                "optical_depth_raymarch, step 0.5 (every voxel)",
                format!("{:>9}  {:.1} ns/voxel (one run)", secs(t_m), ns(t_m)),
            );
            r.row("speed-up over the ray march", format!("{:.0}x", t_m / t_od));
            r.row(
                "|L_sweep - L_march|, L = exp(-tau)",
                format!("max {max_dl:.4}, mean {:.2e}", sum_dl / nv as f64),
            );
            r.row(
                &format!(
                    "memcpy of the volume ({}), source not cached",
                    mib((nv * 4) as f64)
                ),
                format!(
                    "{:>9}  (1 thread {}, all threads {}; cached source: {})",
                    secs(mc),
                    secs(cs),
                    secs(cp),
                    secs(hs.min(hp))
                ),
            );
            let floor = (nv * 4) as f64 / (self.lim.bw.copy_all * 1e9);
            r.row(
                "DRAM floor: 4 B read + 4 B written per voxel",
                format!(
                    "{:>9}  at the big-memcpy rate; optical_depth = {:.1}x it",
                    secs(floor),
                    t_od / floor
                ),
            );
            let x = t_od / mc;
            r.goal(
                &format!("optical_depth / memcpy, {side}^3"),
                format!("{x:.1}x"),
                "<= 5x",
                x <= 5.0,
            );
            r.row("attenuation / memcpy", format!("{:.1}x", t_att / mc));
        }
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

    pub fn player(&mut self, r: &mut Report) -> anyhow::Result<()> {
        let (Some(raw), Some(zstd)) = (self.pkg_raw.clone(), self.pkg_zstd.clone()) else {
            bail!("the workload packages were not baked");
        };
        let side = self.cfg.side;
        let threads = rayon::current_num_threads();
        r.section(&format!(
            "player: frames/s on the workload ({side}^3, 8-bit, {threads} threads; plain and crossfade frames timed separately)"
        ));
        let dims_v = self.voxels();
        let plane_bytes = 2 * dims_v; // two 8-bit channels
        let (hs, hp) = limits::memcpy_seconds(plane_bytes, Duration::from_millis(300));
        let (cs, cp) = limits::memcpy_cold_seconds(plane_bytes, Duration::from_millis(300));
        let mc = cs.min(cp);
        r.row(
            &format!(
                "memcpy of one frame's two channels ({}), not cached",
                mib(plane_bytes as f64)
            ),
            format!(
                "{:>9} = {:.0} frames/s (1 thread {}, all threads {}; cached source: {})",
                secs(mc),
                1.0 / mc,
                secs(cs),
                secs(cp),
                secs(hs.min(hp))
            ),
        );
        let secs_play = self.cfg.play_seconds;
        let base = PlayerOptions {
            seed: 7,
            ..PlayerOptions::default()
        };
        let st = play(&raw, base, secs_play)?;
        for (kind, n, t) in [
            ("plain", st.plain_n, st.plain_s),
            ("crossfade", st.cf_n, st.cf_s),
        ] {
            let per = t / n.max(1) as f64;
            let x = per / mc;
            r.goal(
                &format!("raw package, {kind} frames"),
                format!(
                    "{:>7.0} frames/s ({} frames, {}/frame) = {x:.2}x memcpy",
                    1.0 / per,
                    n,
                    secs(per)
                ),
                "<= 3x memcpy",
                n > 0 && x <= 3.0,
            );
        }
        let st_nocrc = play(
            &raw,
            PlayerOptions {
                check_raw_crc: false,
                ..base
            },
            secs_play,
        )?;
        r.row(
            "raw, check_raw_crc = false (plain / crossfade)",
            format!(
                "{:.0} / {:.0} frames/s",
                st_nocrc.plain_n as f64 / st_nocrc.plain_s,
                st_nocrc.cf_n as f64 / st_nocrc.cf_s
            ),
        );
        let crc_s = st.plain_s / st.plain_n.max(1) as f64
            - st_nocrc.plain_s / st_nocrc.plain_n.max(1) as f64;
        r.row(
            "  => CRC-32 of a plain frame's two planes",
            format!(
                "{} = {:.1} GB/s; the zero-copy frame without it is {:.2}x memcpy",
                secs(crc_s),
                plane_bytes as f64 / crc_s / 1e9,
                st_nocrc.plain_s / st_nocrc.plain_n.max(1) as f64 / mc
            ),
        );
        let st = play(&zstd, base, secs_play)?;
        for (kind, n, t) in [
            ("plain", st.plain_n, st.plain_s),
            ("crossfade", st.cf_n, st.cf_s),
        ] {
            let per = t / n.max(1) as f64;
            r.goal(
                &format!("zstd package, {kind} frames, {side}^3"),
                format!(
                    "{:>7.0} frames/s ({} frames, {}/frame) = {:.1}x memcpy",
                    1.0 / per,
                    n,
                    secs(per),
                    per / mc
                ),
                &format!(
                    ">= 200 fps{}",
                    if side == 128 {
                        ""
                    } else {
                        " (stated for 128^3)"
                    }
                ),
                n > 0 && 1.0 / per >= 200.0,
            );
        }
        r.row(
            "zstd, whole stream",
            format!(
                "{:.0} frames/s ({:.0}% crossfade frames)",
                (st.plain_n + st.cf_n) as f64 / (st.plain_s + st.cf_s),
                100.0 * st.cf_n as f64 / (st.plain_n + st.cf_n).max(1) as f64
            ),
        );
        if let Some(steady) = self.pkg_steady.clone() {
            let st = play(&steady, base, secs_play.min(1.0))?;
            r.row(
                "samples/mantaflow-steady package (plain / crossfade)",
                format!(
                    "{:.0} / {:.0} frames/s",
                    st.plain_n as f64 / st.plain_s,
                    st.cf_n as f64 / st.cf_s
                ),
            );
        }
        Ok(())
    }

    pub fn blend(&mut self, r: &mut Report) -> anyhow::Result<()> {
        r.section("cheap attenuation blend: linear (eq. 6 read linearly) vs exact (eq. 5)");
        if let Some(steady) = self.pkg_steady.clone() {
            blend_accuracy(r, &steady)?;
        } else {
            r.row("accuracy on real frames", "skipped: samples/ not found");
        }
        let zstd = self.pkg_zstd.clone().context("workload package missing")?;
        blend_speed(r, &zstd)?;
        Ok(())
    }

    pub fn render(&mut self, r: &mut Report, samples: Option<&Path>) -> anyhow::Result<()> {
        let zstd = self.pkg_zstd.clone().context("workload package missing")?;
        r.section(&format!(
            "render: 256x256, precomputed attenuation vs light march per sample ({} threads)",
            rayon::current_num_threads()
        ));
        crate::render::workload(r, &zstd, self.cfg.full)?;
        r.section("render: the same VDB frame through our renderer and OpenVDB's vdb_render");
        match samples {
            Some(dir) => crate::render::vdb(r, dir, &self.tmp)?,
            None => r.row("vdb_render comparison", "skipped: samples/ not found"),
        }
        Ok(())
    }

    pub fn scaling(&mut self, r: &mut Report) -> anyhow::Result<()> {
        let cfg = self.cfg.clone();
        r.section("how cost grows: bake stages (seconds) vs frames n and grid N (zstd, defaults)");
        r.note(format!(
            "{:>5} {:>5} {:>8} {:>9} {:>11} {:>10} {:>7} {:>8} {:>6} {:>10} {:>6}",
            "n",
            "grid",
            "ingest",
            "distances",
            "transitions",
            "att+encode",
            "write",
            "total",
            "D %",
            "max RSS",
            "/input"
        ));
        // Sequences on disk, reused where possible: side -> paths.
        let mut seqs: Vec<(usize, Vec<PathBuf>)> = vec![(cfg.side, self.workload.clone())];
        seqs.extend(self.seqs.iter().cloned());
        let mut paths_for = |side: usize, n: usize, tmp: &Path| -> anyhow::Result<Vec<PathBuf>> {
            if let Some((_, p)) = seqs.iter().find(|(s, p)| *s == side && p.len() >= n) {
                return Ok(p[..n].to_vec());
            }
            let dir = tmp.join(format!("seq-{side}"));
            let want = n.max(if side == cfg.scale_side {
                *cfg.scale_counts.iter().max().unwrap_or(&n)
            } else {
                n
            });
            let (p, _) = synthetic::write_sequence(&dir, side, want, usize::MAX)?;
            seqs.push((side, p.clone()));
            Ok(p[..n].to_vec())
        };
        let mut by_n = Vec::new();
        let mut by_side = Vec::new();
        let mut runs: Vec<(usize, usize)> = cfg
            .scale_counts
            .iter()
            .map(|&n| (n, cfg.scale_side))
            .collect();
        runs.extend(cfg.scale_sides.iter().map(|&s| (cfg.scale_frames, s)));
        runs.dedup();
        let mut done: Vec<((usize, usize), BakeRun)> = Vec::new();
        for (n, side) in runs {
            if done.iter().any(|(k, _)| *k == (n, side)) {
                continue;
            }
            let inputs = paths_for(side, n, &self.tmp)?;
            let out = self.tmp.join(format!("scale-{n}-{side}.cloudloop"));
            let b = child::bake(&self.bins.bake, &inputs, &out, &child::raw_args([side; 3]))?;
            let _ = std::fs::remove_file(&out);
            let rss = b.max_rss.unwrap_or(0) as f64;
            r.note(format!(
                "{:>5} {:>4}³ {:>8.3} {:>9.3} {:>11.3} {:>10.3} {:>7.3} {:>8.3} {:>5.0}% {:>10} {:>5.2}x",
                n,
                side,
                b.stage("ingest"),
                b.stage("distances"),
                b.stage("transitions"),
                b.stage("attenuation+encode"),
                b.stage("write"),
                b.total_seconds,
                100.0 * b.stage("distances") / b.total_seconds,
                mib(rss),
                rss / b.f32_input_bytes as f64
            ));
            if side == cfg.scale_side {
                by_n.push((n, b.clone()));
            }
            if n == cfg.scale_frames {
                by_side.push((side, b.clone()));
            }
            done.push(((n, side), b));
        }
        by_side.sort_by_key(|(s, _)| *s);
        scaling_analysis(r, &cfg, &by_n, &by_side, self.distance_rate);
        Ok(())
    }
}

/// Frames/s of a player, split by frame kind.
#[derive(Debug, Default, Clone, Copy)]
struct PlayStats {
    plain_n: u64,
    plain_s: f64,
    cf_n: u64,
    cf_s: f64,
}

/// Play `pkg` for about `seconds` (after touching every mapped page and a warm-up), timing every
/// `next_frame` call and splitting plain from crossfade frames by `FrameView.spec.b`.
fn play(pkg: &Path, opts: PlayerOptions, seconds: f64) -> anyhow::Result<PlayStats> {
    let mut p =
        Player::open_with(pkg, opts).with_context(|| format!("opening {}", pkg.display()))?;
    // Fault the map in: every page of every plane (the package is in the page cache already,
    // it was just written).
    let mut touched = 0u64;
    {
        let pk = p.package();
        for f in 0..pk.frames() {
            for c in 0..2 {
                if let Some(b) = pk.plane_bytes(f, c) {
                    touched += b.iter().step_by(4096).map(|&x| x as u64).sum::<u64>();
                }
            }
        }
    }
    black_box(touched);
    for _ in 0..2 * p.package().frames() {
        black_box(p.next_frame()?.density.len());
    }
    let mut st = PlayStats::default();
    let start = Instant::now();
    loop {
        let t = Instant::now();
        let f = p.next_frame()?;
        let cf = f.spec.b.is_some();
        black_box((f.density.first(), f.attenuation.last()));
        let dt = t.elapsed().as_secs_f64();
        if cf {
            st.cf_n += 1;
            st.cf_s += dt;
        } else {
            st.plain_n += 1;
            st.plain_s += dt;
        }
        let el = start.elapsed().as_secs_f64();
        if (el >= seconds && st.cf_n >= 20 && st.plain_n >= 20) || el >= 4.0 * seconds {
            break;
        }
    }
    Ok(st)
}

fn blend_accuracy(r: &mut Report, pkg: &Path) -> anyhow::Result<()> {
    let base = PlayerOptions {
        seed: 7,
        ..PlayerOptions::default()
    };
    let mut lin = Player::open_with(pkg, base)?;
    let mut exa = Player::open_with(
        pkg,
        PlayerOptions {
            blend: BlendMode::Exact,
            ..base
        },
    )?;
    let meta = lin.package().meta().clone();
    let dims = lin.dims();
    let nv: usize = dims.iter().product();
    let (mut la, mut le, mut lt, mut rho) = (
        vec![0f32; nv],
        vec![0f32; nv],
        vec![0f32; nv],
        vec![0f32; nv],
    );
    #[derive(Default)]
    struct Err {
        max: f64,
        sum: f64,
    }
    impl Err {
        fn add(&mut self, a: &[f32], b: &[f32]) {
            for (&x, &y) in a.iter().zip(b) {
                let d = (x - y).abs() as f64;
                self.max = self.max.max(d);
                self.sum += d;
            }
        }
    }
    let (mut lin_exa, mut exa_true, mut lin_true) =
        (Err::default(), Err::default(), Err::default());
    let (mut crossfades, mut voxels) = (0u64, 0u64);
    for _ in 0..2000 {
        let fl = lin.next_frame()?;
        let spec = fl.spec;
        if spec.b.is_none() {
            exa.next_frame()?;
            continue;
        }
        fl.attenuation_f32(&mut la)?;
        fl.density_f32(&mut rho)?;
        let fe = exa.next_frame()?;
        if fe.spec != spec {
            bail!("linear and exact players diverged at frame {}", spec.frame);
        }
        fe.attenuation_f32(&mut le)?;
        // The attenuation the crossfaded (quantized) density actually casts.
        attenuation::attenuation(&rho, dims, meta.sun_direction, meta.extinction, &mut lt);
        lin_exa.add(&la, &le);
        exa_true.add(&le, &lt);
        lin_true.add(&la, &lt);
        crossfades += 1;
        voxels += nv as u64;
    }
    if crossfades == 0 {
        r.row("accuracy on real frames", "no crossfade in 2000 frames");
        return Ok(());
    }
    let v = voxels as f64;
    r.row(
        "samples/mantaflow-steady, crossfade frames",
        format!("{crossfades} of 2000 output frames (seed 7), 8-bit attenuation"),
    );
    r.row(
        "|linear - exact| (player outputs)",
        format!("max {:.4}, mean {:.2e}", lin_exa.max, lin_exa.sum / v),
    );
    r.row(
        "|exact - L of the blended density| (re-lit)",
        format!("max {:.4}, mean {:.2e}", exa_true.max, exa_true.sum / v),
    );
    r.row(
        "|linear - L of the blended density| (re-lit)",
        format!("max {:.4}, mean {:.2e}", lin_true.max, lin_true.sum / v),
    );
    Ok(())
}

fn blend_speed(r: &mut Report, pkg: &Path) -> anyhow::Result<()> {
    let mut p = Player::open_with(
        pkg,
        PlayerOptions {
            threads: 1,
            ..PlayerOptions::default()
        },
    )?;
    let info8 = p.channels()[1];
    let mut planes: Vec<(u32, Vec<u8>)> = Vec::new();
    for _ in 0..10_000 {
        let f = p.next_frame()?;
        if f.spec.b.is_none()
            && planes
                .iter()
                .all(|(a, _)| (*a as i64 - f.spec.a as i64).abs() > 3)
        {
            planes.push((f.spec.a, f.attenuation.to_vec()));
            if planes.len() == 2 {
                break;
            }
        }
    }
    if planes.len() < 2 || info8.bits != 8 {
        r.row("blend kernels", "skipped: could not pick two 8-bit planes");
        return Ok(());
    }
    let (a, b) = (&planes[0].1, &planes[1].1);
    let nv = a.len();
    let w = 0.4f32;
    let mut out = vec![0u8; nv];
    let mt = Duration::from_millis(300);
    let t_lin = best_of(5, mt, || blend::lerp_q8(w, black_box(a), b, &mut out));
    let t_build = best_of(3, mt, || {
        black_box(ExactTable::new(w, &info8));
    });
    let table = ExactTable::new(w, &info8);
    let t_tab = best_of(5, mt, || table.apply(black_box(a), b, &mut out));
    // The naive exact blend: dequantize, L_a^w L_b^(1-w) per voxel (log2/exp2), requantize.
    let s = info8.scale;
    let t_pow = best_of(3, mt, || {
        for ((o, &x), &y) in out.iter_mut().zip(black_box(a)).zip(b) {
            let l = blend::attenuation_exact(w, x as f32 * s, y as f32 * s);
            *o = (l / s).round().clamp(0.0, 255.0) as u8;
        }
    });
    let a16: Vec<u8> = a
        .iter()
        .flat_map(|&q| (q as u16 * 257).to_le_bytes())
        .collect();
    let b16: Vec<u8> = b
        .iter()
        .flat_map(|&q| (q as u16 * 257).to_le_bytes())
        .collect();
    let info16 = ChannelInfo {
        kind: ChannelKind::Attenuation,
        bits: 16,
        scale: 1.0 / 65535.0,
    };
    let mut out16 = vec![0u8; 2 * nv];
    let t_lin16 = best_of(5, mt, || {
        blend::lerp_q16(w, black_box(&a16), &b16, &mut out16)
    });
    let t_ex16 = best_of(3, mt, || {
        blend::exact_q16(&info16, w, black_box(&a16), &b16, &mut out16)
    });
    let ns = |t: f64| t * 1e9 / nv as f64;
    r.row(
        &format!("kernels on one workload plane ({nv} voxels), 1 thread"),
        format!("w = {w}"),
    );
    r.row(
        "8-bit linear (lerp_q8, fixed point)",
        format!("{:>9}  {:.3} ns/voxel", secs(t_lin), ns(t_lin)),
    );
    r.row(
        "8-bit exact via 256x256 table (ExactTable::apply)",
        format!(
            "{:>9}  {:.3} ns/voxel = {:.1}x linear (+ {} per table, once per weight)",
            secs(t_tab),
            ns(t_tab),
            t_tab / t_lin,
            secs(t_build)
        ),
    );
    r.row(
        "8-bit exact per voxel (log2/exp2, naive)",
        format!(
            "{:>9}  {:.3} ns/voxel = {:.1}x linear",
            secs(t_pow),
            ns(t_pow),
            t_pow / t_lin
        ),
    );
    r.row(
        "16-bit linear (lerp_q16)",
        format!("{:>9}  {:.3} ns/voxel", secs(t_lin16), ns(t_lin16)),
    );
    r.row(
        "16-bit exact per voxel (exact_q16)",
        format!(
            "{:>9}  {:.3} ns/voxel = {:.1}x linear",
            secs(t_ex16),
            ns(t_ex16),
            t_ex16 / t_lin16
        ),
    );
    Ok(())
}

/// Least-squares line y = a + b x.
fn fit_line(pts: &[(f64, f64)]) -> (f64, f64) {
    let n = pts.len() as f64;
    if pts.len() < 2 {
        return (0.0, pts.first().map_or(0.0, |p| p.1 / p.0.max(1.0)));
    }
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |(a, b), p| (a + p.0, b + p.1));
    let (mx, my) = (sx / n, sy / n);
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let b = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    (my - b * mx, b)
}

fn scaling_analysis(
    r: &mut Report,
    cfg: &Config,
    by_n: &[(usize, BakeRun)],
    by_side: &[(usize, BakeRun)],
    distance_rate: f64,
) {
    let Some((n_max, big)) = by_n.iter().max_by_key(|(n, _)| *n) else {
        return;
    };
    let nv = cfg.scale_side.pow(3) as f64;
    let nm = *n_max as f64;
    // Quadratic part (D and the n x n transition work) and linear part (per-frame stages).
    let quad = big.stage("distances") + big.stage("transitions");
    let lin = big.total_seconds - quad;
    let c = quad / (nm * nm * nv); // seconds per frame² per voxel
    let e = lin / (nm * nv); // seconds per frame per voxel
    let n_cross = e / c;
    r.row(
        "per-frame stages (ingest, attenuation+encode, write)",
        format!("{:.2} ns per voxel per frame (from n = {n_max})", e * 1e9),
    );
    r.row(
        "D + transitions (O(n^2 N))",
        format!(
            "{:.3} ns per voxel per frame pair (from n = {n_max})",
            c * 1e9
        ),
    );
    r.row(
        "D dominates the bake beyond",
        format!("n ≈ {n_cross:.0} frames (where c·n² = e·n, independent of N)"),
    );
    if let Some(first) = by_n
        .iter()
        .find(|(_, b)| b.stage("distances") > b.total_seconds / 2.0)
    {
        r.row(
            "  first measured n with D > 50% of the bake",
            format!("n = {}", first.0),
        );
    }
    // Memory per frame.
    let pts: Vec<(f64, f64)> = by_n
        .iter()
        .filter_map(|(n, b)| b.max_rss.map(|m| (*n as f64, m as f64)))
        .collect();
    if pts.len() >= 2 {
        let (a, b) = fit_line(&pts);
        r.row(
            &format!("max RSS vs n at {}^3 (least squares)", cfg.scale_side),
            format!(
                "{} + n x {} per frame (= {:.2}x the f32 frame)",
                mib(a.max(0.0)),
                mib(b),
                b / (nv * 4.0)
            ),
        );
        for side in [64usize, 128, 256] {
            let scale = side.pow(3) as f64 / nv;
            let per = b * scale;
            // a + per·n + 24 n² <= budget: D and the window cost are n×n f64 each (16 n²
            // bytes), 8 n² more for the transition work and slack.
            let qa = 24.0;
            let disc = per * per + 4.0 * qa * (BUDGET_BYTES - a.max(0.0));
            let n = ((-per + disc.sqrt()) / (2.0 * qa)).floor();
            let d_secs = distance::distance_flops(n as usize, side.pow(3)) / distance_rate.max(1.0);
            r.row(
                &format!("  largest sequence in 24 GiB at {side}^3 (+24 n² B)"),
                format!(
                    "n ≈ {n:.0} frames ({} of f32 input); D alone then ≈ {} at this run's {:.1} GFLOP/s",
                    mib(n * side.pow(3) as f64 * 4.0),
                    secs(d_secs),
                    distance_rate / 1e9
                ),
            );
        }
    }
    if by_side.len() >= 2 {
        let per_voxel: Vec<String> = by_side
            .iter()
            .map(|(s, b)| {
                format!(
                    "{s}^3: {:.2}",
                    b.stage("attenuation+encode") * 1e9 / (b.frames as f64 * s.pow(3) as f64)
                )
            })
            .collect();
        r.row(
            "attenuation+encode ns per voxel per frame",
            per_voxel.join(", "),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::fit_line;

    #[test]
    fn fit_line_recovers_a_line_and_averages_noise() {
        let pts: Vec<(f64, f64)> = (0..5).map(|i| (i as f64, 3.0 + 2.0 * i as f64)).collect();
        let (a, b) = fit_line(&pts);
        assert!(
            (a - 3.0).abs() < 1e-12 && (b - 2.0).abs() < 1e-12,
            "{a} {b}"
        );
        // Symmetric ±1 noise around y = x leaves the fit on y = x.
        let noisy = [(0.0, 1.0), (0.0, -1.0), (2.0, 3.0), (2.0, 1.0)];
        let (a, b) = fit_line(&noisy);
        assert!(a.abs() < 1e-12 && (b - 1.0).abs() < 1e-12, "{a} {b}");
    }
}
