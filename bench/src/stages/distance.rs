//! Distances D_ij (eq. 1): the production kernel against the naive double loop and the peak.

use std::hint::black_box;
use std::time::Duration;

use cloudloop_bake::distance;
use cloudloop_isa::{with_isa, Isa};

use crate::limits::{best_of, best_of_pair};
use crate::report::{secs, Report};

use super::Ctx;

impl Ctx {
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
        let pb = self.lim.peak_best;
        r.row(
            "  (distance_matrix above runs on)",
            cloudloop_isa::active().to_string(),
        );
        // Each path this CPU has, on the same frames: time, share of its own peak and of the best.
        let mut baseline_rate = 0.0;
        for isa in Isa::available() {
            let Some(p) = self.lim.peaks[isa as usize] else {
                continue;
            };
            // At least 1 s of runs, like the peaks it is compared with (limits::measure_peak).
            let t = with_isa(isa, || {
                best_of(self.cfg.distance_reps, Duration::from_secs(1), || {
                    black_box(distance::distance_matrix(black_box(&refs)));
                })
            });
            let g = flops / t / 1e9;
            if isa == Isa::Baseline {
                baseline_rate = g;
                let pct = 100.0 * g / pc.all;
                r.goal(
                    &format!("{isa}: share of the compiled-ISA peak"),
                    format!(
                        "{:>9}  {g:>6.2} GFLOP/s = {pct:.0}% of {:.1} ({})",
                        secs(t),
                        pc.all,
                        pc.kernel.describe()
                    ),
                    ">= 30%",
                    pct >= 30.0,
                );
            } else {
                r.row(
                    &format!("{isa}: share of its own peak"),
                    format!(
                        "{:>9}  {g:>6.2} GFLOP/s = {:.0}% of {:.1} ({}); {:.2}x {}",
                        secs(t),
                        100.0 * g / p.all,
                        p.all,
                        p.kernel.describe(),
                        g / baseline_rate,
                        Isa::Baseline
                    ),
                );
            }
            if isa == Isa::best() {
                let pct = 100.0 * g / pb.all;
                r.goal(
                    &format!("{isa}: share of the best-ISA FMA peak, all threads"),
                    format!("{pct:.0}% of {:.1} GFLOP/s", pb.all),
                    ">= 40%",
                    pct >= 40.0,
                );
            }
        }
        if let Ok(pool) = rayon::ThreadPoolBuilder::new().num_threads(1).build() {
            let t1 = best_of(1, Duration::from_secs(1), || {
                black_box(pool.install(|| distance::distance_matrix(black_box(&refs))));
            });
            let g1 = flops / t1 / 1e9;
            r.row(
                &format!("distance_matrix on 1 thread ({})", cloudloop_isa::active()),
                format!(
                    "{:>9}  {g1:>6.2} GFLOP/s = {:.0}% of the best-ISA 1-thread peak {:.1}; {:.1}x naive",
                    secs(t1),
                    100.0 * g1 / pb.single,
                    pb.single,
                    tn / t1
                ),
            );
        }
        r.note(
            "  ceiling: eq. 1 is sub + mul + add per pair-voxel, 3 flops in 3 vector ops, and no FMA\n  \
             (bit-identity on every ISA); the FMA peak does 2 flops per op, so on 2 FMA pipes that also\n  \
             add and multiply (Intel) at most 50% of it is reachable; on Zen's 2 FMA/mul + 2 add pipes\n  \
             sub and add share the add pipes: 75% of the FMA peak for avx2/avx512 (Zen 4 splits zmm\n  \
             ops into two 256-bit halves: the same flops per cycle), 37.5% for sse2 (4 lanes)",
        );
    }
}
