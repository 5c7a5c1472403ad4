//! Seamless loops (`cloudloop_player::find_loop`) against the peer's loop, a SideFX-Labs-style
//! half-offset crossfade of the same frames, at L = n (the only length the peer can make), on the
//! shipped steady sample and on a synthetic sequence (120 frames of `cloudloop_synth`); and the loop search at n = L = 2000.
//!
//! Figures, each over the whole loop including the wrap (step `L-1 -> 0`), on the dequantized
//! density of the package's frames `V_i`:
//! * seam: `max_t ‖O_{t+1} − O_t‖²` / `max_i ‖V_{i+1} − V_i‖²` (≤ 1: no jump bigger than the
//!   simulation itself makes);
//! * motion: mean step / mean natural step (1.0 is the simulation's own motion);
//! * ghosting: `mean_t min_i ‖O_t − V_i‖²` / median natural step;
//! * real frames: share of output frames that are an unblended source frame.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use cloudloop_bake::transition::{build_transitions, TransitionOptions};
use cloudloop_format::{playback, Decoder, Package};
use cloudloop_player::{blend, find_loop, find_loop_in, Player, PlayerOptions};
use rayon::prelude::*;

use crate::report::{secs, Report};
use crate::{child, synthetic};

use super::Ctx;

/// Frames and loop length of the search-time measurement (the n = L = 2000).
const SEARCH_FRAMES: usize = 2000;

/// The four figures of one loop.
#[derive(Debug, Clone, Copy)]
struct Figures {
    seam: f64,
    motion: f64,
    ghosting: f64,
    real: f64,
}

impl Ctx {
    pub fn loops(&mut self, r: &mut Report) -> anyhow::Result<()> {
        r.section("seamless loop (L = n) vs a half-offset crossfade loop of the same frames");
        r.note(
            "seam = max step / max natural step; motion = mean step / mean natural step;\n\
             ghosting = mean distance to the nearest source frame / median natural step;\n\
             real = share of unblended source frames. Steps include the wrap L-1 -> 0.\n\
             The endless stream (seed 7, n frames, no wrap) is shown for reference.",
        );
        if let Some(steady) = self.pkg_steady.clone() {
            compare(r, "samples/mantaflow-steady", &steady)?;
        } else {
            r.row("samples/mantaflow-steady", "skipped: samples/ not found");
        }
        // A synthetic sequence of 120 frames (6 emitter periods): the 64^3 one the scaling
        // sweep uses when it exists (--full), else simulated here at 32^3. Its first n frames,
        // n the largest multiple of 2m (n/2 for the peer) at which a loop of exactly n frames
        // exists (the kept leaps may make some lengths impossible: then the next smaller).
        let m = 5usize;
        let want = 120usize;
        let (side, seq) = match self.seqs.iter().find(|(_, p)| p.len() >= want) {
            Some((side, p)) => (*side, p.clone()),
            None => {
                let side = 32;
                let dir = self.tmp.join(format!("seq-loop-{side}"));
                (side, synthetic::write_sequence(&dir, side, want, 0)?.0)
            }
        };
        let mut n = want / (2 * m) * (2 * m);
        while n >= 4 * m {
            let pkg = self.tmp.join(format!("loop-synthetic-{n}.cloudloop"));
            child::bake(
                &self.bins.bake,
                &seq[..n],
                &pkg,
                &child::raw_args([side; 3]),
            )?;
            match find_loop(&Package::open(&pkg)?, n as u64, 0) {
                Ok(_) => {
                    let label = format!("synthetic ({n} frames x {side}^3)");
                    compare(r, &label, &pkg)?;
                    break;
                }
                Err(e) => {
                    r.row(&format!("synthetic, first {n} frames"), format!("{e}"));
                    n -= 2 * m;
                }
            }
        }
        search_time(r)
    }
}

