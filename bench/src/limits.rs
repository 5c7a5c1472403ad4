//! The machine's limits, measured in the same run: an arithmetic peak micro-kernel (many
//! independent register-resident `a·b + c` chains) and memory bandwidth (big memcpy, streaming
//! sum), plus the timing helpers every section uses.

use std::hint::black_box;
use std::time::{Duration, Instant};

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
/// (FMA latency 4-5 × 2 pipes; mul+add latency 6-8 with 2 mul + 2 add pipes on Zen).
const CHAINS: usize = 12;

/// One arithmetic peak kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeakKernel {
    /// 4-lane SSE `mul` + `add` (x86_64 baseline).
    MulAdd128,
    /// 8-lane AVX `mul` + `add`.
    MulAdd256,
    /// 8-lane AVX2/FMA3 `vfmadd`.
    Fma256,
    /// 16-lane AVX-512 `vfmadd`.
    Fma512,
    /// Portable scalar-array fallback (not x86_64): f32 `c = c·m + a`, auto-vectorised.
    Portable,
}

impl PeakKernel {
    pub fn describe(self) -> &'static str {
        match self {
            PeakKernel::MulAdd128 => "SSE mul+add, 4 lanes (no FMA in this build)",
            PeakKernel::MulAdd256 => "AVX mul+add, 8 lanes (no FMA in this build)",
            PeakKernel::Fma256 => "AVX2 FMA3, 8 lanes",
            PeakKernel::Fma512 => "AVX-512 FMA, 16 lanes",
            PeakKernel::Portable => "portable f32 mul+add",
        }
    }
    /// Flops per inner iteration: CHAINS vectors × lanes × 2 (one mul and one add, or one FMA).
    fn flops_per_iter(self) -> f64 {
        let lanes = match self {
            PeakKernel::MulAdd128 => 4,
            PeakKernel::MulAdd256 | PeakKernel::Fma256 | PeakKernel::Portable => 8,
            PeakKernel::Fma512 => 16,
        };
        (CHAINS * lanes * 2) as f64
    }

    /// The kernel for the ISA this binary was compiled for (what the production kernels can use).
    pub fn compiled() -> PeakKernel {
        if !cfg!(target_arch = "x86_64") {
            PeakKernel::Portable
        } else if cfg!(target_feature = "avx512f") {
            PeakKernel::Fma512
        } else if cfg!(all(target_feature = "avx2", target_feature = "fma")) {
            PeakKernel::Fma256
        } else if cfg!(target_feature = "avx") {
            PeakKernel::MulAdd256
        } else {
            PeakKernel::MulAdd128
        }
    }

    /// The best kernel this CPU can run (runtime detection): the machine's limit.
    pub fn best_available() -> PeakKernel {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return PeakKernel::Fma512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return PeakKernel::Fma256;
            }
            if std::arch::is_x86_feature_detected!("avx") {
                return PeakKernel::MulAdd256;
            }
            PeakKernel::MulAdd128
        }
        #[cfg(not(target_arch = "x86_64"))]
        PeakKernel::Portable
    }

    fn run(self, iters: u64) -> f32 {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            match self {
                PeakKernel::MulAdd128 => {
                    // SAFETY: SSE is part of the x86_64 baseline.
                    return unsafe { x86::muladd128(iters) };
                }
                PeakKernel::MulAdd256 if has!("avx") => {
                    // SAFETY: AVX was detected at run time.
                    return unsafe { x86::muladd256(iters) };
                }
                PeakKernel::Fma256 if has!("avx2") && has!("fma") => {
                    // SAFETY: AVX2 and FMA were detected at run time.
                    return unsafe { x86::fma256(iters) };
                }
                PeakKernel::Fma512 if has!("avx512f") => {
                    // SAFETY: AVX-512F was detected at run time.
                    return unsafe { x86::fma512(iters) };
                }
                _ => {}
            }
        }
        portable(iters)
    }
}

