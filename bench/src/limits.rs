//! The machine's limits, measured in the same run: an arithmetic peak micro-kernel (many
//! independent register-resident `a·b + c` chains) and memory bandwidth (big memcpy, streaming
//! sum), plus the timing helpers every section uses.

use std::hint::black_box;
use std::time::{Duration, Instant};

use cloudloop_isa::Isa;
use rayon::prelude::*;

/// Seconds of one call of `f`.
pub fn time<R>(f: impl FnOnce() -> R) -> (f64, R) {
    let t = Instant::now();
    let r = f();
    (t.elapsed().as_secs_f64(), r)
}

/// Best (minimum) seconds over at least `reps` calls and at least `min_total` of running time
/// (capped at 100 × reps calls). The minimum is the figure least disturbed by other processes on
/// a shared machine.
pub fn best_of(reps: usize, min_total: Duration, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    let mut best = f64::INFINITY;
    let mut k = 0;
    while k < reps || (start.elapsed() < min_total && k < reps * 100) {
        let t = Instant::now();
        f();
        best = best.min(t.elapsed().as_secs_f64());
        k += 1;
    }
    best
}

/// Best seconds of `a` and of `b`, run alternately (a, b, a, b, ...) so that both see the same
/// load drift: `reps` calls each.
pub fn best_of_pair(reps: usize, mut a: impl FnMut(), mut b: impl FnMut()) -> (f64, f64) {
    let (mut ta, mut tb) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..reps.max(1) {
        ta = ta.min(time(&mut a).0);
        tb = tb.min(time(&mut b).0);
    }
    (ta, tb)
}

// ---------------------------------------------------------------------------------------------
// Arithmetic peak.

/// Independent accumulator chains per kernel: enough to cover latency × pipes on current x86
/// (FMA latency 4-5 × 2 pipes; mul+add latency 3 + 3 = 6 with 2 mul + 2 add pipes on Zen, so
/// 12 chains exactly fill them and any hiccup shows: on a Zen 4, 12 chains gave the SSE2
/// mul+add kernel 36 GFLOP/s and 14 gave it 43.8, the 16 flops/cycle peak), and few enough to
/// stay in registers (14 accumulators + the 2 operands fill the 16 xmm/ymm registers of
/// SSE/AVX).
const CHAINS: usize = 14;

/// The arithmetic peak kernel of one ISA ([`cloudloop_isa::Isa`]): CHAINS independent vectors
/// of `lanes` f32, each updated `c = c·m + a` per iteration (one FMA where the ISA has FMA, else
/// one mul and one add), all in registers. Plain safe Rust, compiled for the ISA by
/// [`cloudloop_isa::run_on`] exactly as the production kernels are: the baseline (SSE2, no FMA)
/// is what the build targets, AVX2 and AVX-512 (both with FMA) what the CPU may have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeakKernel {
    pub isa: Isa,
    pub lanes: usize,
    pub fma: bool,
}

impl PeakKernel {
    pub fn for_isa(isa: Isa) -> PeakKernel {
        let (lanes, fma) = match isa {
            Isa::Baseline if cfg!(target_feature = "avx512f") => (16, cfg!(target_feature = "fma")),
            Isa::Baseline if cfg!(target_feature = "avx") => (8, cfg!(target_feature = "fma")),
            Isa::Baseline => (4, cfg!(target_feature = "fma")),
            Isa::Avx2 => (8, true),
            Isa::Avx512 => (16, true),
        };
        PeakKernel { isa, lanes, fma }
    }

    pub fn describe(self) -> String {
        let op = if self.fma { "FMA" } else { "mul+add, no FMA" };
        format!("{} {op}, {} lanes", self.isa, self.lanes)
    }

    /// Flops per inner iteration: CHAINS vectors × lanes × 2 (one mul and one add, or one FMA).
    fn flops_per_iter(self) -> f64 {
        (CHAINS * self.lanes * 2) as f64
    }

    fn run(self, iters: u64) -> f32 {
        cloudloop_isa::run_on(self.isa, Chains { k: self, iters })
    }
}

/// [`chains`] for a [`PeakKernel`], compiled for its ISA.
struct Chains {
    k: PeakKernel,
    iters: u64,
}