fn compare(r: &mut Report, label: &str, pkg_path: &Path) -> anyhow::Result<()> {
    let pkg = Arc::new(Package::open(pkg_path)?);
    let n = pkg.frames();
    let m = pkg.meta().interval as usize;
    let v = source_frames(&pkg)?;
    let natural: Vec<f64> = v.windows(2).map(|w| dist(&w[0], &w[1])).collect();

    // Ours: the seamless loop of n frames.
    let t0 = Instant::now();
    let lp = find_loop(&pkg, n as u64, 0)?;
    let found = t0.elapsed().as_secs_f64();
    let mut player = Player::with_schedule(pkg.clone(), lp.schedule(), PlayerOptions::default())?;
    let ours = play(&mut player, n)?;
    let ours = figures(&ours, &v, &natural, true, lp.real_frames());

    // The peer: O_t = w_t V_t + (1 - w_t) V_{(t + n/2) mod n}, w_t = 1 - |1 - 2t/n| (0 at the
    // base sequence's seam t = 0, 1 at t = n/2).
    let half: Vec<Vec<f32>> = (0..n)
        .map(|t| {
            let w = 1.0 - (1.0 - 2.0 * t as f64 / n as f64).abs();
            let (a, b) = (&v[t], &v[(t + n / 2) % n]);
            a.iter()
                .zip(b)
                .map(|(&x, &y)| (w * x as f64 + (1.0 - w) * y as f64) as f32)
                .collect()
        })
        .collect();
    let unblended = (0..n)
        .filter(|&t| t == 0 || 2 * t == n) // w = 0 or w = 1
        .count();
    let peer = figures(&half, &v, &natural, true, unblended as f64 / n as f64);

    // Reference: today's endless stream, n frames (no wrap: it never repeats).
    let mut stream = Player::from_shared(
        pkg.clone(),
        PlayerOptions {
            seed: 7,
            ..PlayerOptions::default()
        },
    )?;
    let endless = play(&mut stream, n)?;
    let crossfades = stream.stats().crossfades as f64;
    let endless = figures(&endless, &v, &natural, false, 1.0 - crossfades / n as f64);

    r.row(
        label,
        format!(
            "n = L = {n}, m = {m}; our loop: {} leaps, worst D' {:.4e}, total {:.4e}, found in {}",
            lp.leaps().len(),
            lp.max_cost(),
            lp.total_cost(),
            secs(found)
        ),
    );
    r.row(
        "                      ",
        format!(
            "{:>16} {:>16} {:>16}",
            "seamless loop", "half-offset", "endless stream"
        ),
    );
    let row = |r: &mut Report, what: &str, f: fn(&Figures) -> f64, pct: bool| {
        let cell = |x: f64| {
            if pct {
                format!("{:>15.0}%", 100.0 * x)
            } else {
                format!("{x:>16.3}")
            }
        };
        r.row(
            &format!("  {what}"),
            format!(
                "{} {} {}",
                cell(f(&ours)),
                cell(f(&peer)),
                cell(f(&endless))
            ),
        );
    };
    row(r, "seam", |f| f.seam, false);
    row(r, "motion", |f| f.motion, false);
    row(r, "ghosting", |f| f.ghosting, false);
    row(r, "real frames", |f| f.real, true);
    r.goal(
        &format!("  {label}: loop seam"),
        format!("{:.3}", ours.seam),
        "<= 1.0",
        ours.seam <= 1.0,
    );
    r.goal(
        &format!("  {label}: loop motion"),
        format!("{:.3}", ours.motion),
        "within 10% of 1.0",
        (ours.motion - 1.0).abs() <= 0.1,
    );
    r.goal(
        &format!("  {label}: loop ghosting vs half-offset"),
        format!("{:.3} vs {:.3}", ours.ghosting, peer.ghosting),
        "<= 1/5 of it",
        ours.ghosting <= peer.ghosting / 5.0,
    );
    r.goal(
        &format!("  {label}: loop real frames vs half-offset"),
        format!("{:.0}% vs {:.0}%", 100.0 * ours.real, 100.0 * peer.real),
        "more",
        ours.real > peer.real,
    );
    Ok(())
}