fn portable(iters: u64) -> f32 {
    let mut acc = [[0f32; 8]; CHAINS];
    for (k, c) in acc.iter_mut().enumerate() {
        *c = [k as f32 * 0.01; 8];
    }
    let (m, a) = (black_box(0.999_999f32), black_box(1e-7f32));
    for _ in 0..iters {
        for c in acc.iter_mut() {
            for v in c.iter_mut() {
                *v = *v * m + a;
            }
        }
    }
    black_box(acc).iter().flatten().sum()
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! `c = c·m + a` on CHAINS register-resident vectors. The accumulators go through
    //! `black_box` at the end so no lane can be optimised away.
    use super::CHAINS;
    use std::arch::x86_64::*;
    use std::hint::black_box;

    #[target_feature(enable = "sse")]
    pub fn muladd128(iters: u64) -> f32 {
        let m = _mm_set1_ps(black_box(0.999_999));
        let a = _mm_set1_ps(black_box(1e-7));
        let mut acc = [_mm_setzero_ps(); CHAINS];
        for (k, c) in acc.iter_mut().enumerate() {
            *c = _mm_set1_ps(k as f32 * 0.01);
        }
        for _ in 0..iters {
            for c in acc.iter_mut() {
                *c = _mm_add_ps(_mm_mul_ps(*c, m), a);
            }
        }
        let acc = black_box(acc);
        acc.iter().fold(0.0, |s, &c| s + _mm_cvtss_f32(c))
    }

    #[target_feature(enable = "avx")]
    pub fn muladd256(iters: u64) -> f32 {
        let m = _mm256_set1_ps(black_box(0.999_999));
        let a = _mm256_set1_ps(black_box(1e-7));
        let mut acc = [_mm256_setzero_ps(); CHAINS];
        for (k, c) in acc.iter_mut().enumerate() {
            *c = _mm256_set1_ps(k as f32 * 0.01);
        }
        for _ in 0..iters {
            for c in acc.iter_mut() {
                *c = _mm256_add_ps(_mm256_mul_ps(*c, m), a);
            }
        }
        let acc = black_box(acc);
        acc.iter().fold(0.0, |s, &c| s + _mm256_cvtss_f32(c))
    }

    #[target_feature(enable = "avx2,fma")]
    pub fn fma256(iters: u64) -> f32 {
        let m = _mm256_set1_ps(black_box(0.999_999));
        let a = _mm256_set1_ps(black_box(1e-7));
        let mut acc = [_mm256_setzero_ps(); CHAINS];
        for (k, c) in acc.iter_mut().enumerate() {
            *c = _mm256_set1_ps(k as f32 * 0.01);
        }
        for _ in 0..iters {
            for c in acc.iter_mut() {
                *c = _mm256_fmadd_ps(*c, m, a);
            }
        }
        let acc = black_box(acc);
        acc.iter().fold(0.0, |s, &c| s + _mm256_cvtss_f32(c))
    }

    #[target_feature(enable = "avx512f")]
    pub fn fma512(iters: u64) -> f32 {
        let m = _mm512_set1_ps(black_box(0.999_999));
        let a = _mm512_set1_ps(black_box(1e-7));
        let mut acc = [_mm512_setzero_ps(); CHAINS];
        for (k, c) in acc.iter_mut().enumerate() {
            *c = _mm512_set1_ps(k as f32 * 0.01);
        }
        for _ in 0..iters {
            for c in acc.iter_mut() {
                *c = _mm512_fmadd_ps(*c, m, a);
            }
        }
        let acc = black_box(acc);
        acc.iter().fold(0.0, |s, &c| s + _mm512_reduce_add_ps(c))
    }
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

/// Measure `kernel` on one thread and on every usable CPU (best of a few ~0.1-0.2 s runs).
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
    let single = best_of(3, Duration::ZERO, || {
        black_box(kernel.run(black_box(iters)));
    });
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let all = best_of(3, Duration::ZERO, || {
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
    fn peak_kernels_run_and_count_flops() {
        // Every kernel the CPU can run gives the same fixed point c = a / (1 - m) ≈ 0.1 per lane.
        for k in [
            PeakKernel::compiled(),
            PeakKernel::best_available(),
            PeakKernel::Portable,
        ] {
            let v = k.run(200_000);
            assert!(v.is_finite() && v > 0.0, "{k:?}: {v}");
        }
        assert_eq!(
            PeakKernel::MulAdd128.flops_per_iter(),
            (CHAINS * 4 * 2) as f64
        );
        assert_eq!(PeakKernel::Fma256.flops_per_iter(), (CHAINS * 8 * 2) as f64);
    }

    #[test]
    fn par_copy_copies() {
        let src: Vec<u8> = (0..3_000_001u32).map(|i| (i * 7) as u8).collect();
        let mut dst = vec![0u8; src.len()];
        par_copy(&mut dst, &src);
        assert_eq!(dst, src);
    }
}
