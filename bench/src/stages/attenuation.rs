//! Sun attenuation (eq. 3): the O(N) sweep against the per-voxel ray march and memcpy.

use std::hint::black_box;
use std::time::Duration;

use cloudloop_bake::{attenuation, pipeline};
use cloudloop_isa::{with_isa, Isa};

use crate::limits::{self, best_of, time};
use crate::report::{mib, secs, Report};
use crate::synthetic;

use super::Ctx;

impl Ctx {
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
            r.row(
                &format!("attenuation / memcpy ({})", cloudloop_isa::active()),
                format!("{:.1}x", t_att / mc),
            );
            // Each path this CPU has, on the same frame (the same bits on each: tested).
            let mut base = 0.0;
            for isa in Isa::available() {
                let t = with_isa(isa, || {
                    best_of(5, Duration::from_millis(400), || {
                        attenuation::attenuation(black_box(&frame), dims, sun, k, &mut l)
                    })
                });
                if isa == Isa::Baseline {
                    base = t;
                }
                let x = t / mc;
                let line = format!(
                    "{:>9}  {x:.1}x memcpy, {:.2}x faster than {}",
                    secs(t),
                    base / t,
                    Isa::Baseline
                );
                if isa == Isa::best() {
                    r.goal(
                        &format!("{isa}: attenuation / memcpy, max |dL| 0.02"),
                        line,
                        "<= 15x",
                        x <= 15.0,
                    );
                } else {
                    r.row(&format!("{isa}: attenuation"), line);
                }
            }
        }
    }
}