impl cloudloop_isa::Kernel for Chains {
    type Output = f32;
    #[inline(always)]
    fn run(self) -> f32 {
        let iters = self.iters;
        match (self.k.lanes, self.k.fma) {
            (16, true) => chains::<16, true>(iters),
            (16, false) => chains::<16, false>(iters),
            (8, true) => chains::<8, true>(iters),
            (8, false) => chains::<8, false>(iters),
            (_, true) => chains::<4, true>(iters),
            (_, false) => chains::<4, false>(iters),
        }
    }
}

/// `c = c·m + a` on CHAINS vectors of W lanes for `iters` iterations. The accumulators go
/// through `black_box` at the end so no lane can be optimised away; `m` and `a` are opaque so
/// nothing is folded. Converges to a/(1-m) = 0.1: no overflow, no subnormals. `FMA` uses
/// `mul_add`, one instruction where the ISA has FMA (never on the baseline: there it would be
/// a libm call).
#[inline(always)]
fn chains<const W: usize, const FMA: bool>(iters: u64) -> f32 {
    let mut acc = [[0f32; W]; CHAINS];
    for (k, c) in acc.iter_mut().enumerate() {
        *c = [k as f32 * 0.01; W];
    }
    let (m, a) = (black_box(0.999_999f32), black_box(1e-7f32));
    // One flat loop over the CHAINS·W lanes: LLVM keeps them in CHAINS registers. (Nested loops
    // over chains and lanes got the chain loop vectorised with gathers and scatters on AVX-512.)
    let lanes = acc.as_flattened_mut();
    for _ in 0..iters {
        for v in lanes.iter_mut() {
            *v = if FMA { v.mul_add(m, a) } else { *v * m + a };
        }
    }
    black_box(acc).iter().flatten().sum()
}

/// Measured arithmetic peak of one kernel.
#[derive(Debug, Clone, Copy)]
pub struct Peak {
    pub kernel: PeakKernel,
    /// GFLOP/s on one thread.
    pub single: f64,
    /// GFLOP/s with one thread per usable CPU, all running at once.
    pub all: f64,
    pub threads: usize,
}

/// Measure `kernel` on one thread and on every usable CPU (best of at least 6 ~0.1-0.2 s runs
/// and 1 s each: on a VM the 2-thread figure of a best of 3 varied 157-182 GFLOP/s from run to
/// run, and a peak measured low flatters every share of it).
pub fn measure_peak(kernel: PeakKernel, seconds: f64) -> Peak {
    // Calibrate the iteration count to ~`seconds` per run.
    let mut iters = 1u64 << 16;
    loop {
        let (t, _) = time(|| black_box(kernel.run(black_box(iters))));
        if t > 0.02 {
            iters = ((iters as f64) * seconds / t).max(1.0) as u64;
            break;
        }
        iters *= 4;
    }
    let flops = kernel.flops_per_iter() * iters as f64;
    let single = best_of(6, Duration::from_secs(1), || {
        black_box(kernel.run(black_box(iters)));
    });
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let all = best_of(6, Duration::from_secs(1), || {
        std::thread::scope(|s| {
            for _ in 0..threads {
                s.spawn(|| black_box(kernel.run(black_box(iters))));
            }
        });
    });
    Peak {
        kernel,
        single: flops / single / 1e9,
        all: flops * threads as f64 / all / 1e9,
        threads,
    }
}

// ---------------------------------------------------------------------------------------------
// Memory.

/// Copy `src` into `dst` on every rayon thread (contiguous blocks).
pub fn par_copy(dst: &mut [u8], src: &[u8]) {
    const BLOCK: usize = 1 << 20;
    dst.par_chunks_mut(BLOCK)
        .zip(src.par_chunks(BLOCK))
        .for_each(|(d, s)| d.copy_from_slice(s));
}

/// Best seconds to copy `bytes` bytes, single-threaded `copy_from_slice` and [`par_copy`]; the
/// smaller of the two is the reference a parallel stage is compared with.
pub fn memcpy_seconds(bytes: usize, min_total: Duration) -> (f64, f64) {
    let src: Vec<u8> = (0..bytes).map(|i| (i * 31 + 7) as u8).collect();
    let mut dst = vec![0u8; bytes];
    dst.copy_from_slice(&src); // fault the pages in
    let single = best_of(5, min_total, || {
        dst.copy_from_slice(black_box(&src));
        black_box(&mut dst);
    });
    let par = best_of(5, min_total, || {
        par_copy(&mut dst, black_box(&src));
        black_box(&mut dst);
    });
    (single, par)
}