/// The dequantized density of every source frame.
fn source_frames(pkg: &Package) -> anyhow::Result<Vec<Vec<f32>>> {
    let mut dec = Decoder::new().context("creating a zstd decoder")?;
    let mut bytes = vec![0u8; pkg.plane_len(0)];
    (0..pkg.frames())
        .map(|f| {
            pkg.decode_plane(&mut dec, f, 0, &mut bytes)?;
            let mut out = vec![0f32; pkg.voxels()];
            blend::dequantize(&pkg.meta().channels[0], &bytes, &mut out);
            Ok(out)
        })
        .collect()
}

/// The next `n` output frames' dequantized density.
fn play(p: &mut Player, n: usize) -> anyhow::Result<Vec<Vec<f32>>> {
    (0..n)
        .map(|_| {
            let f = p.next_frame()?;
            let mut out = vec![0f32; f.voxels()];
            f.density_f32(&mut out)?;
            Ok(out)
        })
        .collect()
}

/// `‖a − b‖²` in f64.
fn dist(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| {
            let d = x as f64 - y as f64;
            d * d
        })
        .sum()
}

fn figures(o: &[Vec<f32>], v: &[Vec<f32>], natural: &[f64], wrap: bool, real: f64) -> Figures {
    let l = o.len();
    let steps: Vec<f64> = (0..if wrap { l } else { l - 1 })
        .map(|t| dist(&o[t], &o[(t + 1) % l]))
        .collect();
    let max = |x: &[f64]| x.iter().copied().fold(0.0, f64::max);
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let mut sorted = natural.to_vec();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let ghost: Vec<f64> = o
        .par_iter()
        .map(|f| v.iter().map(|s| dist(f, s)).fold(f64::INFINITY, f64::min))
        .collect();
    Figures {
        seam: max(&steps) / max(natural),
        motion: mean(&steps) / mean(natural),
        ghosting: mean(&ghost) / median,
        real,
    }
}

/// The loop search at n = L = 2000 on a synthetic distance matrix: D = squared distances of a
/// 16-dimensional sequence that orbits with a 20-frame period (like the bench's emitter) plus an
/// AR(1) drift per dimension, so that leaps by whole periods are cheap but never free. The
/// transition table is the bake's, default options.
fn search_time(r: &mut Report) -> anyhow::Result<()> {
    let n = SEARCH_FRAMES;
    let dims = 16;
    let mut state = vec![0f64; dims];
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    let mut noise = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let x: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let phase = std::f64::consts::TAU * i as f64 / 20.0;
            for z in state.iter_mut() {
                *z = 0.95 * *z + 0.1 * noise();
            }
            let mut v = state.clone();
            v[0] += phase.cos();
            v[1] += phase.sin();
            v
        })
        .collect();
    let d: Vec<f64> = (0..n * n)
        .into_par_iter()
        .map(|k| {
            let (a, b) = (&x[k / n], &x[k % n]);
            a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum()
        })
        .collect();
    let opts = TransitionOptions::default();
    let m = opts.interval;
    let model = build_transitions(&d, n, &opts)?;
    let t = &model.table;
    let nodes = t.in_component.iter().filter(|&&c| c).count();
    let edges: usize = (0..n)
        .filter(|&i| t.in_component[i])
        .map(|i| t.rows[i].targets.len())
        .sum();
    let c = playback::window_weights(m);
    let t0 = Instant::now();
    let lp = find_loop_in(t, &d, n as u32, m as u32, &c, n as u64, 0)?;
    let secs_found = t0.elapsed().as_secs_f64();
    r.row(
        "loop search, synthetic table",
        format!(
            "n = {n}, m = {m}: {nodes} component nodes, {edges} kept choices; one DP per start \
             would be n·(L/m)·E = {:.1e} steps",
            n as f64 * (n / m) as f64 * edges as f64
        ),
    );
    r.row(
        "  found",
        format!(
            "L = {}: {} leaps, worst D' {:.4e}, total {:.4e}, {:.0}% real frames",
            lp.length(),
            lp.leaps().len(),
            lp.max_cost(),
            lp.total_cost(),
            100.0 * lp.real_frames()
        ),
    );
    r.goal(
        "  find_loop, n = L = 2000",
        secs(secs_found),
        "< 10 s",
        secs_found < 10.0,
    );
    Ok(())
}
