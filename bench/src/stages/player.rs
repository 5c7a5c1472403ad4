//! The player: frames/s on the workload packages, plain and crossfade frames timed apart,
//! against the memcpy of a frame.

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use cloudloop_isa::{with_isa, Isa};
use cloudloop_player::{Player, PlayerOptions};

use crate::limits;
use crate::report::{mib, secs, Report};

use super::Ctx;

impl Ctx {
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
        // The traffic floor of a crossfade frame: two source frames' planes read from the
        // package's map and one frame written, with the cheapest arithmetic (a byte max).
        let floor = two_source_floor(&raw, Duration::from_millis(300))?;
        let per_cf = st.cf_s / st.cf_n.max(1) as f64;
        r.row(
            "  floor: read 2 frames' planes from the map, write 1 (byte max, same threads)",
            format!(
                "{:>9} = {:.2}x memcpy; raw crossfade frames = {:.2}x this floor",
                secs(floor),
                floor / mc,
                per_cf / floor
            ),
        );
        // Crossfade frames on each path this CPU has (the same frames on each: tested).
        for isa in Isa::available() {
            let st = with_isa(isa, || play(&raw, base, secs_play / 2.0))?;
            let per = st.cf_s / st.cf_n.max(1) as f64;
            r.row(
                &format!("  {isa}: raw crossfade frames"),
                format!(
                    "{:>7.0} frames/s ({} frames) = {:.2}x memcpy",
                    1.0 / per,
                    st.cf_n,
                    per / mc
                ),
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
        r.row(
            "  => chunk checksums computed while timed (CRC on)",
            format!(
                "{} of {} chunks (each raw chunk is hashed the first time it is shown, then \
                 remembered: Package::check_chunk); crossfade with / without the check {:.2}x",
                st.checks,
                st.chunks,
                (st.cf_s / st.cf_n.max(1) as f64) / (st_nocrc.cf_s / st_nocrc.cf_n.max(1) as f64)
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
}

/// Faults the map of `pkg` in: one byte of every page of every zero-copy plane (the package is
/// in the page cache already, it was just written).
fn fault_in(pkg: &cloudloop_format::Package) {
    let mut touched = 0u64;
    for f in 0..pkg.frames() {
        for c in 0..2 {
            if let Some(b) = pkg.plane_bytes(f, c) {
                touched += b.iter().step_by(4096).map(|&x| u64::from(x)).sum::<u64>();
            }
        }
    }
    black_box(touched);
}

/// Seconds per frame of the memory traffic of a crossfade with none of its arithmetic: for
/// pairs of source frames (f, f + n/2) of `pkg`, every channel plane of both read from the map
/// and `max` written to one output buffer per channel, split over the rayon threads in blocks
/// like the player's blend (mean over at least `min_total`, after [`fault_in`]).
fn two_source_floor(pkg: &Path, min_total: Duration) -> anyhow::Result<f64> {
    use cloudloop_format::Package;
    use rayon::prelude::*;
    let p = Package::open(pkg).with_context(|| format!("opening {}", pkg.display()))?;
    let n = p.frames();
    let planes = |f: usize| -> anyhow::Result<Vec<&[u8]>> {
        (0..2)
            .map(|c| {
                p.plane_bytes(f, c)
                    .context("the floor needs a raw (zero-copy) package")
            })
            .collect()
    };
    fault_in(&p);
    let mut out: Vec<Vec<u8>> = planes(0)?.iter().map(|b| vec![0u8; b.len()]).collect();
    let (mut frames, mut f) = (0u64, 0usize);
    let start = Instant::now();
    while frames < 20 || start.elapsed() < min_total {
        let (a, b) = (planes(f)?, planes((f + n / 2) % n)?);
        for ((o, x), y) in out.iter_mut().zip(&a).zip(&b) {
            o.par_chunks_mut(1 << 16)
                .zip(x.par_chunks(1 << 16))
                .zip(y.par_chunks(1 << 16))
                .for_each(|((o, x), y)| {
                    for ((o, &x), &y) in o.iter_mut().zip(x).zip(y) {
                        *o = x.max(y);
                    }
                });
        }
        black_box(&mut out);
        frames += 1;
        f = (f + 1) % n;
    }
    Ok(start.elapsed().as_secs_f64() / frames as f64)
}

/// Frames/s of a player, split by frame kind.
#[derive(Debug, Default, Clone, Copy)]
struct PlayStats {
    plain_n: u64,
    plain_s: f64,
    cf_n: u64,
    cf_s: f64,
    /// Chunk checksums computed during the timed frames, and the package's chunk count.
    checks: u64,
    chunks: usize,
}

/// Play `pkg` for about `seconds` (after touching every mapped page and a warm-up), timing every
/// `next_frame` call and splitting plain from crossfade frames by `FrameView.spec.b`.
fn play(pkg: &Path, opts: PlayerOptions, seconds: f64) -> anyhow::Result<PlayStats> {
    let mut p =
        Player::open_with(pkg, opts).with_context(|| format!("opening {}", pkg.display()))?;
    fault_in(p.package());
    for _ in 0..2 * p.package().frames() {
        black_box(p.next_frame()?.density.len());
    }
    let mut st = PlayStats {
        chunks: p.package().records().len(),
        ..PlayStats::default()
    };
    let computed = p.package().chunk_checks_computed();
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
    st.checks = p.package().chunk_checks_computed() - computed;
    Ok(st)
}
