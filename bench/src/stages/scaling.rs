//! How the bake's cost grows with the frame count n and the grid N, and what that predicts.

use std::path::{Path, PathBuf};

use cloudloop_bake::distance;

use crate::child::{self, BakeRun};
use crate::report::{mib, secs, Report};
use crate::synthetic;
use crate::Config;

use super::Ctx;

const GIB: f64 = 1024.0 * 1024.0 * 1024.0;
/// Memory budget for the "largest sequence that bakes" estimate.
const BUDGET_BYTES: f64 = 24.0 * GIB;

impl Ctx {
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