/// Best seconds to copy `bytes` bytes from memory that is not in the cache (single-threaded and
/// [`par_copy`]): every repetition reads the next `bytes` of a source pool of at least 256 MiB
/// (far beyond the last-level cache) into the same destination, as a player reads the frames
/// of a package far bigger than the cache into its reused buffers.
pub fn memcpy_cold_seconds(bytes: usize, min_total: Duration) -> (f64, f64) {
    let slots = (256usize << 20).div_ceil(bytes.max(1)).max(4);
    let pool: Vec<u8> = (0..bytes * slots).map(|i| (i * 31 + 7) as u8).collect();
    let mut dst = vec![0u8; bytes];
    dst.copy_from_slice(&pool[..bytes]);
    let mut k = 0usize;
    let mut next = || {
        k = (k + 1) % slots;
        k * bytes
    };
    let single = best_of(5, min_total, || {
        let o = next();
        dst.copy_from_slice(black_box(&pool[o..o + bytes]));
        black_box(&mut dst);
    });
    let par = best_of(5, min_total, || {
        let o = next();
        par_copy(&mut dst, black_box(&pool[o..o + bytes]));
        black_box(&mut dst);
    });
    (single, par)
}

/// Sum of f32 with 16 independent lanes (vectorises; read-bandwidth bound on big arrays).
pub fn stream_sum(v: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let chunks = v.chunks_exact(16);
    let tail: f32 = chunks.remainder().iter().sum();
    for c in chunks {
        for (a, &x) in acc.iter_mut().zip(c) {
            *a += x;
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Memory bandwidth figures, GB/s (10⁹ bytes per second).
#[derive(Debug, Clone, Copy)]
pub struct Bandwidth {
    pub bytes: usize,
    /// Bytes copied per second (each byte is read once and written once).
    pub copy_single: f64,
    pub copy_all: f64,
    /// Bytes read per second by a streaming sum.
    pub read_single: f64,
    pub read_all: f64,
}

pub fn measure_bandwidth(bytes: usize) -> Bandwidth {
    let (cs, cp) = memcpy_seconds(bytes, Duration::from_millis(300));
    let v: Vec<f32> = (0..bytes / 4).map(|i| (i % 1000) as f32).collect();
    let rs = best_of(5, Duration::from_millis(300), || {
        black_box(stream_sum(black_box(&v)));
    });
    let rp = best_of(5, Duration::from_millis(300), || {
        let s: f32 = v.par_chunks(1 << 18).map(stream_sum).sum();
        black_box(s);
    });
    let gb = bytes as f64 / 1e9;
    Bandwidth {
        bytes,
        copy_single: gb / cs,
        copy_all: gb / cp,
        read_single: gb / rs,
        read_all: gb / rp,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stream_sum_matches_a_plain_sum() {
        for n in [0usize, 1, 15, 16, 17, 1000] {
            let v: Vec<f32> = (0..n).map(|i| (i % 7) as f32).collect();
            let want: f32 = v.iter().sum();
            assert_eq!(stream_sum(&v), want, "n = {n}");
        }
    }

    #[test]
    fn peak_kernel_runs_and_counts_flops() {
        for isa in Isa::available() {
            let k = PeakKernel::for_isa(isa);
            // 200000 iterations of c = c·m + a from c ≤ 0.11 stay near the fixed point 0.1.
            let v = k.run(200_000);
            let n = (CHAINS * k.lanes) as f32;
            assert!(v.is_finite() && v > 0.0 && v < 0.2 * n, "{k:?}: {v}");
            assert_eq!(k.flops_per_iter(), (CHAINS * k.lanes * 2) as f64);
        }
        let start: f32 = (0..CHAINS).map(|i| 4.0 * i as f32 * 0.01).sum();
        assert!((chains::<4, false>(0) - start).abs() < 1e-5);
    }

    #[test]
    fn par_copy_copies() {
        let src: Vec<u8> = (0..3_000_001u32).map(|i| (i * 7) as u8).collect();
        let mut dst = vec![0u8; src.len()];
        par_copy(&mut dst, &src);
        assert_eq!(dst, src);
    }
}
